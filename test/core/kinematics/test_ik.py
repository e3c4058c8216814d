"""Closed-form inverse kinematics: FK -> IK -> FK round trips, branches, paths, failures, batch."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.config.robot import load_robot_dict
from robo_teleop.core.kinematics.ik import (
    BRANCHES,
    ik_batch,
    ik_closest,
    ik_decoupled,
)
from robo_teleop.core.kinematics.ik_numeric import ik_dls
from robo_teleop.core.kinematics.serial_chain import SerialChain, dh_transform

PUMA_DICT = load_robot_dict('puma560')
TWO_PI = 2 * math.pi
WRAPPED = [3, 5]  # joints whose limits span more than 2 pi: equal only modulo 2 pi


def naive_fk(chain: SerialChain, q) -> np.ndarray:
    """Independent reference: the product of dh_transform matrices."""
    T = chain.base.copy()
    for i, qi in enumerate(q):
        T = T @ dh_transform(qi + chain.theta_offset[i], chain.d[i], chain.a[i], chain.alpha[i])
    return T @ chain.tool


def pose_errors(T1: np.ndarray, T2: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle (rad) between two poses."""
    # |R1 - R2|_F = 2 sqrt(2) sin(angle / 2), exact and well conditioned near 0.
    chord = float(np.linalg.norm(T1[:3, :3] - T2[:3, :3])) / (2.0 * math.sqrt(2.0))
    return float(np.linalg.norm(T1[:3, 3] - T2[:3, 3])), 2.0 * math.asin(min(chord, 1.0))


def same_q(q1, q2, atol=1e-7) -> bool:
    d = np.asarray(q1) - np.asarray(q2)
    d[WRAPPED] = (d[WRAPPED] + math.pi) % TWO_PI - math.pi
    return bool(np.all(np.abs(d) < atol))


def variant(edit) -> SerialChain:
    data = copy.deepcopy(PUMA_DICT)
    edit(data)
    return SerialChain.from_dict(data)


def _offsets_base_tool(d):
    for j, off in zip(d['joints'], (0.3, -0.2, 0.5, 0.1, -0.4, 0.25)):
        j['dh']['theta_offset'] = off
    d['base'] = {'xyz': [0.2, -0.1, 0.6], 'rpy': [0.1, -0.3, 0.8]}
    d['tool'] = {'xyz': [0.01, -0.02, 0.05], 'rpy': [0.4, 0.2, -0.6]}


def _mirrored_signs(d):
    # Every alpha sign flipped, shoulder a1 and d1, a flange offset a6 and alpha6.
    for j in d['joints']:
        j['dh']['alpha'] = -j['dh']['alpha']
    d['joints'][0]['dh'].update(a=0.05, d=0.3)
    d['joints'][5]['dh'].update(a=0.02, alpha=0.4)
    d['joints'][2]['dh'].update(d=-0.12)


CHAINS = {
    'puma560': PUMA,
    'offsets_base_tool': variant(_offsets_base_tool),
    'mirrored_signs': variant(_mirrored_signs),
}


def random_q(chain: SerialChain, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(chain.lower, chain.upper, (n, 6))


# --- closed form: round trips ----------------------------------------------------

def test_puma_zero_pose_has_eight_solutions_including_zero():
    sols = ik_decoupled(PUMA, PUMA.fk(np.zeros(6)))
    assert [s.branch for s in sols] == list(BRANCHES)
    assert any(same_q(s.q, np.zeros(6), 1e-12) for s in sols)
    for s in sols:
        assert max(pose_errors(naive_fk(PUMA, s.q), PUMA.fk(np.zeros(6)))) < 1e-12


@pytest.mark.parametrize('name', list(CHAINS))
def test_fk_ik_fk_round_trip(name):
    chain = CHAINS[name]
    for q in random_q(chain, 1500 if name == 'puma560' else 300):
        T = chain.fk(q)
        sols = ik_decoupled(chain, T)
        # With a shoulder offset a1 the far shoulder branch can be out of reach.
        assert len(sols) == 8 or (chain.a[0] != 0.0 and len(sols) == 4)
        assert len({s.branch for s in sols}) == len(sols)
        for s in sols:
            pos, rot = pose_errors(naive_fk(chain, s.q), T)
            assert pos < 1e-9 and rot < 1e-9, (q, s)
            assert s.within_limits == chain.within_limits(s.q)
        # The configuration itself is among them (wrist joints modulo 2 pi).
        assert any(same_q(s.q, q, 1e-6) for s in sols), q
        # Seeded with itself, ik_closest finds exactly it, on its own branch.
        result = ik_closest(chain, T, q)
        assert result.success, (q, result)
        assert np.allclose(result.q, q, atol=1e-6), (q, result)
        own = [s for s in sols if same_q(s.q, q, 1e-6)][0]
        assert result.branch == own.branch


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array),
       st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6).map(np.array))
def test_closest_with_nearby_seed_of_same_branch_returns_truth(u, noise):
    q = (PUMA.lower + PUMA.upper) / 2 + u * (PUMA.upper - PUMA.lower) / 2 * 0.95
    T = PUMA.fk(q)
    result = ik_closest(PUMA, T, q + noise)
    assert result.success
    assert max(pose_errors(naive_fk(PUMA, result.q), T)) < 1e-9
    truth = ik_closest(PUMA, T, q)
    # At the wrist singularity q4 follows the seed by design; elsewhere equal.
    if result.branch == truth.branch and abs(math.sin(q[4])) > 1e-6:
        np.testing.assert_allclose(result.q, q, atol=1e-6)


def test_closest_picks_wrist_representatives_nearest_the_seed():
    # q4 = 3.5 rad and q6 = -4 rad are within +-266 deg; their principal values are not them.
    q = np.array([0.2, -0.4, 0.5, 3.5, 0.8, -4.0])
    T = PUMA.fk(q)
    assert ik_closest(PUMA, T, q + 0.01).q == pytest.approx(q, abs=1e-9)
    near_zero = ik_closest(PUMA, T, [0.2, -0.4, 0.5, 3.5 - TWO_PI, 0.8, -4.0 + TWO_PI])
    np.testing.assert_allclose(near_zero.q, q + [0, 0, 0, -TWO_PI, 0, TWO_PI], atol=1e-9)


def test_closest_follows_a_path_without_branch_changes():
    t = np.linspace(0.0, 1.0, 400)
    path = np.column_stack([0.8 * np.sin(2 * math.pi * t), -0.5 + 0.4 * t, 0.3 + 0.5 * np.sin(
        math.pi * t), 2.0 * np.sin(3 * t), 0.6 + 0.3 * np.cos(5 * t), -3.0 + 6.0 * t])
    q = path[0]
    branches = set()
    for q_true in path:
        result = ik_closest(PUMA, PUMA.fk(q_true), q)
        assert result.success
        assert np.abs(result.q - q).max() < 0.1  # no jumps
        np.testing.assert_allclose(result.q, q_true, atol=1e-7)
        branches.add(result.branch)
        q = result.q
    assert len(branches) == 1


def test_wrist_singularity_keeps_seed_q4():
    q = np.array([0.3, -0.6, 0.4, 1.1, 0.0, -0.2])
    T = PUMA.fk(q)
    result = ik_closest(PUMA, T, [0.3, -0.6, 0.4, 0.7, 0.01, 0.0])
    assert result.success
    assert result.q[3] == 0.7  # kept exactly
    assert result.q[3] + result.q[5] == pytest.approx(q[3] + q[5], abs=1e-9)  # rest in q6
    assert max(pose_errors(naive_fk(PUMA, result.q), T)) < 1e-9
    for sol in ik_decoupled(PUMA, T):
        assert max(pose_errors(naive_fk(PUMA, sol.q), T)) < 1e-9


def test_near_singular_wrist_still_reproduces_pose():
    for q5 in (1e-13, 1e-11, 1e-9, 1e-7, 1e-5, -1e-12, -1e-8):
        q = np.array([0.3, -0.6, 0.4, 1.1, q5, -0.2])
        T = PUMA.fk(q)
        result = ik_closest(PUMA, T, q)
        assert result.success and result.position_error < 1e-9 and result.rotation_error < 1e-9
        assert max(pose_errors(naive_fk(PUMA, result.q), T)) < 1e-9


def test_elbow_stretched_and_shoulder_singular_targets():
    beta = math.atan2(-PUMA.d[3], PUMA.a[2])
    stretched = np.array([0.2, -0.3, beta, 0.5, 1.0, 0.3])
    result = ik_closest(PUMA, PUMA.fk(stretched), stretched)
    assert result.success
    assert max(pose_errors(naive_fk(PUMA, result.q), PUMA.fk(stretched))) < 1e-9


# --- failures are reported, never silent ----------------------------------------------

def _pose(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


@pytest.mark.parametrize('T, what', [
    (_pose([1.5, 0.0, 0.3]), 'arm reaches'),                 # beyond full stretch
    (_pose([0.0, 0.05, 0.5 + 0.1]), 'inside the shoulder offset'),  # wrist centre near z0
])
def test_unreachable_targets(T, what):
    result = ik_closest(PUMA, T, np.zeros(6))
    assert not result.success and result.q is None
    assert result.reason.startswith('unreachable') and what in result.reason
    assert ik_decoupled(PUMA, T) == []
    Q, ok = ik_batch(PUMA, T[None], np.zeros((1, 6)))
    assert not ok[0] and np.isnan(Q[0]).all()


def test_limits_respected_or_reported():
    rng = np.random.default_rng(5)
    seen_fail = seen_other_branch = 0
    for q in rng.uniform(-math.pi, math.pi, (400, 6)):  # often outside the limits
        T = PUMA.fk(q)
        result = ik_closest(PUMA, T, q)
        if result.success:
            assert PUMA.within_limits(result.q)
            assert max(pose_errors(naive_fk(PUMA, result.q), T)) < 1e-9
            seen_other_branch += not np.allclose(result.q, q)
        else:
            assert result.reason.startswith('joint limits')
            assert not any(s.within_limits for s in ik_decoupled(PUMA, T))
            seen_fail += 1
    assert seen_fail and seen_other_branch


def test_near_rotation_target_is_projected():
    T = PUMA.fk([0.1, -0.5, 0.3, 0.2, 0.7, -0.4])
    T[:3, :3] *= 1 + 1e-8  # within validation tolerance, not exactly a rotation
    result = ik_closest(PUMA, T, np.zeros(6))
    assert result.success and result.rotation_error < 1e-7


@pytest.mark.parametrize('T, match', [
    (np.full((4, 4), np.nan), 'T contains NaN'),
    (np.eye(3), r'T must have shape \(4, 4\)'),
    (np.diag([1.0, 1.0, 1.0, 2.0]), 'T is not homogeneous'),
    (np.diag([1.0, 2.0, 1.0, 1.0]), 'is not a rotation'),
    (np.diag([1.0, 1.0, -1.0, 1.0]), 'reflection'),
])
def test_bad_target(T, match):
    with pytest.raises(ValueError, match=match):
        ik_closest(PUMA, T, np.zeros(6))
    with pytest.raises(ValueError, match=match):
        ik_decoupled(PUMA, T)
    with pytest.raises(ValueError, match=match):
        ik_dls(PUMA, T, np.zeros(6))


def test_bad_seed_and_chain():
    T = PUMA.fk(np.zeros(6))
    with pytest.raises(ValueError, match='seed contains NaN'):
        ik_closest(PUMA, T, [0, 0, math.nan, 0, 0, 0])
    with pytest.raises(ValueError, match=r'seed must have shape \(6\)'):
        ik_closest(PUMA, T, np.zeros(7))
    planar = SerialChain.from_dict({'name': '2r', 'joints': [
        {'name': f'j{i}', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
         'limits': {'lower': -3, 'upper': 3}} for i in range(2)]})
    with pytest.raises(ValueError, match='not decouplable.*use ik_dls'):
        ik_closest(planar, np.eye(4), np.zeros(2))
    with pytest.raises(ValueError, match='tol must be > 0'):
        ik_closest(PUMA, T, np.zeros(6), tol=-1.0)


# --- batch ------------------------------------------------------------------------

@pytest.mark.parametrize('name', list(CHAINS))
def test_ik_batch_equals_ik_closest_per_row(name):
    chain = CHAINS[name]
    rng = np.random.default_rng(11)
    Q0 = rng.uniform(-math.pi, math.pi, (9000, 6))  # some rows need another branch or fail
    seeds = Q0 + rng.normal(0.0, 0.1, Q0.shape)
    Ts = chain.fk_batch(Q0)
    Ts[::500, 0, 3] += 5.0  # unreachable rows
    Q, ok = ik_batch(chain, Ts, seeds)
    assert 0 < ok.sum() < len(ok)
    for i in range(0, len(Q0), 7):
        result = ik_closest(chain, Ts[i], seeds[i])
        assert ok[i] == result.success, (i, result)
        if ok[i]:
            np.testing.assert_allclose(Q[i], result.q, atol=1e-9)
            assert max(pose_errors(naive_fk(chain, Q[i]), Ts[i])) < 1e-9
        else:
            assert np.isnan(Q[i]).all()


def test_ik_batch_fixed_branch_equals_ik_decoupled():
    Q0 = random_q(PUMA, 500, seed=2)
    Ts = PUMA.fk_batch(Q0)
    for branch in BRANCHES:
        Q, ok = ik_batch(PUMA, Ts, branch=branch)
        for i in range(0, 500, 13):
            sol = [s for s in ik_decoupled(PUMA, Ts[i]) if s.branch == branch]
            assert ok[i] == (bool(sol) and sol[0].within_limits)
            if ok[i]:
                np.testing.assert_allclose(Q[i], sol[0].q, atol=1e-9)


def test_ik_batch_wrist_singular_rows_keep_seed_q4():
    Q0 = random_q(PUMA, 50, seed=4)
    Q0[:, 4] = 0.0
    seeds = Q0.copy()
    seeds[:, 3] += 0.3
    Q, ok = ik_batch(PUMA, PUMA.fk_batch(Q0), seeds)
    assert ok.all()
    np.testing.assert_array_equal(Q[:, 3], np.clip(seeds[:, 3], PUMA.lower[3], PUMA.upper[3]))


def test_ik_batch_bad_input():
    Ts = PUMA.fk_batch(np.zeros((3, 6)))
    with pytest.raises(ValueError, match='exactly one of seeds'):
        ik_batch(PUMA, Ts)
    with pytest.raises(ValueError, match='exactly one of seeds'):
        ik_batch(PUMA, Ts, np.zeros((3, 6)), branch=BRANCHES[0])
    with pytest.raises(ValueError, match='branch must be one of'):
        ik_batch(PUMA, Ts, branch=('up', 'right', 'noflip'))
    with pytest.raises(ValueError, match=r'seeds must have shape \(3, 6\)'):
        ik_batch(PUMA, Ts, np.zeros((2, 6)))
    bad = Ts.copy()
    bad[2, 3, 3] = 2.0
    with pytest.raises(ValueError, match=r'Ts\[2\] is not homogeneous'):
        ik_batch(PUMA, bad, np.zeros((3, 6)))
    bad = Ts.copy()
    bad[1, 0, 0] = 3.0
    with pytest.raises(ValueError, match=r'Ts\[1\]\[:3, :3\] is not a rotation'):
        ik_batch(PUMA, bad, np.zeros((3, 6)))
    bad = Ts.copy()
    bad[0, 1, 1] = np.nan
    with pytest.raises(ValueError, match='Ts contains NaN'):
        ik_batch(PUMA, bad, np.zeros((3, 6)))


@pytest.mark.parametrize('q4, q6', [(0.4, -0.3), (-1.2, 2.0)])
def test_path_through_q5_zero_continues_without_a_wrist_flip(q4, q6):
    # q5 sweeps +0.4 -> -0.4 rad: the wrist label changes at q5 = 0, the joints must not.
    seed = np.array([0.2, -0.8, 0.7, q4, 0.4, q6])
    previous = seed.copy()
    for q5 in np.linspace(0.4, -0.4, 401):
        truth = np.array([0.2, -0.8, 0.7, q4, q5, q6])
        result = ik_closest(PUMA, PUMA.fk(truth), previous)
        assert result.success
        assert np.max(np.abs(result.q - previous)) < 0.05, (q5, result.q, previous)
        previous = result.q
    np.testing.assert_allclose(previous, [0.2, -0.8, 0.7, q4, -0.4, q6], atol=1e-9)
    Q, ok = ik_batch(PUMA, PUMA.fk(previous)[None], (previous + [0, 0, 0, 0, 0.02, 0])[None])
    assert ok[0] and np.allclose(Q[0], previous, atol=1e-9)
