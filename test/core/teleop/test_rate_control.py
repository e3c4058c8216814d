"""Rate control with the ERRATA's deadband, and the centering spring."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.teleop.rate_control import centering_force, deadband, rate_command


@given(st.floats(-0.1, 0.1), st.floats(0, 0.05))
def test_deadband_matches_the_errata_cases(x, delta):
    got = float(deadband(np.array([x]), delta)[0])
    if x > delta:
        assert got == pytest.approx(x - delta)
    elif x < -delta:                      # the notes' "x_m < delta" would be wrong here
        assert got == pytest.approx(x + delta)
    else:
        assert got == 0.0


def test_inside_the_deadband_the_command_is_exactly_zero():
    v = rate_command(np.array([0.004, -0.0049, 0.0]), gamma=10.0, delta=0.005)
    assert np.array_equal(v, np.zeros(3))


@given(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1))
def test_command_is_continuous_and_monotone(a, b):
    va = rate_command(np.array([a, 0, 0]), gamma=3.0, delta=0.01)[0]
    vb = rate_command(np.array([b, 0, 0]), gamma=3.0, delta=0.01)[0]
    assert (va - vb) * (a - b) >= 0
    assert abs(va - vb) <= 3.0 * abs(a - b) + 1e-12


def test_centering_spring_opposes_the_displacement():
    x = np.array([0.01, -0.02, 0.005])
    f = centering_force(x, k=50.0)
    assert np.dot(f, x) < 0
    np.testing.assert_allclose(f, -50.0 * x)


@pytest.mark.parametrize('call, match', [
    (lambda: deadband(np.zeros(3), -0.1), 'delta must be >= 0'),
    (lambda: centering_force(np.zeros(3), k=-1.0), 'k must be >= 0'),
    (lambda: rate_command(np.array([np.inf, 0, 0]), gamma=1.0, delta=0.0), 'NaN or Inf'),
])
def test_bad_input_is_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()
