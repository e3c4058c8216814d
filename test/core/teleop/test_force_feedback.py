"""Force feedback laws and saturation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.teleop.force_feedback import (
    bilateral_pd_force,
    reflected_force,
    saturate_norm,
)

vec = st.lists(st.floats(-100, 100), min_size=3, max_size=3).map(np.array)


@given(vec, st.floats(0, 10))
def test_saturation_bounds_the_norm_and_keeps_direction(v, limit):
    s = saturate_norm(v, limit)
    assert np.linalg.norm(s) <= limit + 1e-9
    # (a subnormal result keeps only a few bits of its direction: judge normal floats)
    if np.linalg.norm(v) > 1e-100 and np.linalg.norm(s) > 1e-100:
        np.testing.assert_allclose(s / np.linalg.norm(s), v / np.linalg.norm(v), atol=1e-9)
    if np.linalg.norm(v) <= limit:
        np.testing.assert_array_equal(s, v)


def test_bilateral_pd_pulls_master_towards_the_scaled_slave():
    # The slave is stuck at a wall: x_m,des lags; the master is pushed back.
    x_m = np.array([0.02, 0.0, 0.0])
    x_m_des = np.array([0.01, 0.0, 0.0])
    f = bilateral_pd_force(x_m, np.zeros(3), x_m_des, np.zeros(3), mu=2.0, kp=100.0, kd=0.0)
    np.testing.assert_allclose(f, [-1.0, 0.0, 0.0])


def test_bilateral_pd_damps_relative_velocity_only():
    f = bilateral_pd_force(np.zeros(3), np.array([0.1, 0, 0]), np.zeros(3),
                           np.array([0.2, 0, 0]), mu=2.0, kp=100.0, kd=5.0)
    np.testing.assert_allclose(f, np.zeros(3))   # v_s / mu equals v_m: nothing to damp


def test_reflected_force_scales_the_contact_force():
    np.testing.assert_allclose(reflected_force(np.array([-30.0, 0, 5]), gain=0.1),
                               [-3.0, 0, 0.5])


@pytest.mark.parametrize('call, match', [
    (lambda: saturate_norm(np.zeros(3), -1.0), 'limit must be >= 0'),
    (lambda: reflected_force(np.zeros(3), gain=-0.5), 'gain must be >= 0'),
    (lambda: reflected_force(np.array([np.nan, 0, 0]), gain=0.5), 'f_env contains NaN'),
    (lambda: bilateral_pd_force(np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3),
                                mu=1.0, kp=1.0, kd=1.0), r'x_m must have shape \(3\)'),
])
def test_bad_input_is_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()
