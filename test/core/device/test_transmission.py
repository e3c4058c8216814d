"""Tests for robo_teleop.core.device.transmission: gears and capstans."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.device.transmission import (
    capstan_ratio,
    gear_ratio,
    joint_to_motor_angle,
    joint_to_motor_torque,
    joint_to_motor_velocity,
    motor_to_joint_angle,
    motor_to_joint_torque,
    motor_to_joint_velocity,
)


def test_hand_computed():
    # drum 55 mm, capstan 4.5 mm: N = 12.22; 1 motor rev -> 29.45 degrees at the joint
    n = capstan_ratio(r_capstan=0.0045, r_drum=0.055)
    assert n == pytest.approx(12.2222, rel=1e-4)
    assert np.degrees(motor_to_joint_angle(2 * np.pi, ratio=n)) == pytest.approx(29.4545, rel=1e-4)
    assert gear_ratio(r_in=12, r_out=48) == 4.0
    assert motor_to_joint_velocity(100.0, ratio=4.0) == 25.0
    assert motor_to_joint_torque(0.02, ratio=12.0) == pytest.approx(0.24)
    assert joint_to_motor_torque(0.24, ratio=12.0, efficiency=0.8) == pytest.approx(0.025)


@settings(max_examples=100, deadline=None)
@given(st.floats(1e-3, 0.05), st.floats(1e-3, 0.2), st.floats(-10.0, 10.0))
def test_cable_does_not_slip(r_capstan, r_drum, theta_motor):
    # theta_joint r_drum = theta_motor r_capstan: the same cable length passes both
    n = capstan_ratio(r_capstan=r_capstan, r_drum=r_drum)
    theta_joint = motor_to_joint_angle(theta_motor, ratio=n)
    assert theta_joint * r_drum == pytest.approx(theta_motor * r_capstan, rel=1e-12, abs=1e-15)


@settings(max_examples=100, deadline=None)
@given(st.floats(1.0, 50.0), st.floats(-100.0, 100.0), st.floats(-1.0, 1.0),
       st.floats(0.5, 1.0))
def test_round_trips_and_power(n, omega_j, tau_m, eta):
    assert motor_to_joint_angle(joint_to_motor_angle(omega_j, ratio=n), ratio=n) == \
        pytest.approx(omega_j)
    omega_m = joint_to_motor_velocity(omega_j, ratio=n)
    assert motor_to_joint_velocity(omega_m, ratio=n) == pytest.approx(omega_j)
    tau_j = motor_to_joint_torque(tau_m, ratio=n, efficiency=eta)
    assert joint_to_motor_torque(tau_j, ratio=n, efficiency=eta) == pytest.approx(tau_m)
    # power out = eta * power in
    assert tau_j * omega_j == pytest.approx(eta * tau_m * omega_m, rel=1e-9, abs=1e-12)


def test_vectorised_per_joint():
    np.testing.assert_allclose(
        motor_to_joint_angle([12.0, 10.0], ratio=[12.0, 5.0]), [1.0, 2.0])


def test_bad_input():
    with pytest.raises(ValueError, match='ratio must be > 0'):
        motor_to_joint_angle(1.0, ratio=0.0)
    with pytest.raises(ValueError, match=r'efficiency must be in \(0, 1\]'):
        motor_to_joint_torque(1.0, ratio=10.0, efficiency=1.2)
    with pytest.raises(ValueError, match='r_capstan must be > 0'):
        capstan_ratio(r_capstan=-0.01, r_drum=0.05)
    with pytest.raises(ValueError, match='tau_joint contains NaN'):
        joint_to_motor_torque(float('nan'), ratio=10.0)
    with pytest.raises(ValueError, match='theta_motor is not numeric'):
        motor_to_joint_angle('a', ratio=10.0)
