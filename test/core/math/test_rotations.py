"""Tests for robo_teleop.core.math.rotations.

Independent references used here: complex multiplication for rotations in a
plane, numpy's cross product, QR factorisation for random rotations, the
notes' printed matrices transcribed literally, the geometric definition of a
rotation about an axis, and PyBullet's Euler -> quaternion -> matrix chain.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from robo_teleop.core.math import rotations as rot
from robo_teleop.core.math.rotations import (
    axis_angle_to_rot,
    compose_rotations,
    is_rotation,
    orthonormalize,
    rot_to_axis_angle,
    rot_to_rotvec,
    rot_to_rpy,
    rot_to_zyz,
    rot_to_zyz_all,
    rot_x,
    rot_y,
    rot_z,
    rotation_distance,
    rotation_error,
    rotvec_to_rot,
    rpy_to_rot,
    skew,
    vee,
    zyz_to_rot,
)
from robo_teleop.core.math.validation import check_rotation

ATOL = 1e-12
PI = math.pi
# No deadline: the machine is shared, and timing is not what these tests check.
CORE = settings(deadline=None)

angles = st.floats(-PI, PI, allow_nan=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)


def _pi_about(k) -> np.ndarray:
    """Half turn about unit axis k: 2 k k^T - I (written out, not via the module)."""
    k = np.asarray(k, float) / np.linalg.norm(k)
    return 2.0 * np.outer(k, k) - np.eye(3)


# Hand-built rotations at the awkward places: identity, half turns, quarter
# turns, axis permutations and the Euler singularities.
SPECIAL = [
    np.eye(3),
    np.diag([1.0, -1.0, -1.0]),
    np.diag([-1.0, 1.0, -1.0]),
    np.diag([-1.0, -1.0, 1.0]),
    _pi_about([1, 1, 0]),
    _pi_about([1, 1, 1]),
    _pi_about([-1, 2, 3]),
    np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
    np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),   # Ry(+90 deg)
    np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),   # Ry(-90 deg)
    np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]),  # pitch +90, yaw-roll
]


# 1e-12 from a half turn: the axis sign must still come from R, not the convention
NEAR_HALF_TURN = np.array([[0.0, 0.0, 1.0], [-1e-12, -1.0, 0.0], [1.0, -1e-12, 0.0]])


@st.composite
def qr_rotations(draw) -> np.ndarray:
    """Random rotation from the QR factorisation of a random matrix."""
    m = np.array(draw(st.lists(unit, min_size=9, max_size=9))).reshape(3, 3)
    with np.errstate(all='ignore'):  # det of an exactly singular draw warns
        assume(abs(np.linalg.det(m)) > 1e-3)
    Q, Rr = np.linalg.qr(m)
    Q = Q * np.sign(np.diag(Rr))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


rotation_matrices = st.one_of(qr_rotations(), st.sampled_from(SPECIAL))


@st.composite
def unit_vectors(draw) -> np.ndarray:
    v = np.array(draw(st.lists(unit, min_size=3, max_size=3)))
    assume(np.linalg.norm(v) > 0.1)
    return v / np.linalg.norm(v)


# --- basic rotations --------------------------------------------------------

@CORE
@given(angles, st.floats(-10, 10), st.floats(-10, 10))
def test_rot_z_is_complex_multiplication(theta, x, y):
    z = complex(x, y) * complex(math.cos(theta), math.sin(theta))
    np.testing.assert_allclose(rot_z(theta) @ [x, y, 0.7], [z.real, z.imag, 0.7], atol=1e-12)


@CORE
@given(angles, st.floats(-10, 10), st.floats(-10, 10))
def test_rot_x_and_rot_y_are_complex_multiplication_in_their_planes(theta, a, b):
    e = complex(math.cos(theta), math.sin(theta))
    z = complex(a, b) * e
    # x: the (y, z) plane; y: the (z, x) plane (right-handed cyclic order)
    np.testing.assert_allclose(rot_x(theta) @ [0.3, a, b], [0.3, z.real, z.imag], atol=1e-12)
    np.testing.assert_allclose(rot_y(theta) @ [b, 0.3, a], [z.imag, 0.3, z.real], atol=1e-12)


def test_basic_rotations_right_hand_rule():
    e_x, e_y, e_z = np.eye(3)
    np.testing.assert_allclose(rot_x(PI / 2) @ e_y, e_z, atol=ATOL)
    np.testing.assert_allclose(rot_y(PI / 2) @ e_z, e_x, atol=ATOL)
    np.testing.assert_allclose(rot_z(PI / 2) @ e_x, e_y, atol=ATOL)


@CORE
@given(angles, angles)
def test_basic_rotations_form_a_group(a, b):
    for basic in (rot_x, rot_y, rot_z):
        np.testing.assert_allclose(basic(a) @ basic(b), basic(a + b), atol=ATOL)
        np.testing.assert_allclose(basic(a).T, basic(-a), atol=ATOL)
        assert is_rotation(basic(a))


# --- SO(3) checks and orthonormalisation ------------------------------------

@CORE
@given(rotation_matrices)
def test_is_rotation_accepts_rotations(R):
    assert is_rotation(R)


@pytest.mark.parametrize('bad', [
    np.diag([1.0, 1.0, -1.0]),          # reflection
    1.001 * np.eye(3),                  # scaled
    np.eye(4),                          # wrong shape
    np.full((3, 3), np.nan),
    'not a matrix',
    np.array([[1.0, 1e-3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # sheared
])
def test_is_rotation_rejects(bad):
    assert not is_rotation(bad)


def test_is_rotation_tolerance():
    drifted = rot_z(0.3) * (1.0 + 1e-7)
    assert not is_rotation(drifted)
    assert is_rotation(drifted, tol=1e-6)


@CORE
@given(rotation_matrices, st.lists(st.floats(-1e-3, 1e-3), min_size=9, max_size=9))
def test_orthonormalize_pulls_a_drifted_matrix_back(R, noise):
    M = R + np.reshape(noise, (3, 3))
    Rn = orthonormalize(M)
    assert is_rotation(Rn, tol=1e-12)
    np.testing.assert_allclose(Rn, R, atol=1e-2)
    # Nearest in the Frobenius norm: no worse than the original rotation R.
    assert np.linalg.norm(Rn - M) <= np.linalg.norm(R - M) + 1e-12


@CORE
@given(rotation_matrices)
def test_orthonormalize_leaves_rotations_alone(R):
    np.testing.assert_allclose(orthonormalize(R), R, atol=ATOL)


def test_orthonormalize_fixes_drift_of_a_long_product():
    # One million float32 increments drift visibly off SO(3) (the ERRATA's point).
    step = rot_z(1e-3).astype(np.float32) @ rot_x(2e-3).astype(np.float32)
    R = np.eye(3, dtype=np.float32)
    for _ in range(20000):
        R = R @ step
    drift = np.max(np.abs(R.T.astype(float) @ R - np.eye(3)))
    assert drift > 1e-5
    Rn = orthonormalize(R)
    assert is_rotation(Rn, tol=1e-12)
    assert np.max(np.abs(Rn - R)) < 10 * drift


def test_orthonormalize_of_a_reflection_gives_a_rotation():
    Rn = orthonormalize(np.diag([1.0, 1.0, -1.0]) + 1e-3 * np.arange(9).reshape(3, 3))
    assert np.linalg.det(Rn) == pytest.approx(1.0)


def test_orthonormalize_rejects_rank_deficient():
    with pytest.raises(ValueError, match='R has rank < 2'):
        orthonormalize(np.outer([1.0, 2.0, 3.0], [1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r'R must have shape \(3, 3\)'):
        orthonormalize(np.eye(2))


# --- composition ------------------------------------------------------------

def test_compose_current_post_multiplies_fixed_pre_multiplies():
    A, B, C = rot_x(0.5), rot_z(0.7), rot_y(-0.2)
    np.testing.assert_allclose(compose_rotations(A, B, C), A @ B @ C, atol=ATOL)
    np.testing.assert_allclose(compose_rotations(A, B, C, frame='fixed'), C @ B @ A, atol=ATOL)
    assert not np.allclose(compose_rotations(A, B), compose_rotations(A, B, frame='fixed'))
    np.testing.assert_array_equal(compose_rotations(), np.eye(3))


@CORE
@given(angles, angles, unit_vectors())
def test_compose_current_is_rotation_about_the_moved_axis(a, b, p):
    # Turning by b about frame 1's own z axis (Rx(a) e_z, seen from frame 0)
    # after Rx(a) is the current-axis product Rx(a) Rz(b).
    z_moved = rot_x(a) @ [0.0, 0.0, 1.0]
    expected = axis_angle_to_rot(z_moved, b) @ rot_x(a)
    np.testing.assert_allclose(compose_rotations(rot_x(a), rot_z(b)), expected, atol=ATOL)
    # About the fixed z axis instead: the point is turned by Rx, then by Rz.
    fixed = compose_rotations(rot_x(a), rot_z(b), frame='fixed')
    np.testing.assert_allclose(fixed @ p, rot_z(b) @ (rot_x(a) @ p), atol=ATOL)


def test_compose_bad_input():
    with pytest.raises(ValueError, match="frame must be 'current' or 'fixed', got 'world'"):
        compose_rotations(np.eye(3), frame='world')
    with pytest.raises(ValueError, match=r'rotations\[1\] is not a rotation'):
        compose_rotations(np.eye(3), 2 * np.eye(3))


# --- skew / vee -------------------------------------------------------------

vectors = st.lists(st.floats(-100, 100), min_size=3, max_size=3).map(np.array)


@CORE
@given(vectors, vectors)
def test_skew_is_the_cross_product(w, r):
    S = skew(w)
    np.testing.assert_allclose(S @ r, np.cross(w, r), atol=1e-9)
    np.testing.assert_array_equal(S.T, -S)
    np.testing.assert_array_equal(vee(S), w)


def test_vee_rejects_non_skew():
    with pytest.raises(ValueError, match=r'S is not skew-symmetric: \|S \+ S\^T\| = 2'):
        vee(np.eye(3))
    with pytest.raises(ValueError, match=r'w must have shape \(3\), got \(2,\)'):
        skew([1.0, 2.0])
    with pytest.raises(ValueError, match='w contains NaN or Inf'):
        skew([1.0, np.inf, 0.0])


# --- ZYZ Euler angles -------------------------------------------------------

@CORE
@given(angles, angles, angles)
def test_zyz_to_rot_matches_the_product_and_the_notes(phi, theta, psi):
    R = zyz_to_rot(phi, theta, psi)
    np.testing.assert_allclose(R, rot_z(phi) @ rot_y(theta) @ rot_z(psi), atol=ATOL)
    cf, sf, ct, st_, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta),
                               math.sin(theta), math.cos(psi), math.sin(psi))
    notes = [[cf * ct * cp - sf * sp, -cf * ct * sp - sf * cp, cf * st_],
             [sf * ct * cp + cf * sp, -sf * ct * sp + cf * cp, sf * st_],
             [-st_ * cp, st_ * sp, ct]]
    np.testing.assert_allclose(R, notes, atol=ATOL)


@CORE
@given(rotation_matrices)
def test_rot_to_zyz_round_trip_both_branches(R):
    pos, neg = rot_to_zyz_all(R)
    assert 0.0 <= pos[1] <= PI
    assert -PI <= neg[1] <= 0.0
    for branch, angles_ in (('positive', pos), ('negative', neg)):
        assert rot_to_zyz(R, branch=branch) == angles_
        assert all(-PI <= a <= PI for a in angles_)
        np.testing.assert_allclose(zyz_to_rot(*angles_), R, atol=1e-11)


@CORE
@given(st.floats(-3.1, 3.1), st.floats(0.01, PI - 0.01), st.floats(-3.1, 3.1))
def test_rot_to_zyz_recovers_the_angles_and_the_errata_formulas(phi, theta, psi):
    R = zyz_to_rot(phi, theta, psi)
    np.testing.assert_allclose(rot_to_zyz(R), (phi, theta, psi), atol=1e-10)
    # ERRATA: phi = atan2(r23, r13), theta = atan2(+sqrt(1 - r33^2), r33), psi = atan2(r32, -r31)
    assert rot_to_zyz(R)[0] == pytest.approx(math.atan2(R[1, 2], R[0, 2]), abs=1e-12)
    assert rot_to_zyz(R)[1] == pytest.approx(math.atan2(math.sqrt(1 - R[2, 2] ** 2), R[2, 2]),
                                             abs=1e-7)
    assert rot_to_zyz(R)[2] == pytest.approx(math.atan2(R[2, 1], -R[2, 0]), abs=1e-10)
    # the other branch: (phi + pi, -theta, psi + pi)
    phi2, theta2, psi2 = rot_to_zyz(R, branch='negative')
    assert theta2 == pytest.approx(-theta, abs=1e-10)
    assert math.cos(phi2 - phi) == pytest.approx(-1.0, abs=1e-10)
    assert math.cos(psi2 - psi) == pytest.approx(-1.0, abs=1e-10)


@CORE
@given(angles, angles, st.sampled_from([0.0, PI, -PI]))
def test_rot_to_zyz_singular_phi_is_zero(phi, psi, theta):
    R = zyz_to_rot(phi, theta, psi)
    for branch in ('positive', 'negative'):
        phi_r, theta_r, psi_r = rot_to_zyz(R, branch=branch)
        assert phi_r == 0.0
        assert abs(theta_r) == (0.0 if theta == 0.0 else PI)
        np.testing.assert_allclose(zyz_to_rot(phi_r, theta_r, psi_r), R, atol=1e-12)
        # only phi + psi (theta = 0) or phi - psi (theta = pi) is defined
        defined = phi + psi if theta == 0.0 else phi - psi
        got = psi_r if theta == 0.0 else -psi_r
        assert math.cos(got - defined) == pytest.approx(1.0, abs=1e-12)


# rot_x(0.7) rot_y(0.3) rot_y(-0.3) rot_x(-0.7): the identity up to the ~1e-16
# rounding every real product carries. Multiplying by it spreads that noise
# over all entries, which is what breaks the naive inverse formulas near the
# singularities (measured: 6e-7 rebuild error at theta = 1e-10 without the
# sum/difference angle, 2e-16 with it).
ROUNDING = rot_x(0.7) @ rot_y(0.3) @ rot_y(-0.3) @ rot_x(-0.7)
# Below rot.SINGULAR_TOL the convention (phi = 0 / roll = 0) takes over and
# the rebuilt matrix may be off by up to about 2 sin(theta) <= 2 SINGULAR_TOL.
NEAR_SINGULAR_TOL = 2.5 * rot.SINGULAR_TOL


@CORE
@given(angles, st.floats(1e-14, 1e-6), angles, st.booleans())
def test_rot_to_zyz_accurate_near_the_singularity(phi, eps, psi, near_pi):
    theta = PI - eps if near_pi else eps
    R = zyz_to_rot(phi, theta, psi) @ ROUNDING
    for branch in ('positive', 'negative'):
        np.testing.assert_allclose(zyz_to_rot(*rot_to_zyz(R, branch=branch)), R,
                                   atol=NEAR_SINGULAR_TOL)


def test_rot_to_zyz_bad_input():
    with pytest.raises(ValueError, match="branch must be 'positive' or 'negative', got 'up'"):
        rot_to_zyz(np.eye(3), branch='up')
    with pytest.raises(ValueError, match='R is not a rotation'):
        rot_to_zyz(np.ones((3, 3)))
    with pytest.raises(ValueError, match='R is a reflection'):
        rot_to_zyz_all(-np.eye(3))
    with pytest.raises(ValueError, match='phi must be finite'):
        zyz_to_rot(np.nan, 0.0, 0.0)


# --- roll, pitch, yaw -------------------------------------------------------

@CORE
@given(angles, angles, angles)
def test_rpy_to_rot_is_fixed_xyz_and_the_notes_matrix(roll, pitch, yaw):
    R = rpy_to_rot(roll, pitch, yaw)
    np.testing.assert_allclose(R, rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), atol=ATOL)
    fixed = compose_rotations(rot_x(roll), rot_y(pitch), rot_z(yaw), frame='fixed')
    np.testing.assert_allclose(R, fixed, atol=ATOL)
    # The notes' printed matrix, phi = yaw, theta = pitch, psi = roll (ERRATA).
    cf, sf, ct, st_, cp, sp = (math.cos(yaw), math.sin(yaw), math.cos(pitch),
                               math.sin(pitch), math.cos(roll), math.sin(roll))
    notes = [[cf * ct, cf * st_ * sp - sf * cp, sf * sp + cf * st_ * cp],
             [sf * ct, sf * st_ * sp + cf * cp, sf * st_ * cp - cf * sp],
             [-st_, ct * sp, ct * cp]]
    np.testing.assert_allclose(R, notes, atol=ATOL)


@CORE
@given(angles, angles, angles)
def test_rpy_to_rot_matches_pybullet(roll, pitch, yaw):
    q_xyzw = pybullet.getQuaternionFromEuler([roll, pitch, yaw])
    R_pb = np.reshape(pybullet.getMatrixFromQuaternion(q_xyzw), (3, 3))
    # PyBullet computes these in double precision here (measured max error ~4e-16).
    np.testing.assert_allclose(rpy_to_rot(roll, pitch, yaw), R_pb, atol=1e-12)


@CORE
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_rot_to_rpy_recovers_the_angles_and_matches_pybullet(roll, pitch, yaw):
    rpy = rot_to_rpy(rpy_to_rot(roll, pitch, yaw))
    np.testing.assert_allclose(rpy, (roll, pitch, yaw), atol=1e-10)
    q_xyzw = pybullet.getQuaternionFromEuler([roll, pitch, yaw])
    np.testing.assert_allclose(pybullet.getEulerFromQuaternion(q_xyzw), rpy, atol=1e-8)


@CORE
@given(rotation_matrices)
def test_rot_to_rpy_round_trip(R):
    roll, pitch, yaw = rot_to_rpy(R)
    assert -PI / 2 <= pitch <= PI / 2
    assert -PI <= roll <= PI and -PI <= yaw <= PI
    np.testing.assert_allclose(rpy_to_rot(roll, pitch, yaw), R, atol=1e-11)


@CORE
@given(angles, angles, st.sampled_from([PI / 2, -PI / 2]))
def test_rot_to_rpy_gimbal_lock_roll_is_zero(roll, yaw, pitch):
    R = rpy_to_rot(roll, pitch, yaw)
    r, p, y = rot_to_rpy(R)
    assert r == 0.0
    assert p == pytest.approx(pitch, abs=1e-12)
    np.testing.assert_allclose(rpy_to_rot(r, p, y), R, atol=1e-12)
    # only yaw - roll (pitch = +90 deg) or yaw + roll (pitch = -90 deg) is defined
    defined = yaw - roll if pitch > 0 else yaw + roll
    assert math.cos(y - defined) == pytest.approx(1.0, abs=1e-12)


@CORE
@given(angles, st.floats(1e-14, 1e-6), angles, st.booleans())
def test_rot_to_rpy_accurate_near_gimbal_lock(roll, eps, yaw, up):
    pitch = PI / 2 - eps if up else -PI / 2 + eps
    R = rpy_to_rot(roll, pitch, yaw) @ ROUNDING
    np.testing.assert_allclose(rpy_to_rot(*rot_to_rpy(R)), R, atol=NEAR_SINGULAR_TOL)


def test_rpy_bad_input():
    with pytest.raises(ValueError, match='pitch must be finite'):
        rpy_to_rot(0.0, np.inf, 0.0)
    with pytest.raises(ValueError, match='yaw is not a number'):
        rpy_to_rot(0.0, 0.0, 'north')
    with pytest.raises(ValueError, match=r'R must have shape \(3, 3\), got \(9,\)'):
        rot_to_rpy(np.eye(3).ravel())


# --- axis / angle and rotation vector ---------------------------------------

@CORE
@given(unit_vectors(), unit_vectors(), angles)
def test_axis_angle_to_rot_is_a_rotation_about_the_axis(k, u, theta):
    R = axis_angle_to_rot(3.0 * k, theta)
    assert is_rotation(R, tol=1e-12)
    np.testing.assert_allclose(R @ k, k, atol=ATOL)
    # the part of u perpendicular to k turns by theta in the plane (right-handed)
    u_perp = u - (u @ k) * k
    expected = (u @ k) * k + math.cos(theta) * u_perp + math.sin(theta) * np.cross(k, u_perp)
    np.testing.assert_allclose(R @ u, expected, atol=ATOL)


@CORE
@given(unit_vectors(), st.floats(1e-6, PI - 1e-6))
def test_rot_to_axis_angle_recovers_axis_and_angle(k, theta):
    k_r, theta_r = rot_to_axis_angle(axis_angle_to_rot(k, theta))
    assert theta_r == pytest.approx(theta, abs=1e-12)
    np.testing.assert_allclose(k_r, k, atol=1e-9)


@CORE
@given(rotation_matrices)
@example(NEAR_HALF_TURN)
def test_rot_to_axis_angle_round_trip(R):
    k, theta = rot_to_axis_angle(R)
    assert 0.0 <= theta <= PI
    assert np.linalg.norm(k) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(axis_angle_to_rot(k, theta), R, atol=1e-12)


def test_rot_to_axis_angle_zero_angle_convention():
    k, theta = rot_to_axis_angle(np.eye(3))
    assert theta == 0.0
    np.testing.assert_array_equal(k, [1.0, 0.0, 0.0])
    k, theta = rot_to_axis_angle(rot_z(0.5 * rot.ZERO_ANGLE_TOL))
    assert theta == 0.0
    np.testing.assert_array_equal(k, [1.0, 0.0, 0.0])


@CORE
@given(unit_vectors())
@example(np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0))  # a tie for the largest component
@example(np.array([-1.0, -1.0, -1.0]) / math.sqrt(3.0))
def test_rot_to_axis_angle_at_pi(k):
    k_r, theta = rot_to_axis_angle(_pi_about(k))
    assert theta == pytest.approx(PI, abs=1e-12)
    assert abs(k_r @ k) == pytest.approx(1.0, abs=1e-12)  # either sign is the same rotation
    assert k_r[np.argmax(np.abs(k_r))] > 0  # documented choice of sign


@CORE
@given(unit_vectors(), st.sampled_from([1e-9, 1e-7, 1e-5]))
def test_rot_to_axis_angle_just_below_pi_keeps_the_sign(k, eps):
    k_r, theta = rot_to_axis_angle(axis_angle_to_rot(k, PI - eps))
    assert theta == pytest.approx(PI - eps, abs=1e-13)
    np.testing.assert_allclose(k_r, k, atol=1e-8)


@CORE
@given(unit_vectors(), st.floats(0.0, PI - 1e-9))
def test_rotvec_round_trip(k, theta):
    r = theta * k
    R = rotvec_to_rot(r)
    np.testing.assert_allclose(R, axis_angle_to_rot(k, theta), atol=ATOL)
    np.testing.assert_allclose(rot_to_rotvec(R), r, atol=1e-9)


@CORE
@given(rotation_matrices)
@example(NEAR_HALF_TURN)
def test_rot_to_rotvec_round_trip_from_matrix(R):
    r = rot_to_rotvec(R)
    assert np.linalg.norm(r) <= PI + 1e-12
    np.testing.assert_allclose(rotvec_to_rot(r), R, atol=1e-12)


@CORE
@given(unit_vectors(), st.floats(1e-300, 1e-8))
def test_rotvec_tiny_angles_are_first_order(k, theta):
    r = theta * k
    np.testing.assert_allclose(rotvec_to_rot(r), np.eye(3) + skew(r), atol=1e-16)
    np.testing.assert_allclose(rot_to_rotvec(np.eye(3) + skew(r)), r, rtol=1e-6, atol=1e-300)
    np.testing.assert_array_equal(rotvec_to_rot(np.zeros(3)), np.eye(3))


def test_axis_angle_bad_input():
    with pytest.raises(ValueError, match=r'axis must be non-zero for theta = 0.5'):
        axis_angle_to_rot([0.0, 0.0, 0.0], 0.5)
    np.testing.assert_array_equal(axis_angle_to_rot([0.0, 0.0, 0.0], 0.0), np.eye(3))
    with pytest.raises(ValueError, match='axis contains NaN or Inf'):
        axis_angle_to_rot([np.nan, 0.0, 1.0], 0.5)
    with pytest.raises(ValueError, match=r'axis must have shape \(3\), got \(2, 2\)'):
        axis_angle_to_rot(np.eye(2), 0.5)
    with pytest.raises(ValueError, match='theta must be finite'):
        axis_angle_to_rot([0.0, 0.0, 1.0], -np.inf)
    with pytest.raises(ValueError, match='rotvec contains NaN or Inf'):
        rotvec_to_rot([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match='R is not a rotation'):
        rot_to_axis_angle(np.zeros((3, 3)))


# --- orientation error ------------------------------------------------------

@CORE
@given(rotation_matrices, unit_vectors(), st.floats(0.0, PI - 1e-6))
def test_rotation_error_is_the_base_frame_rotation_to_the_goal(R, k, theta):
    e = theta * k
    R_des = rotvec_to_rot(e) @ R  # turn R by e about base-frame axes
    np.testing.assert_allclose(rotation_error(R_des, R), e, atol=1e-9)
    assert rotation_distance(R_des, R) == pytest.approx(theta, abs=1e-12)
    assert rotation_distance(R, R_des) == pytest.approx(theta, abs=1e-12)
    np.testing.assert_allclose(rotation_error(R, R), 0.0, atol=1e-15)


def test_rotation_error_bad_input():
    with pytest.raises(ValueError, match='R_des is not a rotation'):
        rotation_error(np.zeros((3, 3)), np.eye(3))
    with pytest.raises(ValueError, match='R2 contains NaN or Inf'):
        rotation_distance(np.eye(3), np.full((3, 3), np.nan))


# --- the hot-path validators agree with validation.py -----------------------

@CORE
@given(rotation_matrices, st.lists(st.floats(-1e-5, 1e-5), min_size=9, max_size=9),
       st.booleans())
def test_fast_rotation_check_agrees_with_check_rotation(R, noise, flip):
    M = (R + np.reshape(noise, (3, 3))) * (-1.0 if flip else 1.0)
    try:
        check_rotation(M)
        expected = None
    except ValueError as exc:
        expected = str(exc)
    try:
        rot._as_rotation(M)
        got = None
    except ValueError as exc:
        got = str(exc)
    assert got == expected


@pytest.mark.parametrize('bad, message', [
    ([1.0, np.nan, 0.0], 'v contains NaN or Inf'),
    ([1.0, -np.inf, np.inf], 'v contains NaN or Inf'),
    ([1e308, 1e308, 0.0], None),      # finite, even though the sum overflows
    ([1.0, 2.0], r'v must have shape \(3\), got \(2,\)'),
    ('abc', 'v is not numeric'),
])
def test_fast_float_check(bad, message):
    if message is None:
        assert rot._as_floats(bad, 'v', 3) == bad
    else:
        with pytest.raises(ValueError, match=message):
            rot._as_floats(bad, 'v', 3)
