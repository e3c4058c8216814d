"""Gears and capstan drives: motor side <-> joint side.

A reduction of ratio ``N = n_out / n_in = r_out / r_in = w_in / w_out =
tau_out / tau_in``. A capstan drive is one with a cable instead of teeth: the
cable does not slip, so ``theta_joint r_drum = theta_motor r_capstan`` and
``N = r_drum / r_capstan`` (stiff, no backlash, smooth). Angles and
velocities divide by ``N`` on the way out; torques multiply by ``N``, times
the ``efficiency`` eta when power flows from motor to joint (the losses
take their share of the motor's torque).
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_positive_array

__all__ = [
    'capstan_ratio',
    'gear_ratio',
    'joint_to_motor_angle',
    'joint_to_motor_torque',
    'joint_to_motor_velocity',
    'motor_to_joint_angle',
    'motor_to_joint_torque',
    'motor_to_joint_velocity',
]




def _ratio(ratio) -> np.ndarray:
    return as_positive_array(ratio, 'ratio')


def _efficiency(efficiency) -> np.ndarray:
    eta = as_finite_array(efficiency, 'efficiency')
    if np.any(eta <= 0.0) or np.any(eta > 1.0):
        raise ValueError(f'efficiency must be in (0, 1], got {efficiency}')
    return eta


def _out(x: np.ndarray):
    return float(x) if x.ndim == 0 else x


def gear_ratio(*, r_in, r_out):
    """Reduction ``N = r_out / r_in`` (radii, or numbers of teeth).

    >>> gear_ratio(r_in=10, r_out=40)
    4.0
    """
    return _out(as_positive_array(r_out, 'r_out') / as_positive_array(r_in, 'r_in'))


def capstan_ratio(*, r_capstan, r_drum):
    """Capstan reduction ``N = r_drum / r_capstan`` (from ``theta_j r_drum = theta_m r_capstan``).

    >>> capstan_ratio(r_capstan=0.005, r_drum=0.06)
    12.0
    """
    return _out(as_positive_array(r_drum, 'r_drum') / as_positive_array(r_capstan, 'r_capstan'))


def motor_to_joint_angle(theta_motor, *, ratio):
    """Joint angle (rad) ``theta_m / N``.

    >>> motor_to_joint_angle(12.0, ratio=12.0)
    1.0
    """
    return _out(as_finite_array(theta_motor, 'theta_motor') / _ratio(ratio))


def joint_to_motor_angle(theta_joint, *, ratio):
    """Motor angle (rad) ``N theta_j``.

    >>> joint_to_motor_angle(0.5, ratio=12.0)
    6.0
    """
    return _out(as_finite_array(theta_joint, 'theta_joint') * _ratio(ratio))


def motor_to_joint_velocity(omega_motor, *, ratio):
    """Joint velocity (rad/s) ``w_m / N``.

    >>> motor_to_joint_velocity(24.0, ratio=12.0)
    2.0
    """
    return _out(as_finite_array(omega_motor, 'omega_motor') / _ratio(ratio))


def joint_to_motor_velocity(omega_joint, *, ratio):
    """Motor velocity (rad/s) ``N w_j``.

    >>> joint_to_motor_velocity(2.0, ratio=12.0)
    24.0
    """
    return _out(as_finite_array(omega_joint, 'omega_joint') * _ratio(ratio))


def motor_to_joint_torque(tau_motor, *, ratio, efficiency=1.0):
    """Joint torque (N m) a motor torque delivers: ``eta N tau_m``.

    >>> motor_to_joint_torque(0.02, ratio=12.0, efficiency=0.9)
    0.216
    """
    tau = as_finite_array(tau_motor, 'tau_motor')
    return _out(tau * _ratio(ratio) * _efficiency(efficiency))


def joint_to_motor_torque(tau_joint, *, ratio, efficiency=1.0):
    """Motor torque (N m) needed for a joint torque: ``tau_j / (eta N)``.

    The inverse of :func:`motor_to_joint_torque`.

    >>> joint_to_motor_torque(0.216, ratio=12.0, efficiency=0.9)
    0.02
    """
    tau = as_finite_array(tau_joint, 'tau_joint')
    return _out(tau / (_ratio(ratio) * _efficiency(efficiency)))
