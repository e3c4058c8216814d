"""Tests for robo_teleop.core.math.velocity, against central finite differences.

Central differences with step H have error O(H^2) + O(eps / H): about 1e-10
here, so 1e-7 tolerances leave room without hiding a wrong formula (those are
off by O(1)).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.core.math.rotations import axis_angle_to_rot, rot_x, rot_y, rot_z, rpy_to_rot
from robo_teleop.core.math.velocity import (
    angular_velocity,
    angular_velocity_between,
    compose_angular_velocity,
    point_velocity,
    rotation_derivative,
)

H = 1e-6
FD_TOL = 1e-7
# No deadline: the machine is shared, and timing is not what these tests check.
CORE = settings(deadline=None)

unit = st.floats(-1.0, 1.0, allow_nan=False)
vectors = st.lists(st.floats(-3, 3), min_size=3, max_size=3).map(np.array)


@st.composite
def rotations(draw) -> np.ndarray:
    q = np.array(draw(st.lists(unit, min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    return quat_to_rot(q / np.linalg.norm(q))


def _turned(omega, t, R0):
    """exp(S(omega) t) R0: R0 turning at constant base-frame omega for time t."""
    speed = np.linalg.norm(omega)
    return R0 if speed == 0 else axis_angle_to_rot(omega / speed, speed * t) @ R0


def central(f, t=0.0):
    return (f(t + H) - f(t - H)) / (2 * H)


@CORE
@given(vectors, rotations())
def test_rotation_derivative_constant_omega(omega, R0):
    Rdot_fd = central(lambda t: _turned(omega, t, R0))
    np.testing.assert_allclose(rotation_derivative(omega, R0), Rdot_fd, atol=FD_TOL)
    np.testing.assert_allclose(angular_velocity(Rdot_fd, R0), omega, atol=FD_TOL)


@CORE
@given(vectors, vectors, st.floats(-3, 3))
def test_rpy_rates_compose_to_the_angular_velocity_of_R(angles0, rates, t0):
    # R(t) = Rz(yaw) Ry(pitch) Rx(roll) with angles moving at constant rates;
    # its angular velocity is composed frame by frame (z, then y, then x).
    def R(t):
        return rpy_to_rot(*(angles0 + rates * t))

    roll, pitch, yaw = angles0 + rates * t0
    roll_dot, pitch_dot, yaw_dot = rates
    w_yaw = np.array([0.0, 0.0, yaw_dot])
    w_pitch = compose_angular_velocity(w_yaw, rot_z(yaw), [0.0, pitch_dot, 0.0])
    omega = compose_angular_velocity(w_pitch, rot_z(yaw) @ rot_y(pitch), [roll_dot, 0.0, 0.0])
    Rdot_fd = central(R, t0)
    np.testing.assert_allclose(rotation_derivative(omega, R(t0)), Rdot_fd, atol=FD_TOL)


@CORE
@given(vectors, rotations(), vectors)
def test_compose_angular_velocity_two_constant_spins(w01_0, R01_at_0, w12_1):
    # Frame 1 spins at w01_0 (base frame); frame 2 spins relative to frame 1 at
    # w12_1 (frame 1 coordinates): R_02(t) = R_01(t) R_12(t).
    def R02(t):
        return _turned(w01_0, t, R01_at_0) @ _turned(w12_1, t, np.eye(3))

    omega_fd = angular_velocity(central(R02), R02(0.0))
    np.testing.assert_allclose(compose_angular_velocity(w01_0, R01_at_0, w12_1), omega_fd,
                               atol=FD_TOL)


@CORE
@given(vectors, rotations(), vectors, vectors, vectors)
def test_point_velocity_matches_finite_differences(omega, R0, p_local, o0, o_dot):
    def p0(t):
        return _turned(omega, t, R0) @ p_local + o0 + o_dot * t

    expected = central(p0)
    got = point_velocity(omega, R0, p_local, origin_velocity=o_dot)
    np.testing.assert_allclose(got, expected, atol=FD_TOL)
    # the notes' second form: omega x (R p^1) + odot
    np.testing.assert_allclose(got, np.cross(omega, R0 @ p_local) + o_dot, atol=1e-12)
    np.testing.assert_allclose(point_velocity(omega, R0, p_local),
                               np.cross(omega, R0 @ p_local), atol=1e-12)


@CORE
@given(vectors, rotations(), st.floats(1e-3, 1.0))
def test_angular_velocity_between_samples(omega, R0, dt):
    assume(np.linalg.norm(omega) * dt < np.pi - 1e-3)  # shortest rotation is this one
    R1 = _turned(omega, dt, R0)
    np.testing.assert_allclose(angular_velocity_between(R0, R1, dt), omega, atol=1e-8)


def test_known_values():
    # spinning about z at 1 rad/s: the point at x = 1 moves along +y
    np.testing.assert_allclose(point_velocity([0, 0, 1.0], np.eye(3), [1.0, 0, 0]), [0, 1, 0])
    # rot_x(90 deg) maps frame 1's y axis to base z
    np.testing.assert_allclose(compose_angular_velocity([0, 0, 0], rot_x(np.pi / 2), [0, 2, 0]),
                               [0, 0, 2], atol=1e-15)


def test_bad_input():
    with pytest.raises(ValueError, match='omega contains NaN or Inf'):
        rotation_derivative([np.nan, 0, 0], np.eye(3))
    with pytest.raises(ValueError, match='R is not a rotation'):
        rotation_derivative([0, 0, 1], 2 * np.eye(3))
    with pytest.raises(ValueError, match=r'omega must have shape \(3\), got \(2,\)'):
        point_velocity([0, 1], np.eye(3), [1, 0, 0])
    with pytest.raises(ValueError, match='p_local contains NaN or Inf'):
        point_velocity([0, 0, 1], np.eye(3), [1, np.inf, 0])
    with pytest.raises(ValueError, match='origin_velocity contains NaN or Inf'):
        point_velocity([0, 0, 1], np.eye(3), [1, 0, 0], origin_velocity=[np.nan, 0, 0])
    with pytest.raises(ValueError, match='R_01 is a reflection'):
        compose_angular_velocity([0, 0, 1], -np.eye(3), [1, 0, 0])
    with pytest.raises(ValueError, match='omega_12_1 is not numeric'):
        compose_angular_velocity([0, 0, 1], np.eye(3), 'fast')
    with pytest.raises(ValueError, match=r'R_dot must have shape \(3, 3\)'):
        angular_velocity(np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match='dt must be positive, got 0.0'):
        angular_velocity_between(np.eye(3), np.eye(3), 0.0)
    with pytest.raises(ValueError, match='R1 is not a rotation'):
        angular_velocity_between(np.eye(3), np.zeros((3, 3)), 0.1)
