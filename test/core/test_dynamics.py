"""Gravity torques: the gradient of the potential energy, checked by finite differences."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.dynamics import STANDARD_GRAVITY, gravity_torques
from robo_teleop.robot_config import load_chain

CHAIN = load_chain('puma560')


def potential_energy(q) -> float:
    frames = CHAIN.fk_all(q)
    p = np.einsum('kij,kj->ki', frames[1:, :3, :3], CHAIN.com) + frames[1:, :3, 3]
    return float(-np.sum(CHAIN.mass * (p @ np.array(STANDARD_GRAVITY))))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6))
def test_gravity_torque_is_the_gradient_of_potential_energy(q):
    q = np.array(q)
    h = 1e-6
    fd = [(potential_energy(q + h * e) - potential_energy(q - h * e)) / (2 * h)
          for e in np.eye(6)]
    np.testing.assert_allclose(gravity_torques(CHAIN, q), fd, atol=1e-6)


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
