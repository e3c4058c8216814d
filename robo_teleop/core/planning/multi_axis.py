"""Multi-joint trajectories: synchronised profiles, via-point splines, fixed-rate points.

A :class:`JointSpaceTrajectory` is knot times ``times`` (K,) and, between
consecutive knots, one quintic per joint in local time (``coefficients``
(K-1, n, 6)); its ``positions``, ``velocities`` and ``accelerations`` (K, n)
are the values at the knots. Quintics hold every profile of
:mod:`robo_teleop.core.planning.profiles` and every cubic spline exactly, and they are
what a ROS joint_trajectory_controller fits between points that carry
positions, velocities and accelerations.

Built from:

- :func:`synchronized_profiles`: rest-to-rest, every joint as fast as its own
  limits allow, then all stretched to the slowest so they arrive together;
- :func:`via_point_spline`: a cubic spline through waypoints (C2), natural or
  clamped at each end, solved with a tridiagonal (Thomas) system;
- :func:`profiles_to_trajectory` and :func:`knots_to_trajectory`.

Sample it with :func:`sample_trajectory`; :func:`to_points` resamples at a
fixed rate for a trajectory_msgs/JointTrajectory.

Minimum durations (:func:`min_duration`), rest to rest over ``dq`` with
``|qd| <= v_max`` and ``|qdd| <= a_max``:

- linear: ``T = |dq| / v_max`` (its acceleration is an impulse at the ends:
  ``a_max`` cannot apply);
- cubic: peak velocity ``1.5 dq / T``, peak acceleration ``6 dq / T^2``, so
  ``T = max(1.5 |dq| / v_max, sqrt(6 |dq| / a_max))``;
- quintic: peak velocity ``15/8 dq / T`` (1.875), peak acceleration
  ``10/sqrt(3) dq / T^2`` (5.7735), so
  ``T = max(1.875 |dq| / v_max, sqrt(5.7735 |dq| / a_max))``;
- lspb and min_time: the trapezoid, ``T = |dq| / v_max + v_max / a_max`` when
  ``|dq| >= v_max^2 / a_max``, else the triangle ``T = 2 sqrt(|dq| / a_max)``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar
from robo_teleop.core.planning.profiles import (
    PROFILES,
    Profile,
    linear_profile,
    lspb_profile,
    make_profile,
    quintic_coefficients,
)

__all__ = [
    'CUBIC_PEAK_ACCELERATION',
    'CUBIC_PEAK_VELOCITY',
    'QUINTIC_PEAK_ACCELERATION',
    'QUINTIC_PEAK_VELOCITY',
    'JointSpaceTrajectory',
    'TrajectoryPoints',
    'knots_to_trajectory',
    'min_duration',
    'profiles_to_trajectory',
    'sample_trajectory',
    'synchronized_profiles',
    'to_points',
    'via_point_spline',
]

# Peaks of the rest-to-rest polynomials as multiples of dq / T and dq / T^2:
# cubic 3 s^2 - 2 s^3 and quintic 10 s^3 - 15 s^4 + 6 s^5 in s = t / T.
CUBIC_PEAK_VELOCITY = 1.5
CUBIC_PEAK_ACCELERATION = 6.0
QUINTIC_PEAK_VELOCITY = 15.0 / 8.0
QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)

_N_COEFFS = 6


def _derivative(c: np.ndarray) -> np.ndarray:
    out = np.zeros_like(c)
    out[..., :-1] = c[..., 1:] * np.arange(1, c.shape[-1])
    return out


def _horner(c: np.ndarray, tau: np.ndarray) -> np.ndarray:
    out = c[..., -1]
    for k in range(c.shape[-1] - 2, -1, -1):
        out = out * tau + c[..., k]
    return out


@dataclass(frozen=True, eq=False)
class JointSpaceTrajectory:
    """Piecewise-quintic joint trajectory through knots.

    ``times`` (K,) strictly increasing, s; ``coefficients`` (K-1, n, 6): joint
    ``j`` on ``[times[i], times[i+1]]`` is ``sum_k coefficients[i, j, k] (t -
    times[i])**k``. ``profiles`` keeps the single-axis profiles it came from,
    if any. Knot values (K, n): ``positions``, ``velocities``,
    ``accelerations``; where the acceleration jumps at a knot (LSPB blends)
    the value starting the next interval is given (the last knot: the end).
    Build it with the module's functions, which validate their input.

    >>> traj = via_point_spline([0.0, 1.0, 2.0], [[0.0], [1.0], [0.0]])
    >>> traj.n_joints, traj.duration, traj.positions[:, 0].tolist()
    (1, 2.0, [0.0, 1.0, 0.0])
    """

    times: np.ndarray
    coefficients: np.ndarray
    profiles: tuple[Profile, ...] | None = None

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=float)
        c = np.array(self.coefficients, dtype=float)
        if times.ndim != 1 or len(times) < 2 or c.shape[0] != len(times) - 1 \
                or c.ndim != 3 or c.shape[2] != _N_COEFFS:
            raise ValueError(f'need times (K,) with K >= 2 and coefficients (K-1, n, 6); '
                             f'got {times.shape} and {c.shape}')
        d1, d2 = _derivative(c), _derivative(_derivative(c))
        h = np.diff(times)[:, None]
        knots = []
        for poly in (c, d1, d2):
            end = _horner(poly[-1], h[-1])
            knots.append(np.vstack([poly[:, :, 0], end]))
        for a in (times, c, d1, d2, *knots):
            a.setflags(write=False)
        set_ = object.__setattr__
        set_(self, 'times', times)
        set_(self, 'coefficients', c)
        set_(self, '_d1', d1)
        set_(self, '_d2', d2)
        set_(self, 'positions', knots[0])
        set_(self, 'velocities', knots[1])
        set_(self, 'accelerations', knots[2])
        if self.profiles is not None:
            set_(self, 'profiles', tuple(self.profiles))

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.coefficients.shape[1]

    @property
    def t0(self) -> float:
        """Start time, s."""
        return float(self.times[0])

    @property
    def tf(self) -> float:
        """End time, s."""
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        """``tf - t0``, s."""
        return float(self.times[-1] - self.times[0])

    def __repr__(self) -> str:
        return (f'JointSpaceTrajectory(n_joints={self.n_joints}, knots={len(self.times)}, '
                f't0={self.t0:g}, tf={self.tf:g})')

    def sample(self, t):
        """Same as :func:`sample_trajectory`."""
        return sample_trajectory(self, t)


@dataclass(frozen=True, eq=False)
class TrajectoryPoints:
    """Samples for a trajectory_msgs/JointTrajectory: one row per point.

    ``time_from_start`` (M,) s, from 0; ``positions``, ``velocities``,
    ``accelerations`` (M, n) in rad, rad/s, rad/s^2.
    """

    time_from_start: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


# --- single-axis durations and synchronisation ---------------------------------

def _limit(value, name: str, n: int | None) -> np.ndarray:
    arr = as_finite_array(value, name)
    if arr.ndim > 1 or (arr.ndim == 1 and n is not None and len(arr) != n):
        raise ValueError(f'{name} must be a scalar or have shape ({n},), got {arr.shape}')
    if np.any(arr <= 0):
        raise ValueError(f'{name} must be > 0, got {arr}')
    return arr


def min_duration(profile: str, dq, v_max, a_max=None):
    """Shortest rest-to-rest duration (s) of ``profile`` over ``dq`` within the limits.

    ``dq`` (rad), ``v_max`` (rad/s), ``a_max`` (rad/s^2) are scalars or
    arrays that broadcast; the result has their broadcast shape (a float for
    scalars). The formulas are in the module docstring. ``a_max`` is not used
    by ``'linear'`` and is required by the others. A zero move takes 0 s.

    >>> min_duration('cubic', 1.0, v_max=1.0, a_max=24.0)
    1.5
    >>> min_duration('quintic', [1.0, 0.0], v_max=10.0, a_max=10.0 / math.sqrt(3.0))
    array([1., 0.])
    >>> min_duration('min_time', 2.0, 1.0, 2.0)
    2.5
    """
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; known profiles: {", ".join(PROFILES)}')
    d = np.abs(as_finite_array(dq, 'dq'))
    v = _limit(v_max, 'v_max', None)
    if profile == 'linear':
        T = d / v
    else:
        if a_max is None:
            raise ValueError(f'{profile} needs a_max')
        a = _limit(a_max, 'a_max', None)
        if profile == 'cubic':
            T = np.maximum(CUBIC_PEAK_VELOCITY * d / v, np.sqrt(CUBIC_PEAK_ACCELERATION * d / a))
        elif profile == 'quintic':
            T = np.maximum(QUINTIC_PEAK_VELOCITY * d / v,
                           np.sqrt(QUINTIC_PEAK_ACCELERATION * d / a))
        else:
            v, a, d = np.broadcast_arrays(v, a, d)
            T = np.where(d >= v * v / a, d / v + v / a, 2 * np.sqrt(d / a))
    return float(T) if np.ndim(T) == 0 else T


def synchronized_profiles(q0, qf, *, profile: str = 'quintic', v_max, a_max=None,
                          t0: float = 0.0) -> JointSpaceTrajectory:
    """Rest-to-rest motion of n joints that start at ``t0`` and arrive together.

    Each joint's :func:`min_duration` under its own ``v_max``, ``a_max``
    (scalars or (n,)) is computed; every joint then takes the slowest one's
    duration ``T``, which only lowers its peaks. For linear, cubic and quintic
    that is one shared time scaling, so the joint-space path is a straight
    line. For ``'lspb'`` and ``'min_time'`` each joint keeps its blend
    acceleration at ``a_max`` and cruises slower (Siciliano's LSPB of given
    duration and acceleration); the slowest joint's is its minimum-time
    trapezoid. A joint that does not move holds (a constant linear profile).

    >>> traj = synchronized_profiles([0.0, 0.0], [1.0, 2.0], v_max=[1.875, 1.875],
    ...                              a_max=[100.0, 100.0])
    >>> traj.duration, [p.kind for p in traj.profiles]
    (2.0, ['quintic', 'quintic'])
    >>> traj.positions[-1].tolist()
    [1.0, 2.0]
    """
    q0 = as_finite_array(q0, 'q0', (None,))
    n = len(q0)
    qf = as_finite_array(qf, 'qf', (n,))
    t0 = as_finite_scalar(t0, 't0')
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; known profiles: {", ".join(PROFILES)}')
    v = np.broadcast_to(_limit(v_max, 'v_max', n), (n,))
    if profile != 'linear' and a_max is None:
        raise ValueError(f'{profile} needs a_max')
    a = None if a_max is None else np.broadcast_to(_limit(a_max, 'a_max', n), (n,))
    durations = np.atleast_1d(min_duration(profile, qf - q0, v, a))
    T = float(durations.max())
    if T == 0.0:
        raise ValueError('q0 equals qf on every joint: nothing to move (t0 = tf is rejected)')
    tf = t0 + T
    # Rounding in t0 + T must not shorten the motion below what the limits need.
    while tf - t0 < T:
        tf = math.nextafter(tf, math.inf)
    profiles = []
    for j in range(n):
        if q0[j] == qf[j]:
            profiles.append(linear_profile(q0[j], qf[j], t0, tf))
        elif profile in ('lspb', 'min_time'):
            profiles.append(lspb_profile(q0[j], qf[j], t0, tf, acceleration=a[j]))
        else:
            profiles.append(make_profile(profile, q0[j], qf[j], t0, tf))
    return profiles_to_trajectory(profiles)


# --- building trajectories -----------------------------------------------------

def _shift(c: np.ndarray, delta: float) -> np.ndarray:
    """Coefficients of p(tau + delta) from those of p(tau) (Taylor at delta)."""
    out = np.empty_like(c)
    for m in range(len(c)):
        out[m] = sum(math.comb(k, m) * c[k] * delta ** (k - m) for k in range(m, len(c)))
    return out


def profiles_to_trajectory(profiles: Sequence[Profile]) -> JointSpaceTrajectory:
    """One :class:`JointSpaceTrajectory` from n profiles over the same ``[t0, tf]``.

    The knots are every profile's breaks, so each interval is one polynomial
    per joint and the result samples exactly like the profiles.

    >>> from robo_teleop.core.planning.profiles import lspb_profile, cubic_profile
    >>> traj = profiles_to_trajectory([lspb_profile(0.0, 1.0, 0.0, 2.0, V=0.75),
    ...                                cubic_profile(0.0, -1.0, 0.0, 2.0)])
    >>> [round(float(t), 6) for t in traj.times]
    [0.0, 0.666667, 1.333333, 2.0]
    """
    profiles = tuple(profiles)
    if not profiles or not all(isinstance(p, Profile) for p in profiles):
        raise ValueError('profiles must be a non-empty sequence of Profile')
    t0, tf = profiles[0].t0, profiles[0].tf
    tol = 1e-12 * max(1.0, abs(t0), abs(tf))
    for j, p in enumerate(profiles):
        if abs(p.t0 - t0) > tol or abs(p.tf - tf) > tol:
            raise ValueError(f'profiles[{j}] runs over [{p.t0:g}, {p.tf:g}], not [{t0:g}, '
                             f'{tf:g}] like profiles[0]: all must share t0 and tf')
    breaks = np.unique(np.concatenate([p.breaks[1:-1] for p in profiles] + [[t0, tf]]))
    # Breaks of different joints that agree to rounding are one knot.
    knots = [breaks[0]]
    for b in breaks[1:]:
        if b - knots[-1] > 1e-9 * (tf - t0):
            knots.append(b)
    knots[-1] = tf
    knots = np.array(knots)
    c = np.empty((len(knots) - 1, len(profiles), _N_COEFFS))
    for i, (k0, k1) in enumerate(zip(knots[:-1], knots[1:])):
        mid = 0.5 * (k0 + k1)
        for j, p in enumerate(profiles):
            seg = min(int(np.searchsorted(p.breaks, mid, side='right')) - 1, len(p.coeffs) - 1)
            c[i, j] = _shift(p.coeffs[seg], k0 - p.breaks[seg])
    return JointSpaceTrajectory(knots, c, profiles)


def _check_times(times) -> np.ndarray:
    times = as_finite_array(times, 'times', (None,))
    if len(times) < 2:
        raise ValueError(f'times needs at least 2 knots, got {len(times)}')
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise ValueError(f'times must be strictly increasing: times[{i}] = {times[i]:g} '
                         f'<= times[{i - 1}] = {times[i - 1]:g}')
    return times


def knots_to_trajectory(times, positions, velocities, accelerations) -> JointSpaceTrajectory:
    """Quintic Hermite interpolation of knot data, as joint_trajectory_controller does.

    ``times`` (K,) strictly increasing, s; ``positions``, ``velocities``,
    ``accelerations`` (K, n).

    >>> traj = knots_to_trajectory([0.0, 1.0], [[0.0], [1.0]], [[0.0], [0.0]], [[0.0], [0.0]])
    >>> traj.sample(0.5)[1].tolist()
    [1.875]
    """
    times = _check_times(times)
    K = len(times)
    p = as_finite_array(positions, 'positions', (K, None))
    n = p.shape[1]
    v = as_finite_array(velocities, 'velocities', (K, n))
    a = as_finite_array(accelerations, 'accelerations', (K, n))
    h = np.diff(times)[:, None]
    c = quintic_coefficients(p[:-1], p[1:], v[:-1], v[1:], a[:-1], a[1:], h)
    return JointSpaceTrajectory(times, c)


def _solve_tridiagonal(sub: np.ndarray, diag: np.ndarray, sup: np.ndarray,
                       rhs: np.ndarray) -> np.ndarray:
    """Thomas algorithm: ``sub[i] x[i-1] + diag[i] x[i] + sup[i] x[i+1] = rhs[i]``.

    ``rhs`` (K, n) solves n systems at once; the spline's matrix is diagonally
    dominant, so no pivoting is needed.
    """
    K = len(diag)
    c, d = np.empty(K), np.empty_like(rhs)
    c[0], d[0] = sup[0] / diag[0], rhs[0] / diag[0]
    for i in range(1, K):
        m = diag[i] - sub[i] * c[i - 1]
        c[i] = sup[i] / m if i < K - 1 else 0.0
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / m
    x = np.empty_like(rhs)
    x[-1] = d[-1]
    for i in range(K - 2, -1, -1):
        x[i] = d[i] - c[i] * x[i + 1]
    return x


def via_point_spline(times, waypoints, *, v0=None, vf=None) -> JointSpaceTrajectory:
    """Cubic spline through ``waypoints`` (K, n) at ``times`` (K,), C2 at every knot.

    Each end is natural (zero acceleration) when its velocity is ``None``, or
    clamped to ``v0`` / ``vf`` (scalar or (n,), rad/s). The knot
    accelerations M solve, for every interior knot i with ``h_i = t_{i+1} -
    t_i``::

        h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1}
            = 6 ((q_{i+1} - q_i) / h_i - (q_i - q_{i-1}) / h_{i-1})

    with ``2 h_0 M_0 + h_0 M_1 = 6 ((q_1 - q_0) / h_0 - v0)`` for a clamped
    start (and its mirror at the end).

    >>> traj = via_point_spline([0.0, 1.0, 3.0], [[0.0], [2.0], [0.0]], v0=0.0, vf=0.0)
    >>> traj.velocities[:, 0].tolist()
    [0.0, 1.5, 0.0]
    """
    times = _check_times(times)
    K = len(times)
    q = as_finite_array(waypoints, 'waypoints', (K, None))
    n = q.shape[1]
    ends = {}
    for name, value in (('v0', v0), ('vf', vf)):
        if value is not None:
            arr = as_finite_array(value, name)
            if arr.ndim > 1 or (arr.ndim == 1 and len(arr) != n):
                raise ValueError(f'{name} must be a scalar or have shape ({n},), got {arr.shape}')
            ends[name] = np.broadcast_to(arr, (n,))
    h = np.diff(times)
    slope = np.diff(q, axis=0) / h[:, None]
    sub, diag, sup = np.zeros(K), np.ones(K), np.zeros(K)
    rhs = np.zeros((K, n))
    sub[1:-1], diag[1:-1], sup[1:-1] = h[:-1], 2 * (h[:-1] + h[1:]), h[1:]
    rhs[1:-1] = 6 * (slope[1:] - slope[:-1])
    if 'v0' in ends:
        diag[0], sup[0] = 2 * h[0], h[0]
        rhs[0] = 6 * (slope[0] - ends['v0'])
    if 'vf' in ends:
        sub[-1], diag[-1] = h[-1], 2 * h[-1]
        rhs[-1] = 6 * (ends['vf'] - slope[-1])
    M = _solve_tridiagonal(sub, diag, sup, rhs)
    c = np.zeros((K - 1, n, _N_COEFFS))
    hh = h[:, None]
    c[:, :, 0] = q[:-1]
    c[:, :, 1] = slope - hh * (2 * M[:-1] + M[1:]) / 6
    c[:, :, 2] = M[:-1] / 2
    c[:, :, 3] = (M[1:] - M[:-1]) / (6 * hh)
    return JointSpaceTrajectory(times, c)


# --- sampling ------------------------------------------------------------------

def sample_trajectory(traj: JointSpaceTrajectory, t):
    """``(q, qd, qdd)`` at time(s) ``t`` (s): each of shape ``np.shape(t) + (n,)``.

    Before ``t0`` and after ``tf`` the trajectory holds its end positions with
    zero velocity and acceleration.

    >>> traj = synchronized_profiles([0.0], [1.0], profile='cubic', v_max=1.5, a_max=6.0)
    >>> q, qd, qdd = sample_trajectory(traj, [0.5, 2.0])
    >>> q[:, 0].tolist(), qd[:, 0].tolist()
    ([0.5, 1.0], [1.5, 0.0])
    """
    t = as_finite_array(t, 't')
    flat = t.reshape(-1)
    times = traj.times
    tc = np.clip(flat, times[0], times[-1])
    i = np.clip(np.searchsorted(times, tc, side='right') - 1, 0, len(times) - 2)
    tau = (tc - times[i])[:, None]
    q = _horner(traj.coefficients[i], tau)
    qd = _horner(traj._d1[i], tau)
    qdd = _horner(traj._d2[i], tau)
    outside = (flat < times[0]) | (flat > times[-1])
    qd[outside] = 0.0
    qdd[outside] = 0.0
    shape = t.shape + (traj.n_joints,)
    return q.reshape(shape), qd.reshape(shape), qdd.reshape(shape)


def to_points(traj: JointSpaceTrajectory, rate_hz: float) -> TrajectoryPoints:
    """Samples every ``1 / rate_hz`` s from ``t0``, and always the end point at ``tf``.

    >>> traj = synchronized_profiles([0.0], [1.0], profile='cubic', v_max=1.5, a_max=6.0)
    >>> pts = to_points(traj, 4.0)
    >>> pts.time_from_start.tolist(), pts.positions[:, 0].tolist()
    ([0.0, 0.25, 0.5, 0.75, 1.0], [0.0, 0.15625, 0.5, 0.84375, 1.0])
    """
    rate_hz = as_finite_scalar(rate_hz, 'rate_hz')
    if rate_hz <= 0:
        raise ValueError(f'rate_hz must be > 0, got {rate_hz:g}')
    D = traj.duration
    steps = int(math.floor(D * rate_hz * (1 + 1e-12)))
    tfs = np.minimum(np.arange(steps + 1) / rate_hz, D)
    if D - tfs[-1] > 1e-9 / rate_hz:
        tfs = np.append(tfs, D)
    tfs[-1] = D
    q, qd, qdd = sample_trajectory(traj, traj.t0 + tfs)
    return TrajectoryPoints(tfs, q, qd, qdd)
