"""Tests for robo_teleop.core.device.dc_motor: the RL armature circuit and the current amplifier."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.device.dc_motor import (
    CurrentAmplifier,
    DCMotor,
    back_emf,
    command_voltage_to_current,
    current_to_command_voltage,
    current_to_torque,
    motor_current_step,
    torque_to_current,
)

MOTOR = DCMotor(resistance=4.0, inductance=5e-4, k_t=0.02, k_v=0.02)
AMP = CurrentAmplifier(r_sense=1.0, current_limit=1.0, supply_voltage=12.0, loop_gain=200.0)


def _settle(motor, v, omega, steps=200, dt=1e-3):
    i = 0.0
    for _ in range(steps):
        i = motor.current_step(i, v, omega, dt)
    return i


def test_steady_state_current_torque_and_back_emf():
    # stalled: i = V / R = 2 V / 4 ohm = 0.5 A; tau = k_t i = 0.01 N m
    i = _settle(MOTOR, 2.0, 0.0)
    assert i == pytest.approx(0.5)
    assert MOTOR.torque(i) == pytest.approx(0.01)
    # spinning at 50 rad/s: back-emf 1 V, so i = (2 - 1) / 4 = 0.25 A
    assert back_emf(50.0, k_v=0.02) == pytest.approx(1.0)
    assert _settle(MOTOR, 2.0, 50.0) == pytest.approx(0.25)
    # free running: no current when V = k_v w
    assert _settle(MOTOR, 2.0, 100.0) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-12.0, 12.0), st.floats(-200.0, 200.0),
       st.floats(1e-5, 1e-3))
def test_exact_step_matches_fine_euler_integration(i0, v, omega, dt):
    # Independent check: explicit Euler with steps 1000x finer than L/R.
    r, inductance, k_v = 4.0, 5e-4, 0.02
    exact = motor_current_step(i0, v, omega, dt, resistance=r, inductance=inductance, k_v=k_v)
    h = inductance / r / 1000
    n = max(1, int(round(dt / h)))
    h = dt / n
    i = i0
    for _ in range(n):
        i += h * (v - r * i - k_v * omega) / inductance
    assert exact == pytest.approx(i, abs=2e-3 * max(1.0, abs(i)))


def test_stable_for_steps_much_longer_than_l_over_r():
    # dt = 10 ms is 80 time constants: explicit Euler would diverge, the exact step does not.
    i = 5.0
    for _ in range(10):
        i = MOTOR.current_step(i, 4.0, 0.0, 1e-2)
        assert 0.99 <= i <= 5.0
    assert i == pytest.approx(1.0)
    assert motor_current_step(3.0, 4.0, 0.0, 1e-3, resistance=4.0, inductance=0.0,
                              k_v=0.02) == 1.0


def test_current_torque_voltage_helpers_hand_computed():
    assert torque_to_current(0.01, k_t=0.02) == pytest.approx(0.5)
    assert current_to_torque(0.5, k_t=0.02) == pytest.approx(0.01)
    assert current_to_command_voltage(0.75, r_sense=2.0) == pytest.approx(1.5)
    assert command_voltage_to_current(1.5, r_sense=2.0, current_limit=1.0) == pytest.approx(0.75)


def test_amplifier_saturates_at_its_current_limit():
    np.testing.assert_allclose(AMP.command_current([0.3, 1.0, 2.0, -7.0]),
                               [0.3, 1.0, 1.0, -1.0])
    i = np.zeros(2)
    for _ in range(20):
        i = AMP.drive(MOTOR, i, [3.0, -0.4], [30.0, -30.0], 1e-3)
    np.testing.assert_allclose(i, [1.0, -0.4], atol=1e-9)


def test_amplifier_follows_its_command_despite_back_emf():
    # Current drive: torque proportional to the command whatever the speed.
    for omega in (-150.0, 0.0, 150.0):
        i = 0.0
        for _ in range(10):
            i = AMP.drive(MOTOR, i, 0.6, omega, 1e-3)
        assert i == pytest.approx(0.6, abs=1e-9)


def test_amplifier_limited_by_supply_voltage():
    # A 3 V supply cannot push 1 A through 4 ohm: the current stops at
    # (V_s - k_v w) / R = (3 - 0.02 * 50) / 4 = 0.5 A.
    weak = CurrentAmplifier(r_sense=1.0, current_limit=1.0, supply_voltage=3.0, loop_gain=200.0)
    i = 0.0
    for _ in range(50):
        i = weak.drive(MOTOR, i, 1.0, 50.0, 1e-3)
    assert i == pytest.approx(0.5, abs=1e-9)
    assert weak.output_voltage(MOTOR, i, 1.0, 50.0) == pytest.approx(3.0)


def test_amplifier_rise_time_follows_closed_loop_time_constant():
    # A small step stays unsaturated: i(dt) = i_cmd (1 - exp(-dt (R + K) / L))
    dt = 1e-6
    i = AMP.drive(MOTOR, 0.0, 0.01, 0.0, dt)
    assert i == pytest.approx(0.01 * (1 - math.exp(-dt * 204.0 / 5e-4)), rel=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match='resistance must be > 0'):
        DCMotor(resistance=0.0, inductance=1e-3, k_t=0.02, k_v=0.02)
    with pytest.raises(ValueError, match='inductance must be >= 0'):
        DCMotor(resistance=1.0, inductance=-1e-3, k_t=0.02, k_v=0.02)
    with pytest.raises(ValueError, match='current_limit must be > 0'):
        CurrentAmplifier(r_sense=1.0, current_limit=0.0, supply_voltage=12.0, loop_gain=1.0)
    with pytest.raises(ValueError, match='dt must be > 0'):
        MOTOR.current_step(0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='voltage contains NaN'):
        MOTOR.current_step(0.0, float('nan'), 0.0, 1e-3)
    with pytest.raises(ValueError, match='v_command contains NaN'):
        AMP.command_current(float('inf'))
    with pytest.raises(ValueError, match='k_t must be > 0'):
        torque_to_current(1.0, k_t=0.0)


def test_drive_one_unchecked_matches_the_array_drive_in_and_out_of_saturation():
    rng = np.random.default_rng(7)
    weak = CurrentAmplifier(r_sense=1.0, current_limit=1.0, supply_voltage=3.0, loop_gain=200.0)
    saturated = 0
    for amp in (AMP, weak):
        for _ in range(300):
            i = rng.uniform(-1.5, 1.5, 3)
            v = rng.uniform(-2.0, 2.0, 3)
            w = rng.uniform(-300.0, 300.0, 3)
            dt = float(rng.uniform(1e-5, 2e-3))
            want = amp.drive(MOTOR, i, v, w, dt)
            got = [amp.drive_one_unchecked(MOTOR, float(i[j]), float(v[j]), float(w[j]), dt)
                   for j in range(3)]
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            saturated += int(np.any(np.abs(amp.output_voltage(MOTOR, i, v, w))
                                    >= amp.supply_voltage))
    assert saturated > 50           # the saturated branch was exercised
