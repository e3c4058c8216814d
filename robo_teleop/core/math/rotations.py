"""Rotation matrices and their parameterisations (course notes, "Rotation").

A rotation matrix ``R_1^0`` holds the axes of frame 1 expressed in frame 0 as
its columns. All angles are in radians, all arrays float64 numpy.

Parameterisations, each with its inverse (ERRATA.md wins over the notes):

- ZYZ Euler angles ``(phi, theta, psi)``: ``R = Rz(phi) Ry(theta) Rz(psi)``,
  rotations about the current axes.
- Roll, pitch, yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, i.e. roll about the
  fixed x axis, then pitch about fixed y, then yaw about fixed z.
- Axis/angle ``(k, theta)`` (Rodrigues) and the rotation vector ``theta k``.

The inverses handle their singular cases explicitly (gimbal lock, theta = 0,
theta = pi) with the conventions stated in each docstring.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, check_rotation

__all__ = [
    'axis_angle_to_rot',
    'compose_rotations',
    'is_rotation',
    'orthonormalize',
    'rot_to_axis_angle',
    'rot_to_rotvec',
    'rot_to_rpy',
    'rot_to_zyz',
    'rot_to_zyz_all',
    'rot_x',
    'rot_y',
    'rot_z',
    'rotation_distance',
    'rotation_error',
    'rotvec_to_rot',
    'rpy_to_rot',
    'skew',
    'vee',
    'zyz_to_rot',
]

#: Below this value of sin(theta) (ZYZ) or cos(pitch) (RPY) the Euler angles are
#: treated as singular. The inverses stay accurate right up to it (they recover
#: the well-defined sum/difference angle from the 2x2 block), so it only decides
#: where the documented convention (phi = 0, roll = 0) takes over; the matrix
#: rebuilt from the returned angles is then off by at most about twice this much.
SINGULAR_TOL = 1e-12

#: Rotation angles below this are returned as exactly 0 with the conventional
#: axis (1, 0, 0): the axis of a (near-)identity rotation is undefined. Within
#: this of pi, the sign of the axis is set by convention too. It sits just above
#: the rounding noise of products of a few rotations (~1e-16), so the matrix
#: rebuilt from the result is off by at most about twice this.
ZERO_ANGLE_TOL = 1e-14

#: An axis shorter than this has no direction to normalise.
ZERO_AXIS_TOL = 1e-12

_X_AXIS = (1.0, 0.0, 0.0)
_FRAMES = ('current', 'fixed')
_ZYZ_BRANCHES = ('positive', 'negative')


def _as_floats(value, name: str, n: int) -> list[float]:
    """``value`` (n,) as a list of Python floats, validated like ``as_finite_array``.

    The hot-path twin of ``as_finite_array(value, name, (n,))`` (several times
    cheaper on small arrays); anything it does not accept is handed to that
    helper, which raises the usual message.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is not None and arr.shape == (n,):
        vals = arr.tolist()
        # A non-finite entry makes the sum non-finite.
        if math.isfinite(sum(vals)):
            return vals
    return as_finite_array(value, name, (n,)).tolist()


def _as_rotation(R, name: str = 'R', *, tol: float = 1e-6) -> np.ndarray:
    """``R`` as a (3, 3) array in SO(3), validated like ``check_rotation``.

    The hot-path twin of ``check_rotation`` (plain float arithmetic instead of
    small-array numpy calls, several times cheaper); anything it does not
    accept is handed to ``check_rotation``, which raises the usual message.
    """
    try:
        M = np.asarray(R, dtype=float)
    except (TypeError, ValueError):
        M = None
    if M is not None and M.shape == (3, 3):
        (a, b, c), (d, e, f), (g, h, i) = M.tolist()
        if math.isfinite(a + b + c + d + e + f + g + h + i):
            err = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
                      abs(c * c + f * f + i * i - 1.0), abs(a * b + d * e + g * h),
                      abs(a * c + d * f + g * i), abs(b * c + e * f + h * i))
            det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
            if err <= tol and det > 0.0:
                return M
    return check_rotation(R, name, tol=tol)


def _wrap(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def rot_x(theta: float) -> np.ndarray:
    """Basic rotation ``R_{x,theta}`` (3, 3) about the x axis by ``theta`` rad.

    >>> rot_x(np.pi / 2) @ [0.0, 1.0, 0.0]
    array([0., 0., 1.])
    """
    theta = as_finite_scalar(theta, 'theta')
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(theta: float) -> np.ndarray:
    """Basic rotation ``R_{y,theta}`` (3, 3) about the y axis by ``theta`` rad.

    >>> rot_y(np.pi / 2) @ [0.0, 0.0, 1.0]
    array([1., 0., 0.])
    """
    theta = as_finite_scalar(theta, 'theta')
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(theta: float) -> np.ndarray:
    """Basic rotation ``R_{z,theta}`` (3, 3) about the z axis by ``theta`` rad.

    >>> rot_z(np.pi / 2) @ [1.0, 0.0, 0.0]
    array([0., 1., 0.])
    """
    theta = as_finite_scalar(theta, 'theta')
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def is_rotation(R, *, tol: float = 1e-9) -> bool:
    """True if ``R`` is a finite (3, 3) matrix in SO(3): ``|R^T R - I| <= tol``, det > 0.

    Anything else (wrong shape, NaN, reflection, non-numeric) gives False.

    >>> is_rotation(rot_z(0.3))
    True
    >>> is_rotation(np.diag([1.0, 1.0, -1.0]))
    False
    """
    try:
        _as_rotation(R, 'R', tol=tol)
    except ValueError:
        return False
    return True


def orthonormalize(R) -> np.ndarray:
    """Nearest rotation (3, 3) to ``R`` in the Frobenius norm, det = +1, by SVD.

    Rounding drifts a rotation matrix off SO(3) after long products
    (det != 1, columns no longer orthonormal; ERRATA, "rotation matrix
    drawbacks"); call this to pull it back. With ``R = U S V^T`` the answer is
    ``U diag(1, 1, det(U V^T)) V^T`` (the sign fix keeps it a rotation, not a
    reflection).

    >>> R = orthonormalize(rot_z(0.3) * 1.001)
    >>> bool(np.allclose(R, rot_z(0.3)))
    True
    """
    M = as_finite_array(R, 'R', (3, 3))
    U, s, Vt = np.linalg.svd(M)
    if s[1] <= 1e-12 * max(s[0], 1e-300):
        raise ValueError(f'R has rank < 2 (singular values {s}); no unique nearest rotation')
    if np.linalg.det(U @ Vt) < 0:
        U[:, 2] = -U[:, 2]
    return U @ Vt


def compose_rotations(*rotations, frame: str = 'current') -> np.ndarray:
    """Compose successive rotations ``R1, R2, ..., Rn`` into one (3, 3) matrix.

    ``frame='current'``: each rotation is about the current (intermediate)
    frame's axes, so post-multiply: ``R1 @ R2 @ ... @ Rn``.
    ``frame='fixed'``: each rotation is about the fixed frame's axes, so
    pre-multiply: ``Rn @ ... @ R2 @ R1``. No rotations gives the identity.

    >>> A, B = rot_x(0.1), rot_z(0.2)
    >>> bool(np.allclose(compose_rotations(A, B), A @ B))
    True
    >>> bool(np.allclose(compose_rotations(A, B, frame='fixed'), B @ A))
    True
    """
    if frame not in _FRAMES:
        raise ValueError(f"frame must be 'current' or 'fixed', got {frame!r}")
    result = np.eye(3)
    for i, R in enumerate(rotations):
        R = _as_rotation(R, f'rotations[{i}]')
        result = result @ R if frame == 'current' else R @ result
    return result


def skew(w) -> np.ndarray:
    """Skew-symmetric matrix ``S(w)`` (3, 3) with ``S(w) r = w x r``.

    >>> skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0]
    array([-3.,  6., -3.])
    """
    wx, wy, wz = _as_floats(w, 'w', 3)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def vee(S, *, tol: float = 1e-9) -> np.ndarray:
    """Inverse of :func:`skew`: the vector (3,) of a skew-symmetric (3, 3) ``S``.

    Raises ValueError if ``|S + S^T| > tol``.

    >>> vee(skew([1.0, 2.0, 3.0]))
    array([1., 2., 3.])
    """
    S = as_finite_array(S, 'S', (3, 3))
    asym = float(np.max(np.abs(S + S.T)))
    if asym > tol:
        raise ValueError(f'S is not skew-symmetric: |S + S^T| = {asym:.3g} (tol {tol:g})')
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


# --- ZYZ Euler angles -------------------------------------------------------

def zyz_to_rot(phi: float, theta: float, psi: float) -> np.ndarray:
    """ZYZ Euler angles (rad) to ``R = Rz(phi) Ry(theta) Rz(psi)`` (3, 3), current axes.

    >>> R = zyz_to_rot(0.1, 0.2, 0.3)
    >>> bool(np.allclose(R, rot_z(0.1) @ rot_y(0.2) @ rot_z(0.3)))
    True
    """
    phi = as_finite_scalar(phi, 'phi')
    theta = as_finite_scalar(theta, 'theta')
    psi = as_finite_scalar(psi, 'psi')
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [cf * ct * cp - sf * sp, -cf * ct * sp - sf * cp, cf * st],
        [sf * ct * cp + cf * sp, -sf * ct * sp + cf * cp, sf * st],
        [-st * cp, st * sp, ct],
    ])


def _zyz(R: np.ndarray, negative: bool) -> tuple[float, float, float]:
    (r11, r12, r13), (r21, r22, r23), (_, _, r33) = R.tolist()
    # Same as the ERRATA's sqrt(1 - r33^2) for a rotation, but without the
    # cancellation that loses theta when r33 is close to +-1.
    s_theta = math.hypot(r13, r23)
    # (1 + c_theta) (sin, cos)(phi + psi) and (1 - c_theta) (sin, cos)(phi - psi)
    # sit in the upper 2x2 block; they stay well conditioned exactly where
    # phi and psi on their own do not.
    sum_ = math.atan2(r21 - r12, r11 + r22)
    diff = math.atan2(-(r21 + r12), r22 - r11)
    if s_theta <= SINGULAR_TOL:
        # Only phi + psi (theta = 0) or phi - psi (theta = pi) is defined:
        # convention phi = 0.
        if r33 > 0:
            return 0.0, 0.0, _wrap(sum_)
        return 0.0, (-math.pi if negative else math.pi), _wrap(-diff)
    if negative:
        phi = math.atan2(-r23, -r13)
        theta = math.atan2(-s_theta, r33)
    else:
        phi = math.atan2(r23, r13)
        theta = math.atan2(s_theta, r33)
    # psi from the better-conditioned combination keeps R rebuilt from the
    # angles accurate even when phi itself is noisy (theta near 0 or pi).
    psi = sum_ - phi if r33 >= 0 else phi - diff
    return phi, theta, _wrap(psi)


def rot_to_zyz(R, *, branch: str = 'positive') -> tuple[float, float, float]:
    """ZYZ Euler angles ``(phi, theta, psi)`` (rad) of a rotation ``R`` (3, 3).

    ``branch='positive'``: theta in [0, pi], ``phi = atan2(r23, r13)``,
    ``theta = atan2(+sqrt(1 - r33^2), r33)``, ``psi = atan2(r32, -r31)``.
    ``branch='negative'``: theta in [-pi, 0], ``phi = atan2(-r23, -r13)``,
    ``psi = atan2(-r32, r31)`` (the ERRATA formulas). phi and psi are in
    [-pi, pi]. psi is evaluated as ``(phi + psi) - phi`` or ``phi - (phi -
    psi)`` with the sum/difference read off the upper 2x2 block: the same
    angle, but R rebuilt from the result stays accurate to rounding near the
    singularity, where phi on its own is noise.

    Singular case ``sin(theta) <= SINGULAR_TOL`` (r33 = +-1): only
    ``phi + psi`` (theta = 0) or ``phi - psi`` (theta = +-pi) is defined; by
    convention phi = 0 and psi carries the whole angle.

    >>> phi, theta, psi = rot_to_zyz(zyz_to_rot(0.1, 0.2, 0.3))
    >>> round(phi, 12), round(theta, 12), round(psi, 12)
    (0.1, 0.2, 0.3)
    >>> [round(a, 12) for a in rot_to_zyz(zyz_to_rot(0.1, 0.0, 0.3))]
    [0.0, 0.0, 0.4]
    """
    if branch not in _ZYZ_BRANCHES:
        raise ValueError(f"branch must be 'positive' or 'negative', got {branch!r}")
    return _zyz(_as_rotation(R), branch == 'negative')


def rot_to_zyz_all(R) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Both ZYZ solutions of ``R``: ``(positive branch, negative branch)``.

    In the singular case the two coincide (up to theta = pi vs -pi).

    >>> pos, neg = rot_to_zyz_all(zyz_to_rot(0.1, 0.2, 0.3))
    >>> [round(a, 12) for a in neg]
    [-3.041592653590, -0.2, -2.841592653590]
    """
    R = _as_rotation(R)
    return _zyz(R, False), _zyz(R, True)


# --- roll, pitch, yaw -------------------------------------------------------

def rpy_to_rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Roll-pitch-yaw (rad) to ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (3, 3).

    Roll about the fixed x axis, then pitch about fixed y, then yaw about
    fixed z (ERRATA: the notes' matrix is the definition). This is the
    convention of ROS ``tf2`` and PyBullet's ``getQuaternionFromEuler``.

    >>> bool(np.allclose(rpy_to_rot(0.1, 0.2, 0.3), rot_z(0.3) @ rot_y(0.2) @ rot_x(0.1)))
    True
    """
    roll = as_finite_scalar(roll, 'roll')
    pitch = as_finite_scalar(pitch, 'pitch')
    yaw = as_finite_scalar(yaw, 'yaw')
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, sy * sr + cy * sp * cr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rot_to_rpy(R) -> tuple[float, float, float]:
    """Roll, pitch, yaw ``(roll, pitch, yaw)`` (rad) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    pitch in [-pi/2, pi/2], roll and yaw in [-pi, pi]. Gimbal lock
    (``cos(pitch) <= SINGULAR_TOL``, pitch = +-pi/2): only ``yaw - roll``
    (pitch = +pi/2) or ``yaw + roll`` (pitch = -pi/2) is defined; by
    convention roll = 0 and yaw carries the whole angle.

    >>> [round(a, 12) for a in rot_to_rpy(rpy_to_rot(0.1, 0.2, 0.3))]
    [0.1, 0.2, 0.3]
    >>> [round(a, 12) for a in rot_to_rpy(rpy_to_rot(0.1, np.pi / 2, 0.3))]
    [0.0, 1.570796326795, 0.2]
    """
    (r11, r12, r13), (r21, r22, r23), (r31, _, _) = _as_rotation(R).tolist()
    c_pitch = math.hypot(r11, r21)
    pitch = math.atan2(-r31, c_pitch)
    # (1 + s_p) (sin, cos)(yaw - roll) and (1 - s_p) (sin, cos)(yaw + roll):
    # well conditioned exactly where roll and yaw alone are not.
    diff = math.atan2(r23 - r12, r22 + r13)
    sum_ = math.atan2(-(r23 + r12), r22 - r13)
    if c_pitch <= SINGULAR_TOL:
        return 0.0, pitch, _wrap(diff if r31 < 0 else sum_)
    yaw = math.atan2(r21, r11)
    roll = yaw - diff if r31 <= 0 else sum_ - yaw
    return _wrap(roll), pitch, yaw


# --- axis / angle and rotation vector ---------------------------------------

def axis_angle_to_rot(axis, theta: float) -> np.ndarray:
    """Rotation (3, 3) by ``theta`` rad about ``axis`` (3,) (Rodrigues; ERRATA matrix).

    ``axis`` is normalised here; a zero axis is an error unless theta == 0.

    >>> bool(np.allclose(axis_angle_to_rot([0, 0, 2], 0.5), rot_z(0.5)))
    True
    """
    kx, ky, kz = _as_floats(axis, 'axis', 3)
    theta = as_finite_scalar(theta, 'theta')
    norm = math.sqrt(kx * kx + ky * ky + kz * kz)
    if norm < ZERO_AXIS_TOL:
        if theta == 0.0:
            return np.eye(3)
        raise ValueError(f'axis must be non-zero for theta = {theta}, got {[kx, ky, kz]}')
    return _rodrigues(kx / norm, ky / norm, kz / norm, theta)


def _rodrigues(kx: float, ky: float, kz: float, theta: float) -> np.ndarray:
    """The ERRATA axis/angle matrix for a unit axis."""
    c, s = math.cos(theta), math.sin(theta)
    v = 1.0 - c
    return np.array([
        [kx * kx * v + c, kx * ky * v - kz * s, kx * kz * v + ky * s],
        [kx * ky * v + kz * s, ky * ky * v + c, ky * kz * v - kx * s],
        [kx * kz * v - ky * s, ky * kz * v + kx * s, kz * kz * v + c],
    ])


def _angle_and_sin_axis(R: np.ndarray) -> tuple[float, np.ndarray, float]:
    """theta, the vector sin(theta) k = vee(R - R^T) / 2, and cos(theta)."""
    sin_k = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    cos_t = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    # atan2 instead of the notes' acos: accurate at both ends of [0, pi].
    theta = math.atan2(math.sqrt(float(sin_k @ sin_k)), cos_t)
    return theta, sin_k, cos_t


def _axis_near_pi(R: np.ndarray, sin_k: np.ndarray, cos_t: float) -> np.ndarray:
    # Dividing by sin(theta) fails near pi; use the symmetric part instead:
    # (R + R^T)/2 - cos(theta) I = (1 - cos(theta)) k k^T.
    M = 0.5 * (R + R.T) - cos_t * np.eye(3)
    i = int(np.argmax(np.diag(M)))
    k = M[:, i] / math.sqrt(M[i, i])
    k /= math.sqrt(float(k @ k))
    # The sign of k is fixed by sin(theta) k, unless that is rounding noise:
    # within ZERO_ANGLE_TOL of a half turn k and -k are the same rotation, and
    # the largest component of k (the first, on a tie) is made positive.
    if math.sqrt(float(sin_k @ sin_k)) > ZERO_ANGLE_TOL:
        flip = float(k @ sin_k) < 0.0
    else:
        flip = k[int(np.argmax(np.abs(k)))] < 0.0
    return -k if flip else k


def rot_to_axis_angle(R) -> tuple[np.ndarray, float]:
    """Axis (3,) and angle theta in [0, pi] (rad) of a rotation ``R`` (3, 3).

    Three branches (ERRATA): theta < ``ZERO_ANGLE_TOL``: the axis is
    undefined, ``((1, 0, 0), 0.0)`` is returned by convention; theta below
    pi/2: ``k = vee(R - R^T) / (2 sin(theta))``; theta near pi: ``k`` from the
    diagonal of the symmetric part. Within ``ZERO_ANGLE_TOL`` of pi, ``k``
    and ``-k`` are the same rotation: the one whose largest component (the
    first, on a tie) is positive is returned.

    >>> k, theta = rot_to_axis_angle(rot_y(0.5))
    >>> k, round(theta, 12)
    (array([0., 1., 0.]), 0.5)
    >>> rot_to_axis_angle(np.eye(3))
    (array([1., 0., 0.]), 0.0)
    """
    R = _as_rotation(R)
    theta, sin_k, cos_t = _angle_and_sin_axis(R)
    if theta < ZERO_ANGLE_TOL:
        return np.array(_X_AXIS), 0.0
    if cos_t >= 0.0:
        return sin_k / math.sqrt(float(sin_k @ sin_k)), theta
    return _axis_near_pi(R, sin_k, cos_t), theta


def rot_to_rotvec(R) -> np.ndarray:
    """Rotation vector ``theta k`` (3,) (rad) of ``R`` (3, 3), with theta in [0, pi].

    Smooth through the identity (no zero-angle branch needed): for theta below
    pi/2 it is ``vee(R - R^T)/2 * theta / sin(theta)``.

    >>> rot_to_rotvec(rot_x(0.25))
    array([0.25, 0.  , 0.  ])
    """
    R = _as_rotation(R)
    theta, sin_k, cos_t = _angle_and_sin_axis(R)
    if cos_t >= 0.0:
        sin_t = math.sin(theta)
        return sin_k * (theta / sin_t if sin_t > 0.0 else 1.0)
    return theta * _axis_near_pi(R, sin_k, cos_t)


def rotvec_to_rot(rotvec) -> np.ndarray:
    """Rotation (3, 3) of a rotation vector ``theta k`` (3,) (rad).

    >>> bool(np.allclose(rotvec_to_rot([0.0, 0.0, 0.5]), rot_z(0.5)))
    True
    """
    r = _as_floats(rotvec, 'rotvec', 3)
    theta = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if theta == 0.0:
        return np.eye(3)
    # No zero-axis check here: any non-zero vector, however short, has a direction.
    return _rodrigues(r[0] / theta, r[1] / theta, r[2] / theta, theta)


def rotation_error(R_des, R) -> np.ndarray:
    """Orientation error (3,) (rad) in the base frame: the rotation vector of ``R_des R^T``.

    It is the rotation, about a base-frame axis, that takes ``R`` to
    ``R_des``; its norm is the angle between them, in [0, pi]. Zero when
    ``R == R_des``.

    >>> rotation_error(rot_z(0.3), rot_z(0.1)).round(12)
    array([0. , 0. , 0.2])
    """
    R_des = _as_rotation(R_des, 'R_des')
    R = _as_rotation(R, 'R')
    return rot_to_rotvec(R_des @ R.T)


def rotation_distance(R1, R2) -> float:
    """Angle (rad, in [0, pi]) of the rotation ``R1^T R2`` between two orientations.

    >>> round(rotation_distance(rot_x(0.1), rot_x(0.4)), 12)
    0.3
    """
    R1 = _as_rotation(R1, 'R1')
    R2 = _as_rotation(R2, 'R2')
    return _angle_and_sin_axis(R1.T @ R2)[0]
