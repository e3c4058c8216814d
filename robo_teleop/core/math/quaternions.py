"""Unit quaternions (course notes, "Quaternions"; ERRATA for the product).

A quaternion ``Q = (q0, q)`` = ``q0 + i q1 + j q2 + k q3`` is stored as a (4,)
float array. Every function takes ``order='wxyz'`` (scalar first, the notes'
order, the default) or ``order='xyzw'`` (scalar last: ROS
``geometry_msgs/Quaternion`` and PyBullet) and returns its result in the same
order.

Inputs must be unit quaternions within ``UNIT_TOL`` (``| |q| - 1 | <=
1e-6``, loose enough for poses that went through single precision, such as
PyBullet's); anything else raises ValueError, except in
:func:`quat_normalize`. ``q`` and ``-q`` are the same rotation.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.rotations import ZERO_AXIS_TOL, _as_floats, _as_rotation
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'UNIT_TOL',
    'axis_angle_to_quat',
    'quat_angle_between',
    'quat_conjugate',
    'quat_multiply',
    'quat_normalize',
    'quat_rotate',
    'quat_slerp',
    'quat_to_axis_angle',
    'quat_to_rot',
    'rot_to_quat',
]

#: Largest accepted deviation of ``|q|`` from 1.
UNIT_TOL = 1e-6

#: Below this half-angle (rad) between the endpoints slerp's sin(Omega)
#: denominator loses precision and normalised lerp is used; the two agree to
#: about Omega^3 there.
SLERP_LERP_ANGLE = 1e-6

_ORDERS = ('wxyz', 'xyzw')


def _check_order(order: str) -> None:
    if order not in _ORDERS:
        raise ValueError(f"order must be 'wxyz' or 'xyzw', got {order!r}")


def _wxyz(q, name: str, order: str, *, unit: bool = True) -> list[float]:
    """Validated quaternion as a [w, x, y, z] list of Python floats (fast to unpack)."""
    _check_order(order)
    vals = _as_floats(q, name, 4)
    if order == 'xyzw':
        vals = [vals[3], vals[0], vals[1], vals[2]]
    if unit:
        norm = math.sqrt(vals[0] ** 2 + vals[1] ** 2 + vals[2] ** 2 + vals[3] ** 2)
        if abs(norm - 1.0) > UNIT_TOL:
            raise ValueError(f'{name} is not a unit quaternion: |{name}| = {norm:.9g} '
                             f'(tol {UNIT_TOL:g})')
    return vals


def _out(w: float, x: float, y: float, z: float, order: str) -> np.ndarray:
    return np.array([w, x, y, z] if order == 'wxyz' else [x, y, z, w])


def quat_multiply(p, q, *, order: str = 'wxyz') -> np.ndarray:
    """Quaternion product ``p q`` (4,): ``(p0 q0 - p.q, p0 q + q0 p + p x q)``.

    Rotating by ``p q`` rotates by ``q`` first, then by ``p`` (like ``Rp @ Rq``).

    >>> quat_multiply([0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0])  # i j = k
    array([0., 0., 0., 1.])
    """
    p0, p1, p2, p3 = _wxyz(p, 'p', order)
    q0, q1, q2, q3 = _wxyz(q, 'q', order)
    return _out(p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
                p0 * q1 + q0 * p1 + p2 * q3 - p3 * q2,
                p0 * q2 + q0 * p2 + p3 * q1 - p1 * q3,
                p0 * q3 + q0 * p3 + p1 * q2 - p2 * q1, order)


def quat_conjugate(q, *, order: str = 'wxyz') -> np.ndarray:
    """Conjugate ``Q* = (q0, -q)`` (4,); for a unit quaternion, its inverse.

    >>> quat_conjugate([0.0, 0.0, 0.0, 1.0], order='xyzw')
    array([-0., -0., -0.,  1.])
    """
    w, x, y, z = _wxyz(q, 'q', order)
    return _out(w, -x, -y, -z, order)


def quat_normalize(q, *, order: str = 'wxyz') -> np.ndarray:
    """``q / |q|`` (4,); the only function here that accepts a non-unit quaternion.

    ``order`` only needs checking (normalising does not mix components).

    >>> quat_normalize([2.0, 0.0, 0.0, 0.0])
    array([1., 0., 0., 0.])
    """
    _check_order(order)
    arr = as_finite_array(q, 'q', (4,))
    norm = math.sqrt(float(arr @ arr))
    if norm < 1e-12:
        raise ValueError(f'q must be non-zero to normalise, got {arr}')
    return arr / norm


def quat_rotate(q, v, *, order: str = 'wxyz') -> np.ndarray:
    """Rotate vector(s) ``v`` (3,) or (N, 3) by ``q``: the vector part of ``Q (0, v) Q*``.

    Evaluated as ``v + 2 w (u x v) + 2 u x (u x v)`` (``Q = (w, u)``), which
    is that product expanded, for any number of vectors at once.

    >>> quat_rotate([math.cos(np.pi / 4), 0.0, 0.0, math.sin(np.pi / 4)], [1.0, 0.0, 0.0]).round(12)
    array([0., 1., 0.])
    """
    w, x, y, z = _wxyz(q, 'q', order)
    vec = as_finite_array(v, 'v')
    if vec.shape[-1:] != (3,) or vec.ndim > 2:
        raise ValueError(f'v must have shape (3,) or (N, 3), got {vec.shape}')
    if vec.ndim == 1:
        vx, vy, vz = vec.tolist()
    else:
        vx, vy, vz = vec[:, 0], vec[:, 1], vec[:, 2]
    # t = 2 u x v, then v' = v + w t + u x t (np.cross is slow on small arrays)
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    out = (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
           vz + w * tz + x * ty - y * tx)
    return np.array(out) if vec.ndim == 1 else np.stack(out, axis=-1)


def quat_to_rot(q, *, order: str = 'wxyz') -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``q``; ``q`` and ``-q`` give the same R.

    The formula is scaled by ``2 / |q|^2``, so the small norm error that
    ``UNIT_TOL`` allows does not leak into R.

    >>> quat_to_rot([0.0, 0.0, 0.0, 1.0])  # 180 deg about z
    array([[-1.,  0.,  0.],
           [ 0., -1.,  0.],
           [ 0.,  0.,  1.]])
    """
    w, x, y, z = _wxyz(q, 'q', order)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return np.array([
        [1.0 - yy - zz, xy - wz, xz + wy],
        [xy + wz, 1.0 - xx - zz, yz - wx],
        [xz - wy, yz + wx, 1.0 - xx - yy],
    ])


def _canonical(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Pick the sign with w > 0 (at w == 0, the first non-zero of x, y, z positive)."""
    lead = w if w != 0.0 else (x if x != 0.0 else (y if y != 0.0 else z))
    if lead < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def rot_to_quat(R, *, order: str = 'wxyz', canonical: bool = True) -> np.ndarray:
    """Unit quaternion (4,) of a rotation ``R`` (3, 3), by Shepperd's method.

    Shepperd: of ``4 w^2 = 1 + tr R`` and ``4 x^2 = 1 + r11 - r22 - r33`` (and
    likewise y, z), take the square root of the largest and get the other
    three from off-diagonal sums/differences divided by it, so nothing is ever
    divided by a small number. ``canonical=True`` returns the sign with
    ``w >= 0`` (at w == 0 the first non-zero of x, y, z is positive);
    ``canonical=False`` returns whichever sign the method produced.

    >>> rot_to_quat(np.diag([-1.0, -1.0, 1.0]))
    array([0., 0., 0., 1.])
    >>> rot_to_quat(np.eye(3), order='xyzw')
    array([0., 0., 0., 1.])
    """
    _check_order(order)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = _as_rotation(R).tolist()
    tr = r11 + r22 + r33
    if tr >= r11 and tr >= r22 and tr >= r33:
        w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        f = 0.25 / w
        x, y, z = (r32 - r23) * f, (r13 - r31) * f, (r21 - r12) * f
    elif r11 >= r22 and r11 >= r33:
        x = 0.5 * math.sqrt(max(1.0 + r11 - r22 - r33, 0.0))
        f = 0.25 / x
        w, y, z = (r32 - r23) * f, (r12 + r21) * f, (r13 + r31) * f
    elif r22 >= r33:
        y = 0.5 * math.sqrt(max(1.0 - r11 + r22 - r33, 0.0))
        f = 0.25 / y
        w, x, z = (r13 - r31) * f, (r12 + r21) * f, (r23 + r32) * f
    else:
        z = 0.5 * math.sqrt(max(1.0 - r11 - r22 + r33, 0.0))
        f = 0.25 / z
        w, x, y = (r21 - r12) * f, (r13 + r31) * f, (r23 + r32) * f
    # R may be up to check_rotation's tolerance off SO(3): renormalise.
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    if canonical:
        w, x, y, z = _canonical(w, x, y, z)
    return _out(w, x, y, z, order)


def axis_angle_to_quat(axis, theta: float, *, order: str = 'wxyz') -> np.ndarray:
    """``(cos(theta/2), k sin(theta/2))`` (4,) for a rotation of ``theta`` rad about ``axis``.

    ``axis`` (3,) is normalised here; a zero axis is an error unless theta == 0.

    >>> axis_angle_to_quat([0.0, 0.0, 3.0], np.pi).round(12)
    array([0., 0., 0., 1.])
    """
    _check_order(order)
    kx, ky, kz = _as_floats(axis, 'axis', 3)
    theta = as_finite_scalar(theta, 'theta')
    norm = math.sqrt(kx * kx + ky * ky + kz * kz)
    if norm < ZERO_AXIS_TOL:
        if theta == 0.0:
            return _out(1.0, 0.0, 0.0, 0.0, order)
        raise ValueError(f'axis must be non-zero for theta = {theta}, got {[kx, ky, kz]}')
    s = math.sin(0.5 * theta) / norm
    return _out(math.cos(0.5 * theta), kx * s, ky * s, kz * s, order)


def quat_to_axis_angle(q, *, order: str = 'wxyz') -> tuple[np.ndarray, float]:
    """Axis (3,) and angle theta in [0, pi] (rad) of a unit quaternion.

    ``q`` and ``-q`` give the same answer: the sign with w >= 0 is used, and
    at w == 0 (theta = pi, where k and -k are one rotation) the sign that makes
    the largest component of k (the first, on a tie) positive, as
    :func:`rot_to_axis_angle` does.
    theta = 0: the axis is undefined and (1, 0, 0) is returned by convention.

    >>> k, theta = quat_to_axis_angle([0.0, 0.0, -1.0, 0.0])
    >>> k, round(theta, 12)
    (array([0., 1., 0.]), 3.14159265359)
    """
    w, x, y, z = _wxyz(q, 'q', order)
    if w == 0.0:
        lead = max((x, y, z), key=abs)
        if lead < 0.0:
            x, y, z = -x, -y, -z
    elif w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    # atan2 rather than acos(w): accurate near theta = 0 as well.
    theta = 2.0 * math.atan2(s, w)
    if s == 0.0:
        return np.array([1.0, 0.0, 0.0]), 0.0
    return np.array([x / s, y / s, z / s]), theta


def quat_angle_between(q0, q1, *, order: str = 'wxyz') -> float:
    """Rotation angle (rad, in [0, pi]) that takes orientation ``q0`` to ``q1``.

    Sign-blind: ``q1`` and ``-q1`` give the same angle.

    >>> qz = axis_angle_to_quat([0.0, 0.0, 1.0], 0.3)
    >>> round(quat_angle_between([1.0, 0.0, 0.0, 0.0], -qz), 12)
    0.3
    """
    a0, a1, a2, a3 = _wxyz(q0, 'q0', order)
    b0, b1, b2, b3 = _wxyz(q1, 'q1', order)
    # relative rotation conj(q0) q1
    w = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
    x = a0 * b1 - b0 * a1 - a2 * b3 + a3 * b2
    y = a0 * b2 - b0 * a2 - a3 * b1 + a1 * b3
    z = a0 * b3 - b0 * a3 - a1 * b2 + a2 * b1
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def quat_slerp(q0, q1, t, *, order: str = 'wxyz') -> np.ndarray:
    """Spherical linear interpolation from ``q0`` (t = 0) to ``q1`` (t = 1).

    ``t`` is a scalar in [0, 1] (result (4,)) or an array of N such values
    (result (N, 4)). Takes the shortest path: if ``q0 . q1 < 0``, ``-q1``
    (the same orientation) is used, so the result at t = 1 may be ``-q1``.
    The angular speed is constant in t. Below ``SLERP_LERP_ANGLE`` between the
    endpoints it falls back to normalised linear interpolation.

    >>> qz = axis_angle_to_quat([0.0, 0.0, 1.0], 1.0)
    >>> bool(np.allclose(quat_slerp([1.0, 0.0, 0.0, 0.0], qz, 0.5),
    ...                  axis_angle_to_quat([0.0, 0.0, 1.0], 0.5)))
    True
    >>> quat_slerp([1.0, 0.0, 0.0, 0.0], qz, [0.0, 1.0]).shape
    (2, 4)
    """
    a = np.array(_wxyz(q0, 'q0', order))
    b = np.array(_wxyz(q1, 'q1', order))
    ts = as_finite_array(t, 't')
    if ts.ndim > 1:
        raise ValueError(f't must be a scalar or have shape (N,), got {ts.shape}')
    if np.any(ts < 0.0) or np.any(ts > 1.0):
        raise ValueError(f't must lie in [0, 1], got {ts}')
    if float(a @ b) < 0.0:
        b = -b
    # Half the rotation angle between the endpoints, accurate at both ends
    # (|b - a| = 2 sin(Omega/2), |b + a| = 2 cos(Omega/2)).
    omega = 2.0 * math.atan2(float(np.linalg.norm(b - a)), float(np.linalg.norm(b + a)))
    tt = ts[..., None]
    if omega < SLERP_LERP_ANGLE:
        out = (1.0 - tt) * a + tt * b
    else:
        sin_omega = math.sin(omega)
        out = (np.sin((1.0 - tt) * omega) * a + np.sin(tt * omega) * b) / sin_omega
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    if order == 'xyzw':
        out = out[..., [1, 2, 3, 0]]
    return out
