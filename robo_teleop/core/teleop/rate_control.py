"""Rate control: the master's displacement commands the slave's velocity.

    v_s,des = gamma (x_m - delta)   if x_m >  delta
              gamma (x_m + delta)   if x_m < -delta       (ERRATA: -delta)
              0                     otherwise
    F_m = -k x_m                    (a centering spring pushes the hand back)

per axis, with x_m measured from the rate-control centre. Used when the
slave's workspace is much larger than the master's.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = ['centering_force', 'deadband', 'rate_command']


def deadband(x, delta: float) -> np.ndarray:
    """Shrink ``x`` (any shape) towards 0 by ``delta`` >= 0; zero inside [-delta, delta].

    >>> deadband(np.array([0.004, -0.004, 0.015, -0.02]), 0.005)
    array([ 0.   ,  0.   ,  0.01 , -0.015])
    """
    delta = as_finite_scalar(delta, 'delta')
    if delta < 0:
        raise ValueError(f'delta must be >= 0, got {delta}')
    x = as_finite_array(x, 'x')
    return np.where(np.abs(x) > delta, x - np.sign(x) * delta, 0.0)


def rate_command(x_m, *, gamma: float, delta: float) -> np.ndarray:
    """Slave velocity (3,) m/s for master displacement ``x_m`` (3,) m from the centre.

    ``gamma`` is in (m/s) per m of master displacement.

    >>> rate_command(np.array([0.02, 0.0, -0.001]), gamma=5.0, delta=0.005)
    array([0.075, 0.   , 0.   ])
    """
    return as_finite_scalar(gamma, 'gamma') * deadband(x_m, delta)


def centering_force(x_m, *, k: float) -> np.ndarray:
    """F_m = -k x_m (3,) N, the spring that returns the hand to the centre; k in N/m.

    >>> centering_force(np.array([0.01, 0.0, 0.0]), k=100.0)
    array([-1., -0., -0.])
    """
    k = as_finite_scalar(k, 'k')
    if k < 0:
        raise ValueError(f'k must be >= 0, got {k}')
    return -k * as_finite_array(x_m, 'x_m', (3,))
