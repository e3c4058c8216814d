"""TeleopController without ROS: a kinematic slave that reaches each command next cycle.

The same behaviours are checked again over DDS with the simulated arm in
test/nodes/test_bilateral_controller.py.
"""
from __future__ import annotations

import numpy as np
import pytest
from robots import PUMA as CHAIN

from robo_teleop.core.kinematics.dynamics import gravity_torques
from robo_teleop.core.math.rotations import rot_x
from robo_teleop.core.planning.multi_axis import synchronized_profiles
from robo_teleop.core.teleop.teleop_controller import TeleopConfig, TeleopController

HOME = np.radians([0, -55, 50, 0, -75, 0])
DT = 0.001


class Rig:
    """Controller + kinematic slave + a scripted master pose."""

    def __init__(self, q0=HOME, **cfg) -> None:
        # The whole of the joint velocity limits unless a test says otherwise.
        self.c = TeleopController(CHAIN, TeleopConfig(**{'velocity_scale': 1.0, **cfg}))
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.c.update_slave(self.q, self.qd)
        self.t = 0.0
        self.T_m = np.eye(4)

    def step(self, *, master=True, follow=True):
        self.t += DT
        if master:
            self.c.update_master(self.T_m.copy(), np.zeros(3), self.t)
        r = self.c.step(self.t, DT)
        if follow:
            self.qd = (r.q - self.q) / DT
            self.q = r.q
        self.c.update_slave(self.q, self.qd)
        return r

    def tool(self):
        return CHAIN.fk(self.q)[:3, 3]


def test_position_mode_scales_master_motion_and_tracks():
    rig = Rig(scale=2.0)
    rig.step()
    x0 = rig.tool()
    errors = []
    for k in range(1500):                       # 0.05 m/s at the hand, 0.1 m/s at the tool
        rig.T_m[0, 3] = 0.05 * (k + 1) * DT
        r = rig.step()
        errors.append(r.tracking_error)
        assert not r.hold_reason
    np.testing.assert_allclose(rig.tool() - x0, [2.0 * 0.075, 0, 0], atol=2e-4)
    assert np.sqrt(np.mean(np.square(errors))) <= 2e-3


def test_clutch_reengagement_moves_the_tool_less_than_a_millimetre():
    rig = Rig(scale=2.0)
    for _ in range(50):
        rig.step()
    rig.c.update_clutch(True)
    rig.step()
    held = rig.tool()
    for k in range(300):                        # reposition the hand by 3 cm while clutched
        rig.T_m[1, 3] = 0.03 * (k + 1) / 300
        rig.step()
        assert np.linalg.norm(rig.tool() - held) < 1e-9
    rig.c.update_clutch(False)
    for _ in range(20):
        rig.step()
    assert np.linalg.norm(rig.tool() - held) <= 1e-3
    rig.T_m[1, 3] += 0.01                       # and it follows again, from where it held
    for _ in range(400):
        rig.step()
    np.testing.assert_allclose(rig.tool() - held, [0, 0.02, 0], atol=2e-4)


def test_a_clutch_handled_late_takes_effect_where_the_hand_was_at_its_stamp():
    # The controller handles poses stamped with the master's clock; the press (stamped at
    # 0.10 s) and the release (0.40 s) are handled only after the hand has moved on: the
    # reposition between their stamps goes into the offset, as if handled at once.
    rig = Rig(scale=2.0)
    stamps = []

    def step_at(y):
        rig.T_m[1, 3] = y
        rig.t += DT
        rig.c.update_master(rig.T_m.copy(), np.zeros(3), rig.t, stamp=rig.t)
        stamps.append(rig.t)
        r = rig.c.step(rig.t, DT)
        rig.qd, rig.q = (r.q - rig.q) / DT, r.q
        rig.c.update_slave(rig.q, rig.qd)

    for _ in range(100):                       # 0.1 s still: the press comes at 0.10 s
        step_at(0.0)
    x_press = rig.tool()
    for k in range(300):                       # the hand repositions 3 cm by 0.40 s ...
        step_at(0.03 * (k + 1) / 300)
    for _ in range(100):                       # ... and holds till 0.50 s
        step_at(0.03)
    rig.c.update_clutch(True, stamp=0.100)     # both messages handled now, late
    rig.c.update_clutch(False, stamp=0.400)
    for _ in range(600):                       # the slave goes back where it was at the press
        step_at(0.03)
    np.testing.assert_allclose(rig.tool(), x_press, atol=5e-4)
    for k in range(100):                       # and follows from there
        step_at(0.03 + 0.01 * (k + 1) / 100)
    for _ in range(300):
        step_at(0.04)
    np.testing.assert_allclose(rig.tool() - x_press, [0, 0.02, 0], atol=5e-4)


def test_a_clutch_without_a_stamp_takes_effect_at_the_newest_pose():
    rig = Rig(scale=2.0)
    for _ in range(50):
        rig.step()
    rig.T_m[1, 3] = 0.01
    for _ in range(200):
        rig.step()
    rig.c.update_clutch(True, stamp=123.0)     # no pose near this stamp: the newest
    rig.step()
    held = rig.tool()
    for k in range(100):
        rig.T_m[1, 3] = 0.01 + 0.02 * (k + 1) / 100
        rig.step()
    np.testing.assert_allclose(rig.tool(), held, atol=1e-9)


def test_stale_master_holds_within_two_cycles_and_zeroes_the_force():
    rig = Rig(master_timeout_s=0.05)
    for _ in range(100):
        rig.step()
    t_last = rig.t
    held_at = None
    for _ in range(100):
        r = rig.step(master=False)
        if r.hold_reason:
            held_at = rig.t
            assert 'stale' in r.hold_reason
            assert np.all(r.force == 0.0)
            break
    assert held_at is not None and held_at - t_last <= 0.05 + 2 * DT + 1e-9
    q_hold = rig.q.copy()
    for _ in range(50):
        r = rig.step(master=False)
        assert np.all(r.force == 0.0)
    np.testing.assert_array_equal(rig.q, q_hold)


def test_master_returning_after_a_stale_period_glides_back_without_a_jump():
    rig = Rig(scale=2.0, rejoin_speed=0.05)
    for _ in range(50):
        rig.step()
    x_mapped0 = rig.tool()
    for _ in range(100):
        rig.step(master=False)
    rig.T_m[:3, 3] = [0.01, -0.01, 0.005]         # the hand moved meanwhile
    path = []
    for _ in range(1000):
        r = rig.step()
        path.append(rig.tool())
    speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / DT
    assert speeds.max() <= 0.05 * 1.05            # the gap closes no faster than rejoin_speed
    # and the mapping was kept: the tool ends where mu * master motion says
    np.testing.assert_allclose(rig.tool(), x_mapped0 + 2.0 * rig.T_m[:3, 3], atol=1e-4)
    assert 'rejoining' not in r.limited


def test_rate_mode_inside_the_deadband_commands_zero_velocity():
    rig = Rig(mode='rate', rate_deadband=0.005, rate_gamma=4.0)
    rig.step()
    q0 = rig.q.copy()
    rig.T_m[0, 3] = 0.004                       # inside the deadband
    for _ in range(200):
        r = rig.step()
        assert np.allclose(r.qd, 0.0)
        assert r.force[0] < 0                   # the centering spring pulls back
    np.testing.assert_array_equal(rig.q, q0)
    rig.T_m[0, 3] = 0.015                       # 1 cm past it: 4 cm/s along +x
    x0 = rig.tool()
    for _ in range(500):
        rig.step()
    np.testing.assert_allclose(rig.tool() - x0, [0.04 * 0.5, 0, 0], atol=1e-3)


def test_path_through_the_wrist_singularity_never_flips_the_wrist():
    # A tool path whose joint-space origin passes q5 = 0 (the wrist singularity).
    q_start = np.radians([0, -55, 50, 10, 20, 0])
    q_end = np.radians([0, -50, 45, 10, -20, 0])
    rig = Rig(q0=q_start, scale=1.0)
    rig.T_m = CHAIN.fk(q_start)
    rig.step()
    qs, speeds = [], []
    for k in range(1, 3001):
        s = k / 3000
        rig.T_m = CHAIN.fk((1 - s) * q_start + s * q_end)
        r = rig.step()
        qs.append(r.q.copy())
        speeds.append(np.abs(r.qd))
    qs = np.array(qs)
    assert np.max(np.abs(np.diff(qs, axis=0))) <= CHAIN.velocity_limit.max() * DT + 1e-12
    # no flip: q4 and q6 never swing by anything like pi
    assert np.ptp(qs[:, 3]) < 0.5 and np.ptp(qs[:, 5]) < 0.5
    assert np.max(speeds) <= np.max(CHAIN.velocity_limit)


def test_unreachable_target_holds_and_says_so():
    rig = Rig(scale=2.0, workspace_lower=(-5, -5, -5), workspace_upper=(5, 5, 5))
    rig.step()
    rig.T_m[0, 3] = 1.0                         # 2 m further out: beyond the reach
    r = rig.step()
    assert r.hold_reason.startswith('unreachable')
    assert np.all(r.force == 0.0)


def test_workspace_box_clamps_the_target():
    rig = Rig(scale=2.0, workspace_upper=(0.45, 0.9, 1.1))
    rig.step()
    rig.T_m[0, 3] = 0.2
    for _ in range(2000):
        r = rig.step()
    assert 'workspace' in r.limited
    assert rig.tool()[0] <= 0.45 + 1e-6


def test_the_workspace_box_moved_while_running_clamps_the_next_targets():
    rig = Rig(scale=2.0)
    rig.step()
    with pytest.raises(ValueError, match='must be < upper'):
        rig.c.set_workspace((0.5, -0.9, -0.4), (0.45, 0.9, 1.1))    # crossed: nothing changes
    assert rig.c.config.workspace_upper == (0.9, 0.9, 1.1)
    rig.c.set_workspace((-0.9, -0.9, -0.4), (0.45, 0.9, 1.1))
    rig.T_m[0, 3] = 0.2
    for _ in range(2000):
        r = rig.step()
    assert 'workspace' in r.limited and rig.tool()[0] <= 0.45 + 1e-6


def test_commands_respect_joint_and_velocity_limits():
    rig = Rig(scale=3.0, velocity_scale=0.5)
    v_max = 0.5 * CHAIN.velocity_limit
    prev = rig.q.copy()
    limited = []
    for k in range(2000):
        rig.T_m[:3, 3] = 0.08 * np.array([np.sin(k * 0.01), np.cos(k * 0.013) - 1, 0.3])
        r = rig.step()
        assert np.all(np.abs(r.q - prev) <= v_max * DT + 1e-12)
        assert np.all(r.q >= CHAIN.lower + 0.1 - 1e-12) and np.all(r.q <= CHAIN.upper - 0.1)
        # The feed-forward is g at the command sent, whether the step was limited (g
        # computed again) or not (g from the singularity measure's frames).
        np.testing.assert_allclose(r.effort, gravity_torques(CHAIN, r.q), rtol=0, atol=1e-12)
        limited.append('velocity' in r.limited)
        prev = r.q
    assert 0 < sum(limited) < len(limited)


def test_a_joint_margin_set_while_running_takes_effect_next_cycle():
    rig = Rig()
    assert 'joint_limits' not in rig.step().limited
    rig.c.config.joint_margin = 0.5          # joint 5 at home is 0.44 rad off its limit
    r = rig.step()
    assert 'joint_limits' in r.limited
    for _ in range(300):
        r = rig.step()
    assert r.q[4] == pytest.approx(CHAIN.lower[4] + 0.5, abs=1e-12)


def test_without_gravity_feedforward_the_effort_is_zero():
    rig = Rig(gravity_feedforward=False)
    for k in range(50):
        rig.T_m[0, 3] = 0.05 * (k + 1) * DT
        np.testing.assert_array_equal(rig.step().effort, 0.0)


def test_orientation_follows_unscaled_and_rate_limited():
    rig = Rig(scale=2.0, orientation_rate=1.0)
    rig.step()
    R0 = CHAIN.fk(rig.q)[:3, :3]
    rig.T_m[:3, :3] = rot_x(0.2)                # the hand turns 0.2 rad at once
    rig.step()
    R1 = CHAIN.fk(rig.q)[:3, :3]
    assert np.degrees(np.arccos((np.trace(R0.T @ R1) - 1) / 2)) <= np.degrees(1.0 * DT) + 1e-6
    for _ in range(400):
        rig.step()
    R2 = CHAIN.fk(rig.q)[:3, :3]
    np.testing.assert_allclose(R2, rot_x(0.2) @ R0, atol=1e-6)   # same angle, not 2x


@pytest.mark.parametrize('fraction', [0.5, 0.999, 1.001, 2.0])
def test_a_turn_just_inside_the_rate_limit_is_followed_and_one_just_outside_is_limited(
        fraction):
    # Either side of the cheap trace test that lets most cycles skip the rotation vector.
    rig = Rig(scale=2.0, orientation_rate=1.0)
    rig.step()
    R_cmd = rig.c.R_cmd.copy()
    turn = fraction * 1.0 * DT
    rig.T_m[:3, :3] = rot_x(turn) @ rig.T_m[:3, :3]
    rig.step()
    step = np.arccos(np.clip((np.trace(R_cmd.T @ rig.c.R_cmd) - 1) / 2, -1, 1))
    np.testing.assert_allclose(step, min(turn, 1.0 * DT), rtol=1e-6)


def test_mode_changes_do_not_jump():
    rig = Rig()
    for _ in range(20):
        rig.step()
    rig.c.set_mode('hold')
    for _ in range(20):
        r = rig.step()
        assert r.hold_reason == 'hold mode'
    before = rig.tool()
    rig.T_m[:3, 3] = [0.03, 0.02, -0.01]
    rig.step()
    rig.c.set_mode('position')
    for _ in range(10):
        rig.step()
    assert np.linalg.norm(rig.tool() - before) < 1e-6


def test_trajectory_mode_arrives_at_the_goal():
    rig = Rig(mode='trajectory')
    goal = HOME + np.radians([20, 10, -10, 30, 15, -20])
    traj = synchronized_profiles(HOME, goal, profile='quintic', v_max=CHAIN.velocity_limit * 0.3,
                                 a_max=np.full(6, 2.0))
    rig.c.set_trajectory(traj, rig.t)
    steps = int((traj.duration + 0.2) / DT)
    for _ in range(steps):
        rig.step()
    np.testing.assert_allclose(rig.q, goal, atol=1e-9)


def test_blocked_slave_pushes_the_master_back_within_the_force_limit():
    rig = Rig(scale=2.0, kp_force=150.0, force_limit=3.3)
    rig.step()
    forces = []
    for k in range(400):                        # the hand pushes +x, the slave cannot move
        rig.T_m[0, 3] = 0.05 * (k + 1) / 400
        forces.append(rig.step(follow=False).force)
    forces = np.array(forces)
    assert forces[-1][0] < -1.0                 # opposes the push
    assert np.all(np.linalg.norm(forces, axis=1) <= 3.3 + 1e-9)


def _lead(rig, r) -> float:
    return float(np.abs(r.q - rig.q).max())


def test_a_slave_that_falls_behind_is_waited_for():
    # The slave stops for 0.4 s (its drives saturated, its simulator starved) while the hand
    # moves on at 0.1 m/s: the command leads it by the limit at most, then follows again.
    rig = Rig(scale=2.0, following_error_limit=0.02)
    rig.step()
    leads, limited = [], set()
    for k in range(1200):
        rig.T_m[1, 3] = 0.1 * (k + 1) * DT
        r = rig.step(follow=not 200 <= k < 600)
        leads.append(_lead(rig, r))
        limited.update(r.limited)
        if 200 <= k < 600:
            assert leads[-1] <= 0.02 and r.following_error == pytest.approx(leads[-1])
    assert 'following' in limited
    assert max(leads[:200]) < 0.02 / 2            # free following never meets the limit
    assert max(leads[800:]) < 1e-12 and not r.limited   # caught up: the limit is off again
    assert r.tracking_error < 1e-3


def test_a_command_past_the_limit_may_go_back_towards_the_slave():
    rig = Rig(scale=2.0, following_error_limit=0.02)
    rig.step()
    for k in range(300):                        # pushing on while the slave cannot move
        rig.T_m[0, 3] = 0.05 * (k + 1) * DT
        r = rig.step(follow=False)
    stuck = _lead(rig, r)
    assert 0.015 < stuck <= 0.02 and 'following' in r.limited
    for _ in range(300):                        # the hand goes back: so does the command
        rig.T_m[0, 3] -= 0.05 * DT
        r = rig.step(follow=False)
    assert _lead(rig, r) < stuck / 4 and 'following' not in r.limited


def test_rate_mode_does_not_integrate_a_target_the_slave_cannot_follow():
    rig = Rig(mode='rate', rate_gamma=4.0, rate_deadband=0.005, following_error_limit=0.02)
    rig.step()
    x0 = rig.tool()
    rig.T_m[0, 3] = 0.015                       # 1 cm past the deadband: 4 cm/s
    for _ in range(1000):                       # a second of a slave that cannot move
        r = rig.step(follow=False)
    # The target waited for it: not 4 cm ahead, only as far as the window's command.
    assert np.linalg.norm(rig.c.x_des - x0) < 0.02
    assert _lead(rig, r) <= 0.02


def test_force_reflection_scales_the_contact_force():
    rig = Rig(feedback='force_reflection', reflection_gain=0.1)
    rig.c.update_slave(rig.q, force=np.array([-20.0, 0.0, 0.0]))
    rig.step()
    r = rig.step()
    np.testing.assert_allclose(r.force, [-2.0, 0.0, 0.0])


@pytest.mark.parametrize('kw, match', [
    ({'mode': 'warp'}, 'mode must be one of'),
    ({'feedback': 'telepathy'}, 'feedback must be one of'),
    ({'scale': 0.0}, 'scale must be finite and > 0'),
    ({'master_timeout_s': float('nan')}, 'master_timeout_s must be finite'),
    ({'following_error_limit': 0.0}, 'following_error_limit must be finite and > 0'),
    ({'condition_slow': 30.0, 'condition_stop': 30.0}, 'condition_slow 30.0 must be below'),
    ({'condition_slow': 40.0}, 'must be below condition_stop 30.0'),
])
def test_bad_config_is_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        TeleopController(CHAIN, TeleopConfig(**kw))


def test_emergency_stop_and_disable_hold():
    rig = Rig()
    rig.step()
    rig.c.estopped = True
    assert rig.step().hold_reason == 'emergency stop'
    rig.c.estopped, rig.c.enabled = False, False
    assert rig.step().hold_reason == 'disabled'


# -- a slave that jumps (docs/design.md, "Bad input and faults") ----------------------
def _hold_for(rig, seconds, **kw):
    return [rig.step(**kw) for _ in range(int(round(seconds / DT)))]


def test_a_slave_that_jumps_is_re_aligned_to_not_driven_back():
    # A reset of the simulator puts the arm home while the command is elsewhere: the next
    # cycle commands where the arm is, holds saying why, then follows the hand again.
    rig = Rig(scale=2.0)
    for k in range(300):
        rig.T_m[1, 3] = 0.03 * (k + 1) / 300    # the tool moves 6 cm
        rig.step()
    away = rig.q.copy()
    rig.q = away - np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0])   # reset (to its home)
    rig.c.update_slave(rig.q, np.zeros(6))
    r = rig.step()
    assert r.hold_reason == 'slave jumped 0.80 rad (reset or restart): re-aligning'
    assert 'realigned' in r.limited and np.all(r.force == 0.0)
    np.testing.assert_array_equal(r.q, rig.q)          # where the arm is, not back to `away`
    assert r.following_error == 0.0
    assert rig.c.realignments == 1 and 'jumped' in rig.c.last_realign
    held = _hold_for(rig, 0.29)
    assert all(h.hold_reason == r.hold_reason for h in held)
    assert all(np.array_equal(h.q, r.q) for h in held)
    # Re-engaged like after a mode change: no jump of the target, then the hand leads.
    x0 = rig.tool()
    for _ in range(20):
        r = rig.step()
    assert not r.hold_reason and rig.c.engaged
    assert np.linalg.norm(rig.tool() - x0) < 1e-9
    rig.T_m[1, 3] += 0.005
    for _ in range(300):
        r = rig.step()
    np.testing.assert_allclose(rig.tool() - x0, [0, 0.01, 0], atol=2e-4)


def test_measured_joints_within_the_window_are_not_a_jump():
    rig = Rig(following_error_limit=0.05)
    for _ in range(20):
        rig.step()
    rig.q = rig.q + np.array([0.0, 0.06, 0.0, 0.0, 0.0, 0.0])   # under the window + margin
    r = rig.step(follow=False)
    assert not r.hold_reason and 'realigned' not in r.limited
    assert rig.c.realignments == 0


def test_a_jump_while_holding_is_re_aligned_too():
    # E-stopped (or in hold mode), the command stays; a reset meanwhile must not leave
    # the old command to be driven to when the stop clears.
    rig = Rig()
    rig.step()
    rig.c.emergency_stop()
    rig.step()
    rig.q = rig.q + np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])
    rig.c.update_slave(rig.q, np.zeros(6))
    r = rig.step()
    assert 'jumped' in r.hold_reason
    np.testing.assert_array_equal(r.q, rig.q)
    assert rig.step().hold_reason == 'emergency stop'


def test_joint_states_that_stop_and_come_back_are_re_aligned():
    rig = Rig()
    for _ in range(50):
        rig.step()
    before = rig.q.copy()
    # The slave stops publishing (a crash): the commands go on as they were, then hold,
    # and none is sent (a restarted slave must not be driven to the old command).
    results = []
    for _ in range(700):
        rig.t += DT
        rig.c.update_master(rig.T_m.copy(), np.zeros(3), rig.t)
        results.append(rig.c.step(rig.t, DT))
    assert not results[100].hold_reason and results[100].send
    assert results[-1].hold_reason.startswith('slave joint states stale')
    assert not results[-1].send and rig.c.slave_lost
    # It comes back where the restart put it, 0.02 rad away: within the window, and still
    # re-aligned, because its states stopped.
    rig.q = before + np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    rig.c.update_slave(rig.q, np.zeros(6))
    r = rig.step(follow=False)
    assert r.hold_reason.startswith('slave joint states back after') and r.send
    assert 're-aligning' in r.hold_reason
    np.testing.assert_array_equal(r.q, rig.q)
    held = _hold_for(rig, 0.25)
    assert all('back after' in h.hold_reason for h in held)
    for _ in range(100):
        r = rig.step()
    assert not r.hold_reason and rig.c.engaged


def test_a_controller_that_stalled_itself_does_not_take_the_slave_for_lost():
    # Fresh joint states on the first cycle after a long cycle gap: not a lost slave.
    rig = Rig()
    for _ in range(20):
        rig.step()
    rig.t += 1.0
    rig.c.update_master(rig.T_m.copy(), np.zeros(3), rig.t)
    rig.c.update_slave(rig.q, np.zeros(6))
    r = rig.c.step(rig.t, 1.0)
    assert not r.hold_reason and r.send and rig.c.realignments == 0


def test_a_jump_during_a_trajectory_drops_it():
    rig = Rig(mode='trajectory')
    rig.step()
    goal = HOME + np.radians([20, 10, -10, 30, 15, -20])
    traj = synchronized_profiles(HOME, goal, profile='quintic', v_max=CHAIN.velocity_limit * 0.3,
                                 a_max=np.full(6, 2.0))
    rig.c.set_trajectory(traj, rig.t)
    for _ in range(200):
        rig.step()
    rig.q = rig.q - np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])   # pushed mid-trajectory
    jumped = rig.q.copy()
    rig.c.update_slave(rig.q, np.zeros(6))
    assert 'jumped' in rig.step().hold_reason
    for _ in range(int(traj.duration / DT)):
        r = rig.step()
    assert r.hold_reason == 'no trajectory'
    np.testing.assert_array_equal(rig.q, jumped)


# -- mode changes only by intent ----------------------------------------------------------
def _traj_to(goal):
    return synchronized_profiles(HOME, goal, profile='quintic', v_max=CHAIN.velocity_limit * 0.3,
                                 a_max=np.full(6, 2.0))


def test_a_trajectory_is_refused_while_position_or_rate_mode_is_engaged():
    for mode in ('position', 'rate'):
        rig = Rig(mode=mode)
        rig.step()
        assert rig.c.engaged
        with pytest.raises(ValueError, match=f'engaged in {mode} mode'):
            rig.c.set_trajectory(_traj_to(HOME + 0.1), rig.t)
        assert rig.c.mode == mode and rig.c.trajectory is None
        assert not rig.step().hold_reason
    # Not engaged (no master yet), the trajectory is taken and switches the mode.
    rig = Rig()
    rig.step(master=False)
    rig.c.set_trajectory(_traj_to(HOME + 0.1), rig.t)
    assert rig.c.mode == 'trajectory'


def test_an_estop_drops_the_trajectory_and_the_reset_does_not_resume_it():
    rig = Rig(mode='trajectory')
    rig.step()
    traj = _traj_to(HOME + np.radians([20, 10, -10, 30, 15, -20]))
    rig.c.set_trajectory(traj, rig.t)
    for _ in range(300):
        rig.step()
    rig.c.emergency_stop()
    stopped = rig.q.copy()
    assert rig.step().hold_reason == 'emergency stop'
    with pytest.raises(ValueError, match='emergency stop latched'):
        rig.c.set_trajectory(traj, rig.t)              # none queued for after the reset
    rig.c.clear_emergency_stop()
    for _ in range(int(traj.duration / DT)):
        r = rig.step()
    assert r.hold_reason == 'no trajectory'
    np.testing.assert_array_equal(rig.q, stopped)
    rig.c.set_trajectory(_traj_to(rig.q), rig.t)       # a new one is taken
    assert not rig.step().hold_reason


def test_every_trajectory_point_is_checked_against_the_limits():
    c = TeleopController(CHAIN)
    inside = np.vstack([HOME, HOME + 0.1, HOME])
    c.check_trajectory_points(inside)
    out = inside.copy()
    out[1, 2] = CHAIN.upper[2] + 0.1                   # the middle point only
    with pytest.raises(ValueError, match='point 1: joint .* outside its limits'):
        c.check_trajectory_points(out)
    fast = np.zeros_like(inside)
    fast[2, 0] = CHAIN.velocity_limit[0] * 1.1
    with pytest.raises(ValueError, match='point 2: joint .* over its velocity limit'):
        c.check_trajectory_points(inside, fast)
    c.check_trajectory_points(inside, np.zeros_like(inside))


# -- the control plane ---------------------------------------------------------------------
def test_unsafe_settings_are_out_of_the_declared_ranges():
    from robo_teleop.core.params import check_value, params_of
    spec = {p.name: p for p in params_of(TeleopConfig)}
    for name, bad, good in [('following_error_limit', 0.25, 0.2), ('master_timeout_s', 0.3, 0.2),
                            ('kp_force', 500.0, 400.0), ('kd_force', 5.0, 4.0),
                            ('centering_k', 500.0, 400.0)]:
        assert check_value(spec[name], bad), name
        assert check_value(spec[name], good) is None, name
    for p in spec.values():            # every default inside its own range
        assert check_value(p, p.default) is None, p.name


def _box_in_front_of(tool, *, gap=0.02, size=0.04, frame='slave_base'):
    from robo_teleop.core.teleop.virtual_fixtures import BoxShape, Fixture
    centre = tool + np.array([gap + size / 2, 0.0, 0.0])
    return Fixture(shape=BoxShape(centre=centre, size=[size] * 3), kind='forbidden',
                   frame=frame, stiffness=400.0, damping=2.0, name='block')


@pytest.mark.parametrize('seed', range(5))
def test_the_tool_target_never_enters_a_forbidden_box_whatever_the_hand_does(seed):
    rig = Rig(scale=2.0)
    rig.step()
    x0 = rig.tool()
    box = _box_in_front_of(x0)
    rig.c.set_fixtures([box])
    margin = rig.c.config.fixture_margin
    rng = np.random.default_rng(seed)
    held = 0
    for _ in range(8):            # straight hand moves through and around the box
        start, goal = rig.T_m[:3, 3].copy(), rng.uniform([0.0, -0.02, -0.02], [0.05, 0.02, 0.02])
        for k in range(150):
            rig.T_m[:3, 3] = start + (goal - start) * (k + 1) / 150
            r = rig.step()
            assert box.shape.signed_distance(rig.c.x_des) >= margin - 1e-9
            # the tool itself may cut a corner (a joint-space step under the velocity
            # limits is no straight tool line): within the margin, never inside
            assert box.shape.signed_distance(rig.tool()) > 0.0
            held += 'fixture' in r.limited
    assert held > 0, 'the hand never pushed into the box: the test tests nothing'


def test_a_master_base_fixture_is_enforced_where_the_clutched_scaling_puts_it():
    rig = Rig(scale=2.0)
    rig.step()
    x0 = rig.tool()
    # a wall 1 cm ahead of the hand in master_base: 2 cm ahead of the tool on the slave
    from robo_teleop.core.teleop.virtual_fixtures import Fixture, PlaneShape
    wall = Fixture(shape=PlaneShape(point=[0.01, 0.0, 0.0], normal=[-1.0, 0.0, 0.0]),
                   kind='forbidden', frame='master_base', stiffness=400.0, damping=2.0)
    rig.c.set_fixtures([wall])
    for k in range(400):
        rig.T_m[0, 3] = 0.03 * (k + 1) / 400
        rig.step()
    stop = x0[0] + 0.02 - rig.c.config.fixture_margin
    assert rig.c.x_des[0] == pytest.approx(stop, abs=1e-6)
    assert rig.c.fixture_state.constrained and rig.c.fixture_state.penetration > 0.03
