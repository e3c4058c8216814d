"""What the operator feels: bilateral PD or reflected contact force, saturated.

Bilateral PD (position-position), in master coordinates:

    F_m = -Kp (x_m - x_m,des) - Kd (v_m - v_s / mu),   x_m,des = (x_s + x_offset) / mu

Force reflection: F_m = k_f F_env, the wrench the environment exerts on the
slave's tool (from the wrist F/T sensor), scaled down by k_f.

Either is saturated to the device's peak force, keeping its direction, so the
feedback never exceeds what the hardware can render safely.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = ['bilateral_pd_force', 'reflected_force', 'saturate_norm']


def saturate_norm(v, limit: float) -> np.ndarray:
    """``v`` scaled down, if needed, so that ||v|| <= ``limit`` (direction kept).

    >>> saturate_norm(np.array([3.0, 4.0, 0.0]), 2.5)
    array([1.5, 2. , 0. ])
    """
    limit = as_finite_scalar(limit, 'limit')
    if limit < 0:
        raise ValueError(f'limit must be >= 0, got {limit}')
    v = as_finite_array(v, 'v')
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


def bilateral_pd_force(x_m, v_m, x_m_des, v_s, *, mu: float, kp: float, kd: float
                       ) -> np.ndarray:
    """F_m (3,) N pulling the master towards where the slave is, scaled back by ``mu``.

    ``x_m``, ``x_m_des`` in m; ``v_m``, ``v_s`` in m/s; ``kp`` N/m, ``kd`` N s/m.

    >>> bilateral_pd_force(np.array([0.01, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3),
    ...                    mu=2.0, kp=200.0, kd=1.0)
    array([-2., -0., -0.])
    """
    x_m = as_finite_array(x_m, 'x_m', (3,))
    v_m = as_finite_array(v_m, 'v_m', (3,))
    x_m_des = as_finite_array(x_m_des, 'x_m_des', (3,))
    v_s = as_finite_array(v_s, 'v_s', (3,))
    return -kp * (x_m - x_m_des) - kd * (v_m - v_s / mu)


def reflected_force(f_env, *, gain: float) -> np.ndarray:
    """F_m = gain * F_env (3,) N: the contact force on the slave's tool, scaled.

    >>> reflected_force(np.array([-20.0, 0.0, 0.0]), gain=0.1)
    array([-2.,  0.,  0.])
    """
    gain = as_finite_scalar(gain, 'gain')
    if gain < 0:
        raise ValueError(f'gain must be >= 0, got {gain}')
    return gain * as_finite_array(f_env, 'f_env', (3,))
