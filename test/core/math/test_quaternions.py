"""Tests for robo_teleop.core.math.quaternions.

Independent references: a Hamilton product written here from the ERRATA's
vector formula with numpy dot/cross, the unit-quaternion multiplication table,
the rotation-matrix code in core.rotations, and PyBullet (xyzw order):
getMatrixFromQuaternion and getQuaternionFromEuler (double precision here),
multiplyTransforms and getQuaternionFromAxisAngle (single precision here:
measured errors up to 2.6e-7 and 1.4e-7).
"""
from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from robo_teleop.core.math.quaternions import (
    UNIT_TOL,
    axis_angle_to_quat,
    quat_angle_between,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_axis_angle,
    quat_to_rot,
    rot_to_quat,
)
from robo_teleop.core.math.rotations import (
    axis_angle_to_rot,
    is_rotation,
    rot_to_axis_angle,
    rot_x,
    rot_y,
    rotation_distance,
    rpy_to_rot,
)

PI = math.pi
ATOL = 1e-12
PYBULLET_FLOAT32_TOL = 1e-6
# No deadline: the machine is shared, and timing is not what these tests check.
CORE = settings(deadline=None)

unit = st.floats(-1.0, 1.0, allow_nan=False)
angles = st.floats(-PI, PI, allow_nan=False)


@st.composite
def quaternions(draw) -> np.ndarray:
    """Random unit quaternion, wxyz."""
    q = np.array(draw(st.lists(unit, min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    return q / np.linalg.norm(q)


@st.composite
def unit_vectors(draw) -> np.ndarray:
    v = np.array(draw(st.lists(unit, min_size=3, max_size=3)))
    assume(np.linalg.norm(v) > 0.1)
    return v / np.linalg.norm(v)


vectors = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


def xyzw(q):
    return np.asarray(q)[..., [1, 2, 3, 0]]


def hamilton(x, y):
    """XY = (x0 y0 - x . y, x0 y + y0 x + x cross y) for any quaternions (wxyz)."""
    x0, xv, y0, yv = x[0], np.asarray(x[1:]), y[0], np.asarray(y[1:])
    return np.concatenate([[x0 * y0 - xv @ yv], x0 * yv + y0 * xv + np.cross(xv, yv)])


def same_rotation(p, q, atol=ATOL):
    """p and q equal up to the sign (q and -q are one rotation)."""
    p, q = np.asarray(p), np.asarray(q)
    return min(np.abs(p - q).max(), np.abs(p + q).max()) <= atol


# --- product ----------------------------------------------------------------

def test_multiplication_table():
    one, i, j, k = np.eye(4)
    for a, b, c in ((i, j, k), (j, k, i), (k, i, j)):
        np.testing.assert_array_equal(quat_multiply(a, b), c)
        np.testing.assert_array_equal(quat_multiply(b, a), -c)
    for a in (i, j, k):
        np.testing.assert_array_equal(quat_multiply(a, a), -one)


@CORE
@given(quaternions(), quaternions())
def test_multiply_matches_the_vector_formula_and_matrices(p, q):
    pq = quat_multiply(p, q)
    np.testing.assert_allclose(pq, hamilton(p, q), atol=ATOL)
    np.testing.assert_allclose(quat_to_rot(pq), quat_to_rot(p) @ quat_to_rot(q), atol=ATOL)
    np.testing.assert_allclose(quat_multiply(xyzw(p), xyzw(q), order='xyzw'), xyzw(pq))


@CORE
@given(quaternions(), quaternions())
def test_multiply_matches_pybullet(p, q):
    _, pq = pybullet.multiplyTransforms([0, 0, 0], xyzw(p), [0, 0, 0], xyzw(q))
    assert same_rotation(quat_multiply(xyzw(p), xyzw(q), order='xyzw'), pq,
                         atol=PYBULLET_FLOAT32_TOL)


@CORE
@given(quaternions())
def test_conjugate_is_the_inverse(q):
    np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), [1, 0, 0, 0], atol=ATOL)
    np.testing.assert_allclose(quat_to_rot(quat_conjugate(q)), quat_to_rot(q).T, atol=ATOL)
    np.testing.assert_array_equal(quat_conjugate(xyzw(q), order='xyzw'), xyzw(quat_conjugate(q)))


def test_normalize():
    np.testing.assert_allclose(quat_normalize([0.0, 3.0, 0.0, 4.0]), [0, 0.6, 0, 0.8])
    np.testing.assert_allclose(quat_normalize([3.0, 0.0, 0.0, 4.0], order='xyzw'),
                               [0.6, 0, 0, 0.8])


# --- rotating vectors -------------------------------------------------------

@CORE
@given(quaternions(), vectors)
def test_rotate_is_q_v_qstar_and_the_matrix(q, v):
    expected = hamilton(hamilton(q, np.concatenate([[0.0], v])), quat_conjugate(q))
    assert expected[0] == pytest.approx(0.0, abs=1e-12)
    got = quat_rotate(q, v)
    np.testing.assert_allclose(got, expected[1:], atol=1e-12)
    np.testing.assert_allclose(got, quat_to_rot(q) @ v, atol=1e-12)
    np.testing.assert_allclose(quat_rotate(xyzw(q), v, order='xyzw'), got, atol=0)


@CORE
@given(quaternions(), st.integers(0, 5))
def test_rotate_many_vectors(q, n):
    V = np.arange(3.0 * n).reshape(n, 3) - 4.0
    got = quat_rotate(q, V)
    assert got.shape == (n, 3)
    np.testing.assert_allclose(got, V @ quat_to_rot(q).T, atol=1e-12)


# --- matrix conversions -----------------------------------------------------

@CORE
@given(quaternions())
def test_quat_to_rot_matches_pybullet(q):
    R_pb = np.reshape(pybullet.getMatrixFromQuaternion(xyzw(q)), (3, 3))
    R = quat_to_rot(q)
    np.testing.assert_allclose(R, R_pb, atol=1e-12)
    assert is_rotation(R, tol=1e-12)
    np.testing.assert_array_equal(quat_to_rot(-q), R)  # antipodal: same rotation


@CORE
@given(angles, angles, angles)
def test_rot_to_quat_matches_pybullet_euler(roll, pitch, yaw):
    q_pb = pybullet.getQuaternionFromEuler([roll, pitch, yaw])
    q = rot_to_quat(rpy_to_rot(roll, pitch, yaw), order='xyzw')
    assert same_rotation(q, q_pb, atol=1e-12)
    assert q[3] >= 0.0


def _half_turn(k) -> np.ndarray:
    k = np.asarray(k, float) / np.linalg.norm(k)
    return 2.0 * np.outer(k, k) - np.eye(3)


# Each Shepperd branch (largest of tr, r11, r22, r33) and the w = 0 half turns.
SPECIAL = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
           np.diag([-1.0, -1.0, 1.0]), _half_turn([1, 1, 0]), _half_turn([0, -1, 1]),
           _half_turn([1, -2, 3]), axis_angle_to_rot([1, 0, 0], PI - 1e-9),
           axis_angle_to_rot([0, 1, 1], PI - 1e-9), axis_angle_to_rot([-1, 2, 0.5], 2.9)]


@CORE
@given(st.one_of(quaternions(), st.sampled_from([np.eye(4)[i] for i in range(4)])))
def test_quat_to_rot_to_quat_round_trip(q):
    back = rot_to_quat(quat_to_rot(q))
    assert same_rotation(back, q, atol=1e-12)
    assert back[0] >= 0.0
    np.testing.assert_allclose(rot_to_quat(quat_to_rot(q), order='xyzw'), xyzw(back), atol=0)


@pytest.mark.parametrize('R', SPECIAL)
def test_rot_to_quat_special_matrices(R):
    for canonical in (True, False):
        q = rot_to_quat(R, canonical=canonical)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(quat_to_rot(q), R, atol=1e-15)
    q = rot_to_quat(R)
    lead = q[np.flatnonzero(q)[0]]  # documented sign: w >= 0, at w == 0 first non-zero > 0
    assert lead > 0


def test_rot_to_quat_half_turn_sign_convention():
    np.testing.assert_array_equal(rot_to_quat(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0])
    q = rot_to_quat(_half_turn([-1, 1, 0]))
    np.testing.assert_allclose(q, [0, 1 / math.sqrt(2), -1 / math.sqrt(2), 0], atol=1e-15)


@CORE
@given(quaternions(), st.lists(st.floats(-3e-7, 3e-7), min_size=9, max_size=9))
def test_rot_to_quat_of_a_drifted_matrix_is_unit(q, noise):
    R = quat_to_rot(q) + np.reshape(noise, (3, 3))
    assume(is_rotation(R, tol=1e-6))
    qr = rot_to_quat(R)
    assert np.linalg.norm(qr) == pytest.approx(1.0, abs=1e-15)
    assert same_rotation(qr, q, atol=1e-5)


# --- axis / angle -----------------------------------------------------------

@CORE
@given(unit_vectors(), st.floats(0.0, 2 * PI))
def test_axis_angle_to_quat_matches_matrix_and_pybullet(k, theta):
    q = axis_angle_to_quat(2.5 * k, theta)
    np.testing.assert_allclose(quat_to_rot(q), axis_angle_to_rot(k, theta), atol=ATOL)
    q_pb = pybullet.getQuaternionFromAxisAngle(k, theta)
    np.testing.assert_allclose(axis_angle_to_quat(k, theta, order='xyzw'), q_pb,
                               atol=PYBULLET_FLOAT32_TOL)


@CORE
@given(quaternions())
@example(np.array([0.0, 0.0, 0.0, 1.0]))
@example(np.array([0.0, -0.6, 0.0, 0.8]))
@example(np.array([0.0, 0.0, -0.6, -0.8]))
@example(np.array([0.0, -1.0, 1.0, 0.0]) / math.sqrt(2.0))
def test_quat_to_axis_angle_round_trip_and_agrees_with_matrix(q):
    k, theta = quat_to_axis_angle(q)
    assert 0.0 <= theta <= PI
    assert same_rotation(axis_angle_to_quat(k, theta), q, atol=ATOL)
    k_m, theta_m = rot_to_axis_angle(quat_to_rot(q))
    assert theta == pytest.approx(theta_m, abs=1e-7)
    if 1e-3 < theta < PI - 1e-3:
        np.testing.assert_allclose(k, k_m, atol=1e-9)
    k2, theta2 = quat_to_axis_angle(-q)  # antipodal: same axis and angle
    assert theta2 == theta
    np.testing.assert_array_equal(k2, k)
    if q[0] == 0.0:  # half turn: the sign convention shared with rot_to_axis_angle
        assert k[np.argmax(np.abs(k))] > 0
        np.testing.assert_allclose(k, k_m, atol=1e-12)


def test_quat_to_axis_angle_identity_and_half_turn():
    k, theta = quat_to_axis_angle([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(k, [1.0, 0.0, 0.0])
    assert theta == 0.0
    k, theta = quat_to_axis_angle([0.0, 0.0, 1.0, 0.0], order='xyzw')
    np.testing.assert_array_equal(k, [0.0, 0.0, 1.0])
    assert theta == PI


# --- angle between and slerp ------------------------------------------------

@CORE
@given(quaternions(), quaternions())
def test_angle_between_is_the_matrix_distance(p, q):
    angle = quat_angle_between(p, q)
    assert angle == pytest.approx(rotation_distance(quat_to_rot(p), quat_to_rot(q)), abs=1e-7)
    assert quat_angle_between(p, -q) == angle
    assert quat_angle_between(xyzw(p), xyzw(q), order='xyzw') == angle


@CORE
@given(quaternions(), quaternions())
def test_slerp_endpoints(q0, q1):
    np.testing.assert_allclose(quat_slerp(q0, q1, 0.0), q0, atol=ATOL)
    assert same_rotation(quat_slerp(q0, q1, 1.0), q1, atol=ATOL)
    assert quat_slerp(q0, q1, 1.0) @ q0 >= 0.0  # the sign on the short way


@CORE
@given(quaternions(), quaternions(), st.integers(2, 20))
def test_slerp_constant_angular_speed_along_the_geodesic(q0, q1, n):
    total = quat_angle_between(q0, q1)
    t = np.linspace(0.0, 1.0, n + 1)
    qs = quat_slerp(q0, q1, t)
    assert qs.shape == (n + 1, 4)
    steps = [quat_angle_between(a, b) for a, b in zip(qs[:-1], qs[1:])]
    np.testing.assert_allclose(steps, total / n, atol=1e-7)
    # the same curve as q0 * (rotation by t * total about the relative axis), unless the
    # two are half a turn apart (q0 . q1 = 0): then two geodesics are equally short
    if abs(float(q0 @ q1)) > 1e-6:
        k, angle = quat_to_axis_angle(quat_multiply(quat_conjugate(q0), q1))
        for ti, qi in zip(t, qs):
            assert same_rotation(qi, quat_multiply(q0, axis_angle_to_quat(k, ti * angle)),
                                 atol=1e-7)
    np.testing.assert_allclose(quat_slerp(xyzw(q0), xyzw(q1), t, order='xyzw'), xyzw(qs))


@CORE
@given(quaternions(), unit_vectors(), st.floats(1e-6, 0.1))
def test_slerp_near_antipodal_takes_the_short_way(q0, k, delta):
    # -q0 turned a little: as a rotation it is within delta of q0.
    q1 = -quat_multiply(q0, axis_angle_to_quat(k, delta))
    mid = quat_slerp(q0, q1, 0.5)
    assert quat_angle_between(q0, mid) == pytest.approx(delta / 2, abs=1e-9)
    assert quat_angle_between(mid, q1) == pytest.approx(delta / 2, abs=1e-9)


@CORE
@given(quaternions(), unit_vectors(), st.sampled_from([0.0, 1e-15, 1e-9, 1e-7, 1e-4, 1e-2]),
       st.floats(0.0, 1.0))
# normalised lerp here would be off by 4e-9 rad: slerp proper must still be used
@example(np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 1e-2, 0.25)
def test_slerp_nearly_parallel(q0, k, delta, t):
    q1 = quat_multiply(q0, axis_angle_to_quat(k, delta))
    q = quat_slerp(q0, q1, t)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    assert quat_angle_between(q0, q) == pytest.approx(t * delta, abs=1e-12)


# --- bad input --------------------------------------------------------------

@pytest.mark.parametrize('call', [
    lambda o: quat_multiply([1, 0, 0, 0], [0, 0, 0, 1], order=o),
    lambda o: quat_conjugate([1, 0, 0, 0], order=o),
    lambda o: quat_normalize([1, 0, 0, 0], order=o),
    lambda o: quat_rotate([1, 0, 0, 0], [1, 2, 3], order=o),
    lambda o: quat_to_rot([1, 0, 0, 0], order=o),
    lambda o: rot_to_quat(np.eye(3), order=o),
    lambda o: axis_angle_to_quat([1, 0, 0], 0.1, order=o),
    lambda o: quat_to_axis_angle([1, 0, 0, 0], order=o),
    lambda o: quat_angle_between([1, 0, 0, 0], [1, 0, 0, 0], order=o),
    lambda o: quat_slerp([1, 0, 0, 0], [1, 0, 0, 0], 0.5, order=o),
])
def test_bad_order(call):
    with pytest.raises(ValueError, match="order must be 'wxyz' or 'xyzw', got 'zyxw'"):
        call('zyxw')


def test_non_unit_quaternions_are_rejected():
    with pytest.raises(ValueError, match=r'q is not a unit quaternion: \|q\| = 2 '):
        quat_to_rot([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='p is not a unit quaternion'):
        quat_multiply([1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='q1 is not a unit quaternion'):
        quat_slerp([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], 0.5)
    # the documented tolerance, on either side
    quat_to_rot([1.0 + 0.9 * UNIT_TOL, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='not a unit quaternion'):
        quat_rotate([1.0 + 1.1 * UNIT_TOL, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0])


def test_bad_shapes_and_values():
    with pytest.raises(ValueError, match=r'q must have shape \(4\), got \(3,\)'):
        quat_to_rot([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='q contains NaN or Inf'):
        quat_conjugate([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match='q0 is not numeric'):
        quat_angle_between('identity', [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'v must have shape \(3,\) or \(N, 3\), got \(2,\)'):
        quat_rotate([1.0, 0.0, 0.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError, match='v contains NaN or Inf'):
        quat_rotate([1.0, 0.0, 0.0, 0.0], [[1.0, 2.0, np.inf]])
    with pytest.raises(ValueError, match='R is not a rotation'):
        rot_to_quat(np.ones((3, 3)))
    with pytest.raises(ValueError, match='R is a reflection'):
        rot_to_quat(rot_x(0.2) @ rot_y(0.1) @ np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match='q must be non-zero to normalise'):
        quat_normalize([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'axis must be non-zero for theta = 0.3'):
        axis_angle_to_quat([0.0, 0.0, 0.0], 0.3)
    np.testing.assert_array_equal(axis_angle_to_quat([0.0, 0.0, 0.0], 0.0), [1, 0, 0, 0])
    with pytest.raises(ValueError, match='theta must be finite'):
        axis_angle_to_quat([0.0, 0.0, 1.0], np.nan)


def test_slerp_bad_t():
    q0, q1 = [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match=r't must lie in \[0, 1\], got \[-0.1  0.5\]'):
        quat_slerp(q0, q1, [-0.1, 0.5])
    with pytest.raises(ValueError, match=r't must lie in \[0, 1\]'):
        quat_slerp(q0, q1, 1.5)
    with pytest.raises(ValueError, match=r't must be a scalar or have shape \(N,\)'):
        quat_slerp(q0, q1, np.zeros((2, 2)))
    with pytest.raises(ValueError, match='t contains NaN or Inf'):
        quat_slerp(q0, q1, np.nan)
