"""Tests for robo_teleop.core.math.transforms.

Independent references: the 4x4 product with homogeneous coordinates
[p, 1] / [v, 0], np.linalg.inv, a hand-worked chain, and PyBullet's
multiplyTransforms / invertTransform (single precision here).
"""
from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.core.math.rotations import rot_x, rot_y, rot_z
from robo_teleop.core.math.transforms import (
    check_transform,
    compose_transforms,
    make_transform,
    pose_to_transform,
    rot_x_h,
    rot_y_h,
    rot_z_h,
    trans_x,
    trans_y,
    trans_z,
    transform_inverse,
    transform_parts,
    transform_point,
    transform_to_pose,
    transform_vector,
)

ATOL = 1e-12
PYBULLET_FLOAT32_TOL = 1e-5
# No deadline: the machine is shared, and timing is not what these tests check.
CORE = settings(deadline=None)

unit = st.floats(-1.0, 1.0, allow_nan=False)
vectors = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


@st.composite
def quaternions(draw) -> np.ndarray:
    q = np.array(draw(st.lists(unit, min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    return q / np.linalg.norm(q)


@st.composite
def transforms(draw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(draw(quaternions()))
    T[:3, 3] = draw(vectors)
    return T


def test_make_transform_places_the_parts():
    R, d = rot_z(0.3), [1.0, -2.0, 0.5]
    T = make_transform(R, d)
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], d)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(make_transform(), np.eye(4))
    np.testing.assert_array_equal(make_transform(d=d)[:3, :3], np.eye(3))
    R2, d2 = transform_parts(T)
    np.testing.assert_array_equal(R2, R)
    np.testing.assert_array_equal(d2, d)
    R2[0, 0] = 99.0  # a copy, not a view
    assert T[0, 0] != 99.0


@CORE
@given(transforms())
def test_inverse_composes_to_identity_and_matches_linalg(T):
    Ti = transform_inverse(T)
    np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T @ Ti, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-12)
    np.testing.assert_array_equal(Ti[3], [0, 0, 0, 1])
    np.testing.assert_allclose(compose_transforms(T, Ti), np.eye(4), atol=1e-12)


@CORE
@given(transforms(), transforms())
def test_inverse_and_composition_match_pybullet(A, B):
    pa, qa = transform_to_pose(A, order='xyzw')
    pb, qb = transform_to_pose(B, order='xyzw')
    p, q = pybullet.multiplyTransforms(pa, qa, pb, qb)
    np.testing.assert_allclose(compose_transforms(A, B),
                               pose_to_transform(p, q / np.linalg.norm(q), order='xyzw'),
                               atol=PYBULLET_FLOAT32_TOL)
    p, q = pybullet.invertTransform(pa, qa)
    np.testing.assert_allclose(transform_inverse(A),
                               pose_to_transform(p, q / np.linalg.norm(q), order='xyzw'),
                               atol=PYBULLET_FLOAT32_TOL)


def test_compose_current_and_fixed():
    A, B = trans_x(1.0), rot_z_h(math.pi / 2)
    # current frame: move 1 along x, turn about the new z, move 1 along the new x
    np.testing.assert_allclose(compose_transforms(A, B, A)[:3, 3], [1.0, 1.0, 0.0], atol=ATOL)
    # fixed frame: move 1 along x, turn about the fixed z (carrying the origin), move along x
    np.testing.assert_allclose(compose_transforms(A, B, A, frame='fixed')[:3, 3],
                               [1.0, 1.0, 0.0], atol=ATOL)
    np.testing.assert_allclose(compose_transforms(A, B), A @ B, atol=0)
    np.testing.assert_allclose(compose_transforms(A, B, frame='fixed'), B @ A, atol=0)
    np.testing.assert_allclose(compose_transforms(B, A, frame='fixed')[:3, 3], [1, 0, 0],
                               atol=ATOL)
    np.testing.assert_allclose(compose_transforms(A, B, frame='fixed')[:3, 3], [0, 1, 0],
                               atol=ATOL)
    np.testing.assert_array_equal(compose_transforms(), np.eye(4))


@CORE
@given(transforms(), vectors, st.integers(0, 6))
def test_transform_point_and_vector_are_homogeneous_products(T, p, n):
    np.testing.assert_allclose(transform_point(T, p), (T @ np.append(p, 1.0))[:3], atol=1e-12)
    np.testing.assert_allclose(transform_vector(T, p), (T @ np.append(p, 0.0))[:3], atol=1e-12)
    P = np.arange(3.0 * n).reshape(n, 3) - 2.0
    got = transform_point(T, P)
    assert got.shape == (n, 3)
    for row, p_i in zip(got, P):
        np.testing.assert_allclose(row, (T @ np.append(p_i, 1.0))[:3], atol=1e-12)
    np.testing.assert_allclose(transform_vector(T, P), P @ T[:3, :3].T, atol=1e-12)


@CORE
@given(st.floats(-5, 5), st.floats(-3.2, 3.2))
def test_elementary_transforms(d, theta):
    for trans, axis in ((trans_x, 0), (trans_y, 1), (trans_z, 2)):
        expected = np.eye(4)
        expected[axis, 3] = d
        np.testing.assert_array_equal(trans(d), expected)
    for rot_h, rot in ((rot_x_h, rot_x), (rot_y_h, rot_y), (rot_z_h, rot_z)):
        np.testing.assert_array_equal(rot_h(theta), make_transform(rot(theta)))


@CORE
@given(quaternions(), vectors)
def test_pose_round_trip(q, p):
    T = pose_to_transform(p, q)
    np.testing.assert_allclose(transform_point(T, [0, 0, 0]), p, atol=ATOL)
    p2, q2 = transform_to_pose(T)
    np.testing.assert_allclose(p2, p, atol=0)
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) <= 1e-12  # q and -q: one rotation
    assert q2[0] >= 0.0
    p3, q3 = transform_to_pose(T, order='xyzw')
    np.testing.assert_array_equal(q3, q2[[1, 2, 3, 0]])
    np.testing.assert_allclose(pose_to_transform(p, q3, order='xyzw'), T, atol=1e-15)


def test_bad_transforms():
    bad_row = np.eye(4)
    bad_row[3, 0] = 0.1
    with pytest.raises(ValueError, match=r'T is not homogeneous: last row must be \[0, 0, 0, 1\]'):
        transform_inverse(bad_row)
    sheared = np.eye(4)
    sheared[0, 1] = 0.1
    with pytest.raises(ValueError, match=r'T\[:3, :3\] is not a rotation'):
        transform_point(sheared, [0, 0, 0])
    with pytest.raises(ValueError, match=r'T\[:3, :3\] is a reflection'):
        check_transform(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match=r'T must have shape \(4, 4\), got \(3, 3\)'):
        transform_vector(np.eye(3), [0, 0, 0])
    with pytest.raises(ValueError, match='T contains NaN or Inf'):
        transform_parts(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match=r'transforms\[1\] is not homogeneous'):
        compose_transforms(np.eye(4), np.zeros((4, 4)))
    with pytest.raises(ValueError, match="frame must be 'current' or 'fixed', got 'base'"):
        compose_transforms(np.eye(4), frame='base')
    with pytest.raises(ValueError, match='T is not numeric'):
        check_transform('identity')


def test_bad_parts():
    with pytest.raises(ValueError, match='R is not a rotation'):
        make_transform(2 * np.eye(3))
    with pytest.raises(ValueError, match=r'd must have shape \(3\)'):
        make_transform(d=[1.0, 2.0])
    with pytest.raises(ValueError, match=r'p must have shape \(3,\) or \(N, 3\), got \(2, 4\)'):
        transform_point(np.eye(4), np.zeros((2, 4)))
    with pytest.raises(ValueError, match='v contains NaN or Inf'):
        transform_vector(np.eye(4), [np.nan, 0, 0])
    with pytest.raises(ValueError, match='d must be finite'):
        trans_y(np.inf)
    with pytest.raises(ValueError, match='q is not a unit quaternion'):
        pose_to_transform([0, 0, 0], [1.0, 1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='position contains NaN or Inf'):
        pose_to_transform([0, np.nan, 0], [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="order must be 'wxyz' or 'xyzw', got 'ros'"):
        transform_to_pose(np.eye(4), order='ros')
