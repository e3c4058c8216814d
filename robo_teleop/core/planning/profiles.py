"""Single-axis trajectory profiles q(t): linear, cubic, quintic, LSPB, minimum time.

Every profile is a :class:`Profile`: a piecewise polynomial in time on
``[t0, tf]`` that is sampled for position, velocity and acceleration with
``profile.sample(t)`` (or ``profile(t)``). The course notes' list:

- ``'linear'``: constant velocity ``(qf - q0) / T`` (``T = tf - t0``).
- ``'cubic'``: position and velocity given at both ends.
- ``'quintic'``: position, velocity and acceleration given at both ends.
- ``'lspb'``: linear segment with parabolic blends, rest to rest, cruise
  speed ``V``. A blend exists only if ``|qf - q0| / T < V <= 2 |qf - q0| / T``
  (ERRATA); at the upper bound it is bang-bang.
- ``'min_time'``: rest to rest in the least time under ``v_max`` and
  ``a_max``: a trapezoid, or a triangle (bang-bang) when ``v_max`` is not
  reached. Its ``tf`` is computed, not given.

The boundary-value systems of the polynomials are singular only when
``t0 = tf`` (ERRATA); that, ``tf < t0`` and other infeasible requests raise
``ValueError``. Outside ``[t0, tf]`` a profile holds its end positions with
zero velocity and acceleration (``outside='hold'``), or continues with its
boundary velocity and acceleration (``outside='extrapolate'``).

The notes warn that every profile but the linear one can leave the interval
between q0 and qf; :func:`position_range` finds the extrema analytically (the
roots of the velocity polynomial of each segment) and :func:`overshoot` says
whether they leave ``[min(q0, qf), max(q0, qf)]``.

:func:`time_scaling` gives the normalised ``s(t)`` in ``[0, 1]`` that
Cartesian paths reuse as ``x(t) = x0 + s(t) (xf - x0)``.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, as_positive_scalar

__all__ = [
    'PROFILES',
    'Profile',
    'cubic_profile',
    'linear_profile',
    'lspb_profile',
    'make_profile',
    'min_time_profile',
    'overshoot',
    'position_range',
    'quintic_coefficients',
    'quintic_profile',
    'time_scaling',
]

PROFILES = ('linear', 'cubic', 'quintic', 'lspb', 'min_time')
_OUTSIDE = ('hold', 'extrapolate')
# Every segment is stored as a quintic (lower-order ones padded with zeros) so
# one Horner loop serves all profiles.
_N_COEFFS = 6


def _derivative(coeffs: np.ndarray) -> np.ndarray:
    """Power-basis derivative along the last axis, padded back to the same length."""
    k = np.arange(1, coeffs.shape[-1])
    out = np.zeros_like(coeffs)
    out[..., :-1] = coeffs[..., 1:] * k
    return out


def _horner(coeffs, tau):
    """Evaluate power-basis polynomials; ``coeffs[..., k]`` multiplies ``tau**k``."""
    out = coeffs[..., -1]
    for k in range(coeffs.shape[-1] - 2, -1, -1):
        out = out * tau + coeffs[..., k]
    return out


@dataclass(frozen=True, eq=False)
class Profile:
    """A time profile q(t): polynomial segments between ``breaks``.

    ``breaks`` (m+1,) are absolute times in s, ``breaks[0] = t0`` and
    ``breaks[-1] = tf``; ``coeffs`` (m, 6) holds segment ``i`` as
    ``q = sum_k coeffs[i, k] (t - breaks[i])**k``. ``q0`` and ``qf`` are the
    requested end positions; ``params`` records what built it (``v0``, ``V``,
    ``v_max``, ...). Build profiles with the ``*_profile`` functions or
    :func:`make_profile`, which validate their input.

    >>> p = make_profile('cubic', 0.0, 1.0, 0.0, 2.0)
    >>> p.duration, p.t0, p.tf
    (2.0, 0.0, 2.0)
    >>> p.sample(1.0)
    (0.5, 0.75, 0.0)
    """

    kind: str
    q0: float
    qf: float
    breaks: np.ndarray
    coeffs: np.ndarray
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        breaks = np.array(self.breaks, dtype=float)
        coeffs = np.zeros((len(breaks) - 1, _N_COEFFS))
        for row, given in zip(coeffs, self.coeffs):
            given = np.asarray(given, dtype=float)
            row[:len(given)] = given
        d1 = _derivative(coeffs)
        d2 = _derivative(d1)
        for a in (breaks, coeffs, d1, d2):
            a.setflags(write=False)
        set_ = object.__setattr__
        set_(self, 'breaks', breaks)
        set_(self, 'coeffs', coeffs)
        set_(self, '_d1', d1)
        set_(self, '_d2', d2)
        set_(self, 'params', dict(self.params))
        # Python-float copies for the scalar fast path (no numpy per call).
        set_(self, '_breaks_list', breaks.tolist())
        set_(self, '_rows', [(c.tolist(), e.tolist(), f.tolist())
                             for c, e, f in zip(coeffs, d1, d2)])
        end_len = breaks[-1] - breaks[-2]
        set_(self, '_start', (float(coeffs[0, 0]), float(d1[0, 0]), float(d2[0, 0])))
        set_(self, '_end', tuple(float(_horner(c[-1], end_len)) for c in (coeffs, d1, d2)))

    @property
    def t0(self) -> float:
        """Start time, s."""
        return float(self.breaks[0])

    @property
    def tf(self) -> float:
        """End time, s."""
        return float(self.breaks[-1])

    @property
    def duration(self) -> float:
        """``tf - t0``, s."""
        return float(self.breaks[-1] - self.breaks[0])

    def __repr__(self) -> str:
        return (f'Profile({self.kind!r}, q0={self.q0:g}, qf={self.qf:g}, '
                f't0={self.t0:g}, tf={self.tf:g})')

    def __call__(self, t, *, outside: str = 'hold'):
        """Same as :meth:`sample`."""
        return self.sample(t, outside=outside)

    def sample(self, t, *, outside: str = 'hold'):
        """Position, velocity and acceleration ``(q, qd, qdd)`` at time(s) ``t`` (s).

        ``t`` is a scalar (floats come back) or an array of any shape (arrays of
        that shape come back). At ``t0`` and ``tf`` the boundary values; before
        and after, ``outside='hold'`` keeps the end position with zero velocity
        and acceleration, ``outside='extrapolate'`` continues with the boundary
        velocity and acceleration (a second-order Taylor step).

        >>> p = make_profile('linear', 0.0, 2.0, 0.0, 1.0)
        >>> p.sample([0.5, 3.0])
        (array([1., 2.]), array([2., 0.]), array([0., 0.]))
        >>> p.sample(3.0, outside='extrapolate')
        (6.0, 2.0, 0.0)
        """
        if outside not in _OUTSIDE:
            raise ValueError(f'outside must be one of {_OUTSIDE}, got {outside!r}')
        if np.ndim(t) == 0:
            return self._sample_scalar(as_finite_scalar(t, 't'), outside)
        t = as_finite_array(t, 't')
        t0, tf = self.breaks[0], self.breaks[-1]
        tc = np.clip(t, t0, tf)
        i = np.clip(np.searchsorted(self.breaks, tc, side='right') - 1,
                    0, len(self.coeffs) - 1)
        tau = tc - self.breaks[i]
        q = _horner(self.coeffs[i], tau)
        qd = _horner(self._d1[i], tau)
        qdd = _horner(self._d2[i], tau)
        before, after = t < t0, t > tf
        if outside == 'hold':
            qd[before | after] = 0.0
            qdd[before | after] = 0.0
        else:
            for mask, (q_b, v_b, a_b), t_b in ((before, self._start, t0),
                                               (after, self._end, tf)):
                dt = t[mask] - t_b
                q[mask] = q_b + v_b * dt + 0.5 * a_b * dt * dt
                qd[mask] = v_b + a_b * dt
                qdd[mask] = a_b
        return q, qd, qdd

    def _sample_scalar(self, t: float, outside: str) -> tuple[float, float, float]:
        b = self._breaks_list
        if t < b[0] or t > b[-1]:
            q_b, v_b, a_b = self._start if t < b[0] else self._end
            if outside == 'hold':
                return q_b, 0.0, 0.0
            dt = t - (b[0] if t < b[0] else b[-1])
            return q_b + v_b * dt + 0.5 * a_b * dt * dt, v_b + a_b * dt, a_b
        i = min(bisect.bisect_right(b, t) - 1, len(self._rows) - 1)
        tau = t - b[i]
        out = []
        for c in self._rows[i]:
            acc = 0.0
            for ck in reversed(c):
                acc = acc * tau + ck
            out.append(acc)
        return out[0], out[1], out[2]


# --- validation ---------------------------------------------------------------

def _check_times(t0, tf) -> tuple[float, float, float]:
    t0 = as_finite_scalar(t0, 't0')
    tf = as_finite_scalar(tf, 'tf')
    if tf == t0:
        raise ValueError(f'tf must differ from t0 (both {t0:g}): the boundary-value '
                         'system is singular when t0 = tf')
    if tf < t0:
        raise ValueError(f'tf = {tf:g} is before t0 = {t0:g}: tf must be after t0')
    return t0, tf, tf - t0




def quintic_coefficients(q0, qf, v0, vf, a0, af, T):
    """Coefficients ``c[..., 0:6]`` of the quintic q(tau) = sum c_k tau^k, tau in [0, T].

    Solves the six boundary conditions in closed form; arguments broadcast.
    Low-level: no validation (``T`` must be non-zero); :func:`quintic_profile`
    is the checked entry point. A cubic's data give zero ``c4`` and ``c5``.

    >>> quintic_coefficients(0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    array([  0.,   0.,   0.,  10., -15.,   6.])
    """
    q0, qf, v0, vf, a0, af, T = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (q0, qf, v0, vf, a0, af, T)))
    dq = qf - q0
    T2 = T * T
    c3 = (20 * dq - (8 * vf + 12 * v0) * T - (3 * a0 - af) * T2) / (2 * T2 * T)
    c4 = (-30 * dq + (14 * vf + 16 * v0) * T + (3 * a0 - 2 * af) * T2) / (2 * T2 * T2)
    c5 = (12 * dq - 6 * (vf + v0) * T + (af - a0) * T2) / (2 * T2 * T2 * T)
    return np.stack([q0, v0, 0.5 * a0, c3, c4, c5], axis=-1)


# --- the profiles -------------------------------------------------------------

def linear_profile(q0: float, qf: float, t0: float, tf: float) -> Profile:
    """Constant velocity ``(qf - q0) / (tf - t0)`` from q0 at t0 to qf at tf.

    Its acceleration is an impulse at the ends, so no acceleration limit can
    hold; it never leaves ``[q0, qf]``.

    >>> linear_profile(1.0, 3.0, 0.0, 4.0).sample(2.0)
    (2.0, 0.5, 0.0)
    """
    q0, qf = as_finite_scalar(q0, 'q0'), as_finite_scalar(qf, 'qf')
    t0, tf, T = _check_times(t0, tf)
    return Profile('linear', q0, qf, [t0, tf], [[q0, (qf - q0) / T]])


def cubic_profile(q0: float, qf: float, t0: float, tf: float, *,
                  v0: float = 0.0, vf: float = 0.0) -> Profile:
    """Cubic through (t0, q0, v0) and (tf, qf, vf); rad (or m), s, rad/s.

    Rest to rest (the default) its peak velocity is ``1.5 dq / T`` at mid-time
    and its peak acceleration ``6 dq / T^2`` at the ends.

    >>> cubic_profile(0.0, 1.0, 0.0, 1.0).sample(0.5)
    (0.5, 1.5, 0.0)
    """
    q0, qf = as_finite_scalar(q0, 'q0'), as_finite_scalar(qf, 'qf')
    v0, vf = as_finite_scalar(v0, 'v0'), as_finite_scalar(vf, 'vf')
    t0, tf, T = _check_times(t0, tf)
    dq = qf - q0
    c2 = (3 * dq - (2 * v0 + vf) * T) / T**2
    c3 = (-2 * dq + (v0 + vf) * T) / T**3
    return Profile('cubic', q0, qf, [t0, tf], [[q0, v0, c2, c3]], {'v0': v0, 'vf': vf})


def quintic_profile(q0: float, qf: float, t0: float, tf: float, *,
                    v0: float = 0.0, vf: float = 0.0,
                    a0: float = 0.0, af: float = 0.0) -> Profile:
    """Quintic through (t0, q0, v0, a0) and (tf, qf, vf, af).

    Rest to rest its peak velocity is ``15/8 dq / T`` (1.875) and its peak
    acceleration ``10 / sqrt(3) dq / T^2`` (5.7735); jerk is finite.

    >>> quintic_profile(0.0, 1.0, 0.0, 1.0).sample(0.5)
    (0.5, 1.875, 0.0)
    """
    vals = {n: as_finite_scalar(v, n) for n, v in
            (('q0', q0), ('qf', qf), ('v0', v0), ('vf', vf), ('a0', a0), ('af', af))}
    t0, tf, T = _check_times(t0, tf)
    c = quintic_coefficients(vals['q0'], vals['qf'], vals['v0'], vals['vf'],
                             vals['a0'], vals['af'], T)
    params = {k: vals[k] for k in ('v0', 'vf', 'a0', 'af')}
    return Profile('quintic', vals['q0'], vals['qf'], [t0, tf], [c], params)


def _trapezoid(kind: str, q0: float, qf: float, t0: float, tf: float,
               blend_time: float, speed: float, accel: float, params) -> Profile:
    """Rest-to-rest accelerate / cruise / decelerate; ``speed``, ``accel`` >= 0."""
    dq = qf - q0
    if dq == 0.0:
        return Profile(kind, q0, qf, [t0, tf], [[q0]], params)
    sign = math.copysign(1.0, dq)
    v, a, tb = sign * speed, sign * accel, blend_time
    t1, t2 = t0 + tb, tf - tb
    # The deceleration is written from qf back so the end position is exact.
    q2 = qf - 0.5 * v * tb
    accelerate = [q0, 0.0, 0.5 * a]
    decelerate = [q2, v, -0.5 * a]
    if t2 > t1:
        breaks = [t0, t1, t2, tf]
        coeffs = [accelerate, [q0 + 0.5 * v * tb, v], decelerate]
    else:
        # bang-bang: no cruise segment.
        breaks = [t0, t1, tf]
        coeffs = [accelerate, decelerate]
    return Profile(kind, q0, qf, breaks, coeffs, params)


def lspb_profile(q0: float, qf: float, t0: float, tf: float, *,
                 V: float | None = None, acceleration: float | None = None) -> Profile:
    """Linear segment with parabolic blends, rest to rest, given the cruise speed ``V``.

    Spong's form: ``V`` > 0 gives the blend time ``tb = T - |qf - q0| / V`` and
    the blend acceleration ``V / tb``. Feasible only for
    ``|qf - q0| / T < V <= 2 |qf - q0| / T`` (ERRATA; the direction comes from
    ``qf - q0``); at the upper bound ``tb = T / 2`` and it is bang-bang.

    Siciliano's form: the blend ``acceleration`` > 0 instead of ``V`` gives
    ``tb = T/2 - sqrt(T^2 a - 4 |qf - q0|) / (2 sqrt(a))``, feasible for
    ``a >= 4 |qf - q0| / T^2`` (the same upper bound on V). Give exactly one.

    >>> p = lspb_profile(0.0, 1.0, 0.0, 2.0, V=0.75)
    >>> round(p.params['blend_time'], 6), round(p.params['acceleration'], 6)
    (0.666667, 1.125)
    >>> p.sample(1.0)
    (0.5, 0.75, 0.0)
    >>> round(lspb_profile(0.0, 1.0, 0.0, 2.0, acceleration=1.125).params['V'], 12)
    0.75
    """
    q0, qf = as_finite_scalar(q0, 'q0'), as_finite_scalar(qf, 'qf')
    t0, tf, T = _check_times(t0, tf)
    if (V is None) == (acceleration is None):
        raise ValueError('lspb needs exactly one of V (cruise speed) and acceleration (blend)')
    dq = abs(qf - q0)
    # A few ulps of slack, also on qf - q0, let callers pass the bang-bang bound
    # they computed from their own rounding of the distance.
    rel = 4 * np.finfo(float).eps
    dq_slack = rel * max(abs(q0), abs(qf))
    if acceleration is not None:
        a = as_positive_scalar(acceleration, 'acceleration')
        if dq == 0.0:
            raise ValueError('lspb needs qf != q0: a zero move has no blend; use the linear '
                             'profile to hold')
        a_min = 4 * dq / T**2
        if a * (1 + rel) < 4 * (dq - dq_slack) / T**2:
            raise ValueError(f'acceleration = {a:g} is too small for an LSPB: it must be >= '
                             f'4 |qf - q0| / T^2 = {a_min:g} for T = {T:g} (bang-bang at '
                             'equality)')
        # tb = (T - sqrt(T^2 - 4 dq / a)) / 2, written without the cancellation.
        root = math.sqrt(max(T * T - 4 * dq / a, 0.0))
        tb = min(2 * dq / a / (T + root), 0.5 * T)
        V = a * tb
    else:
        V = as_finite_scalar(V, 'V')
        if V <= 0:
            raise ValueError('V is a speed and must be > 0 (the direction comes from qf - q0), '
                             f'got {V:g}')
        if dq == 0.0:
            raise ValueError('lspb needs qf != q0: for a zero move the feasible interval of V, '
                             '(0, 0], is empty; use the linear profile to hold')
        lo, hi = dq / T, 2 * dq / T
        interval = f'(|qf - q0|/T, 2 |qf - q0|/T] = ({lo:g}, {hi:g}] for T = {T:g}'
        if V <= lo:
            raise ValueError(f'V = {V:g} is too small for an LSPB: it must lie in {interval}; '
                             'at that speed even a linear segment without blends cannot '
                             'cover the distance')
        if V > 2 * (dq + dq_slack) / T * (1 + rel):
            raise ValueError(f'V = {V:g} is too large for an LSPB: it must lie in {interval}; '
                             'no blend fits (the upper bound is bang-bang)')
        tb = min(T - dq / V, 0.5 * T)
        a = V / tb
    params = {'V': V, 'blend_time': tb, 'acceleration': a}
    return _trapezoid('lspb', q0, qf, t0, tf, tb, V, a, params)


def min_time_profile(q0: float, qf: float, t0: float = 0.0, *,
                     v_max: float, a_max: float) -> Profile:
    """Fastest rest-to-rest motion under ``|qd| <= v_max`` and ``|qdd| <= a_max``.

    Bang-bang in acceleration: a trapezoid of duration
    ``|dq| / v_max + v_max / a_max`` when ``|dq| >= v_max^2 / a_max``, else a
    triangle of duration ``2 sqrt(|dq| / a_max)`` that peaks below ``v_max``.
    ``tf`` is the result. ``q0 = qf`` raises (its duration would be zero).

    >>> p = min_time_profile(0.0, 2.0, v_max=1.0, a_max=2.0)
    >>> p.tf, p.params['blend_time']
    (2.5, 0.5)
    >>> min_time_profile(0.0, 0.5, v_max=1.0, a_max=2.0).tf
    1.0
    """
    q0, qf = as_finite_scalar(q0, 'q0'), as_finite_scalar(qf, 'qf')
    t0 = as_finite_scalar(t0, 't0')
    v_max, a_max = as_positive_scalar(v_max, 'v_max'), as_positive_scalar(a_max, 'a_max')
    dq = abs(qf - q0)
    if dq == 0.0:
        raise ValueError('min_time needs qf != q0: a zero move takes zero time, and '
                         't0 = tf is rejected')
    if dq >= v_max * v_max / a_max:
        tb, speed = v_max / a_max, v_max
        T = dq / v_max + tb
    else:
        tb = math.sqrt(dq / a_max)
        speed, T = a_max * tb, 2 * tb
    params = {'v_max': v_max, 'a_max': a_max, 'V': speed, 'blend_time': tb,
              'acceleration': a_max}
    return _trapezoid('min_time', q0, qf, t0, t0 + T, tb, speed, a_max, params)


_FACTORIES: dict[str, Callable[..., Profile]] = {
    'linear': linear_profile,
    'cubic': cubic_profile,
    'quintic': quintic_profile,
    'lspb': lspb_profile,
}


def make_profile(profile: str, q0: float, qf: float, t0: float = 0.0,
                 tf: float | None = None, **kw) -> Profile:
    """Build a profile by name: one of :data:`PROFILES`.

    ``kw`` are the profile's own keywords: ``v0, vf`` (cubic), ``v0, vf, a0,
    af`` (quintic), ``V`` or ``acceleration`` (lspb), ``v_max, a_max``
    (min_time). ``tf`` is required, except for ``'min_time'``, which computes
    it (pass ``tf=None``).

    >>> make_profile('quintic', 0.0, 1.0, 0.0, 2.0, vf=0.1)
    Profile('quintic', q0=0, qf=1, t0=0, tf=2)
    >>> make_profile('septic', 0.0, 1.0, 0.0, 1.0)
    Traceback (most recent call last):
    ...
    ValueError: unknown profile 'septic'; known profiles: linear, cubic, quintic, lspb, min_time
    """
    if profile == 'min_time':
        if tf is not None:
            raise ValueError(f'min_time computes its own tf from v_max and a_max; pass '
                             f'tf=None (got tf={tf!r})')
        return min_time_profile(q0, qf, t0, **kw)
    if profile not in _FACTORIES:
        raise ValueError(f'unknown profile {profile!r}; known profiles: {", ".join(PROFILES)}')
    if tf is None:
        raise ValueError(f'{profile} needs tf (only min_time computes its own)')
    return _FACTORIES[profile](q0, qf, t0, tf, **kw)


# --- extrema and normalised time scaling -------------------------------------

def position_range(profile: Profile) -> tuple[float, float]:
    """``(q_min, q_max)`` reached on ``[t0, tf]``, from the velocity polynomial's roots.

    Candidates are the segment ends and the real parts of the roots of each
    segment's velocity (clipped into the segment): every candidate is a point
    of the motion, so the result never overstates the range.

    >>> lo, hi = position_range(cubic_profile(0.0, 1.0, 0.0, 1.0, v0=4.0))
    >>> lo, round(hi, 6)  # q = 28/27 at t = 2/3, where qd = 2 (3 t - 2) (t - 1) = 0
    (0.0, 1.037037)
    """
    lo, hi = math.inf, -math.inf
    for b0, b1, c, d in zip(profile.breaks[:-1], profile.breaks[1:],
                            profile.coeffs, profile._d1):
        L = b1 - b0
        candidates = [0.0, L]
        nz = np.flatnonzero(d)
        if len(nz) > 1:
            roots = np.roots(d[:nz[-1] + 1][::-1])
            candidates.extend(np.clip(roots.real, 0.0, L))
        q = _horner(c, np.asarray(candidates))
        lo, hi = min(lo, float(q.min())), max(hi, float(q.max()))
    return lo, hi


def overshoot(profile: Profile, *, tol: float | None = None) -> bool:
    """True if the profile leaves ``[min(q0, qf), max(q0, qf)]`` by more than ``tol``.

    ``tol`` defaults to ``1e-10 max(1, |q0|, |qf|)``, above rounding.

    >>> overshoot(cubic_profile(0.0, 1.0, 0.0, 1.0))
    False
    >>> overshoot(cubic_profile(0.0, 1.0, 0.0, 1.0, v0=4.0))
    True
    """
    if tol is None:
        tol = 1e-10 * max(1.0, abs(profile.q0), abs(profile.qf))
    lo, hi = position_range(profile)
    return (lo < min(profile.q0, profile.qf) - tol) or (hi > max(profile.q0, profile.qf) + tol)


def time_scaling(profile: str | Profile, T: float | None = None, **kw) -> Profile:
    """Normalised time scaling ``s(t)``: a profile from s = 0 at t = 0 to s = 1.

    ``profile`` is a name (then ``T`` is the duration and ``kw`` are in units
    of s: ``V`` in 1/s for lspb; ``v_max``, ``a_max`` in 1/s, 1/s^2 with
    ``T=None`` for min_time) or an existing :class:`Profile`, which is
    normalised as ``(q - q0) / (qf - q0)`` on its own times (``T`` must then
    be ``None``). Call the result: ``s, sdot, sddot = s_of_t(t)``.

    >>> s = time_scaling('quintic', 2.0)
    >>> s(1.0)
    (0.5, 0.9375, 0.0)
    >>> time_scaling(linear_profile(1.0, 3.0, 0.0, 4.0))(2.0)
    (0.5, 0.25, 0.0)
    """
    if isinstance(profile, Profile):
        if T is not None or kw:
            raise ValueError('a Profile brings its own times: pass T=None and no keywords')
        dq = profile.qf - profile.q0
        if dq == 0.0:
            raise ValueError('cannot normalise a profile with qf = q0 (s = (q - q0)/(qf - q0))')
        coeffs = profile.coeffs / dq
        coeffs[:, 0] -= profile.q0 / dq
        return Profile(profile.kind, 0.0, 1.0, profile.breaks, coeffs, profile.params)
    if profile == 'min_time':
        if T is not None:
            raise ValueError('min_time computes its own duration; pass T=None')
        return make_profile(profile, 0.0, 1.0, 0.0, **kw)
    if T is None:
        raise ValueError(f'time_scaling({profile!r}) needs the duration T')
    return make_profile(profile, 0.0, 1.0, 0.0, T, **kw)
