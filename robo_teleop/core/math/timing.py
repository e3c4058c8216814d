"""Run-long timing statistics cheap enough for a 1 kHz loop.

A node that reports a latency over a whole run cannot keep every sample
(an hour is 3.6 million of them) nor sort them ten times a second. A
histogram with fixed bins can: adding a sample is an index and an
increment, and a percentile is read off the cumulative counts to within one
bin.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from robo_teleop.core.math.validation import as_count, as_finite_scalar

__all__ = ['LONG_CYCLE_S', 'LatencyHistogram', 'LoopStatistics', 'RollingWindow', 'StepPacer']


def _check_percentiles(qs: Sequence[float]) -> None:
    for q in qs:
        if not 0.0 <= q <= 100.0:       # NaN fails this too
            raise ValueError(f'q must be within [0, 100], got {q}')


class LatencyHistogram:
    """Counts of durations (s) in bins of ``resolution_s`` from 0 to ``max_s``.

    Samples at or over ``max_s`` land in the last bin (their count stays
    known: :attr:`over`); negative ones (a clock stepped back) in the first.
    Percentiles are the upper edge of the bin holding them: never under the
    true value, at most one bin over it. The largest sample is kept exactly
    (:attr:`maximum`), as is the count at or over a bin edge
    (:meth:`count_at_least`): "no cycle over 5 ms" is a count, not a percentile.

    >>> h = LatencyHistogram(resolution_s=1e-4, max_s=0.1)
    >>> for ms in (0.2, 0.4, 0.4, 3.0):
    ...     h.add(ms * 1e-3)
    >>> h.count, round(h.percentile(50) * 1e3, 1), round(h.percentile(100) * 1e3, 1)
    (4, 0.5, 3.1)
    >>> round(h.maximum * 1e3, 1), h.count_at_least(1e-3)
    (3.0, 1)
    """

    def __init__(self, *, resolution_s: float = 5e-5, max_s: float = 0.5) -> None:
        self.resolution_s = as_finite_scalar(resolution_s, 'resolution_s')
        max_s = as_finite_scalar(max_s, 'max_s')
        if not 0.0 < self.resolution_s < max_s:
            raise ValueError(f'need 0 < resolution_s < max_s, got {resolution_s}, {max_s}')
        # A numpy array: an increment costs more than a list's, but a status read sums
        # every bin (10 Hz, twice), which a list makes ten times dearer.
        self._bins = np.zeros(as_count(math.ceil(max_s / self.resolution_s), 'bins', 1),
                              dtype=np.int64)
        self._scale = 1.0 / self.resolution_s
        self._last = len(self._bins) - 1
        self.count = 0
        self.over = 0
        self.maximum = math.nan

    def add(self, seconds: float) -> None:
        """Count one duration (s); no validation (the hot path): NaN counts as over."""
        k = int(seconds * self._scale) if seconds == seconds else self._last + 1
        if k > self._last:
            k = self._last
            self.over += 1
        elif k < 0:
            k = 0
        self._bins[k] += 1
        self.count += 1
        if seconds == seconds and not seconds <= self.maximum:   # NaN: the first one
            self.maximum = seconds

    def percentiles(self, qs: Sequence[float]) -> list[float]:
        """The ``qs``-th percentiles (each 0..100) of the durations (s), in one pass;
        NaN for each with none counted."""
        _check_percentiles(qs)
        if self.count == 0:
            return [math.nan] * len(qs)
        cumulative = self._bins.cumsum()
        ranks = [max(1.0, q / 100.0 * self.count) for q in qs]
        return [(int(k) + 1) * self.resolution_s for k in cumulative.searchsorted(ranks)]

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the durations (s); NaN with none counted."""
        return self.percentiles([q])[0]

    def count_at_least(self, seconds: float) -> int:
        """How many durations were at or over ``seconds``, rounded down to a bin edge
        (exact for a multiple of ``resolution_s``); samples over the range included."""
        k = int(math.floor(as_finite_scalar(seconds, 'seconds') * self._scale + 1e-9))
        return int(self._bins[max(k, 0):].sum()) if k <= self._last else self.over


class RollingWindow:
    """The last ``size`` samples of a quantity (a node's recent periods, costs, latencies).

    A status read ten times a second needs their mean, maximum and a few
    percentiles. Turning a deque into an array and calling ``np.percentile`` per
    figure costs a 1 kHz loop more than its whole cycle; this ring is an array
    already, and one sort serves every percentile. Percentiles interpolate
    linearly, as numpy's default.

    >>> w = RollingWindow(3)
    >>> for x in (5.0, 1.0, 2.0, 3.0):    # 5.0 falls out
    ...     w.add(x)
    >>> len(w), w.mean(), w.maximum(), w.percentiles((0, 50, 100))
    (3, 2.0, 3.0, [1.0, 2.0, 3.0])
    """

    def __init__(self, size: int) -> None:
        self._buf = np.zeros(as_count(size, 'size', 1))
        self._next = 0
        self._n = 0

    def add(self, value: float) -> None:
        """Keep one sample (no validation: the hot path), dropping the oldest when full."""
        self._buf[self._next] = value
        self._next = (self._next + 1) % len(self._buf)
        if self._n < len(self._buf):
            self._n += 1

    def __len__(self) -> int:
        return self._n

    def values(self) -> np.ndarray:
        """The kept samples (a view, in no particular order)."""
        return self._buf[:self._n]

    def mean(self) -> float:
        """Their mean; NaN when empty."""
        return float(self.values().mean()) if self._n else math.nan

    def maximum(self) -> float:
        """The largest; NaN when empty."""
        return float(self.values().max()) if self._n else math.nan

    def percentiles(self, qs: Sequence[float]) -> list[float]:
        """The ``qs``-th percentiles (each 0..100), interpolated linearly between the
        sorted samples as ``np.percentile`` does; NaN for each when empty."""
        _check_percentiles(qs)
        if self._n == 0:
            return [math.nan] * len(qs)
        ordered = np.sort(self.values())
        top = self._n - 1
        out = []
        for q in qs:
            pos = q / 100.0 * top
            k = int(pos)
            frac = pos - k
            lo = float(ordered[k])
            out.append(lo if frac == 0.0 else lo + frac * (float(ordered[k + 1]) - lo))
        return out


#: The teleop loop's target: no cycle of this period (s) or longer.
LONG_CYCLE_S = 0.005


class LoopStatistics:
    """A fixed-rate loop's figures: the last ``window`` cycles, and the whole run.

    The recent figures (rate, period p99 and maximum, the cycle's own cost, the
    latency from its input's stamp) come from :class:`RollingWindow` s; the
    run-long ones (period p50/p99/max, the count of cycles of
    :data:`LONG_CYCLE_S` or more, latency p50/p99) from :class:`LatencyHistogram` s
    on the loop's own clock: the loop's true cycle, not the spacing a subscriber
    happens to get.
    :meth:`figures` names them as the nodes' status does (ms, us, Hz).

    >>> stats = LoopStatistics(window=10)
    >>> for dt in (0.001, 0.001, 0.006):
    ...     stats.add_period(dt)
    >>> f = stats.figures()
    >>> round(f['run_rate_hz']), f['run_periods_over_5ms'], round(f['period_max_ms'], 1)
    (375, 1, 6.0)
    """

    def __init__(self, window: int = 1000) -> None:
        self.periods = RollingWindow(window)
        self.latencies = RollingWindow(window)
        self.costs = RollingWindow(window)
        self.run_periods = LatencyHistogram(max_s=1.0)
        self.run_latency = LatencyHistogram()
        self._run_period_sum = 0.0

    def add_period(self, dt: float) -> None:
        """One cycle's period ``dt`` (s), measured on the loop's clock."""
        self.periods.add(dt)
        self.run_periods.add(dt)
        self._run_period_sum += dt

    def add_latency(self, seconds: float) -> None:
        """The delay (s) from the stamp of the input a cycle served to its output."""
        self.latencies.add(seconds)
        self.run_latency.add(seconds)

    def add_cost(self, seconds: float) -> None:
        """The wall time (s) of one cycle's own work."""
        self.costs.add(seconds)

    def figures(self) -> dict[str, float | int]:
        """The figures there are samples for, by their status names."""
        out: dict[str, float | int] = {}
        if p := self.periods:
            out.update(loop_rate_hz=1.0 / p.mean(), period_p99_ms=p.percentiles((99,))[0] * 1e3,
                       period_max_ms=p.maximum() * 1e3)
        if self.costs:
            p50, p99 = self.costs.percentiles((50, 99))
            out.update(cycle_cost_us_p50=p50 * 1e6, cycle_cost_us_p99=p99 * 1e6)
        if self.latencies:
            p50, p99 = self.latencies.percentiles((50, 99))
            out.update(latency_p50_ms=p50 * 1e3, latency_p99_ms=p99 * 1e3)
        if (h := self.run_periods).count:
            p50, p99 = h.percentiles((50, 99))
            out.update(run_cycles=h.count, run_rate_hz=h.count / self._run_period_sum,
                       run_period_ms_p50=p50 * 1e3, run_period_ms_p99=p99 * 1e3,
                       run_period_ms_max=h.maximum * 1e3,
                       run_periods_over_5ms=h.count_at_least(LONG_CYCLE_S))
        if (h := self.run_latency).count:
            p50, p99 = h.percentiles((50, 99))
            out.update(run_latency_ms_p50=p50 * 1e3, run_latency_ms_p99=p99 * 1e3)
        return out


class StepPacer:
    """Fixed steps of ``dt`` (s) kept on wall time: how many steps each tick owes.

    A loop timer is not punctual, so a simulator that stepped once per tick
    would drift from real time. Each tick asks :meth:`due` with the wall time
    and the steps taken so far: the answer is as many steps as wall time has
    advanced (rounded, simulated time allowed to lead by under a step, so
    timer jitter neither skips nor doubles a step), at most
    ``max_catch_up_s`` worth. Further behind, simulated time slips (counted
    in :attr:`dropped_steps`) rather than a burst of steps starving
    everything else. Real time is anchored one step before the first tick.

    >>> pacer = StepPacer(0.001)
    >>> pacer.due(10.0, steps=0), pacer.due(10.0035, steps=1)   # 4.5 steps since the anchor
    (1, 4)
    >>> pacer.due(11.0, steps=5), pacer.dropped_steps   # 1 s late: 0.1 s caught up
    (100, 896)
    """

    def __init__(self, dt: float, *, max_catch_up_s: float = 0.1) -> None:
        self.dt = as_finite_scalar(dt, 'dt')
        if self.dt <= 0.0:
            raise ValueError(f'dt must be > 0, got {dt}')
        self.max_steps = max(1, math.ceil(as_finite_scalar(max_catch_up_s, 'max_catch_up_s')
                                          / self.dt))
        self.wall0: float | None = None     # the anchor: wall time of step steps0
        self.steps0 = 0
        self.slipped_s = 0.0                # simulated time given up, in all
        self.dropped_steps = 0
        self.late_ticks = 0                 # ticks that owed more than one step

    def due(self, now: float, steps: int) -> int:
        """Steps owed at wall time ``now`` (s) with ``steps`` taken so far."""
        if self.wall0 is None:
            self.wall0, self.steps0 = now - self.dt, steps
        behind = (now - self.wall0) / self.dt - (steps - self.steps0)
        due = max(round(behind), 1 if behind > -0.5 else 0)
        if due <= 0:
            return 0
        if due > self.max_steps:
            slip = due - self.max_steps
            self.dropped_steps += slip
            self.wall0 += slip * self.dt
            self.slipped_s += slip * self.dt
            due = self.max_steps
        if due > 1:
            self.late_ticks += 1
        return due

    def since_anchor_s(self, steps: int) -> float:
        """The real time (s) after the anchor that step ``steps`` stands for."""
        return (steps - self.steps0) * self.dt + self.slipped_s
