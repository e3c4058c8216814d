"""The drive's authority (core.teleop.drive): stamps, commanders, motion limits, e-stop, gains."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.config.robot import load_chain
from robo_teleop.core.teleop.drive import (
    FUTURE_TOLERANCE_S,
    Drive,
    DriveSettings,
    commander_reason,
    gain_bound_reason,
    step_towards,
)

CHAIN = load_chain('puma560')
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
DT = 1e-3
#: slave_sim's default gains (nodes/slave_sim.py; not imported: core tests need no rclpy).
DEFAULT_KP = [2500.0, 2500.0, 600.0, 40.0, 25.0, 4.0]
DEFAULT_KD = [100.0, 100.0, 20.0, 0.4, 0.2, 0.02]


def tool(q):
    return CHAIN.fk_fast(q)[:3, 3]


def make_drive(**changes) -> Drive:
    drive = Drive(velocity_limit=CHAIN.velocity_limit, lower=CHAIN.lower, upper=CHAIN.upper,
                  effort_limit=CHAIN.effort_limit, tool_position=tool,
                  settings=DriveSettings(**changes))
    drive.reset(HOME)
    return drive


joint_targets = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(
    lambda d: np.clip(HOME + np.array(d) * 1.5, CHAIN.lower, CHAIN.upper))


# -- motion limits -------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(target=joint_targets, scale=st.floats(0.01, 1.0), tool_speed=st.floats(0.05, 2.0))
def test_set_point_speed_never_exceeds_the_joint_or_tool_limits(target, scale, tool_speed):
    drive = make_drive(velocity_scale=scale, max_tool_speed=tool_speed)
    s, p = drive.set_point.copy(), tool(drive.set_point)
    for _ in range(200):
        new, v = drive.follow(target, np.zeros(6), DT)
        assert np.all(np.abs(new - s) <= CHAIN.velocity_limit * scale * DT * (1 + 1e-9))
        assert np.all(np.abs(v) <= CHAIN.velocity_limit * scale * (1 + 1e-9))
        p_new = tool(new)
        assert np.linalg.norm(p_new - p) <= tool_speed * DT * (1 + 1e-6)
        s, p = new, p_new


@settings(max_examples=25, deadline=None)
@given(target=joint_targets)
def test_it_converges_to_a_reachable_command_and_stays(target):
    drive = make_drive()
    for _ in range(20000):
        s, _ = drive.follow(target, np.zeros(6), DT)
        if np.array_equal(s, target):
            break
    np.testing.assert_array_equal(s, target)
    np.testing.assert_array_equal(drive.follow(target, np.zeros(6), DT)[0], target)


def test_a_far_command_is_approached_along_the_straight_joint_line():
    drive = make_drive(max_tool_speed=10.0)
    target = HOME + np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    for i in range(300):
        s, v = drive.follow(target, np.zeros(6), DT)
        # along the line: joint 2 moves half as far as joint 1, whatever the speed
        assert (s - HOME)[1] == pytest.approx(0.5 * (s - HOME)[0], rel=1e-9)
        if i == 0:          # from rest, not at once at full speed
            assert v[0] == pytest.approx(CHAIN.velocity_limit[0] * DT / 0.2)
    # at full speed by stop_time_s: joint 1 binds (2.0 rad/s), joint 2 at half that
    np.testing.assert_allclose(v[:2], [CHAIN.velocity_limit[0], CHAIN.velocity_limit[0] / 2])
    assert drive.limit(HOME, target, DT)[1] < 1.0


def test_a_command_within_one_step_is_taken_exactly_with_its_velocity():
    # The controller's commands move at half the joint limits: not changed by the drive.
    drive = make_drive()
    v = 0.5 * CHAIN.velocity_limit * np.array([0.1, 0.1, 0.1, 0.0, 0.0, 0.0])
    target = HOME + v * DT
    s, sv = drive.follow(target, v, DT)
    np.testing.assert_array_equal(s, target)
    np.testing.assert_array_equal(sv, v)


def test_a_command_velocity_over_the_limits_is_scaled_down():
    drive = make_drive()
    v = 3.0 * CHAIN.velocity_limit * np.array([1.0, 0, 0, 0, 0, 0])
    _, sv = drive.follow(HOME, v, DT)
    assert np.max(np.abs(sv) / CHAIN.velocity_limit) == pytest.approx(1.0)


def test_step_towards_is_exact_within_reach_and_proportional_beyond():
    s, k = step_towards(np.zeros(2), np.array([0.1, -0.05]), np.array([0.2, 0.2]))
    assert k == 1.0 and s.tolist() == [0.1, -0.05]
    s, k = step_towards(np.zeros(2), np.array([1.0, -0.5]), np.array([0.1, 0.1]))
    assert k == pytest.approx(0.1) and s == pytest.approx([0.1, -0.05])


# -- the controlled stop and the e-stop ----------------------------------------------------

def test_estop_decelerates_within_the_limits_then_holds():
    drive = make_drive(max_tool_speed=10.0)
    target = HOME + np.array([1.0, 0, 0, 0, 0, 0])
    for _ in range(200):
        drive.follow(target, np.zeros(6), DT)
    v0 = drive.velocity[0]
    assert v0 == pytest.approx(CHAIN.velocity_limit[0])
    drive.estop()
    assert drive.gate(target, drive.set_point) == 'e-stop (call /slave_sim/release)'
    speeds = []
    for _ in range(400):
        _, v = drive.stop(DT)
        speeds.append(v[0])
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds) <= 1e-12)                    # only slows down
    decel = -np.diff(np.r_[v0, speeds]) / DT
    assert decel.max() <= CHAIN.velocity_limit[0] / drive.settings.stop_time_s * 1.0001
    stopped_at = int(np.argmax(speeds == 0.0))
    assert speeds[stopped_at] == 0.0
    assert stopped_at * DT <= drive.settings.stop_time_s + 2 * DT
    held = drive.set_point.copy()
    for _ in range(10):
        np.testing.assert_array_equal(drive.stop(DT)[0], held)


def test_release_then_only_an_aligned_command_is_followed():
    drive = make_drive()
    drive.estop()
    measured = HOME.copy()
    assert drive.gate(HOME, measured) is not None
    assert drive.release() is True and drive.release() is False
    far = HOME + np.array([0.0, 0.3, 0, 0, 0, 0])
    reason = drive.gate(far, measured)
    assert 'resume_window 0.02 rad' in reason and 'joint 2 is 0.300 rad off' in reason
    assert drive.resume_pending
    assert drive.gate(None, measured) is not None
    near = HOME + 0.019
    assert drive.gate(near, measured) is None and not drive.resume_pending
    assert drive.gate(far, measured) is None           # following again: limits apply


def test_a_second_commander_holds_and_then_waits_for_alignment():
    drive = make_drive()
    reason = commander_reason(['/bilateral_controller', '/foo'], 'bilateral_controller')
    assert drive.gate(HOME, HOME, reason) == 'second commander /foo on slave/joint_command'
    assert 'waiting' in drive.gate(HOME + 0.1, HOME)
    assert drive.gate(HOME + 0.001, HOME) is None


@pytest.mark.parametrize('publishers, owner, expected', [
    ([], 'bilateral_controller', None),
    (['/bilateral_controller'], 'bilateral_controller', None),
    (['/robot/bilateral_controller'], 'bilateral_controller', None),
    (['/robot/bilateral_controller'], '/bilateral_controller',
     'commander /robot/bilateral_controller on slave/joint_command is not command_owner '
     '/bilateral_controller'),
    (['/probe'], 'bilateral_controller',
     'commander /probe on slave/joint_command is not command_owner bilateral_controller'),
    (['/foo', '/bilateral_controller'], 'bilateral_controller',
     'second commander /foo on slave/joint_command'),
    (['/bilateral_controller', '/bilateral_controller'], 'bilateral_controller',
     '2 publishers named bilateral_controller on slave/joint_command'),
])
def test_commander_reason(publishers, owner, expected):
    assert commander_reason(publishers, owner) == expected


# -- stamps --------------------------------------------------------------------------------

@pytest.mark.parametrize('stamp, now, words', [
    (0.0, 100.0, 'zero stamp'),
    (99.9, 100.0, '100.0 ms old, over command_max_age_s 50 ms'),
    (100.0 + FUTURE_TOLERANCE_S + 1e-3, 100.0, 'ms in the future'),
])
def test_bad_stamps_are_refused(stamp, now, words):
    assert words in make_drive().admit(stamp, now)


@pytest.mark.parametrize('stamp', [100.0, 99.951, 100.004])
def test_fresh_stamps_are_admitted(stamp):
    assert make_drive().admit(stamp, 100.0) is None


# -- effort and settings ---------------------------------------------------------------------

def test_effort_is_bounded_by_gravity_plus_the_margin():
    drive = make_drive(effort_margin=0.1)
    g = np.array([0.0, 23.2, 1.0, 0.0, 0.03, 0.0])
    bound = np.abs(g) + 0.1 * CHAIN.effort_limit
    np.testing.assert_allclose(drive.bound_effort(g, g), g)             # g passes
    np.testing.assert_allclose(drive.bound_effort(10 * CHAIN.effort_limit, g), bound)
    np.testing.assert_allclose(drive.bound_effort(-10 * CHAIN.effort_limit, g), -bound)


def test_a_bad_setting_raises_and_changes_nothing():
    drive = make_drive()
    for change in ({'velocity_scale': 0.0}, {'velocity_scale': 1.5}, {'max_tool_speed': -1},
                   {'effort_margin': 2.0}, {'resume_window': float('nan')}, {'nope': 1}):
        with pytest.raises(ValueError):
            drive.configure(**change)
    assert drive.settings == DriveSettings()
    drive.configure(velocity_scale=0.5)
    np.testing.assert_allclose(drive.max_velocity, 0.5 * CHAIN.velocity_limit)


# -- gains ----------------------------------------------------------------------------------

def test_gain_bound_accepts_the_defaults_and_refuses_the_wrist_past_its_stable_kd():
    # Effective inertias of the PUMA 560 at home (PyBullet, 1 / diag(M^-1)).
    M = np.array([1.968, 1.423, 0.3432, 1.822e-3, 6.381e-4, 3.994e-5])
    assert gain_bound_reason(DEFAULT_KP, DEFAULT_KD, M, DT) is None
    # the physics at 250 Hz: the defaults' wrist is past the bound (joint 5 first; b = 2.0
    # for joint 6), a quarter of its damping (b as at 1 kHz) is not
    assert 'of joint 5' in gain_bound_reason(DEFAULT_KP, DEFAULT_KD, M, 4 * DT)
    assert gain_bound_reason(DEFAULT_KP, np.array(DEFAULT_KD) / 4, M, 4 * DT) is None
    kd = np.array(DEFAULT_KD)
    assert gain_bound_reason(DEFAULT_KP, 2.5 * kd, M, DT) is None   # held in PyBullet at 3.5x
    kd[5] = 3.1 * kd[5]
    assert 'kd of joint 6' in gain_bound_reason(DEFAULT_KP, kd, M, DT)
    kp = np.array(DEFAULT_KP)
    kp[3] = 5000.0
    assert 'kp of joint 4' in gain_bound_reason(kp, DEFAULT_KD, M, DT)
    with pytest.raises(ValueError):
        gain_bound_reason(DEFAULT_KP, DEFAULT_KD, np.zeros(6), DT)


def test_late_commands_are_caught_up_without_a_velocity_spike():
    # A sender at 0.4 rad/s on joint 1 whose commands come late now and then (2-3 steps
    # of motion at once): the set-point catches up within the limits, and the velocity the
    # servo is given stays the sender's (kd turned the set-point's one-step catch-up speed
    # into torque spikes at the effort limit).
    drive = make_drive()
    v = np.array([0.4, 0.2, 0.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    command, caught_up = HOME.copy(), 0
    for i in range(2000):
        if rng.random() < 0.7:            # this step's command came (with the late ones)
            command = HOME + v * (i + 1) * DT
        s, sv = drive.follow(command, v, DT)
        np.testing.assert_allclose(sv, v, rtol=0, atol=1e-12)
        caught_up += np.array_equal(s, command)
    assert caught_up > 1000
    np.testing.assert_array_equal(drive.follow(command, v, DT)[0], command)


def test_the_velocity_is_held_to_the_tool_speed_while_the_set_point_is_limited():
    drive = make_drive(max_tool_speed=0.05)
    v = 0.5 * CHAIN.velocity_limit * np.array([1.0, 0, 0, 0, 0, 0])
    target = HOME.copy()
    for _ in range(200):
        target = target + v * DT
        s, sv = drive.follow(target, v, DT)
        assert np.linalg.norm(tool(s + sv * DT) - tool(s)) <= 0.05 * DT * (1 + 1e-6)
    assert not np.array_equal(s, target)      # the tool speed held it back
