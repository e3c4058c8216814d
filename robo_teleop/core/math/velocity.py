"""Angular velocity and the velocity of points in rotating frames (course notes, "Velocity").

Notation: ``omega_ij^k`` is the angular velocity of frame j relative to frame
i, expressed in frame k. With ``S(w) r = w x r``, a rotating frame obeys
``Rdot = S(omega) R``; a point fixed in frame 1, ``p^0 = R_1^0 p^1 + o_1^0``,
moves with ``pdot^0 = S(omega) R_1^0 p^1 + odot_1^0``. Units: rad/s, m, m/s.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.rotations import _as_floats, _as_rotation, rot_to_rotvec, skew
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'angular_velocity',
    'angular_velocity_between',
    'compose_angular_velocity',
    'point_velocity',
    'rotation_derivative',
]


def rotation_derivative(omega, R) -> np.ndarray:
    """``Rdot = S(omega) R`` (3, 3) for a frame ``R`` (3, 3) turning at ``omega`` (3,) rad/s.

    ``omega`` is expressed in the base frame (the frame ``R`` is relative to).

    >>> rotation_derivative([0.0, 0.0, 2.0], np.eye(3))
    array([[ 0., -2.,  0.],
           [ 2.,  0.,  0.],
           [ 0.,  0.,  0.]])
    """
    return skew(_as_floats(omega, 'omega', 3)) @ _as_rotation(R, 'R')


def angular_velocity(R_dot, R) -> np.ndarray:
    """``omega`` (3,) rad/s, base frame, from ``Rdot`` (3, 3) and ``R`` (3, 3): ``vee(Rdot R^T)``.

    ``Rdot R^T`` is skew-symmetric for an exact derivative; for an estimate
    (finite differences) its skew part is used, no symmetry check is made.

    >>> angular_velocity(rotation_derivative([0.1, 0.2, 0.3], np.eye(3)), np.eye(3))
    array([0.1, 0.2, 0.3])
    """
    S = as_finite_array(R_dot, 'R_dot', (3, 3)) @ _as_rotation(R, 'R').T
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def angular_velocity_between(R0, R1, dt: float) -> np.ndarray:
    """Constant ``omega`` (3,) rad/s, base frame, that turns ``R0`` into ``R1`` in ``dt`` s.

    ``R1 = exp(S(omega) dt) R0``, i.e. ``omega = rotvec(R1 R0^T) / dt``: the
    shortest such rotation (angle <= pi), so sample faster than half a turn
    per ``dt``.

    >>> from robo_teleop.core.math.rotations import rot_z
    >>> angular_velocity_between(rot_z(0.1), rot_z(0.3), 0.1).round(12)
    array([0., 0., 2.])
    """
    dt = as_finite_scalar(dt, 'dt')
    if dt <= 0.0:
        raise ValueError(f'dt must be positive, got {dt}')
    R0 = _as_rotation(R0, 'R0')
    R1 = _as_rotation(R1, 'R1')
    return rot_to_rotvec(R1 @ R0.T) / dt


def point_velocity(omega, R, p_local, *, origin_velocity=None) -> np.ndarray:
    """Velocity (3,) m/s, base frame, of a point fixed in a rotating, moving frame.

    ``p^0 = R p^1 + o``, so ``pdot^0 = S(omega) R p^1 + odot``: ``omega``
    (3,) rad/s and ``origin_velocity`` ``odot`` (3,) m/s (default zero) in the
    base frame, ``p_local`` ``p^1`` (3,) m in the moving frame.

    >>> point_velocity([0.0, 0.0, 1.0], np.eye(3), [1.0, 0.0, 0.0], origin_velocity=[0, 0, 0.5])
    array([0. , 1. , 0.5])
    """
    wx, wy, wz = _as_floats(omega, 'omega', 3)
    r = _as_rotation(R, 'R') @ np.array(_as_floats(p_local, 'p_local', 3))
    rx, ry, rz = r.tolist()
    v = [wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx]
    if origin_velocity is not None:
        ox, oy, oz = _as_floats(origin_velocity, 'origin_velocity', 3)
        v = [v[0] + ox, v[1] + oy, v[2] + oz]
    return np.array(v)


def compose_angular_velocity(omega_01_0, R_01, omega_12_1) -> np.ndarray:
    """``omega_02^0 = omega_01^0 + R_1^0 omega_12^1`` (3,) rad/s.

    Angular velocities add once expressed in the same frame: frame 2's
    velocity relative to 1 (given in frame 1) is rotated into frame 0 by
    ``R_01 = R_1^0`` (3, 3).

    >>> from robo_teleop.core.math.rotations import rot_x
    >>> compose_angular_velocity([1.0, 0.0, 0.0], rot_x(np.pi / 2), [0.0, 1.0, 0.0]).round(12)
    array([1., 0., 1.])
    """
    w01 = np.array(_as_floats(omega_01_0, 'omega_01_0', 3))
    w12 = np.array(_as_floats(omega_12_1, 'omega_12_1', 3))
    return w01 + _as_rotation(R_01, 'R_01') @ w12
