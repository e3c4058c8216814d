"""Homogeneous transformations (course notes, "Homogeneous transformation").

``H = [[R, d], [0, 1]]`` (4, 4): the rotation ``R`` (columns n, s, a:
normal, sliding, approach) and the origin ``d`` (m) of one frame expressed in
another. Points move with rotation and translation, free vectors (velocities,
forces, axes) with the rotation only.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.quaternions import quat_to_rot, rot_to_quat
from robo_teleop.core.math.rotations import _as_floats, _as_rotation, rot_x, rot_y, rot_z
from robo_teleop.core.math.validation import all_finite, as_finite_array, as_finite_scalar

__all__ = [
    'check_transform',
    'compose_transforms',
    'make_transform',
    'pose_to_transform',
    'rot_x_h',
    'rot_y_h',
    'rot_z_h',
    'trans_x',
    'trans_y',
    'trans_z',
    'transform_inverse',
    'transform_parts',
    'transform_point',
    'transform_to_pose',
    'transform_vector',
]

_FRAMES = ('current', 'fixed')


def check_transform(T, name: str = 'T', *, tol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as a (4, 4) array, checking it is homogeneous within ``tol``.

    Homogeneous: finite, last row ``[0, 0, 0, 1]``, upper-left 3x3 block in
    SO(3) (as ``check_rotation``).

    >>> check_transform(np.eye(4)).shape
    (4, 4)
    >>> check_transform(2 * np.eye(4))
    Traceback (most recent call last):
    ...
    ValueError: T is not homogeneous: last row must be [0, 0, 0, 1], got [0.0, 0.0, 0.0, 2.0]
    """
    try:
        M = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        M = None
    if M is None or M.shape != (4, 4) or not all_finite(M):
        M = as_finite_array(T, name, (4, 4))
    last = M[3].tolist()
    if max(abs(last[0]), abs(last[1]), abs(last[2]), abs(last[3] - 1.0)) > tol:
        raise ValueError(f'{name} is not homogeneous: last row must be [0, 0, 0, 1], got {last}')
    _as_rotation(M[:3, :3], f'{name}[:3, :3]', tol=tol)
    return M


def make_transform(R=None, d=None) -> np.ndarray:
    """``H = [[R, d], [0, 1]]`` (4, 4) from a rotation ``R`` (3, 3) and origin ``d`` (3,) m.

    ``R`` defaults to the identity, ``d`` to the zero vector.

    >>> make_transform(d=[1.0, 2.0, 3.0])[:3, 3]
    array([1., 2., 3.])
    """
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = _as_rotation(R, 'R')
    if d is not None:
        T[:3, 3] = _as_floats(d, 'd', 3)
    return T


def transform_parts(T) -> tuple[np.ndarray, np.ndarray]:
    """``(R (3, 3), d (3,))`` of a homogeneous transform (copies).

    >>> R, d = transform_parts(trans_z(0.5))
    >>> d
    array([0. , 0. , 0.5])
    """
    T = check_transform(T)
    return T[:3, :3].copy(), T[:3, 3].copy()


def transform_inverse(T) -> np.ndarray:
    """Inverse ``[[R^T, -R^T d], [0, 1]]`` (4, 4), exact for a rigid motion.

    Uses the structure rather than ``np.linalg.inv``: cheaper, and the result
    is homogeneous to rounding by construction.

    >>> T = make_transform(rot_z(0.3), [1.0, 2.0, 3.0])
    >>> bool(np.allclose(transform_inverse(T) @ T, np.eye(4)))
    True
    """
    T = check_transform(T)
    Rt = T[:3, :3].T
    out = np.eye(4)
    out[:3, :3] = Rt
    out[:3, 3] = -Rt @ T[:3, 3]
    return out


def compose_transforms(*transforms, frame: str = 'current') -> np.ndarray:
    """Compose successive transforms ``T1, ..., Tn`` into one (4, 4).

    As for rotations: ``frame='current'`` (each relative to the intermediate
    frame, as along a DH chain) post-multiplies, ``T1 @ ... @ Tn``;
    ``frame='fixed'`` pre-multiplies, ``Tn @ ... @ T1``. None gives the identity.

    >>> compose_transforms(trans_x(1.0), rot_z_h(np.pi / 2), trans_x(1.0))[:3, 3].round(12)
    array([1., 1., 0.])
    """
    if frame not in _FRAMES:
        raise ValueError(f"frame must be 'current' or 'fixed', got {frame!r}")
    result = np.eye(4)
    for i, T in enumerate(transforms):
        T = check_transform(T, f'transforms[{i}]')
        result = result @ T if frame == 'current' else T @ result
    return result


def _points(p, name: str) -> np.ndarray:
    arr = as_finite_array(p, name)
    if arr.shape[-1:] != (3,) or arr.ndim > 2:
        raise ValueError(f'{name} must have shape (3,) or (N, 3), got {arr.shape}')
    return arr


def transform_point(T, p) -> np.ndarray:
    """Point(s) ``p`` (3,) or (N, 3) m in frame 1 -> frame 0: ``R p + d``.

    >>> transform_point(trans_x(1.0), [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    array([[1., 0., 0.],
           [2., 2., 3.]])
    """
    T = check_transform(T)
    return _points(p, 'p') @ T[:3, :3].T + T[:3, 3]


def transform_vector(T, v) -> np.ndarray:
    """Free vector(s) ``v`` (3,) or (N, 3) in frame 1 -> frame 0: ``R v`` (no translation).

    >>> transform_vector(trans_x(1.0), [0.0, 0.0, 1.0])
    array([0., 0., 1.])
    """
    T = check_transform(T)
    return _points(v, 'v') @ T[:3, :3].T


def trans_x(d: float) -> np.ndarray:
    """Pure translation (4, 4) by ``d`` m along x.

    >>> float(trans_x(2.0)[0, 3])
    2.0
    """
    T = np.eye(4)
    T[0, 3] = as_finite_scalar(d, 'd')
    return T


def trans_y(d: float) -> np.ndarray:
    """Pure translation (4, 4) by ``d`` m along y.

    >>> float(trans_y(2.0)[1, 3])
    2.0
    """
    T = np.eye(4)
    T[1, 3] = as_finite_scalar(d, 'd')
    return T


def trans_z(d: float) -> np.ndarray:
    """Pure translation (4, 4) by ``d`` m along z.

    >>> float(trans_z(2.0)[2, 3])
    2.0
    """
    T = np.eye(4)
    T[2, 3] = as_finite_scalar(d, 'd')
    return T


def rot_x_h(theta: float) -> np.ndarray:
    """Pure rotation (4, 4) by ``theta`` rad about x.

    >>> bool(np.allclose(rot_x_h(0.3)[:3, :3], rot_x(0.3)))
    True
    """
    T = np.eye(4)
    T[:3, :3] = rot_x(theta)
    return T


def rot_y_h(theta: float) -> np.ndarray:
    """Pure rotation (4, 4) by ``theta`` rad about y.

    >>> bool(np.allclose(rot_y_h(0.3)[:3, :3], rot_y(0.3)))
    True
    """
    T = np.eye(4)
    T[:3, :3] = rot_y(theta)
    return T


def rot_z_h(theta: float) -> np.ndarray:
    """Pure rotation (4, 4) by ``theta`` rad about z.

    >>> bool(np.allclose(rot_z_h(0.3)[:3, :3], rot_z(0.3)))
    True
    """
    T = np.eye(4)
    T[:3, :3] = rot_z(theta)
    return T


def pose_to_transform(position, quaternion, *, order: str = 'wxyz') -> np.ndarray:
    """(4, 4) transform of a pose: ``position`` (3,) m and unit ``quaternion`` (4,).

    ``order='xyzw'`` takes a ROS ``geometry_msgs/Pose`` orientation as is.

    >>> float(pose_to_transform([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], order='xyzw')[0, 3])
    1.0
    """
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(quaternion, order=order)
    T[:3, 3] = _as_floats(position, 'position', 3)
    return T


def transform_to_pose(T, *, order: str = 'wxyz') -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,) m, quaternion (4,))`` of a transform; the quaternion has w >= 0.

    >>> p, q = transform_to_pose(trans_y(2.0), order='xyzw')
    >>> p, q
    (array([0., 2., 0.]), array([0., 0., 0., 1.]))
    """
    T = check_transform(T)
    return T[:3, 3].copy(), rot_to_quat(T[:3, :3], order=order)
