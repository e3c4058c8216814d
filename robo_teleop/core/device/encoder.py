"""Incremental quadrature encoder: channels, 4x decoding, counter register, angle, velocity.

Two channels A and B, 90 degrees out of phase, so the order of their edges
tells the direction. With ``n`` cycles per revolution, quadrature (4x)
decoding counts every edge of both channels: ``4 n`` counts per revolution,
and (ERRATA) ``theta = (2 pi / 4n) (Q - Q_zero)``. The encoder is relative:
``Q_zero`` comes from a calibration pose.

The Gray sequence of the state ``(A, B)`` for positive rotation is
``00 -> 10 -> 11 -> 01 -> 00`` (A leads B). One step forward counts +1, one
step back -1, and a jump of two steps (both channels changed at once) is
illegal: the direction is unknown, so it is counted as an error and not as a
motion.

Hardware counts into a register of ``counter_bits`` that wraps (a 16-bit
counter goes 65535 -> 0); the driver unwraps successive readings into a
continuous count, which works while fewer than ``2**(bits-1)`` counts pass
between two readings.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.filters import LowPassFilter
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'GRAY_SEQUENCE',
    'EncoderVelocityEstimator',
    'QuadratureCounter',
    'QuadratureDecoder',
    'angle_to_counts',
    'calibrate_zero_counts',
    'counts_per_rev',
    'counts_to_angle',
    'quadrature_channels',
    'unwrap_counts',
]

#: Channel states (A, B) in order of positive rotation; index = count mod 4.
GRAY_SEQUENCE: tuple[tuple[bool, bool], ...] = (
    (False, False), (True, False), (True, True), (False, True))

_POSITION = {state: k for k, state in enumerate(GRAY_SEQUENCE)}
# Gray-position difference (mod 4) -> count step; 2 is the illegal double transition.
_STEP = (0, 1, None, -1)


def _check_cycles(cycles_per_rev) -> np.ndarray:
    n = as_finite_array(cycles_per_rev, 'cycles_per_rev')
    if np.any(n <= 0):
        raise ValueError(f'cycles_per_rev must be > 0, got {cycles_per_rev}')
    return n


def _check_bits(bits) -> int:
    if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)) or not 1 <= bits <= 62:
        raise ValueError(f'bits must be an integer in [1, 62], got {bits!r}')
    return int(bits)


def _as_integers(value, name: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in 'iu':
        if arr.dtype.kind != 'f' or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f'{name} must be integer counts, got {value!r}')
    return arr.astype(np.int64)


def counts_per_rev(cycles_per_rev: float) -> float:
    """Counts per revolution with 4x decoding: ``4 n``.

    >>> counts_per_rev(500)
    2000.0
    """
    return 4.0 * float(_check_cycles(cycles_per_rev))


def angle_to_counts(angle, *, cycles_per_rev, zero_counts=0):
    """Count ``Q`` an ideal 4x decoder shows at shaft ``angle`` (rad): ``floor(4n theta/2pi)+Q0``.

    Works element-wise on arrays; returns int64.

    >>> angle_to_counts(np.pi / 2, cycles_per_rev=500)
    500
    >>> angle_to_counts([-1e-9, 2 * np.pi], cycles_per_rev=1, zero_counts=10)
    array([ 9, 14])
    """
    angle = as_finite_array(angle, 'angle')
    n = _check_cycles(cycles_per_rev)
    zero = _as_integers(zero_counts, 'zero_counts')
    q = np.floor(angle * (4.0 * n / (2.0 * math.pi))).astype(np.int64) + zero
    return int(q) if q.ndim == 0 else q


def counts_to_angle(counts, *, cycles_per_rev, zero_counts=0):
    """Shaft angle (rad) of a continuous count: ``theta = (2 pi / 4n) (Q - Q_zero)`` (ERRATA).

    ``zero_counts`` may be fractional (from :func:`calibrate_zero_counts`).
    Works element-wise on arrays (e.g. one entry per joint).

    >>> counts_to_angle(500, cycles_per_rev=500)
    1.5707963267948966
    >>> counts_to_angle([0, 1000], cycles_per_rev=500, zero_counts=1000).round(6)
    array([-3.141593,  0.      ])
    """
    q = as_finite_array(counts, 'counts')
    n = _check_cycles(cycles_per_rev)
    zero = as_finite_array(zero_counts, 'zero_counts')
    theta = (2.0 * math.pi / (4.0 * n)) * (q - zero)
    return float(theta) if theta.ndim == 0 else theta


def calibrate_zero_counts(counts, angle, *, cycles_per_rev):
    """``Q_zero`` such that :func:`counts_to_angle` of ``counts`` is ``angle`` (rad).

    Read the counts with the device held in a known calibration pose (the
    Touch's inkwell), and pass that pose's joint angles. The result is
    fractional in general; element-wise on arrays.

    >>> calibrate_zero_counts(1234, 0.0, cycles_per_rev=500)
    1234.0
    >>> q0 = calibrate_zero_counts(1500, np.pi / 2, cycles_per_rev=500)
    >>> q0, counts_to_angle(1500, cycles_per_rev=500, zero_counts=q0)
    (1000.0, 1.5707963267948966)
    """
    q = as_finite_array(counts, 'counts')
    theta = as_finite_array(angle, 'angle')
    n = _check_cycles(cycles_per_rev)
    zero = q - theta * (4.0 * n / (2.0 * math.pi))
    return float(zero) if zero.ndim == 0 else zero


def quadrature_channels(angle, cycles_per_rev):
    """Channel levels ``(A, B)`` (bools, or bool arrays) of an encoder at shaft ``angle`` (rad).

    A leads B by 90 electrical degrees for positive rotation; the state is
    ``GRAY_SEQUENCE[Q mod 4]`` with ``Q = floor(4 n theta / 2 pi)``, so each
    channel is high for half of each of the ``n`` cycles.

    >>> quadrature_channels(0.0, 1)
    (False, False)
    >>> [quadrature_channels(k * np.pi / 2 + 0.1, 1) for k in range(5)]
    [(False, False), (True, False), (True, True), (False, True), (False, False)]
    """
    q = np.asarray(angle_to_counts(angle, cycles_per_rev=cycles_per_rev)) % 4
    a = (q == 1) | (q == 2)
    b = q >= 2
    if a.ndim == 0:
        return bool(a), bool(b)
    return a, b


class QuadratureDecoder:
    """4x quadrature decoder state machine: ``update(a, b)`` per sample of the channels.

    Counts +1 or -1 for each valid edge (direction from the Gray sequence),
    nothing when the state is unchanged, and increments :attr:`errors` on an
    illegal double transition (A and B both changed: an edge was missed).

    >>> d = QuadratureDecoder()
    >>> for a, b in [(1, 0), (1, 1), (0, 1), (1, 1), (0, 0)]:
    ...     _ = d.update(a, b)
    >>> d.count, d.errors
    (2, 1)
    """

    def __init__(self, a: bool = False, b: bool = False, *, count: int = 0) -> None:
        self._position = _POSITION[(bool(a), bool(b))]
        self.count = int(count)
        self.errors = 0

    @property
    def state(self) -> tuple[bool, bool]:
        """The last channel levels ``(A, B)``."""
        return GRAY_SEQUENCE[self._position]

    def update(self, a: bool, b: bool) -> int:
        """Feed one sample of the channel levels; returns the count step (-1, 0 or +1)."""
        position = _POSITION[(bool(a), bool(b))]
        step = _STEP[(position - self._position) % 4]
        self._position = position
        if step is None:
            self.errors += 1
            return 0
        self.count += step
        return step


class QuadratureCounter:
    """Hardware quadrature counter: a decoder clocked fast enough to see every edge,
    counting into a register of ``counter_bits`` that wraps.

    :meth:`track` moves the shaft to a new angle and feeds the decoder every
    channel state passed on the way, in order, as a hardware decoder sampling
    at MHz rates would see them (the device loop at 1 kHz could not).
    :attr:`raw` is the register a driver reads.

    >>> c = QuadratureCounter(cycles_per_rev=500, counter_bits=16)
    >>> c.track(-2 * np.pi / 2000 * 3.5)
    >>> c.count, c.raw
    (-4, 65532)
    """

    def __init__(self, *, cycles_per_rev: float, counter_bits: int = 16,
                 angle: float = 0.0, initial_raw: int = 0) -> None:
        self.cycles_per_rev = float(_check_cycles(cycles_per_rev))
        self.counter_bits = _check_bits(counter_bits)
        self._modulus = 1 << self.counter_bits
        self._counts_per_rad = 4.0 * self.cycles_per_rev / (2.0 * math.pi)
        initial_raw = int(_as_integers(initial_raw, 'initial_raw'))
        if not 0 <= initial_raw < self._modulus:
            raise ValueError(f'initial_raw must be in [0, {self._modulus}), got {initial_raw}')
        self._index = angle_to_counts(angle, cycles_per_rev=self.cycles_per_rev)
        self.decoder = QuadratureDecoder(*GRAY_SEQUENCE[self._index % 4], count=initial_raw)

    @property
    def count(self) -> int:
        """Unwrapped count since power-on (the model's truth; hardware shows only :attr:`raw`)."""
        return self.decoder.count

    @property
    def raw(self) -> int:
        """The counter register, in ``[0, 2**counter_bits)``."""
        return self.decoder.count % self._modulus

    def track(self, angle: float) -> None:
        """Move the shaft to ``angle`` (rad), decoding each edge crossed on the way."""
        index = math.floor(as_finite_scalar(angle, 'angle') * self._counts_per_rad)
        step = 1 if index > self._index else -1
        update = self.decoder.update
        for k in range(self._index + step, index + step, step):
            update(*GRAY_SEQUENCE[k % 4])
        self._index = index


def unwrap_counts(prev_raw, raw, bits: int):
    """Signed count change from register reading ``prev_raw`` to ``raw`` of a ``bits`` counter.

    The shortest way round: the result is in ``[-2**(bits-1), 2**(bits-1))``,
    correct while fewer than ``2**(bits-1)`` counts pass between readings.
    Add it to the driver's continuous count. Element-wise on arrays.

    >>> unwrap_counts(65534, 3, 16)
    5
    >>> unwrap_counts([3, 100], [65534, 90], 16)
    array([ -5, -10])
    """
    bits = _check_bits(bits)
    prev = _as_integers(prev_raw, 'prev_raw')
    new = _as_integers(raw, 'raw')
    if prev.shape != new.shape:
        raise ValueError(f'prev_raw and raw must have the same shape, got {prev.shape} '
                         f'and {new.shape}')
    modulus = 1 << bits
    for name, arr in (('prev_raw', prev), ('raw', new)):
        if np.any(arr < 0) or np.any(arr >= modulus):
            raise ValueError(f'{name} must be in [0, {modulus}) for a {bits}-bit counter, '
                             f'got {arr}')
    half = modulus >> 1
    delta = (new - prev + half) % modulus - half
    return int(delta) if delta.ndim == 0 else delta


class EncoderVelocityEstimator:
    """Shaft velocity (rad/s) from continuous counts over the measured time, low-passed.

    ``(Q_k - Q_{k-1}) (2 pi / 4n) / (t_k - t_{k-1})`` with the timestamps the
    caller measured, never an assumed rate, then a first-order low-pass at
    ``cutoff_hz`` (the raw difference jumps by a whole count per sample).
    The first update returns zeros. Element-wise over joints.

    >>> est = EncoderVelocityEstimator(cycles_per_rev=500, cutoff_hz=20.0)
    >>> est.update([0], t=0.0)
    array([0.])
    >>> est.update([2], t=0.002).round(4)   # 3.1416 rad/s raw, alpha = 0.2009
    array([0.631])
    """

    def __init__(self, *, cycles_per_rev, cutoff_hz: float = 20.0) -> None:
        self._rad_per_count = 2.0 * math.pi / (4.0 * _check_cycles(cycles_per_rev))
        self._filter = LowPassFilter(cutoff_hz)
        self._last: tuple[np.ndarray, float] | None = None

    def reset(self) -> None:
        """Forget the last sample and the filter state."""
        self._filter.reset()
        self._last = None

    def update(self, counts, t: float) -> np.ndarray:
        """Feed continuous ``counts`` read at time ``t`` (s); returns the filtered velocity."""
        q = as_finite_array(counts, 'counts')
        t = as_finite_scalar(t, 't')
        if self._last is None:
            self._last = (q, t)
            self._filter.reset(np.zeros_like(q))
            return np.zeros_like(q)
        q_prev, t_prev = self._last
        if q.shape != q_prev.shape:
            raise ValueError(f'counts must have shape {q_prev.shape}, got {q.shape}')
        dt = t - t_prev
        if dt <= 0.0:
            raise ValueError(f't must increase: got {t} after {t_prev}')
        self._last = (q, t)
        return self._filter.update((q - q_prev) * self._rad_per_count / dt, dt)
