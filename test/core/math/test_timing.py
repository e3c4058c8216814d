"""core.timing: a run-long latency histogram and a rolling window, against numpy's percentiles."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.math.timing import (
    LatencyHistogram,
    LoopStatistics,
    RollingWindow,
    StepPacer,
)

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


def test_loop_statistics_figures_match_their_windows_and_histograms():
    rng = np.random.default_rng(3)
    stats = LoopStatistics(window=100)
    assert stats.figures() == {}
    periods = rng.uniform(0.0008, 0.0012, 500)
    periods[[10, 400]] = 0.007                   # two long cycles, one inside the window
    for dt in periods:
        stats.add_period(float(dt))
    for s in rng.uniform(0.0002, 0.002, 300):
        stats.add_latency(float(s))
        stats.add_cost(float(s) / 4)
    f = stats.figures()
    recent = periods[-100:]
    assert f['loop_rate_hz'] == pytest.approx(1.0 / recent.mean())
    assert f['period_max_ms'] == pytest.approx(recent.max() * 1e3)
    assert f['run_cycles'] == 500 and f['run_periods_over_5ms'] == 2
    assert f['run_rate_hz'] == pytest.approx(500 / periods.sum())
    assert f['run_period_ms_max'] == pytest.approx(7.0)
    assert f['run_latency_ms_p99'] >= f['run_latency_ms_p50'] > 0.2
    assert f['cycle_cost_us_p99'] < 500.0 + 1e-9


def test_step_pacer_keeps_steps_on_wall_time_through_jitter_and_slips():
    rng = np.random.default_rng(1)
    pacer, steps, now = StepPacer(0.001, max_catch_up_s=0.01), 0, 5.0
    for _ in range(2000):                    # a timer jittering by up to half a period
        now += 0.001 + rng.uniform(-0.0005, 0.0005)
        steps += pacer.due(now, steps)
    assert abs((steps - 1) * 0.001 - (now - 5.0)) <= 0.0015
    assert pacer.dropped_steps == 0
    now += 0.5                                # a 0.5 s stall: 10 ms caught up, the rest slips
    owed = pacer.due(now, steps)
    assert owed == pacer.max_steps == 10
    assert pacer.dropped_steps == pytest.approx(490, abs=1)
    steps += owed
    assert pacer.since_anchor_s(steps) == pytest.approx(now - pacer.wall0 + pacer.slipped_s,
                                                        abs=0.0015)
    assert pacer.due(now, steps) <= 1         # caught up: it may lead by under a step
