"""Tests for robo_teleop.core.teleop.joint_servo:
PD + feed-forward law, saturation, hold, encoder.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.teleop.joint_servo import (
    EncoderModel,
    JointServo,
    pd_feedforward_torque,
    quantize,
    saturate_torque,
)

N = 3
vec = st.lists(st.floats(-10.0, 10.0), min_size=N, max_size=N).map(np.array)
gains = st.lists(st.floats(0.0, 500.0), min_size=N, max_size=N).map(np.array)


def make_servo(**kw) -> JointServo:
    args = {'kp': [100.0] * N, 'kd': [20.0] * N, 'torque_limit': [50.0] * N, 'timeout_s': 0.1}
    return JointServo(**{**args, **kw})


@settings(max_examples=200, deadline=None)
@given(vec, vec, vec, vec, vec, gains, gains)
def test_pd_law_is_the_textbook_formula_joint_by_joint(q_des, qd_des, ff, q, qd, kp, kd):
    tau = pd_feedforward_torque(q_des, qd_des, ff, q, qd, kp=kp, kd=kd)
    for i in range(N):
        expect = kp[i] * (q_des[i] - q[i]) + kd[i] * (qd_des[i] - qd[i]) + ff[i]
        assert tau[i] == pytest.approx(expect, rel=1e-12, abs=1e-9)


def test_pd_law_broadcasts_scalars():
    tau = pd_feedforward_torque(1.0, 0.0, 0.0, [0.0, 0.5], [0.0, 0.0], kp=10.0, kd=1.0)
    np.testing.assert_allclose(tau, [10.0, 5.0])


@settings(max_examples=200, deadline=None)
@given(vec, st.lists(st.floats(0.01, 5.0), min_size=N, max_size=N).map(np.array))
def test_saturation_bounds_and_keeps_what_is_inside(tau, limit):
    out = saturate_torque(tau, limit)
    assert np.all(np.abs(out) <= limit)
    inside = np.abs(tau) <= limit
    np.testing.assert_array_equal(out[inside], tau[inside])
    np.testing.assert_array_equal(np.sign(out[~inside]), np.sign(tau[~inside]))


@settings(max_examples=100, deadline=None)
@given(vec, vec, vec, vec, vec)
def test_servo_torque_equals_saturated_pd_law_plus_gravity(q_des, qd_des, ff, q, qd):
    servo = make_servo()
    gravity = np.array([1.0, -2.0, 3.0])
    servo.command(q_des, qd_des, ff, t=0.0)
    tau = servo.torque(q, qd, 0.05, gravity)
    law = pd_feedforward_torque(q_des, qd_des, ff, q, qd, kp=servo.kp, kd=servo.kd) + gravity
    np.testing.assert_allclose(tau, saturate_torque(law, servo.torque_limit), rtol=1e-12,
                               atol=1e-9)
    assert not servo.holding


def simulate(servo: JointServo, inertia: np.ndarray, dts, *, q0=None, command_at=None,
             gravity=None):
    """Integrate qdd = (tau - g) / I (semi-implicit Euler) over the steps ``dts``; the servo
    adds ``gravity`` back as compensation. ``command_at(t)`` may send commands."""
    q = np.zeros(N) if q0 is None else np.array(q0, dtype=float)
    qd = np.zeros(N)
    t = 0.0
    g = np.zeros(N) if gravity is None else gravity
    for dt in dts:
        if command_at is not None:
            command_at(servo, t)
        tau = servo.torque(q, qd, t, g if gravity is not None else None)
        qd = qd + (tau - g) / inertia * dt
        q = q + qd * dt
        t += dt
    return q, qd, t


def test_step_command_settles_like_a_second_order_system_with_uneven_steps():
    # Critically damped unit-mass joints: kd = 2 sqrt(kp I). A step settles to 2 %
    # in about 5.8 / omega_n; the steps are jittered between 0.5 and 2 ms.
    inertia = np.array([0.5, 1.0, 2.0])
    kp = np.array([400.0, 400.0, 400.0])
    kd = 2.0 * np.sqrt(kp * inertia)
    servo = make_servo(kp=kp, kd=kd, torque_limit=[1e6] * N)
    target = np.array([0.3, -0.2, 0.1])
    servo.command(target, t=0.0)
    rng = np.random.default_rng(1)
    t_settle = 5.8 / np.sqrt(kp / inertia).min()
    dts = rng.uniform(0.0005, 0.002, int(1.3 * t_settle / 0.00125))

    def keep_commanding(s, t):
        s.command(target, t=t)

    q, qd, _ = simulate(servo, inertia, dts, command_at=keep_commanding,
                        gravity=np.array([5.0, -3.0, 1.0]))
    np.testing.assert_allclose(q, target, atol=0.02 * np.abs(target).max())
    np.testing.assert_allclose(qd, 0.0, atol=0.05)


def test_torque_limit_slows_the_step_to_the_bang_bang_time():
    # Saturated at tau_max the joint cannot move farther than tau_max/I t^2/2
    # (plus t dt / 2 from the semi-implicit Euler sum).
    inertia = np.ones(N)
    servo = make_servo(kp=[1e4] * N, kd=[200.0] * N, torque_limit=[1.0] * N)
    servo.command([1.0] * N, t=0.0)
    dts = [0.001] * 500

    def keep(s, t):
        s.command([1.0] * N, t=t)

    q, _, t = simulate(servo, inertia, dts, command_at=keep)
    assert np.all(q <= 0.5 * 1.0 * t**2 + 0.5 * t * 0.001 + 1e-9)
    assert np.all(q > 0.0)


def test_stale_command_holds_the_position_measured_when_the_stream_stopped():
    servo = make_servo()
    servo.command([1.0, 1.0, 1.0], t=0.0)
    q_at_timeout = np.array([0.4, 0.5, 0.6])
    assert not np.allclose(servo.torque(q_at_timeout, np.zeros(N), 0.1), 0.0)
    # Just after the timeout the servo holds where the arm is, not the old target.
    np.testing.assert_allclose(servo.torque(q_at_timeout, np.zeros(N), 0.1001), 0.0)
    assert servo.holding
    tau = servo.torque(q_at_timeout + 0.01, np.zeros(N), 0.2)
    np.testing.assert_allclose(tau, -servo.kp * 0.01)
    np.testing.assert_allclose(servo.set_point[0], q_at_timeout)
    # The next command ends the hold.
    servo.command([0.0] * N, t=0.3)
    servo.torque(q_at_timeout, np.zeros(N), 0.31)
    assert not servo.holding


def test_before_the_first_command_the_servo_holds_where_it_starts():
    servo = make_servo()
    q0 = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(servo.torque(q0, np.zeros(N), 0.0), 0.0)
    assert servo.holding and math.isinf(servo.command_age(0.0))


def test_hold_overrides_the_command_until_the_next_one():
    servo = make_servo()
    servo.command([1.0] * N, t=0.0)
    servo.hold([0.2] * N)
    np.testing.assert_allclose(servo.torque(np.full(N, 0.2), np.zeros(N), 0.01), 0.0)
    servo.command([1.0] * N, t=0.02)
    assert servo.torque(np.full(N, 0.2), np.zeros(N), 0.03)[0] > 0.0


def test_bad_command_raises_and_keeps_the_previous_one():
    servo = make_servo()
    servo.command([0.5] * N, [0.1] * N, [1.0] * N, t=0.0)
    before = servo.set_point
    for bad in ({'position': [float('nan')] * N}, {'position': [0.0] * (N + 1)},
                {'position': [0.0] * N, 'velocity': [float('inf')] * N},
                {'position': [0.0] * N, 'effort': [0.0] * (N - 1)}):
        with pytest.raises(ValueError):
            servo.command(**bad, t=0.01)
    servo.torque(np.zeros(N), np.zeros(N), 0.02)
    after = servo.set_point
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)
    assert servo.command_age(0.02) == pytest.approx(0.02)


@pytest.mark.parametrize('kw, message', [
    ({'kp': [-1.0] * N}, 'kp must be >= 0'),
    ({'kd': [1.0] * (N + 1)}, r'kd must have shape \(3\)'),
    ({'kp': [float('nan')] * N}, 'kp contains NaN or Inf'),
    ({'torque_limit': [0.0] * N}, 'torque_limit must be a vector of values > 0'),
    ({'torque_limit': 'big'}, 'torque_limit is not numeric'),
    ({'timeout_s': 0.0}, 'timeout_s must be > 0'),
    ({'timeout_s': float('nan')}, 'timeout_s must be finite'),
])
def test_bad_servo_configuration_is_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        make_servo(**kw)


def test_infinite_torque_limit_means_no_saturation():
    servo = make_servo(torque_limit=[math.inf] * N)
    servo.command([100.0] * N, t=0.0)
    np.testing.assert_allclose(servo.torque(np.zeros(N), np.zeros(N), 0.0), 1e4)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=6), st.floats(1e-6, 0.1))
def test_quantize_is_within_half_a_count_and_on_the_grid(q, res):
    out = quantize(q, res)
    assert np.all(np.abs(out - np.array(q)) <= res / 2 * (1 + 1e-9))
    counts = out / res
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_quantize_zero_resolution_is_identity_and_negative_is_refused():
    np.testing.assert_array_equal(quantize([0.123456789], 0.0), [0.123456789])
    with pytest.raises(ValueError, match='resolution must be >= 0'):
        quantize([0.0], -1e-3)


def test_encoder_noise_has_the_configured_spread_and_is_reproducible():
    q = np.zeros(6)
    enc = EncoderModel(noise_std=1e-3, seed=7)
    reads = np.array([enc.read(q) for _ in range(4000)])
    assert reads.std() == pytest.approx(1e-3, rel=0.05)
    assert abs(reads.mean()) < 1e-4
    again = EncoderModel(noise_std=1e-3, seed=7)
    np.testing.assert_array_equal(again.read(q), reads[0])


def test_encoder_quantises_after_the_noise():
    enc = EncoderModel(resolution=0.01, noise_std=0.002, seed=3)
    reads = np.array([enc.read(np.array([0.004])) for _ in range(2000)])
    # Dithered: the readings sit on the grid and average towards the true angle.
    np.testing.assert_allclose(reads / 0.01, np.round(reads / 0.01), atol=1e-9)
    assert set(np.round(reads.ravel() / 0.01).astype(int)) <= {-1, 0, 1}
    assert 0.0 < reads.mean() < 0.01


def test_ideal_encoder_returns_a_copy_of_the_truth():
    q = np.array([0.1, 0.2])
    out = EncoderModel().read(q)
    np.testing.assert_array_equal(out, q)
    assert out is not q


@pytest.mark.parametrize('kw, message', [
    ({'resolution': -1.0}, 'resolution must be >= 0'),
    ({'noise_std': -1.0}, 'noise_std must be >= 0'),
    ({'noise_std': float('inf')}, 'noise_std must be finite'),
])
def test_bad_encoder_configuration_is_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        EncoderModel(**kw)


def test_interpolation_moves_the_set_point_along_the_command_velocity_up_to_its_horizon():
    servo = JointServo(kp=[100.0], kd=[0.0], torque_limit=[1e6], timeout_s=0.1)
    servo.command([1.0], [2.0], t=0.0)
    assert servo.torque(np.array([1.0]), np.zeros(1), 0.001)[0] == pytest.approx(0.0)  # held
    servo.set_interpolation(0.002)
    # 1 ms after the command the set-point is 1.0 + 2.0 * 0.001
    assert servo.torque(np.array([1.0]), np.zeros(1), 0.001)[0] == pytest.approx(0.2)
    # never further than the horizon: 1.0 + 2.0 * 0.002
    assert servo.torque(np.array([1.0]), np.zeros(1), 0.05)[0] == pytest.approx(0.4)
    with pytest.raises(ValueError, match='horizon_s must be >= 0'):
        servo.set_interpolation(-1.0)
    assert servo.interpolation_s == 0.002
