"""ROS plumbing shared by the nodes: QoS, parameters, status, conversions, spinning."""
