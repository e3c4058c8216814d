"""DH forward kinematics: known values, the naive DH product, batch, limits, bad input."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.config.robot import load_robot_dict
from robo_teleop.core.kinematics.serial_chain import SerialChain, dh_transform

PUMA_DICT = load_robot_dict('puma560')

angles = st.floats(-math.pi, math.pi, allow_nan=False)
q6 = st.lists(angles, min_size=6, max_size=6).map(np.array)


def naive_fk_all(chain: SerialChain, q) -> list[np.ndarray]:
    """Reference: base, then the running product of dh_transform matrices, then the tool."""
    T = chain.base.copy()
    frames = [T]
    for i, qi in enumerate(q):
        if chain.joint_types[i] == 'revolute':
            A = dh_transform(qi + chain.theta_offset[i], chain.d[i], chain.a[i], chain.alpha[i])
        else:
            A = dh_transform(chain.theta_offset[i], chain.d[i] + qi, chain.a[i], chain.alpha[i])
        T = T @ A
        frames.append(T)
    frames.append(T @ chain.tool)
    return frames


def mixed_chain() -> SerialChain:
    """A chain with generic alphas, offsets, a prismatic joint, base and tool."""
    rows = [('revolute', 0.1, 0.2, 0.3, 0.4), ('prismatic', 0.0, 0.3, -1.1, 0.2),
            ('revolute', 0.25, -0.05, math.pi / 2, -0.7), ('revolute', 0.0, 0.1, 0.0, 0.0)]
    return SerialChain.from_dict({
        'name': 'mixed',
        'joints': [{'name': f'j{i}', 'type': t, 'dh': {'a': a, 'd': d, 'alpha': al,
                                                       'theta_offset': off},
                    'limits': {'lower': -2.0, 'upper': 2.0}}
                   for i, (t, a, d, al, off) in enumerate(rows)],
        'base': {'xyz': [0.1, -0.2, 0.3], 'rpy': [0.3, -0.2, 1.0]},
        'tool': {'xyz': [0.0, 0.05, 0.12], 'rpy': [-0.5, 0.1, 0.2]},
    })


def test_dh_transform_matches_rotz_transz_transx_rotx():
    theta, d, a, alpha = 0.7, 0.2, -0.3, 1.1

    def rot(axis, t):
        c, s = math.cos(t), math.sin(t)
        R = {'x': [[1, 0, 0], [0, c, -s], [0, s, c]], 'z': [[c, -s, 0], [s, c, 0], [0, 0, 1]]}
        T = np.eye(4)
        T[:3, :3] = R[axis]
        return T

    def trans(axis, x):
        T = np.eye(4)
        T['xyz'.index(axis), 3] = x
        return T

    expected = rot('z', theta) @ trans('z', d) @ trans('x', a) @ rot('x', alpha)
    np.testing.assert_allclose(dh_transform(theta, d, a, alpha), expected, atol=1e-15)


def test_puma_at_zero_known_pose():
    # At q = 0: R1 = Rx(pi/2) and alpha3 = -pi/2 undoes it, so R3 = I; alpha4 and
    # alpha5 cancel likewise, so R6 = I. Position: a2 + a3 along x0, the
    # shoulder offset d3 along z1 = z2 = -y0, and d4 + d6 along z3 = z0.
    expected = np.eye(4)
    expected[:3, 3] = [0.4318 + 0.0203, -0.15005, 0.4318 + 0.1]
    np.testing.assert_allclose(PUMA.fk(np.zeros(6)), expected, atol=1e-15)


def test_puma_ready_pose_arm_straight_up():
    # q2 = pi/2, q3 = -pi/2 (Corke's qr): upper arm straight up along z0 (a2);
    # q2 + q3 = 0 gives frame 3 the orientation it has at q = 0 (R3 = I), so
    # a3 steps along x0, d3 along -y0 and the forearm d4 and tool d6 along z0.
    T = PUMA.fk([0.0, math.pi / 2, -math.pi / 2, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0.0203, -0.15005, 0.4318 + 0.4318 + 0.1], atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(q6)
def test_fk_matches_naive_dh_product(q):
    frames = naive_fk_all(PUMA, q)
    np.testing.assert_allclose(PUMA.fk(q), frames[-1], atol=1e-14)
    np.testing.assert_allclose(PUMA.fk_fast(q), frames[-1], atol=1e-14)
    np.testing.assert_allclose(PUMA.fk_all(q), np.array(frames[:-1]), atol=1e-14)
    np.testing.assert_allclose(PUMA.fk_all(q, include_tool=True), np.array(frames), atol=1e-14)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=4, max_size=4).map(np.array))
def test_mixed_chain_with_prismatic_offsets_base_tool(q):
    chain = mixed_chain()
    frames = naive_fk_all(chain, q)
    np.testing.assert_allclose(chain.fk(q), frames[-1], atol=1e-14)
    np.testing.assert_allclose(chain.fk_all(q, include_tool=True), np.array(frames), atol=1e-14)
    np.testing.assert_allclose(chain.fk_batch(q[None]), frames[-1][None], atol=1e-14)


def test_fk_batch_equals_fk_rows():
    rng = np.random.default_rng(1)
    Q = rng.uniform(-math.pi, math.pi, (10_000, 6))  # more than one chunk
    poses = PUMA.fk_batch(Q)
    assert poses.shape == (10_000, 4, 4)
    for i in range(0, 10_000, 97):
        np.testing.assert_allclose(poses[i], PUMA.fk(Q[i]), atol=1e-15)
    np.testing.assert_array_equal(poses[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (10_000, 1)))
    assert PUMA.fk_batch(np.zeros((0, 6))).shape == (0, 4, 4)


def test_fk_results_are_rigid_transforms():
    T = PUMA.fk([0.3, -1.0, 2.0, 0.1, 0.5, -2.5])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-14)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_puma_table_is_design_table():
    np.testing.assert_allclose(PUMA.a, [0, 0.4318, 0.0203, 0, 0, 0])
    np.testing.assert_allclose(PUMA.d, [0, 0, 0.15005, 0.4318, 0, 0.1])
    np.testing.assert_allclose(PUMA.alpha, np.array([1, 0, -1, 1, -1, 0]) * math.pi / 2)
    np.testing.assert_allclose(np.degrees(PUMA.upper), [160, 110, 135, 266, 100, 266])
    np.testing.assert_allclose(PUMA.lower, -PUMA.upper)
    np.testing.assert_allclose(PUMA.mass, [0, 17.4, 4.8, 0.82, 0.34, 0.09])
    assert PUMA.joint_names == tuple(f'joint_{i}' for i in range(1, 7))
    assert PUMA.decoupling_issue() is None


def test_limits():
    inside = np.radians([150, -100, 130, 260, -90, 0])
    outside = np.radians([170, 0, 0, 0, 0, 0])
    assert PUMA.within_limits(inside)
    assert not PUMA.within_limits(outside)
    np.testing.assert_allclose(PUMA.clamp_to_limits(outside), np.radians([160, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(PUMA.clamp_to_limits(inside), inside)


def test_chain_arrays_read_only():
    with pytest.raises(ValueError, match='read-only'):
        PUMA.a[0] = 1.0


# --- bad input ----------------------------------------------------------------

@pytest.mark.parametrize('q, match', [
    ([0, 0, float('nan'), 0, 0, 0], 'q contains NaN or Inf'),
    ([0, 0, 0, float('inf'), 0, 0], 'q contains NaN or Inf'),
    (np.zeros(5), r'q must have shape \(6\), got \(5,\)'),
    (np.zeros((6, 1)), r'q must have shape \(6\)'),
    ('abc', 'q is not numeric'),
])
def test_fk_bad_q(q, match):
    with pytest.raises(ValueError, match=match):
        PUMA.fk(q)
    with pytest.raises(ValueError, match=match):
        PUMA.fk_all(q)


def test_fk_batch_bad_shape_and_nan():
    with pytest.raises(ValueError, match=r'Q must have shape \(N, 6\)'):
        PUMA.fk_batch(np.zeros((3, 5)))
    Q = np.zeros((3, 6))
    Q[1, 2] = np.nan
    with pytest.raises(ValueError, match='Q contains NaN'):
        PUMA.fk_batch(Q)


def test_dh_transform_bad_input():
    with pytest.raises(ValueError, match='alpha must be finite'):
        dh_transform(0.0, 0.0, 0.0, float('nan'))


def _without(path: tuple):
    data = copy.deepcopy(PUMA_DICT)
    node = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return data


@pytest.mark.parametrize('path, match', [
    (('name',), 'missing field robot.name'),
    (('joints',), 'missing field robot.joints'),
    (('joints', 2, 'dh'), r'missing field joints\[2\]\.dh'),
    (('joints', 1, 'dh', 'alpha'), r'missing field joints\[1\]\.dh\.alpha'),
    (('joints', 3, 'dh', 'a'), r'missing field joints\[3\]\.dh\.a'),
    (('joints', 0, 'dh', 'd'), r'missing field joints\[0\]\.dh\.d'),
    (('joints', 4, 'limits', 'upper'), r'missing field joints\[4\]\.limits\.upper'),
    (('joints', 5, 'type'), r'missing field joints\[5\]\.type'),
    (('joints', 5, 'name'), r'missing field joints\[5\]\.name'),
])
def test_from_dict_missing_field(path, match):
    with pytest.raises(ValueError, match=match):
        SerialChain.from_dict(_without(path))


@pytest.mark.parametrize('edit, match', [
    (lambda d: d['joints'][1]['dh'].update(a='long'), r'joints\[1\]\.dh\.a must be a number'),
    (lambda d: d['joints'][1]['dh'].update(a=float('nan')), r'joints\[1\]\.dh\.a must be finite'),
    (lambda d: d['joints'][0].update(type='ball'), r'joints\[0\]\.type must be one of'),
    (lambda d: d['joints'][2]['link'].update(com=[0, 1]), r'joints\[2\]\.link\.com must have'),
    (lambda d: d['joints'][2]['limits'].update(lower=3.0),
     r'joints\[2\]\.limits: lower 3.0 > upper'),
    (lambda d: d['joints'][3]['link'].update(mass=-1.0), r'joints\[3\]\.link\.mass must be >= 0'),
    (lambda d: d['joints'][1].update(name='joint_1'), 'joint names must be unique'),
    (lambda d: d.update(joints=[]), 'robot.joints must be a non-empty list'),
    (lambda d: d.update(base={'xyz': [0, 0]}), r'base\.xyz must have shape \(3\)'),
])
def test_from_dict_ill_typed_field(edit, match):
    data = copy.deepcopy(PUMA_DICT)
    edit(data)
    with pytest.raises(ValueError, match=match):
        SerialChain.from_dict(data)
