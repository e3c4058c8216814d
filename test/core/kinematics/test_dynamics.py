"""Gravity torques: the gradient of the potential energy, checked by finite differences."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA as CHAIN

from robo_teleop.core.kinematics.dynamics import (
    STANDARD_GRAVITY,
    gravity_torques,
    jacobian_and_gravity,
)
from robo_teleop.core.kinematics.jacobian import geometric_jacobian
from robo_teleop.core.kinematics.serial_chain import SerialChain


def potential_energy(q, chain: SerialChain = CHAIN, gravity=STANDARD_GRAVITY) -> float:
    frames = chain.fk_all(q)
    p = np.einsum('kij,kj->ki', frames[1:, :3, :3], chain.com) + frames[1:, :3, 3]
    return float(-np.sum(chain.mass * (p @ np.asarray(gravity))))


def mixed_chain(**extra) -> SerialChain:
    """Generic alphas and offsets, a prismatic joint, a tilted base, off-axis masses."""
    rows = [('revolute', 0.1, 0.2, 0.3, 0.4, 1.5, [0.05, -0.02, 0.1]),
            ('prismatic', 0.0, 0.3, -1.1, 0.2, 2.0, [0.0, 0.1, -0.05]),
            ('revolute', 0.25, -0.05, math.pi / 2, -0.7, 0.7, [-0.1, 0.0, 0.02]),
            ('revolute', 0.0, 0.1, 0.0, 0.0, 0.3, [0.01, 0.02, 0.03])]
    return SerialChain.from_dict({
        'name': 'mixed',
        'joints': [{'name': f'j{i}', 'type': t,
                    'dh': {'a': a, 'd': d, 'alpha': al, 'theta_offset': off},
                    'limits': {'lower': -2.0, 'upper': 2.0},
                    'link': {'mass': m, 'com': com}}
                   for i, (t, a, d, al, off, m, com) in enumerate(rows)],
        'base': {'xyz': [0.1, -0.2, 0.3], 'rpy': [0.3, -0.2, 1.0]},
        **extra,
    })


MIXED = mixed_chain()


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6))
def test_gravity_torque_is_the_gradient_of_potential_energy(q):
    q = np.array(q)
    h = 1e-6
    fd = [(potential_energy(q + h * e) - potential_energy(q - h * e)) / (2 * h)
          for e in np.eye(6)]
    np.testing.assert_allclose(gravity_torques(CHAIN, q), fd, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6))
def test_the_standard_gravity_kernel_agrees_with_the_general_one(q):
    # The default gravity has its own kernel, with the zero components folded away.
    np.testing.assert_allclose(gravity_torques(CHAIN, q),
                               gravity_torques(CHAIN, q, gravity=list(STANDARD_GRAVITY)),
                               rtol=1e-12, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4),
       st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3))
def test_any_chain_any_gravity_is_the_gradient_too(q, gravity):
    # a prismatic joint, a tilted base and a gravity vector in any direction
    q = np.array(q)
    h = 1e-6
    fd = [(potential_energy(q + h * e, MIXED, gravity)
           - potential_energy(q - h * e, MIXED, gravity)) / (2 * h) for e in np.eye(4)]
    np.testing.assert_allclose(gravity_torques(MIXED, q, gravity=gravity), fd, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6),
       st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4),
       st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3))
def test_jacobian_and_gravity_are_the_two_separate_results(q, q_mixed, gravity):
    # One set of frames for both: the Jacobian to the tool, gravity to frame n (a
    # tool frame has no mass), with the standard and with any gravity.
    tooled = mixed_chain(tool={'xyz': [0.0, 0.05, 0.12], 'rpy': [-0.5, 0.1, 0.2]})
    for chain, qc, g in ((CHAIN, q, STANDARD_GRAVITY), (tooled, q_mixed, STANDARD_GRAVITY),
                         (tooled, q_mixed, gravity)):
        J, tau = jacobian_and_gravity(chain, qc, gravity=g)
        np.testing.assert_allclose(J, geometric_jacobian(chain, qc), rtol=0, atol=1e-14)
        np.testing.assert_allclose(tau, gravity_torques(chain, qc, gravity=g),
                                   rtol=1e-13, atol=1e-12)


def test_a_vertical_slider_is_held_up_by_its_weight():
    slider = SerialChain.from_dict({'name': 'slider', 'joints': [
        {'name': 'j1', 'type': 'prismatic', 'dh': {'a': 0.0, 'd': 0.0, 'alpha': 0.0},
         'limits': {'lower': 0.0, 'upper': 1.0}, 'link': {'mass': 3.0, 'com': [0.2, 0.0, 0.0]}}]})
    assert gravity_torques(slider, [0.5])[0] == pytest.approx(3.0 * 9.80665, rel=1e-12)


def test_joint_1_axis_is_vertical_so_it_carries_no_gravity_torque():
    rng = np.random.default_rng(1)
    for q in rng.uniform(-1, 1, (20, 6)):
        assert abs(gravity_torques(CHAIN, q)[0]) < 1e-12


def test_no_gravity_no_torque():
    assert np.allclose(gravity_torques(CHAIN, np.zeros(6), gravity=np.zeros(3)), 0.0)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match='gravity contains NaN'):
        gravity_torques(CHAIN, np.zeros(6), gravity=[0, 0, np.nan])
    with pytest.raises(ValueError):
        gravity_torques(CHAIN, np.zeros(5))
    with pytest.raises(ValueError, match='q contains NaN or Inf'):
        jacobian_and_gravity(CHAIN, [0, 0, 0, np.inf, 0, 0])
    with pytest.raises(ValueError, match='gravity contains NaN'):
        jacobian_and_gravity(CHAIN, np.zeros(6), gravity=[0, np.nan, 0])
