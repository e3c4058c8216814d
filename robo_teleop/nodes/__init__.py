"""One module per node: a Node subclass and main(); ROS plumbing only."""
