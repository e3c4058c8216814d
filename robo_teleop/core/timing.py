"""Run-long timing statistics cheap enough for a 1 kHz loop.

A node that reports a latency over a whole run cannot keep every sample
(an hour is 3.6 million of them) nor sort them ten times a second. A
histogram with fixed bins can: adding a sample is an index and an
increment, and a percentile is read off the cumulative counts to within one
bin.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.validation import as_count, as_finite_scalar

__all__ = ['LatencyHistogram']


class LatencyHistogram:
    """Counts of durations (s) in bins of ``resolution_s`` from 0 to ``max_s``.

    Samples at or over ``max_s`` land in the last bin (their count stays
    known: :attr:`over`); negative ones (a clock stepped back) in the first.
    Percentiles are the upper edge of the bin holding them: never under the
    true value, at most one bin over it.

    >>> h = LatencyHistogram(resolution_s=1e-4, max_s=0.1)
    >>> for ms in (0.2, 0.4, 0.4, 3.0):
    ...     h.add(ms * 1e-3)
    >>> h.count, round(h.percentile(50) * 1e3, 1), round(h.percentile(100) * 1e3, 1)
    (4, 0.5, 3.1)
    """

    def __init__(self, *, resolution_s: float = 5e-5, max_s: float = 0.5) -> None:
        self.resolution_s = as_finite_scalar(resolution_s, 'resolution_s')
        max_s = as_finite_scalar(max_s, 'max_s')
        if not 0.0 < self.resolution_s < max_s:
            raise ValueError(f'need 0 < resolution_s < max_s, got {resolution_s}, {max_s}')
        self._bins = [0] * as_count(math.ceil(max_s / self.resolution_s), 'bins', 1)
        self._scale = 1.0 / self.resolution_s
        self._last = len(self._bins) - 1
        self.count = 0
        self.over = 0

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

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the durations (s); NaN with none counted."""
        q = as_finite_scalar(q, 'q')
        if not 0.0 <= q <= 100.0:
            raise ValueError(f'q must be within [0, 100], got {q}')
        if self.count == 0:
            return math.nan
        cumulative = np.cumsum(self._bins)
        k = int(np.searchsorted(cumulative, max(1.0, q / 100.0 * self.count)))
        return (k + 1) * self.resolution_s
