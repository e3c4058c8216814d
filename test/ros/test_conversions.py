"""Message <-> numpy conversions: quaternion order, name matching, refusals."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.ros.conversions import (
    arrays_to_pose,
    arrays_to_twist,
    arrays_to_wrench,
    joint_state_to_arrays,
    make_joint_state,
    pose_to_arrays,
    pose_to_transform,
    sec_to_stamp,
    stamp_to_sec,
    transform_to_pose,
    twist_to_arrays,
    wrench_to_arrays,
)

NAMES = [f'joint_{i}' for i in range(1, 7)]
finite = st.floats(-10, 10, allow_nan=False)


def test_ros_quaternion_is_xyzw_core_is_wxyz():
    pose = Pose()
    # 90 deg about z: ROS (x, y, z, w) = (0, 0, sin 45, cos 45)
    pose.orientation.z = pose.orientation.w = math.sqrt(0.5)
    _, q = pose_to_arrays(pose)
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    np.testing.assert_allclose(pose_to_transform(pose)[:3, :3],
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


@given(st.lists(finite, min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
           lambda q: np.linalg.norm(q) > 0.1))
def test_transform_pose_round_trip(p, q):
    q = np.array(q) / np.linalg.norm(q)
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(q)
    T[:3, 3] = p
    np.testing.assert_allclose(pose_to_transform(transform_to_pose(T)), T, atol=1e-12)


def test_joint_state_matched_by_name_not_position():
    msg = make_joint_state(NAMES[::-1], position=np.arange(6.0)[::-1])
    pos, vel, eff = joint_state_to_arrays(msg, NAMES)
    np.testing.assert_array_equal(pos, np.arange(6.0))
    assert vel is None and eff is None


@pytest.mark.parametrize('msg, reason', [
    (make_joint_state(NAMES[:5], position=np.zeros(5)), r"lack \['joint_6'\]"),
    (make_joint_state(NAMES, position=np.zeros(6)[:4]), 'position has 4 values for 6 names'),
    (make_joint_state(NAMES, position=[0, 0, math.nan, 0, 0, 0]), 'position contains NaN'),
    (make_joint_state(NAMES, velocity=np.zeros(6)), 'position is empty'),
    (make_joint_state(NAMES + ['joint_1'], position=np.zeros(7)), 'duplicate joint names'),
])
def test_bad_joint_states_are_refused(msg, reason):
    with pytest.raises(ValueError, match=reason):
        joint_state_to_arrays(msg, NAMES)


def test_non_unit_or_nan_pose_is_refused():
    pose = arrays_to_pose([0, 0, 0], [2, 0, 0, 0])
    with pytest.raises(ValueError, match='not a unit quaternion'):
        pose_to_arrays(pose)
    pose = arrays_to_pose([0, math.inf, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match='NaN or Inf'):
        pose_to_arrays(pose)


def test_twist_and_wrench_round_trip_and_refuse_nan():
    v, w = twist_to_arrays(arrays_to_twist([1, 2, 3], [4, 5, 6]))
    np.testing.assert_array_equal(np.r_[v, w], np.arange(1.0, 7.0))
    f, n = wrench_to_arrays(arrays_to_wrench([1, 2, 3], [4, 5, 6]))
    np.testing.assert_array_equal(np.r_[f, n], np.arange(1.0, 7.0))
    with pytest.raises(ValueError, match='wrench contains NaN'):
        wrench_to_arrays(arrays_to_wrench([math.nan, 0, 0], [0, 0, 0]))
    with pytest.raises(ValueError, match='twist contains NaN'):
        twist_to_arrays(arrays_to_twist([0, 0, 0], [0, -math.inf, 0]))


@given(st.floats(0, 2e9, allow_nan=False))
def test_stamp_round_trip(t):
    assert abs(stamp_to_sec(sec_to_stamp(t)) - t) < 1e-6


# -- joint trajectories ---------------------------------------------------------------
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from robo_teleop.ros.conversions import (  # noqa: E402
    arrays_to_joint_trajectory,
    joint_trajectory_to_arrays,
    sec_to_duration,
)


def test_joint_trajectory_round_trip_matched_by_name():
    rng = np.random.default_rng(3)
    times = np.array([0.0, 0.25, 1.5])
    pos, vel, acc = (rng.normal(size=(3, 6)) for _ in range(3))
    msg = arrays_to_joint_trajectory(NAMES[::-1], times, pos[:, ::-1], vel[:, ::-1],
                                     acc[:, ::-1])
    t, p, v, a = joint_trajectory_to_arrays(msg, NAMES)
    np.testing.assert_allclose(t, times)
    for got, want in ((p, pos), (v, vel), (a, acc)):
        np.testing.assert_array_equal(got, want)
    assert sec_to_duration(1.5).sec == 1 and sec_to_duration(1.5).nanosec == 500_000_000


def test_empty_velocities_read_as_zero():
    msg = JointTrajectory(joint_names=NAMES, points=[JointTrajectoryPoint(positions=[0.1] * 6)])
    _, _, v, a = joint_trajectory_to_arrays(msg, NAMES)
    assert not v.any() and not a.any()


@pytest.mark.parametrize('msg, reason', [
    (JointTrajectory(joint_names=NAMES), 'no points'),
    (JointTrajectory(joint_names=['x'] * 6, points=[JointTrajectoryPoint(positions=[0.0] * 6)]),
     'trajectory joints'),
    (JointTrajectory(joint_names=NAMES, points=[JointTrajectoryPoint(positions=[0.0] * 5)]),
     'point 0 has 5 positions for 6 joints'),
    (JointTrajectory(joint_names=NAMES, points=[JointTrajectoryPoint(
        positions=[0.0] * 6, velocities=[0.0, math.nan, 0, 0, 0, 0])]), 'NaN or Inf'),
])
def test_bad_joint_trajectories_are_refused(msg, reason):
    with pytest.raises(ValueError, match=reason):
        joint_trajectory_to_arrays(msg, NAMES)
