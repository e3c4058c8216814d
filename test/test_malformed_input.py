"""Malformed input never ends a node (issue 25 item 5; docs/design.md, "Bad input and
faults"): a truncated (12-byte) or garbage CDR packet on each raw subscription of each
node is refused, counted on its status, and every process is alive 5 s later."""
from __future__ import annotations

import os
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from ros_harness import Collector, has_status_from, status_of, wait_until
from sensor_msgs.msg import JointState

from robo_teleop.ros.qos import RELIABLE_QOS

TRUNCATED = b'\x00\x01\x00\x00' + b'\x07' * 8             # 12 bytes: a header cut short
GARBAGE = b'\x00\x01\x00\x00' + bytes(range(7, 250, 3))   # little-endian, nonsense lengths
RANDOM = os.urandom(64)                                      # not even an encapsulation

# Two groups, so that no node there publishes a topic whose bad packets are judged: a
# node that takes only the newest sample (polled) would skip a bad one a valid one
# followed. (node, topic, message type, the status source that counts it)
GROUPS = {
    'loop_consumers': (
        ('kinematics', '/slave/joint_states', JointState, 'slave/joint_states'),
        ('bilateral_controller', '/master/pose', PoseStamped, 'master/pose'),
        ('bilateral_controller', '/slave/joint_states', JointState, 'slave/joint_states'),
        ('trajectory_generator', '/slave/joint_states', JointState, None),  # read on a goal
        ('bilateral_controller', '/master/port_energy', Vector3Stamped, 'master/port_energy'),
    ),
    'drive_and_device': (
        ('slave_sim', '/slave/joint_command', JointState, 'joint_command'),
        ('master_device', '/master/force_feedback', WrenchStamped, 'master/force_feedback'),
        ('master_device', '/slave/port_energy', Vector3Stamped, 'slave/port_energy'),
    ),
}


@pytest.mark.parametrize('group', sorted(GROUPS))
def test_bad_cdr_on_every_raw_subscription_is_counted_and_ends_no_process(
        group, ros_context, spin, node_process):
    cases = GROUPS[group]
    names = sorted({c[0] for c in cases})
    probe = Node('malformed_probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    pubs = {topic: probe.create_publisher(msg_type, topic, RELIABLE_QOS)
            for _, topic, msg_type, _ in cases}
    spin(probe)
    procs = {name: node_process(name) for name in names}
    assert wait_until(lambda: all(has_status_from(status, n) for n in names), 60.0), \
        {n: p.output[-1500:] for n, p in procs.items()}
    readers = {}
    for _, topic, *_ in cases:
        readers[topic] = readers.get(topic, 0) + 1
    assert wait_until(lambda: all(pubs[t].get_subscription_count() >= n
                                  for t, n in readers.items()), 20.0)
    for _ in range(5):
        for pub in pubs.values():
            for raw in (TRUNCATED, GARBAGE, RANDOM):
                pub.publish(raw)
                time.sleep(0.01)       # one at a time: a polled reader takes each
    time.sleep(5.0)
    dead = {n: p.output[-3000:] for n, p in procs.items() if not p.alive()}
    assert not dead, dead
    for name, _, _, source in cases:
        if source is None:
            continue
        values = status_of(status, name)
        assert int(values.get(f'rejected.{source}', 0)) >= 3, (name, source, values)
        assert 'malformed' in values.get('last_rejection', '') or int(
            values['rejected_total']) >= 3, values
