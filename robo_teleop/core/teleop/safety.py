"""What stands between a command and the arm: limits, boxes, watchdogs.

Every slave command passes these before it is sent: the Cartesian target is
kept in a workspace box, the joint target inside the joint limits less a
margin, each joint's step bounded by its velocity limit over the measured dt,
and motion slowed, then stopped, as the Jacobian's condition number grows
(MoveIt Servo's defaults: slow from 17, stop at 30, 0.1 rad from limits).
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = ['Watchdog', 'WorkspaceBox', 'clamp_to_limits_with_margin', 'limit_joint_step',
           'singularity_speed_scale', 'trajectory_points_reason']


class WorkspaceBox:
    """An axis-aligned box (m) the slave tool's target must stay in.

    >>> box = WorkspaceBox([-1, -1, 0], [1, 1, 1])
    >>> box.clamp(np.array([1.5, 0.0, 0.5]))
    (array([1. , 0. , 0.5]), True)
    """

    def __init__(self, lower, upper) -> None:
        self.lower = as_finite_array(lower, 'lower', (3,))
        self.upper = as_finite_array(upper, 'upper', (3,))
        if np.any(self.lower >= self.upper):
            raise ValueError(f'workspace box: lower {self.lower} must be < upper {self.upper}')
        self._bounds = tuple(zip(self.lower.tolist(), self.upper.tolist()))

    def contains(self, p) -> bool:
        p = np.asarray(p, dtype=float)
        return bool(np.all(p >= self.lower) and np.all(p <= self.upper))

    def clamp(self, p) -> tuple[np.ndarray, bool]:
        """(p clipped into the box, whether it had to be)."""
        p = np.asarray(p, dtype=float)
        if p.shape == (3,):
            # The controller's case, a target inside the box, on three floats: the
            # array calls cost its 1 kHz cycle more than the comparisons do.
            (x, y, z), ((x0, x1), (y0, y1), (z0, z1)) = p.tolist(), self._bounds
            if x0 <= x <= x1 and y0 <= y <= y1 and z0 <= z <= z1:
                return p.copy(), False
        clipped = np.minimum(np.maximum(p, self.lower), self.upper)   # cheaper than np.clip
        return clipped, bool((clipped != p).any())


def clamp_to_limits_with_margin(q, lower, upper, margin: float) -> tuple[np.ndarray, bool]:
    """(q clipped to [lower + margin, upper - margin] (rad), whether it had to be).

    >>> clamp_to_limits_with_margin(np.array([0.0, 3.0]), np.array([-1, -3.0]),
    ...                             np.array([1, 3.0]), 0.1)
    (array([0. , 2.9]), True)
    """
    q = np.asarray(q, dtype=float)
    clipped = np.clip(q, np.asarray(lower) + margin, np.asarray(upper) - margin)
    return clipped, bool(np.any(clipped != q))


def limit_joint_step(q_des, q_prev, *, v_max, dt: float) -> tuple[np.ndarray, bool]:
    """(q_des moved no further than v_max dt from q_prev, per joint; whether it was limited).

    ``v_max`` (n,) rad/s, ``dt`` the measured cycle time in s.

    >>> limit_joint_step(np.array([0.5, 0.0]), np.zeros(2), v_max=np.array([1.0, 1.0]),
    ...                  dt=0.001)
    (array([0.001, 0.   ]), True)
    """
    dt = as_finite_scalar(dt, 'dt')
    if dt < 0:
        raise ValueError(f'dt must be >= 0, got {dt}')
    q_prev = np.asarray(q_prev, dtype=float)
    step = np.asarray(v_max, dtype=float) * dt
    delta = np.clip(np.asarray(q_des, dtype=float) - q_prev, -step, step)
    limited = q_prev + delta
    return limited, bool(np.any(limited != q_des))


def singularity_speed_scale(condition: float, *, slow_at: float, stop_at: float) -> float:
    """1 below ``slow_at``, falling linearly to 0 at ``stop_at`` (Jacobian condition number).

    >>> singularity_speed_scale(10.0, slow_at=17.0, stop_at=30.0)
    1.0
    >>> singularity_speed_scale(23.5, slow_at=17.0, stop_at=30.0)
    0.5
    """
    if not slow_at < stop_at:
        raise ValueError(f'slow_at {slow_at} must be < stop_at {stop_at}')
    if not math.isfinite(condition):
        return 0.0
    # scalar math: the controller calls this every cycle, and np.clip on a float is dearer
    return min(max((stop_at - condition) / (stop_at - slow_at), 0.0), 1.0)


def trajectory_points_reason(positions, velocities=None, *, lower, upper, v_max=None,
                             names=None) -> str:
    """Why a trajectory's points are refused ('' when they are not): every point's
    positions (K, n) rad within [lower, upper], and, given, every point's velocities
    (K, n) rad/s within +-v_max; the first offending point and joint are named.

    Every point, not only the end: a path out of the limits between its ends would
    otherwise be followed to the limit and along it.

    >>> lower, upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    >>> trajectory_points_reason([[0, 0], [1.5, 0], [0, 0.5]], lower=lower, upper=upper)
    'trajectory point 1: joint 1 at 1.5 rad is outside its limits [-1, 1]'
    >>> trajectory_points_reason([[0, 0], [0.5, 0]], [[0, 0], [0, -3]], lower=lower,
    ...                          upper=upper, v_max=np.array([2.0, 2.0]))
    'trajectory point 1: joint 2 at -3 rad/s is over its velocity limit 2'
    """
    pos = np.asarray(positions, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)

    def joint(j: int) -> str:
        return str(names[j]) if names is not None else str(j + 1)

    bad = (pos < lower) | (pos > upper) | ~np.isfinite(pos)
    if bad.any():
        k, j = (int(i) for i in np.argwhere(bad)[0])
        return (f'trajectory point {k}: joint {joint(j)} at {pos[k, j]:.4g} rad is outside '
                f'its limits [{lower[j]:.4g}, {upper[j]:.4g}]')
    if velocities is not None and v_max is not None:
        vel = np.asarray(velocities, dtype=float)
        v_max = np.asarray(v_max, dtype=float)
        bad = (np.abs(vel) > v_max) | ~np.isfinite(vel)
        if bad.any():
            k, j = (int(i) for i in np.argwhere(bad)[0])
            return (f'trajectory point {k}: joint {joint(j)} at {vel[k, j]:.4g} rad/s is over '
                    f'its velocity limit {v_max[j]:.4g}')
    return ''


class Watchdog:
    """Says an input stream is stale when it has been silent longer than ``timeout`` s.

    >>> w = Watchdog(0.05)
    >>> w.stale(now=1.0)        # never fed: stale
    True
    >>> w.feed(now=1.0); w.stale(now=1.04), w.stale(now=1.06)
    (False, True)
    """

    def __init__(self, timeout: float) -> None:
        self.timeout = as_finite_scalar(timeout, 'timeout')
        if self.timeout <= 0:
            raise ValueError(f'timeout must be > 0, got {self.timeout}')
        self.last: float | None = None

    def feed(self, now: float) -> None:
        self.last = now

    def age(self, now: float) -> float:
        return float('inf') if self.last is None else now - self.last

    def stale(self, now: float) -> bool:
        return self.age(now) > self.timeout
