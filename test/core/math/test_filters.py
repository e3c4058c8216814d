"""Tests for robo_teleop.core.math.filters: first-order low-pass with the measured dt."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.math.filters import LowPassFilter, low_pass_alpha


def test_alpha_hand_computed():
    # tau = 1 / (2 pi 20) = 7.9577e-3 s; alpha = 1e-3 / (1e-3 + 7.9577e-3)
    assert low_pass_alpha(1e-3, 20.0) == pytest.approx(1e-3 / (1e-3 + 7.957747e-3), rel=1e-6)


def test_first_update_passes_through_and_step_response_is_geometric():
    f = LowPassFilter(10.0, initial=0.0)
    alpha = low_pass_alpha(0.002, 10.0)
    for n in range(1, 6):
        y = f.update(1.0, 0.002)
        assert float(y) == pytest.approx(1.0 - (1.0 - alpha) ** n)
    g = LowPassFilter(10.0)
    assert g.value is None
    np.testing.assert_array_equal(g.update([3.0, -1.0], 0.002), [3.0, -1.0])


@settings(max_examples=30, deadline=None)
@given(st.integers(min_value=0, max_value=2**31 - 1))
def test_jittered_dt_matches_continuous_time_response(seed):
    # With the measured dt, the response to a step follows 1 - exp(-t / tau)
    # whatever the jitter (to the discretisation error of small steps).
    rng = np.random.default_rng(seed)
    fc = 5.0
    tau = 1.0 / (2 * math.pi * fc)
    f = LowPassFilter(fc, initial=0.0)
    t = 0.0
    while t < 0.1:
        dt = rng.uniform(0.2e-4, 1.8e-4)
        t += dt
        y = float(f.update(1.0, dt))
    assert y == pytest.approx(1.0 - math.exp(-t / tau), abs=2e-3)


def test_sine_at_cutoff_is_attenuated_to_half_power():
    fc, dt = 20.0, 1e-5
    f = LowPassFilter(fc, initial=0.0)
    t = np.arange(0.0, 0.5, dt)
    y = np.array([float(f.update(math.sin(2 * math.pi * fc * tk), dt)) for tk in t])
    amplitude = np.max(np.abs(y[t > 0.3]))
    assert amplitude == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_reset_and_vector_shape():
    f = LowPassFilter(20.0)
    f.update([1.0, 2.0, 3.0], 0.001)
    f.reset([0.0, 0.0, 0.0])
    y = f.update([1.0, 1.0, 1.0], 0.001)
    np.testing.assert_allclose(y, low_pass_alpha(0.001, 20.0))
    with pytest.raises(ValueError, match=r'x must have shape \(3,\)'):
        f.update([1.0, 2.0], 0.001)
    f.reset()
    np.testing.assert_array_equal(f.update([5.0], 0.001), [5.0])


@pytest.mark.parametrize('dt', [0.0, -1e-3])
def test_rejects_non_positive_dt(dt):
    with pytest.raises(ValueError, match='dt must be > 0'):
        LowPassFilter(20.0).update(1.0, dt)
    with pytest.raises(ValueError, match='dt must be > 0'):
        low_pass_alpha(dt, 20.0)


def test_rejects_bad_cutoff_and_nan():
    with pytest.raises(ValueError, match='cutoff_hz must be > 0'):
        LowPassFilter(0.0)
    with pytest.raises(ValueError, match='cutoff_hz must be finite'):
        LowPassFilter(float('inf'))
    with pytest.raises(ValueError, match='x contains NaN'):
        LowPassFilter(20.0).update([float('nan')], 0.001)
    with pytest.raises(ValueError, match='dt must be finite'):
        LowPassFilter(20.0).update([1.0], float('nan'))


def test_update_unchecked_matches_update():
    rng = np.random.default_rng(3)
    checked, fast = LowPassFilter(20.0), LowPassFilter(20.0)
    for _ in range(300):
        x, dt = rng.normal(size=4), float(rng.uniform(1e-4, 5e-3))
        np.testing.assert_allclose(fast.update_unchecked(x, dt), checked.update(x, dt),
                                   rtol=0, atol=1e-12)
