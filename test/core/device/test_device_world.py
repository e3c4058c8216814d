"""Tests for robo_teleop.core.device.device_world: the simulated device and hand stepped as one."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.config.device import load_device_config
from robo_teleop.core.device import DeviceWorld, SimulatedTouchBackend, TouchDriver
from robo_teleop.core.device.virtual_hand import OperatorSession, VirtualHand
from robo_teleop.core.math.rotations import rotation_error

PARAMS = load_device_config()
HOME = np.asarray(PARAMS.home_position)
HAND = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.02,
                   rotational_damping=1e-3)
MAX_STEP = 0.002


def session():
    x, y, z = HOME.tolist()
    return OperatorSession.from_dict({'start': [x, y, z], 'segments': [
        {'type': 'hold', 'duration': 0.05},
        {'type': 'move', 'to': [x + 0.02, y - 0.01, z + 0.01], 'duration': 0.2,
         'profile': 'minimum_jerk'},
        {'type': 'clutch', 'action': 'press'},
        {'type': 'move', 'to': [x, y + 0.01, z], 'duration': 0.15, 'profile': 'linear'},
        {'type': 'clutch', 'action': 'release'},
        {'type': 'hold', 'duration': 0.1}]})


def old_hand_wrench(hand, R_target, x_target, v_target, T, twist):
    """master_device's former ``hand_wrench``, as it was written in the node."""
    (a, b, c, px), (d, e, f, py), (g, h, i, pz), _ = T.tolist()
    v0, v1, v2, w0, w1, w2 = twist.tolist()
    x0, x1, x2 = x_target.tolist()
    u0, u1, u2 = v_target.tolist()
    k, damping = hand.stiffness, hand.damping
    force = np.array([k * (x0 - px) + damping * (u0 - v0), k * (x1 - py) + damping * (u1 - v1),
                      k * (x2 - pz) + damping * (u2 - v2)])
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_target.tolist()
    e01, e02 = r00 * d + r01 * e + r02 * f, r00 * g + r01 * h + r02 * i
    e10, e12 = r10 * a + r11 * b + r12 * c, r10 * g + r11 * h + r12 * i
    e20, e21 = r20 * a + r21 * b + r22 * c, r20 * d + r21 * e + r22 * f
    cos_t = 0.5 * (r00 * a + r01 * b + r02 * c + r10 * d + r11 * e + r12 * f
                   + r20 * g + r21 * h + r22 * i - 1.0)
    if cos_t < 0.0:
        error = rotation_error(R_target, T[:3, :3]).tolist()
    else:
        s0, s1, s2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
        theta = math.atan2(math.sqrt(s0 * s0 + s1 * s1 + s2 * s2), cos_t)
        sin_t = math.sin(theta)
        scale = theta / sin_t if sin_t > 0.0 else 1.0
        error = [s0 * scale, s1 * scale, s2 * scale]
    k, damping = hand.rotational_stiffness, hand.rotational_damping
    torque = np.array([k * error[0] - damping * w0, k * error[1] - damping * w1,
                       k * error[2] - damping * w2])
    return force, torque


class OldNodeWorld:
    """master_device's former node-side stepping (``_sample``'s loop and ``_world_step``)."""

    def __init__(self, source, hand, start, seed):
        self.backend = SimulatedTouchBackend(
            dataclasses.replace(PARAMS, rate_hz=1.0 / MAX_STEP),
            rng=np.random.default_rng(seed))
        self.backend.step(0.0)
        self.source, self.hand = source, hand
        self.rotation = self.backend.handle_pose()[:3, :3].copy()
        self.t, self.session_start = 0.0, None
        self.target, self.hand_force, self.buttons = np.asarray(start), np.zeros(3), None
        self.volts = np.zeros(3)

    def sample(self, dt):
        steps = max(1, math.ceil(dt / MAX_STEP - 1e-9))
        t_start = self.t
        for k in range(1, steps + 1):
            self.world_step(t_start + dt * k / steps)

    def world_step(self, t):
        session_t = 0.0 if self.session_start is None else t - self.session_start
        target, target_velocity, self.buttons = self.source(session_t)
        self.target = target
        backend = self.backend
        self.hand_force, torque = old_hand_wrench(
            self.hand, self.rotation, target, target_velocity,
            backend.handle_pose(), backend.handle_twist())
        backend.apply_hand_force(self.hand_force, torque)
        backend.write_amplifier_commands(self.volts)
        backend.step(t)
        self.t = t


def recorded_periods(n, seed=5):
    """Cycle periods (s) as a loaded 1 kHz loop sees them: jitter and some late cycles."""
    rng = np.random.default_rng(seed)
    dts = rng.uniform(0.0008, 0.0013, n)
    dts[rng.choice(n, n // 20, replace=False)] = rng.uniform(0.002, 0.0075, n // 20)
    return dts.tolist()


def test_advance_matches_the_former_node_stepping_exactly():
    """The same world, bit for bit: a session with waiting, late cycles and force feedback."""
    s = session()
    world = DeviceWorld(PARAMS, s.sample, HAND, s.start, max_step=MAX_STEP,
                        rng=np.random.default_rng(7))
    old = OldNodeWorld(s.sample, HAND, s.start, seed=7)
    driver = TouchDriver(PARAMS)
    driver.calibrate(world.backend.read_encoder_counts())
    clutch_seen = False
    for k, dt in enumerate(recorded_periods(700)):
        if k == 40:                     # the operator's clock starts late, as in the node
            world.start_session()
            old.session_start = old.t
        world.advance(dt)
        old.sample(dt)
        assert world.t == old.t and world.session_start == old.session_start
        assert world.buttons == old.buttons
        np.testing.assert_array_equal(world.target, old.target)
        np.testing.assert_array_equal(world.hand_force, old.hand_force)
        np.testing.assert_array_equal(world.backend.dynamics.q, old.backend.dynamics.q)
        np.testing.assert_array_equal(world.backend.dynamics.qd, old.backend.dynamics.qd)
        np.testing.assert_array_equal(world.backend.currents, old.backend.currents)
        raw = world.backend.read_encoder_counts()
        np.testing.assert_array_equal(raw, old.backend.read_encoder_counts())
        adc = world.backend.read_pot_adc()
        np.testing.assert_array_equal(adc, old.backend.read_pot_adc())
        # a force feedback command from the driver, held by the amplifiers to the next cycle
        q, _ = driver.update(raw, adc, world.t)
        volts, _ = driver.force_to_commands(q, [0.5 * math.sin(k / 50.0), 0.3, -0.2])
        world.backend.write_amplifier_commands(volts)
        old.volts = volts
        clutch_seen |= world.buttons[0]
    assert clutch_seen and world.session_time() > s.duration
    assert world.tracking_error() < 2e-3       # the hand holds the handle at the end


def test_a_late_cycle_is_split_into_equal_steps_the_hand_pulling_at_each():
    s = session()
    world = DeviceWorld(PARAMS, s.sample, HAND, s.start, max_step=MAX_STEP,
                        rng=np.random.default_rng(0))
    times = []
    world.source = lambda t: (times.append(t), s.sample(t))[1]
    world.start_session()
    world.advance(0.0051)                            # 2.55 steps: 3 of 1.7 ms
    np.testing.assert_allclose(times, [0.0017, 0.0034, 0.0051], rtol=0, atol=1e-15)
    times.clear()
    world.advance(MAX_STEP)                          # exactly one step: not two
    assert len(times) == 1 and world.t == pytest.approx(0.0071, abs=1e-15)


def test_the_operator_is_sampled_at_zero_until_the_session_starts():
    s = session()
    world = DeviceWorld(PARAMS, s.sample, HAND, s.start, max_step=MAX_STEP,
                        rng=np.random.default_rng(0))
    for _ in range(300):
        world.advance(0.001)
    assert world.session_time() == 0.0 and world.t == pytest.approx(0.3)
    np.testing.assert_array_equal(world.target, s.start)
    world.start_session()
    assert world.session_start == world.t
    for _ in range(100):
        world.advance(0.001)
    assert world.session_time() == pytest.approx(0.1)
    np.testing.assert_array_equal(world.target, s.sample(world.session_time())[0])


@settings(deadline=None, max_examples=20)
@given(offset=st.lists(st.floats(-0.01, 0.01), min_size=3, max_size=3))
def test_the_hand_pulls_the_handle_to_a_still_target(offset):
    target = HOME + np.array(offset)
    world = DeviceWorld(PARAMS, lambda t: (target, np.zeros(3), (False, False, False)), HAND,
                        HOME, max_step=MAX_STEP, rng=np.random.default_rng(1))
    start_error = float(np.linalg.norm(target - HOME))
    for _ in range(1500):
        world.advance(0.001)
    # the spring balances the device's friction and gravity residue: well under a millimetre
    assert world.tracking_error() <= 0.2 * start_error + 5e-4


@pytest.mark.parametrize('dt', [0.0, -0.001, float('nan')])
def test_advance_refuses_a_step_that_is_not_forward(dt):
    s = session()
    world = DeviceWorld(PARAMS, s.sample, HAND, s.start, max_step=MAX_STEP)
    with pytest.raises(ValueError, match='dt must be > 0'):
        world.advance(dt)
    assert world.t == 0.0


@pytest.mark.parametrize('max_step', [0.0, -1e-3, float('inf')])
def test_max_step_must_be_a_positive_time(max_step):
    s = session()
    with pytest.raises(ValueError, match='max_step'):
        DeviceWorld(PARAMS, s.sample, HAND, s.start, max_step=max_step)
