"""core.validation: the finiteness tests every 1 kHz input goes through."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from robo_teleop.core.math.validation import all_finite, as_finite_vector

# Finite values up to 1e300, 200 of them, cannot overflow their sum; NaN and Inf anywhere.
VALUES = st.one_of(st.floats(-1e300, 1e300), st.sampled_from([math.nan, math.inf, -math.inf]))


@given(arrays(np.float64, st.integers(0, 200), elements=VALUES))
def test_all_finite_agrees_with_numpy(a):
    assert all_finite(a) == bool(np.isfinite(a).all())


def test_all_finite_sees_one_nan_or_inf_anywhere_in_a_matrix():
    for bad in (np.nan, np.inf, -np.inf):
        M = np.eye(4)
        M[2, 1] = bad
        assert not all_finite(M)
    assert all_finite(np.eye(4))


@pytest.mark.parametrize('value', [[0.0, np.nan, 1.0], np.array([0.0, 1.0]), 'abc',
                                   np.array([1, 2, np.inf])])
def test_as_finite_vector_refuses_nan_inf_and_wrong_shapes(value):
    with pytest.raises(ValueError, match='f '):
        as_finite_vector(value, 'f', 3)


def test_as_finite_vector_passes_a_float_vector_through_uncopied():
    v = np.array([1.0, 2.0, 3.0])
    assert as_finite_vector(v, 'f', 3) is v
    np.testing.assert_array_equal(as_finite_vector([1, 2, 3], 'f', 3), v)
