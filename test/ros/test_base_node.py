"""ros.base_node: what every node shares; here, what a node that cannot start leaves."""
from __future__ import annotations

import pytest
from rclpy.node import Node
from std_msgs.msg import String

from robo_teleop.ros.base_node import StartupError, TeleopNode


class _Refuses(TeleopNode):
    made: list[Node] = []

    def __init__(self, **kwargs) -> None:
        super().__init__('refuses', **kwargs)
        self.create_publisher(String, 'refuses/out', 10)
        _Refuses.made.append(self)
        raise StartupError('no')


def test_a_node_that_refuses_to_start_is_destroyed_before_the_error_reaches_the_caller(
        ros_context):
    _Refuses.made.clear()
    with pytest.raises(StartupError, match='no'):
        _Refuses(context=ros_context)
    node = _Refuses.made[0]
    assert [*node.publishers, *node.subscriptions, *node.timers, *node.services] == []
    probe = Node('probe', context=ros_context)
    try:
        assert 'refuses' not in probe.get_node_names()
    finally:
        probe.destroy_node()

