"""core.cartesian_path: straight lines in position, SLERP in orientation, joints on one branch."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.core.kinematics.ik import ik_closest, ik_decoupled
from robo_teleop.core.math.quaternions import quat_slerp, quat_to_rot, rot_to_quat
from robo_teleop.core.math.rotations import rotation_distance, rpy_to_rot
from robo_teleop.core.planning.cartesian_path import (
    cartesian_path,
    cartesian_trajectory,
    limited_time_scaling,
    line_poses,
)
from robo_teleop.core.planning.profiles import PROFILES

HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
LIMITS = dict(v_max=0.5, a_max=2.0, w_max=1.5, dw_max=5.0,
              joint_v_max=PUMA.velocity_limit, joint_a_max=10.0, rate_hz=100.0)
LINE_TOL = 1e-6   # m, the bound


def _goal(q0, dp, rpy):
    T0 = PUMA.fk(q0)
    Tf = T0.copy()
    Tf[:3, 3] += dp
    Tf[:3, :3] = rpy_to_rot(*rpy) @ T0[:3, :3]
    return T0, Tf


def _distance_to_segment(P, a, b):
    d = b - a
    s = np.clip(((P - a) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(P - (a + s[:, None] * d), axis=1)


small = st.floats(-0.12, 0.12)
tilt = st.floats(-0.15, 0.15)   # keeps joint 5 (-75 deg at home) inside +-100 deg


@settings(max_examples=25, deadline=None)
@given(st.tuples(small, small, small), st.tuples(tilt, tilt, tilt),
       st.sampled_from(PROFILES))
def test_the_executed_line_stays_within_1e6_m_of_the_line(dp, rpy, profile):
    dp = np.array(dp)
    if np.linalg.norm(dp) < 1e-3:
        dp = dp + [0.01, 0.0, 0.0]
    T0, Tf = _goal(HOME, dp, rpy)
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, profile=profile, **LIMITS)
    if not out.success:
        # Refused only when, independently, the start's branch cannot hold the goal in limits
        # (a lower, tilted goal drives joint 5 past its limit on the home branch).
        branch = ik_closest(PUMA, T0, HOME).branch
        goal = next(sol for sol in ik_decoupled(PUMA, Tf) if sol.branch == branch)
        assert not goal.within_limits, out.reason
        return
    traj = out.trajectory
    # at the knots and between them, interpolated as the controller does (quintic Hermite)
    t = np.linspace(traj.t0, traj.tf, 20 * len(traj.times))
    q, _, _ = traj.sample(t)
    F = PUMA.fk_batch(q)
    assert _distance_to_segment(F[:, :3, 3], T0[:3, 3], Tf[:3, 3]).max() <= LINE_TOL
    # it starts where the arm is and ends at the goal
    assert np.allclose(traj.positions[0], HOME, atol=1e-9)
    assert np.allclose(PUMA.fk(traj.positions[-1]), Tf, atol=1e-9)
    # orientation at each knot is the SLERP at that knot's progress along the line
    P = PUMA.fk_batch(traj.positions)
    s = ((P[:, :3, 3] - T0[:3, 3]) @ dp) / (dp @ dp)
    for Fk, sk in zip(P[::10], s[::10]):
        R = quat_to_rot(quat_slerp(rot_to_quat(T0[:3, :3]), rot_to_quat(Tf[:3, :3]),
                                   min(max(sk, 0.0), 1.0)))
        assert rotation_distance(Fk[:3, :3], R) < 1e-6


def test_joint_velocities_and_accelerations_match_finite_differences_of_the_ik():
    T0, Tf = _goal(HOME, [0.1, 0.2, -0.1], [0.2, -0.1, 0.3])
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='quintic', **LIMITS)
    traj, scaling = out.trajectory, out.scaling
    h = 1e-4
    for i in range(5, len(traj.times) - 5, 17):
        t = traj.times[i]
        qs = []
        for tt in (t - h, t, t + h):
            s = scaling.sample(tt)[0]
            qs.append(ik_closest(PUMA, line_poses(T0, Tf, [s])[0], traj.positions[i]).q)
        fd_v = (qs[2] - qs[0]) / (2 * h)
        fd_a = (qs[2] - 2 * qs[1] + qs[0]) / h ** 2
        assert np.allclose(traj.velocities[i], fd_v, atol=1e-6)
        assert np.allclose(traj.accelerations[i], fd_a, atol=1e-3)


def test_joint_limits_slow_the_line_down_and_are_respected():
    T0, Tf = _goal(HOME, [0.1, 0.25, 0.15], [0.3, -0.2, 0.4])
    tight = dict(LIMITS, joint_v_max=0.3, joint_a_max=1.0)
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='quintic', **tight)
    free = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='quintic', **LIMITS)
    assert out.success and out.stretch > 1.0
    assert out.trajectory.duration == pytest.approx(free.trajectory.duration * out.stretch,
                                                    rel=1e-9)
    assert np.all(np.abs(out.trajectory.velocities) <= 0.3 + 1e-12)
    assert np.all(np.abs(out.trajectory.accelerations) <= 1.0 + 1e-12)
    # a duration too short for the joints is refused, not stretched
    short = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='quintic',
                                 duration=free.trajectory.duration, **tight)
    assert not short.success and short.trajectory is None
    assert 'too short for the joint limits' in short.reason


def test_tool_limits_set_the_duration():
    T0, Tf = _goal(HOME, [0.2, 0.0, 0.0], [0.0, 0.0, 0.0])
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='quintic',
                               **dict(LIMITS, v_max=0.1, a_max=100.0))
    # rest-to-rest quintic peak speed is 15/8 L / T: T = 1.875 * 0.2 / 0.1
    assert out.trajectory.duration == pytest.approx(3.75)
    P = PUMA.fk_batch(out.trajectory.positions)[:, :3, 3]
    speeds = np.linalg.norm(np.diff(P, axis=0), axis=1) * 100.0
    assert speeds.max() <= 0.1 * 1.001


def test_a_line_through_the_wrist_singularity_is_refused():
    qa = np.radians([10.0, -40.0, 30.0, 20.0, 25.0, 0.0])
    qb = qa * [1, 1, 1, 1, -1, 1]          # q5 from +25 to -25 deg: theta5 passes 0
    # sampled finely, the wrist measure |sin theta5| falls below the tolerance
    path = cartesian_path(PUMA, PUMA.fk(qa), PUMA.fk(qb), qa, max_step=0.0005)
    assert not path.success
    assert 'near the wrist singularity' in path.reason
    assert 0.0 < path.failed_at < 1.0
    assert len(path.q) < len(path.s)
    # sampled coarsely, q4 and q6 flip between samples instead: refused as well
    coarse = cartesian_path(PUMA, PUMA.fk(qa), PUMA.fk(qb), qa, max_step=0.01)
    assert not coarse.success and 'wrist singularity' in coarse.reason


def test_a_joint_limit_on_the_branch_is_named():
    # rotating the tool down past joint 5's -100 deg limit: only another branch reaches it
    T0, Tf = _goal(HOME, [0.0, 0.0, 0.0625], [0.0, 0.5, 0.0])
    path = cartesian_path(PUMA, T0, Tf, HOME)
    assert not path.success
    assert 'IK branch hits the limits of joint 5' in path.reason


def test_an_unreachable_goal_is_refused_with_where():
    T0 = PUMA.fk(HOME)
    Tf = T0.copy()
    Tf[:3, 3] = [1.5, 0.0, 0.2]
    path = cartesian_path(PUMA, T0, Tf, HOME)
    assert not path.success and path.reason.startswith('unreachable at s =')
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, **LIMITS)
    assert not out.success and out.trajectory is None and 'unreachable' in out.reason


def test_path_samples_respect_the_steps_and_stay_on_one_branch():
    T0, Tf = _goal(HOME, [0.0, 0.3, 0.0], [0.0, 0.0, 0.5])
    path = cartesian_path(PUMA, T0, Tf, HOME, max_step=0.01, max_angle_step=0.01)
    assert path.success
    P = path.poses
    assert np.max(np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)) <= 0.01 + 1e-12
    angles = [rotation_distance(a[:3, :3], b[:3, :3]) for a, b in zip(P[:-1], P[1:])]
    assert max(angles) <= 0.01 + 1e-12
    assert len(path.s) == 1 + math.ceil(0.5 / 0.01)
    assert np.allclose(PUMA.fk_batch(path.q), P, atol=1e-9)
    branch = ik_closest(PUMA, T0, HOME).branch
    assert path.branch == branch


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(PROFILES), st.floats(0.2, 5.0), st.floats(0.5, 20.0))
def test_limited_time_scaling_respects_its_bounds(profile, sdot_max, sddot_max):
    s = limited_time_scaling(profile, sdot_max, sddot_max)
    t = np.linspace(s.t0, s.tf, 2001)
    pos, vel, acc = s.sample(t)
    assert pos[0] == pytest.approx(0.0, abs=1e-12) and pos[-1] == pytest.approx(1.0)
    assert np.max(np.abs(vel)) <= sdot_max * (1 + 1e-9)
    if profile != 'linear':     # the linear profile's acceleration is an impulse
        assert np.max(np.abs(acc)) <= sddot_max * (1 + 1e-9)
        # and one of them is reached: it is the fastest
        assert (np.max(np.abs(vel)) >= sdot_max * 0.99 or
                np.max(np.abs(acc)) >= sddot_max * 0.99)


# --- bad input ----------------------------------------------------------------------------

def test_same_pose_is_t0_equals_tf():
    T0 = PUMA.fk(HOME)
    with pytest.raises(ValueError, match=r'same pose: nothing to move \(t0 = tf\)'):
        cartesian_trajectory(PUMA, T0, T0, HOME, **LIMITS)


def test_bad_durations_and_lspb_speeds():
    with pytest.raises(ValueError, match='duration must be > 0'):
        limited_time_scaling('cubic', 1.0, 1.0, duration=0.0)
    with pytest.raises(ValueError, match='too short: the limits need at least'):
        limited_time_scaling('cubic', 1.0, 1.0, duration=0.5)
    with pytest.raises(ValueError, match='V = 0.3 is too small for an LSPB'):
        limited_time_scaling('lspb', 1.0, 10.0, duration=3.0, V=0.3)   # needs V > 1/3
    with pytest.raises(ValueError, match='is too large for an LSPB'):
        limited_time_scaling('lspb', 10.0, 100.0, duration=2.0, V=1.5)
    with pytest.raises(ValueError, match='beyond the limits'):
        limited_time_scaling('lspb', 0.6, 100.0, duration=2.0, V=0.9)
    with pytest.raises(ValueError, match='min_time computes its own duration'):
        limited_time_scaling('min_time', 1.0, 1.0, duration=2.0)
    with pytest.raises(ValueError, match='V .* applies only to the lspb profile'):
        limited_time_scaling('cubic', 1.0, 1.0, duration=2.0, V=0.7)
    with pytest.raises(ValueError, match="unknown profile 'septic'"):
        limited_time_scaling('septic', 1.0, 1.0)


def test_infeasible_lspb_speed_on_a_line():
    T0, Tf = _goal(HOME, [0.1, 0.0, 0.0], [0.0, 0.0, 0.0])
    # over 2 s a 0.1 m line needs 0.05 < V <= 0.1 m/s
    with pytest.raises(ValueError, match='too small for an LSPB'):
        cartesian_trajectory(PUMA, T0, Tf, HOME, profile='lspb', duration=2.0, V=0.04,
                             **LIMITS)
    out = cartesian_trajectory(PUMA, T0, Tf, HOME, profile='lspb', duration=2.0, V=0.08,
                               **LIMITS)
    assert out.success and out.trajectory.duration == pytest.approx(2.0)


def test_bad_poses_and_limits():
    T0 = PUMA.fk(HOME)
    bad = T0.copy()
    bad[:3, :3] *= 2.0
    with pytest.raises(ValueError, match='T_goal'):
        cartesian_path(PUMA, T0, bad, HOME)
    nan = T0.copy()
    nan[0, 3] = np.nan
    with pytest.raises(ValueError, match='T_start'):
        cartesian_path(PUMA, nan, T0, HOME)
    with pytest.raises(ValueError, match=r'q_seed must have shape \(6\)'):
        cartesian_path(PUMA, T0, T0, HOME[:5])
    with pytest.raises(ValueError, match='max_step must be > 0'):
        cartesian_path(PUMA, T0, T0, HOME, max_step=0.0)
    Tf = T0.copy()
    Tf[0, 3] += 0.1
    with pytest.raises(ValueError, match='v_max must be > 0'):
        cartesian_trajectory(PUMA, T0, Tf, HOME, **dict(LIMITS, v_max=-1.0))
    with pytest.raises(ValueError, match='joint_v_max and joint_a_max must be > 0'):
        cartesian_trajectory(PUMA, T0, Tf, HOME, **dict(LIMITS, joint_a_max=0.0))
    with pytest.raises(ValueError, match=r's must lie in \[0, 1\]'):
        line_poses(T0, Tf, [0.5, 1.5])
