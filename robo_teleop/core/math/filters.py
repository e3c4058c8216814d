"""First-order low-pass filter, discretised with the measured time step.

The notes warn that velocity from encoder counts is noisy ("significant noise
on velocity") and that a loop does not run at an even rate, so a constant
``dt`` must not be assumed. The filter

    y_k = y_{k-1} + alpha (x_k - y_{k-1}),   alpha = dt / (dt + 1 / (2 pi f_c))

is the backward-Euler discretisation of ``tau dy/dt = x - y`` with
``tau = 1 / (2 pi f_c)``, recomputed from each update's own ``dt``: it is
stable for any ``dt > 0`` and gives the same corner frequency whatever the
loop jitter. The Geomagic Touch driver low-passes velocity at 20 Hz.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = ['LowPassFilter', 'low_pass_alpha']


def low_pass_alpha(dt: float, cutoff_hz: float) -> float:
    """Smoothing factor ``alpha = dt / (dt + 1/(2 pi f_c))`` in (0, 1) for a step of ``dt`` s.

    >>> round(low_pass_alpha(0.001, 20.0), 6)
    0.111635
    """
    dt = as_finite_scalar(dt, 'dt')
    cutoff_hz = as_finite_scalar(cutoff_hz, 'cutoff_hz')
    if dt <= 0.0:
        raise ValueError(f'dt must be > 0 s, got {dt}')
    if cutoff_hz <= 0.0:
        raise ValueError(f'cutoff_hz must be > 0 Hz, got {cutoff_hz}')
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


class LowPassFilter:
    """First-order low-pass filter of a scalar or vector signal, cutoff ``cutoff_hz`` (Hz).

    The first update after construction or :meth:`reset` passes its input
    through unchanged (no start-up transient from an arbitrary zero).

    >>> f = LowPassFilter(20.0)
    >>> f.update([1.0, 2.0], dt=0.001)
    array([1., 2.])
    >>> f.update([2.0, 2.0], dt=0.001).round(6)
    array([1.111635, 2.      ])
    """

    def __init__(self, cutoff_hz: float, *, initial=None) -> None:
        cutoff_hz = as_finite_scalar(cutoff_hz, 'cutoff_hz')
        if cutoff_hz <= 0.0:
            raise ValueError(f'cutoff_hz must be > 0 Hz, got {cutoff_hz}')
        self.cutoff_hz = cutoff_hz
        self._tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self._y: np.ndarray | None = None
        self.reset(initial)

    @property
    def value(self) -> np.ndarray | None:
        """The current output (a copy), or ``None`` before the first update."""
        return None if self._y is None else self._y.copy()

    def reset(self, value=None) -> None:
        """Forget the state; with ``value``, start from it instead of the next input."""
        self._y = None if value is None else as_finite_array(value, 'value').copy()

    def update(self, x, dt: float) -> np.ndarray:
        """Filter one sample ``x`` taken ``dt`` s (> 0, measured) after the previous one.

        Returns the new output, same shape as ``x``.
        """
        x = as_finite_array(x, 'x')
        dt = as_finite_scalar(dt, 'dt')
        if dt <= 0.0:
            raise ValueError(f'dt must be > 0 s, got {dt}')
        if self._y is None:
            self._y = x.copy()
        else:
            if x.shape != self._y.shape:
                raise ValueError(f'x must have shape {self._y.shape}, got {x.shape}')
            self._y = self._y + (dt / (dt + self._tau)) * (x - self._y)
        return self._y.copy()

    def update_unchecked(self, x: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`update` for the hot path, no validation: ``x`` a finite float array of the
        filter's shape, ``dt > 0``."""
        if self._y is None:
            self._y = x.copy()
        else:
            self._y = self._y + (dt / (dt + self._tau)) * (x - self._y)
        return self._y.copy()
