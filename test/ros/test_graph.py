"""The graph helpers: QoS matched to the publishers, message classes, hidden topics."""
from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import JointState

from robo_teleop.ros.graph import adapted_qos, is_hidden, message_class
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS


@pytest.mark.parametrize('publishers, reliable, latched', [
    ([RELIABLE_QOS], True, False),
    ([LATCHED_QOS], True, True),
    ([LATCHED_QOS, RELIABLE_QOS], True, False),     # one volatile publisher: volatile
    ([RELIABLE_QOS, SENSOR_QOS], False, False),     # one best-effort publisher: best effort
    ([], False, False),
])
def test_adapted_qos_matches_every_publisher(publishers, reliable, latched):
    qos = adapted_qos(publishers, depth=7)
    assert qos.depth == 7
    assert (qos.reliability == ReliabilityPolicy.RELIABLE) is reliable
    assert (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL) is latched


def test_message_class_finds_installed_types_and_names_missing_ones():
    assert message_class('sensor_msgs/msg/JointState') is JointState
    for bad in ('sensor_msgs/msg/NoSuchType', 'no_pkg/msg/X', 'JointState'):
        with pytest.raises(ValueError, match='is not installed'):
            message_class(bad)


def test_hidden_topics():
    assert is_hidden('/_private/x') and is_hidden('/a/_b')
    assert not is_hidden('/slave/joint_states')
