"""core.timing: a run-long latency histogram and a rolling window, against numpy's percentiles."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.math.timing import LatencyHistogram, RollingWindow

RES = 5e-5


@given(st.lists(st.floats(0.0, 0.4), min_size=1, max_size=500),
       st.sampled_from([0.0, 1.0, 50.0, 90.0, 99.0, 100.0]))
def test_a_percentile_is_the_upper_edge_of_the_bin_holding_it(samples, q):
    h = LatencyHistogram(resolution_s=RES, max_s=0.5)
    for x in samples:
        h.add(x)
    exact = float(np.percentile(samples, q, method='inverted_cdf'))
    got = h.percentile(q)
    assert exact <= got + 1e-12 and got - exact <= RES + 1e-12, (exact, got)
    assert h.count == len(samples) and h.over == 0


def test_samples_past_the_range_are_counted_as_over_and_land_in_the_last_bin():
    h = LatencyHistogram(resolution_s=1e-3, max_s=0.01)
    for x in (0.0005, 0.02, math.nan, -0.001):
        h.add(x)
    assert h.count == 4 and h.over == 2 and h.maximum == 0.02   # NaN is no maximum
    assert h.percentile(0) == pytest.approx(1e-3) and h.percentile(100) == pytest.approx(0.01)


def test_no_samples_no_percentile_and_bad_arguments_are_refused():
    assert math.isnan(LatencyHistogram().percentile(50))
    with pytest.raises(ValueError, match='q must be within'):
        LatencyHistogram().percentile(101)
    with pytest.raises(ValueError, match='resolution_s < max_s'):
        LatencyHistogram(resolution_s=1.0, max_s=0.5)


@given(st.lists(st.floats(0.0, 0.4), min_size=1, max_size=300), st.integers(0, 9000))
def test_the_maximum_is_exact_and_counts_over_a_bin_edge_are_exact(samples, edge_bins):
    h = LatencyHistogram(resolution_s=RES, max_s=0.5)
    for x in samples:
        h.add(x)
    edge = edge_bins * RES
    # What the histogram sees is the bin each sample falls in, as add() computes it.
    expected = sum(int(x / RES) >= edge_bins for x in samples)
    assert h.maximum == max(samples)
    assert h.count_at_least(edge) == expected, (edge, expected)


def test_percentiles_in_one_pass_are_the_single_ones():
    h = LatencyHistogram(resolution_s=1e-4, max_s=0.1)
    for ms in np.linspace(0.05, 20.0, 997):
        h.add(ms * 1e-3)
    assert h.percentiles([50, 99, 100]) == [h.percentile(50), h.percentile(99), h.percentile(100)]
    assert all(math.isnan(v) for v in LatencyHistogram().percentiles([50, 99]))
    with pytest.raises(ValueError, match='q must be within'):
        h.percentiles([50, -1])
    with pytest.raises(ValueError, match='seconds'):
        h.count_at_least(math.inf)


@given(st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=80), st.integers(1, 30),
       st.lists(st.floats(0.0, 100.0), min_size=1, max_size=4))
def test_a_window_holds_the_last_samples_and_matches_numpy_on_them(samples, size, qs):
    w = RollingWindow(size)
    for x in samples:
        w.add(x)
    kept = samples[-size:]
    assert len(w) == len(kept) and sorted(w.values().tolist()) == sorted(kept)
    assert w.maximum() == max(kept) and w.mean() == pytest.approx(np.mean(kept), abs=1e-12)
    assert w.percentiles(qs) == pytest.approx(np.percentile(kept, qs).tolist(), abs=1e-12)


def test_an_empty_window_has_no_figures_and_bad_arguments_are_refused():
    w = RollingWindow(4)
    assert not w and math.isnan(w.mean()) and math.isnan(w.maximum())
    assert all(math.isnan(v) for v in w.percentiles([50, 99]))
    w.add(1.0)
    for q in (-1.0, 100.5, math.nan):
        with pytest.raises(ValueError, match='q must be within'):
            w.percentiles([q])
    with pytest.raises(ValueError, match='size'):
        RollingWindow(0)
