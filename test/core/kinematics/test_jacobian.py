"""Jacobians against finite differences, singularities, manipulability, statics."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.core.kinematics.jacobian import (
    analytical_jacobian,
    condition_number,
    ee_twist,
    geometric_jacobian,
    jacobian_det,
    joint_torques,
    manipulability,
    pose_and_jacobian,
    singularities,
)
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.rotations import rot_to_rotvec, rot_to_rpy, rot_to_zyz

H = 1e-6  # central-difference step (rad or m)

q_puma = st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6).map(np.array)


def mixed_chain() -> SerialChain:
    """Generic alphas and offsets, a prismatic joint, base and tool transforms."""
    rows = [('revolute', 0.1, 0.2, 0.3, 0.4), ('prismatic', 0.0, 0.3, -1.1, 0.2),
            ('revolute', 0.25, -0.05, math.pi / 2, -0.7), ('revolute', 0.0, 0.1, 0.0, 0.0)]
    return SerialChain.from_dict({
        'name': 'mixed',
        'joints': [{'name': f'j{i}', 'type': t,
                    'dh': {'a': a, 'd': d, 'alpha': al, 'theta_offset': off},
                    'limits': {'lower': -2.0, 'upper': 2.0}}
                   for i, (t, a, d, al, off) in enumerate(rows)],
        'base': {'xyz': [0.1, -0.2, 0.3], 'rpy': [0.3, -0.2, 1.0]},
        'tool': {'xyz': [0.0, 0.05, 0.12], 'rpy': [-0.5, 0.1, 0.2]},
    })


def fd_jacobian(chain: SerialChain, q: np.ndarray) -> np.ndarray:
    """Linear rows from position differences, angular rows from rotation differences."""
    J = np.zeros((6, chain.n))
    for i in range(chain.n):
        dq = np.zeros(chain.n)
        dq[i] = H
        Tp, Tm = chain.fk(q + dq), chain.fk(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * H)
        # omega dt = rotation vector of R(q + h) R(q - h)^T, in the base frame.
        J[3:, i] = rot_to_rotvec(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * H)
    return J


@settings(max_examples=100, deadline=None)
@given(q_puma)
def test_geometric_jacobian_matches_finite_differences(q):
    np.testing.assert_allclose(geometric_jacobian(PUMA, q), fd_jacobian(PUMA, q), atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=4, max_size=4).map(np.array))
def test_jacobian_prismatic_base_tool_matches_finite_differences(q):
    chain = mixed_chain()
    J = geometric_jacobian(chain, q)
    np.testing.assert_allclose(J, fd_jacobian(chain, q), atol=1e-8)
    np.testing.assert_array_equal(J[3:, 1], 0.0)  # a prismatic joint does not rotate


@settings(max_examples=50, deadline=None)
@given(q_puma, st.lists(st.floats(-2, 2), min_size=4, max_size=4).map(np.array))
def test_pose_and_jacobian_are_fk_and_the_jacobian(q, q_mixed):
    # One pass over the frames gives what the two separate kernels give.
    for chain, qc in ((PUMA, q), (mixed_chain(), q_mixed)):
        T, J = pose_and_jacobian(chain, qc)
        np.testing.assert_allclose(T, chain.fk(qc), rtol=0, atol=1e-14)
        np.testing.assert_allclose(J, geometric_jacobian(chain, qc), rtol=0, atol=1e-14)


def test_pose_and_jacobian_bad_input():
    with pytest.raises(ValueError, match='q contains NaN or Inf'):
        pose_and_jacobian(PUMA, [0, 0, math.nan, 0, 0, 0])
    with pytest.raises(ValueError, match=r'q must have shape \(6\)'):
        pose_and_jacobian(PUMA, np.zeros(7))


def test_condition_number_matches_numpy_on_random_and_singular_matrices():
    # condition_number calls numpy's SVD gufunc directly, past np.linalg's wrapper.
    rng = np.random.default_rng(7)
    for _ in range(200):
        J = rng.normal(size=(6, 6)) * rng.uniform(1e-3, 1e3, size=(6, 1))
        assert condition_number(J) == pytest.approx(np.linalg.cond(J), rel=1e-9)
    J = geometric_jacobian(PUMA, [0.1, -0.5, 0.3, 0.2, 0.0, -0.4])    # wrist aligned
    assert condition_number(J) > 1e12
    assert condition_number(np.zeros((6, 6))) == math.inf
    assert condition_number([[1, 0], [0, 2]]) == pytest.approx(2.0)    # ints, a list


def test_planar_two_link_by_hand():
    chain = SerialChain.from_dict({'name': '2r', 'joints': [
        {'name': f'j{i}', 'type': 'revolute', 'dh': {'a': a, 'd': 0.0, 'alpha': 0.0},
         'limits': {'lower': -3, 'upper': 3}} for i, a in enumerate((1.0, 0.5))]})
    q1, q2 = 0.3, 0.9
    # Textbook: J_v = [[-l1 s1 - l2 s12, -l2 s12], [l1 c1 + l2 c12, l2 c12]].
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    J = geometric_jacobian(chain, [q1, q2])
    np.testing.assert_allclose(J[:2], [[-s1 - 0.5 * s12, -0.5 * s12], [c1 + 0.5 * c12, 0.5 * c12]],
                               atol=1e-15)
    np.testing.assert_allclose(J[5], [1.0, 1.0])
    # Square 2x2 part: manipulability = |det| = l1 l2 |sin q2|.
    assert manipulability(J[:2]) == pytest.approx(0.5 * abs(math.sin(q2)))


@pytest.mark.parametrize('representation, angles_of', [('rpy', rot_to_rpy), ('zyz', rot_to_zyz)])
@settings(max_examples=40, deadline=None)
@given(q=q_puma)
def test_analytical_jacobian_matches_finite_differences(representation, angles_of, q):
    R = PUMA.fk(q)[:3, :3]
    # Stay away from the representation's own singularity, where E^-1 blows up.
    guard = abs(math.cos(angles_of(R)[1])) if representation == 'rpy' else abs(
        math.sin(angles_of(R)[1]))
    if guard < 0.05:
        return
    JA = analytical_jacobian(PUMA, q, representation=representation)
    fd = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = H
        Tp, Tm = PUMA.fk(q + dq), PUMA.fk(q - dq)
        fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * H)
        diff = np.array(angles_of(Tp[:3, :3])) - np.array(angles_of(Tm[:3, :3]))
        fd[3:, i] = (diff + math.pi) % (2 * math.pi) - math.pi  # across the +-pi seam
        fd[3:, i] /= 2 * H
    np.testing.assert_allclose(JA, fd, atol=1e-6 / guard)


def test_analytical_jacobian_bad_input():
    with pytest.raises(ValueError, match='representation must be one of'):
        analytical_jacobian(PUMA, np.zeros(6), representation='xyz')
    # q = 0: the tool frame is the identity rotation, theta = 0 for zyz.
    with pytest.raises(ValueError, match='representation singularity'):
        analytical_jacobian(PUMA, np.zeros(6), representation='zyz')


def test_statics_and_twist_are_dual():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qdot, F = rng.uniform(-2, 2, 6), rng.normal(size=6), rng.normal(size=6)
        J = geometric_jacobian(PUMA, q)
        tau = joint_torques(J, F)
        np.testing.assert_allclose(tau, J.T @ F)
        # Power balance: tau . qdot = F . twist.
        assert tau @ qdot == pytest.approx(F @ ee_twist(J, qdot))


def test_twist_matches_motion_along_a_path():
    q, dt = np.array([0.2, -0.4, 0.6, 0.1, 0.8, -0.3]), 1e-6
    qdot = np.array([0.3, -0.2, 0.5, 1.0, -1.0, 2.0])
    twist = ee_twist(geometric_jacobian(PUMA, q), qdot)
    Tp, Tm = PUMA.fk(q + qdot * dt), PUMA.fk(q - qdot * dt)
    np.testing.assert_allclose(twist[:3], (Tp[:3, 3] - Tm[:3, 3]) / (2 * dt), atol=1e-7)
    np.testing.assert_allclose(twist[3:], rot_to_rotvec(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * dt),
                               atol=1e-7)


def test_manipulability_condition_det():
    J = np.array([[1.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    s = np.linalg.svd(J, compute_uv=False)
    assert manipulability(J) == pytest.approx(s.prod())  # Yoshikawa, not |det|
    assert condition_number(J) == pytest.approx(s[0] / s[-1])
    assert condition_number(np.diag([1.0, 0.0])) == math.inf
    assert manipulability(np.diag([1.0, 0.0])) == 0.0
    Jq = geometric_jacobian(PUMA, [0.1, -0.5, 0.3, 0.2, 0.7, -0.4])
    assert jacobian_det(Jq) == pytest.approx(np.linalg.det(Jq))
    assert manipulability(Jq) == pytest.approx(abs(np.linalg.det(Jq)))
    with pytest.raises(ValueError, match='needs a square J'):
        jacobian_det(J)


# --- singularities ---------------------------------------------------------------

BETA = math.atan2(-PUMA.d[3], PUMA.a[2])  # theta3 with the forearm along x2 (alpha3 = -pi/2)
L3 = math.hypot(PUMA.a[2], PUMA.d[3])


def smallest_singular_value(q) -> float:
    return float(np.linalg.svd(geometric_jacobian(PUMA, q), compute_uv=False)[-1])


def test_wrist_singularity_q5_zero():
    for q5 in (0.0, math.pi):
        q = [0.3, -0.6, 0.4, 1.1, q5, -0.2]
        sing = singularities(PUMA, q)
        assert sing.names == ('wrist',)
        assert sing.wrist_measure < 1e-12
        assert smallest_singular_value(q) < 1e-9


def test_shoulder_singularity_wrist_centre_over_the_offset_axis():
    # a2 cos(q2) + L3 cos(q2 + q3 - beta) = 0: the wrist centre's frame-1 x is 0.
    q3 = 0.4
    q2 = math.atan2(PUMA.a[1] + L3 * math.cos(q3 - BETA), L3 * math.sin(q3 - BETA))
    q = [0.7, q2, q3, 0.2, 0.9, 0.0]
    centre = PUMA.fk_all(q)[4, :3, 3]
    # Independent: the wrist centre is at the shoulder offset's distance from z0.
    assert math.hypot(centre[0], centre[1]) == pytest.approx(0.15005, abs=1e-12)
    sing = singularities(PUMA, q)
    assert sing.names == ('shoulder',)
    assert smallest_singular_value(q) < 1e-9


@pytest.mark.parametrize('q3, reach', [(BETA, 0.4318 + L3), (BETA + math.pi, 0.4318 - L3)])
def test_elbow_singularity_stretched_and_folded(q3, reach):
    q = [0.2, -0.3, q3, 0.5, 1.0, 0.3]
    frames = PUMA.fk_all(q)
    o1, z1, centre = frames[1, :3, 3], frames[1, :3, 2], frames[4, :3, 3]
    v = centre - o1
    # Independent: shoulder-to-wrist distance across z1 is a2 + L3 (or a2 - L3).
    assert np.linalg.norm(v - (v @ z1) * z1) == pytest.approx(abs(reach), abs=1e-12)
    sing = singularities(PUMA, q)
    assert 'elbow' in sing.names and 'wrist' not in sing.names
    assert smallest_singular_value(q) < 1e-9


def test_random_configurations_not_flagged_and_det_factorises():
    rng = np.random.default_rng(7)
    for q in rng.uniform(PUMA.lower, PUMA.upper, (300, 6)):
        sing = singularities(PUMA, q)
        J = geometric_jacobian(PUMA, q)
        # det J does not depend on the reference point (wrist centre vs tool).
        assert sing.det_j11 * sing.det_j22 == pytest.approx(np.linalg.det(J), abs=1e-12)
        if smallest_singular_value(q) > 1e-4:
            assert not sing.any, (q, sing)


def test_singularities_bad_input():
    with pytest.raises(ValueError, match='not decouplable'):
        singularities(mixed_chain(), np.zeros(4))
    with pytest.raises(ValueError, match='q contains NaN'):
        singularities(PUMA, [0, 0, math.nan, 0, 0, 0])


@pytest.mark.parametrize('call, match', [
    (lambda: geometric_jacobian(PUMA, np.zeros(5)), r'q must have shape \(6\)'),
    (lambda: geometric_jacobian(PUMA, [0, 0, 0, math.inf, 0, 0]), 'q contains NaN or Inf'),
    (lambda: joint_torques(np.eye(6), [1, 2, 3]), r'wrench must have shape \(6\)'),
    (lambda: joint_torques(np.eye(3), [1, 2, 3, 4, 5, 6]), 'J must have 6 rows'),
    (lambda: ee_twist(np.eye(6), np.zeros(5)), r'qdot must have shape \(6\)'),
    (lambda: manipulability([[1.0, math.nan]]), 'J contains NaN'),
    (lambda: condition_number(np.zeros(3)), r'J must have shape \(N, N\)'),
])
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
