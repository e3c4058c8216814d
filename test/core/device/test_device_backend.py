"""Tests for robo_teleop.core.device.device_backend:
the simulated Touch and the driver conversions.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.config.device import load_device_config
from robo_teleop.core.device.device_backend import DeviceBackend, SimulatedTouchBackend, TouchDriver
from robo_teleop.core.device.haptic_device import handle_position_to_joints, positional_jacobian
from robo_teleop.core.device.virtual_hand import VirtualHand

PARAMS = load_device_config()
G = PARAMS.geometry
JOINT_COUNT = 2 * math.pi / (4 * PARAMS.cycles_per_rev * PARAMS.ratio)   # rad per count (3,)


def _setup(**kwargs):
    dev = SimulatedTouchBackend(PARAMS, rng=np.random.default_rng(0), **kwargs)
    drv = TouchDriver(PARAMS)
    drv.calibrate(dev.read_encoder_counts())
    return dev, drv


def _drive(dev, drv, seconds, t0=0.0, force=(0, 0, 0), jitter=0.0, rng=None, feedback=None):
    """Run the loop at ~1 kHz; returns the last driver reading and time."""
    t = t0
    q = qd = None
    while t < t0 + seconds:
        t += 1e-3 + (rng.uniform(-jitter, jitter) if jitter else 0.0)
        dev.apply_hand_force(force)
        dev.step(t)
        q, qd = drv.update(dev.read_encoder_counts(), dev.read_pot_adc(), t)
        if feedback is not None:
            dev.write_amplifier_commands(drv.force_to_amplifier_commands(q, feedback))
    return q, qd, t


def test_simulated_backend_is_a_device_backend():
    dev = SimulatedTouchBackend(PARAMS)
    assert isinstance(dev, DeviceBackend)
    assert dev.read_encoder_counts().dtype == np.int64
    assert dev.read_pot_adc().shape == (3,)


def test_driver_reads_home_after_calibration():
    dev, drv = _setup(initial_raw=[65000, 12, 300])
    dev.step(0.0)
    q, qd = drv.update(dev.read_encoder_counts(), dev.read_pot_adc(), 0.0)
    np.testing.assert_allclose(q[:3], G.home, atol=JOINT_COUNT.max())
    np.testing.assert_allclose(q[3:], 0.0, atol=5e-3)          # pot noise ~ 2 codes
    np.testing.assert_array_equal(qd, 0.0)


def test_driver_tracks_the_true_joints_through_counter_wrap():
    # Start the registers just above 0: moving a joint the negative way
    # wraps them to 65535; the driver must unwrap.
    dev, drv = _setup(initial_raw=[2, 2, 2])
    rng = np.random.default_rng(3)
    t = 0.0
    for force in ([0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0], [0, 1.0, 0.5]):
        q, _, t = _drive(dev, drv, 0.15, t0=t, force=force, jitter=2e-4, rng=rng)
        true = dev.joint_positions
        assert np.all(np.abs(q[:3] - true[:3]) <= JOINT_COUNT + 1e-12)
        assert np.all(np.abs(q[3:] - true[3:]) <= 0.01)
    raw = dev.read_encoder_counts()
    assert np.any(raw > 60000), 'test meant to exercise the wrap'


def test_motor_direction_reverses_the_count():
    # joint 2's motor turns the other way (motor_direction -1): its count falls as q2 rises
    assert PARAMS.motor_direction[1] == -1
    dev = SimulatedTouchBackend(PARAMS, initial_raw=[1000, 1000, 1000])
    dev.step(0.0)
    for k in range(1, 30):
        dev.apply_hand_force([0.0, 0.0, 1.0])   # up: q2 rises
        dev.step(k * 1e-3)
    assert dev.joint_positions[1] > G.home[1]
    assert dev.read_encoder_counts()[1] < 1000


def test_driver_velocity_matches_the_true_velocity():
    # The hand drags the handle along y at 0.05 m/s (a spring-damper to a
    # moving target), sampled with jittered periods.
    dev, drv = _setup()
    hand = VirtualHand(stiffness=300.0, damping=3.0)
    rng = np.random.default_rng(5)
    x0 = dev.handle_pose()[:3, 3]
    t = 0.0
    dev.step(t)
    drv.update(dev.read_encoder_counts(), dev.read_pot_adc(), t)
    while t < 0.6:
        target = x0 + [0.0, 0.05 * t, 0.0]
        dev.apply_hand_force(hand.force(target, dev.handle_pose()[:3, 3], [0.0, 0.05, 0.0],
                                        dev.handle_twist()[:3]))
        t += 1e-3 + rng.uniform(-3e-4, 3e-4)
        dev.step(t)
        q, qd = drv.update(dev.read_encoder_counts(), dev.read_pot_adc(), t)
    assert dev.handle_twist()[1] == pytest.approx(0.05, rel=0.05)
    assert qd[0] == pytest.approx(dev.joint_velocities[0], rel=0.05)
    assert drv.handle_twist(q, qd)[1] == pytest.approx(0.05, rel=0.05)


def test_motor_torques_are_j_transpose_f():
    # Command a force; after the amplifiers settle, the joint torques the
    # motors deliver equal J^T F (currents -> k_t -> capstan).
    dev, drv = _setup()
    dev.step(0.0)
    q = G.home_joints
    F = np.array([0.5, -0.3, 0.8])
    dev.write_amplifier_commands(drv.force_to_amplifier_commands(q, F))
    dev.step(1e-4)   # 0.1 ms: the current loop has settled, the arm has not moved
    tau = dev.currents * PARAMS.motor.k_t * PARAMS.ratio * PARAMS.motor_direction \
        * PARAMS.transmission_efficiency
    J = positional_jacobian(dev.joint_positions[:3], G)
    np.testing.assert_allclose(tau, J.T @ F, rtol=1e-3, atol=1e-6)


def test_force_feedback_balances_an_equal_hand_force():
    # Motors push with F, the hand with -F: the handle stays put; with the
    # motors alone the same F moves it by centimetres.
    F = np.array([0.0, 0.8, 0.6])
    dev, drv = _setup()
    p0 = dev.handle_pose()[:3, 3]
    _drive(dev, drv, 0.5, force=-F, feedback=F)
    assert np.linalg.norm(dev.handle_pose()[:3, 3] - p0) < 2e-4
    dev, drv = _setup()
    _drive(dev, drv, 0.1, feedback=F)
    moved = dev.handle_pose()[:3, 3] - p0
    assert moved @ F / np.linalg.norm(F) > 5e-3


def _workspace_q():
    centre = PARAMS.home_position
    return st.tuples(st.floats(-0.035, 0.035), st.floats(-0.08, 0.08),
                     st.floats(-0.06, 0.06), st.floats(-2, 2), st.floats(-1, 1),
                     st.floats(-2, 2)).map(
        lambda v: np.concatenate([handle_position_to_joints(centre + np.array(v[:3]), G),
                                  v[3:]]))


@settings(max_examples=300, deadline=None)
@given(_workspace_q(), st.tuples(*[st.floats(-100.0, 100.0)] * 3))
def test_handle_force_never_exceeds_the_peak(q, force):
    drv = TouchDriver(PARAMS)
    force = np.array(force)
    i = drv.force_to_currents(q, force)
    assert np.all(np.abs(i) <= PARAMS.amplifier.current_limit * (1 + 1e-12))
    made = drv.currents_to_force(q, i)
    assert np.linalg.norm(made) <= PARAMS.peak_force * (1 + 1e-9)
    if np.linalg.norm(force) > 1e-6:
        # saturation keeps the direction: only the magnitude is lost
        cos = made @ force / (np.linalg.norm(made) * np.linalg.norm(force))
        assert cos == pytest.approx(1.0, abs=1e-9)
    volts = drv.force_to_amplifier_commands(q, force)
    np.testing.assert_allclose(volts, i * PARAMS.amplifier.r_sense)


@settings(max_examples=100, deadline=None)
@given(_workspace_q(), st.tuples(*[st.floats(-0.5, 0.5)] * 3))
def test_small_forces_are_reproduced_exactly(q, force):
    # The motors make at least 1.0 N in every direction anywhere in the
    # workspace (weakest: along y at the near corners); |F| <= 0.87 N here.
    drv = TouchDriver(PARAMS)
    np.testing.assert_allclose(drv.currents_to_force(q, drv.force_to_currents(q, force)), force,
                               atol=1e-12)


def test_peak_force_at_home_hand_computed():
    # At home the yaw lever is the reach r = 0.188 m: a y force needs tau_1 = r F_y,
    # so the most the yaw motor can give is eta N k_t i_max / r = 1.26 N.
    drv = TouchDriver(PARAMS)
    q = G.home_joints
    made = drv.currents_to_force(q, drv.force_to_currents(q, [0.0, 50.0, 0.0]))
    assert made[1] == pytest.approx(PARAMS.max_joint_torque[0] / PARAMS.home_position[0])
    assert made[1] == pytest.approx(1.26, abs=0.01)


def test_backend_clock_and_input_errors():
    dev = SimulatedTouchBackend(PARAMS)
    dev.step(1.0)
    dev.step(1.0)                                  # same time: nothing happens
    np.testing.assert_array_equal(dev.joint_positions, G.home_joints)
    with pytest.raises(ValueError, match='t must not go backwards'):
        dev.step(0.5)
    with pytest.raises(ValueError, match='volts contains NaN'):
        dev.write_amplifier_commands([0.0, float('nan'), 0.0])
    with pytest.raises(ValueError, match=r'volts must have shape \(3\)'):
        dev.write_amplifier_commands([0.0, 0.0])
    with pytest.raises(ValueError, match=r'force must have shape \(3\)'):
        dev.apply_hand_force([1.0])
    with pytest.raises(ValueError, match='t must be finite'):
        dev.step(float('inf'))


def test_driver_input_errors():
    drv = TouchDriver(PARAMS)
    with pytest.raises(ValueError, match='before calibrate'):
        drv.update([0, 0, 0], [0, 0, 0], 0.0)
    drv.calibrate([0, 0, 0])
    with pytest.raises(ValueError, match=r'raw_counts must be in \[0, 65536\)'):
        drv.update([0, 70000, 0], [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match='raw_counts must be integer registers'):
        drv.update([0.5, 0, 0], [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match=r'raw_counts must have shape \(3,\)'):
        drv.update([0, 0], [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match=r'pot_adc\[2\] must be in \[0, 4096\)'):
        drv.update([0, 0, 0], [0, 0, 5000], 0.0)
    drv.update([0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(ValueError, match='t must increase'):
        drv.update([0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(ValueError, match='force contains NaN'):
        drv.force_to_currents(G.home_joints, [float('nan'), 0, 0])


def _reference_currents(q, force):
    """The textbook form of TouchDriver.force_to_currents: clip |F|, tau = J_v^T F, capstan."""
    p = PARAMS
    J = positional_jacobian(q[:3], G)
    F = np.asarray(force, float)
    norm = float(np.linalg.norm(F))
    if norm > p.peak_force:
        F = F * (p.peak_force / norm)
    i = (J.T @ F) / (p.motor_direction * p.ratio * p.transmission_efficiency) / p.motor.k_t
    worst = float(np.max(np.abs(i))) / p.amplifier.current_limit
    return i / worst if worst > 1.0 else i


def test_driver_fast_paths_match_the_validated_functions():
    from robo_teleop.core.device.haptic_device import handle_jacobian, handle_pose
    rng = np.random.default_rng(5)
    drv = TouchDriver(PARAMS)
    lo, hi = PARAMS.joint_limits[:, 0], PARAMS.joint_limits[:, 1]
    clipped = 0
    for _ in range(400):
        q, qd = rng.uniform(lo, hi), rng.normal(0.0, 2.0, 6)
        force = rng.normal(0.0, 3.0, 3)
        np.testing.assert_allclose(drv.handle_pose(q), handle_pose(q, G), rtol=0, atol=1e-12)
        np.testing.assert_allclose(drv.handle_twist(q, qd), handle_jacobian(q, G) @ qd,
                                   rtol=0, atol=1e-12)
        volts = drv.force_to_amplifier_commands(q, force)
        np.testing.assert_allclose(volts, _reference_currents(q, force) * PARAMS.amplifier.r_sense,
                                   rtol=0, atol=1e-12)
        clipped += int(np.linalg.norm(force) > PARAMS.peak_force)
    assert clipped > 20
    # the per-q cache follows a q changed in place
    q = G.home_joints
    drv.handle_pose(q)
    q[0] = 0.3
    np.testing.assert_allclose(drv.handle_pose(q), handle_pose(q, G), atol=1e-15)
