"""kinematics node over real DDS: ee pose from joint states, IK round trip, refusals."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import DEEP_SENSOR_QOS, Collector, wait_until
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from robo_teleop.config.robot import load_chain
from robo_teleop.nodes.kinematics import Kinematics
from robo_teleop.ros.conversions import (
    make_joint_state,
    pose_to_transform,
    sec_to_stamp,
    transform_to_pose,
)
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

CHAIN = load_chain('puma560')
NAMES = list(CHAIN.joint_names)
Q = np.radians([10, -55, 50, 20, -75, 30])


@pytest.fixture
def graph(ros_context, spin):
    node = Kinematics(context=ros_context)
    user = Node('user', context=ros_context)
    io = {
        'joints': user.create_publisher(JointState, '/slave/joint_states', SENSOR_QOS),
        'request': user.create_publisher(PoseStamped, '/kinematics/ik_request', RELIABLE_QOS),
        'pose': Collector(user, PoseStamped, '/slave/ee_pose', DEEP_SENSOR_QOS),
        'solution': Collector(user, JointState, '/kinematics/ik_solution', RELIABLE_QOS),
        'status': Collector(user, DiagnosticArray, '/teleop/status', RELIABLE_QOS),
        'markers': Collector(user, MarkerArray, '/visualization/markers', RELIABLE_QOS),
    }
    spin(node, user)
    assert wait_until(lambda: io['request'].get_subscription_count() == 1
                      and io['joints'].get_subscription_count() == 1, 10.0)
    return node, io


def publish_joints(io, q, n=20, stamp=12.5):
    for _ in range(n):
        io['joints'].publish(make_joint_state(NAMES, q, stamp=sec_to_stamp(stamp)))


def kinematics_status(io):
    for msg in reversed(io['status'].messages):
        for s in msg.status:
            if s.name == '/kinematics':
                return {kv.key: kv.value for kv in s.values}, s.message
    return None, None


def test_ee_pose_is_the_fk_of_the_joint_states(graph):
    _, io = graph
    publish_joints(io, Q)
    msg = io['pose'].wait_for(1, 10.0)[-1]
    assert msg.header.frame_id == 'slave_base'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)   # copied
    np.testing.assert_allclose(pose_to_transform(msg.pose), CHAIN.fk(Q), atol=1e-12)


def test_ik_round_trip_keeps_the_request_header(graph):
    _, io = graph
    publish_joints(io, Q)
    io['pose'].wait_for(1, 10.0)
    target = CHAIN.fk(Q + 0.05)
    req = PoseStamped()
    req.header.frame_id, req.header.stamp = 'slave_base', sec_to_stamp(42.25)
    req.pose = transform_to_pose(target)
    io['request'].publish(req)
    sol = io['solution'].wait_for(1, 10.0)[-1]
    assert sol.header.stamp == req.header.stamp and sol.header.frame_id == 'slave_base'
    q = np.array(sol.position)
    np.testing.assert_allclose(CHAIN.fk(q), target, atol=1e-9)
    np.testing.assert_allclose(q, Q + 0.05, atol=1e-9)   # the seed's branch


def test_unreachable_request_gets_empty_solution_and_a_reason(graph):
    _, io = graph
    req = PoseStamped()
    req.header.frame_id = 'slave_base'
    req.pose.position.x, req.pose.orientation.w = 3.0, 1.0
    io['request'].publish(req)
    sol = io['solution'].wait_for(1, 10.0)[-1]
    assert len(sol.position) == 0
    assert wait_until(lambda: 'unreachable' in (kinematics_status(io)[0] or {}).get(
        'last_rejection', ''), 5.0)


def test_bad_joint_states_are_rejected_and_publish_nothing(graph):
    node, io = graph
    bad = make_joint_state(NAMES, [0, 0, math.nan, 0, 0, 0])
    for _ in range(5):
        io['joints'].publish(bad)
    assert wait_until(lambda: node.rejections['slave/joint_states'] >= 1, 5.0)
    assert len(io['pose']) == 0
    wrong = make_joint_state(NAMES[:5], np.zeros(5))
    io['joints'].publish(wrong)
    assert wait_until(lambda: node.rejections['slave/joint_states'] >= 2, 5.0)
    assert len(io['pose']) == 0


def test_status_names_singularities_and_markers_show_frames(graph):
    _, io = graph
    q = Q.copy()
    q[4] = 0.0                     # wrist singular
    publish_joints(io, q)
    assert wait_until(lambda: 'wrist' in (kinematics_status(io)[1] or ''), 5.0)
    values, _ = kinematics_status(io)
    assert float(values['wrist_measure']) < 1e-9 and 'wrist' in values['singular']
    assert int(values['joint_states_received']) >= 1      # what ee_pose_divisor counts
    markers = io['markers'].wait_for(1, 5.0)[-1].markers[0]
    assert len(markers.points) == 2 * 3 * (CHAIN.n + 2)   # frames 0..6 and the tool


def test_ee_pose_divisor_publishes_every_nth_joint_state(graph):
    node, io = graph
    io['pose'].messages.clear()
    assert node.set_parameters([Parameter('ee_pose_divisor', value=4)])[0].successful
    assert not node.set_parameters([Parameter('ee_pose_divisor', value=0)])[0].successful
    start = node._states
    for k in range(40):
        io['joints'].publish(make_joint_state(NAMES, Q, stamp=sec_to_stamp(20.0 + k * 1e-3)))
        time.sleep(0.002)
    assert wait_until(lambda: node._states - start >= 30, 5.0)
    time.sleep(0.2)
    received = node._states - start
    assert received // 4 - 1 <= len(io['pose']) <= received // 4 + 1


def test_marker_rate_takes_effect_when_set_and_zero_stops_them(graph):
    node, io = graph
    publish_joints(io, Q)
    io['markers'].wait_for(1, 5.0)
    assert node.set_parameters([Parameter('marker_rate_hz', value=0.0)])[0].successful
    time.sleep(0.2)                                  # one queued before the set may land
    io['markers'].messages.clear()
    time.sleep(0.5)
    assert len(io['markers']) == 0                   # 0: no markers
    assert node.set_parameters([Parameter('marker_rate_hz', value=50.0)])[0].successful
    io['markers'].messages.clear()
    time.sleep(1.0)
    assert 25 <= len(io['markers']) <= 60            # about 50 in a second


def test_the_robot_is_fixed_once_the_node_runs(graph):
    node, _ = graph
    result = node.set_parameters([Parameter('robot', value='robots/other.yaml')])[0]
    assert not result.successful and 'read-only' in result.reason
    assert node.get_parameter('robot').value == 'robots/puma560.yaml'
