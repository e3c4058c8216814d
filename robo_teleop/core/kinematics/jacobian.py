"""Jacobians, singularities, manipulability and statics (course notes, "Jacobian").

The geometric Jacobian ``J`` (6, n) maps joint velocities to the tool twist
``[v; omega]`` in the base frame. Column ``i`` (joint ``i``, 1-based) is::

    revolute:  [z_{i-1} x (o_n - o_{i-1});  z_{i-1}]
    prismatic: [z_{i-1};                    0      ]

with ``z_{i-1}``, ``o_{i-1}`` the axis and origin of DH frame ``i-1`` and
``o_n`` the tool origin, all in the base frame. Statics is its transpose:
``tau = J^T F`` for a wrench ``F = [fx, fy, fz, nx, ny, nz]`` at the tool.

For a spherical wrist the Jacobian taken at the wrist centre
(``o4 = o5 = o6``) is block triangular, so ``det J = det J11 det J22``
(arm and wrist singularities separate).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.kinematics import codegen as cg
from robo_teleop.core.kinematics.serial_chain import (
    SerialChain,
)
from robo_teleop.core.math.rotations import rot_to_rpy, rot_to_zyz
from robo_teleop.core.math.validation import as_finite_array

__all__ = [
    'REPRESENTATIONS',
    'Singularities',
    'analytical_jacobian',
    'condition_number',
    'condition_number_unchecked',
    'ee_twist',
    'geometric_jacobian',
    'jacobian_det',
    'joint_torques',
    'manipulability',
    'pose_and_jacobian',
    'singularities',
]

REPRESENTATIONS = ('rpy', 'zyz')

try:
    # The gufunc np.linalg.svd calls: on a 6x6 its Python wrapper (the error-state
    # context and type checks) costs more than LAPACK's work, and the controller
    # takes one every cycle (bench_cycle_instructions counts both).
    from numpy.linalg._umath_linalg import svd as _svd_values
except ImportError:     # another numpy's layout: the public call
    _svd_values = None

#: Below this, cos(pitch) (rpy) or sin(theta) (zyz) makes the analytical
#: Jacobian's angle-rate map singular (gimbal lock).
REPRESENTATION_SINGULAR_TOL = 1e-9


def _jacobian_columns(chain: SerialChain, frames, em: cg.Emitter) -> list[list]:
    """The Jacobian's symbolic columns from ``cg.symbolic_frames`` (with the tool)."""
    o_n = frames[-1][1]
    columns = []
    for i in range(chain.n):
        R, o = frames[i]
        z = [R[k][2] for k in range(3)]
        if chain.joint_types[i] == 'prismatic':
            columns.append(z + [{}, {}, {}])
            continue
        r = [em.keep(cg.add(o_n[k], cg.scale(o[k], -1.0))) for k in range(3)]
        columns.append(cg.cross(z, r) + z)
    return columns


def _jacobian_code(chain: SerialChain, columns) -> str:
    entries = ', '.join(cg.code(columns[i][row]) for row in range(6) for i in range(chain.n))
    return f'array([{entries}]).reshape(6, {chain.n})'


def _jacobian_kernel(chain: SerialChain, *, with_pose: bool = False):
    """The chain's compiled geometric Jacobian ``f(q) -> (6, n)``, built once;
    ``with_pose``: ``f(q) -> (T (4, 4), J)``, the pose from the same frames."""
    key = 'pose_jacobian' if with_pose else 'jacobian'
    kernel = chain._kernels.get(key)
    if kernel is not None:
        return kernel

    def body(em: cg.Emitter) -> str:
        frames = cg.symbolic_frames(chain, em)
        jacobian = _jacobian_code(chain, _jacobian_columns(chain, frames, em))
        if not with_pose:
            return jacobian
        pose = ', '.join(cg.code(e) for e in cg.flat_pose(*frames[-1]))
        return f'array([{pose}, {cg.HOMOGENEOUS_ROW}]).reshape(4, 4), {jacobian}'

    source = cg.scalar_source(chain, key, body)
    kernel = cg.compile_source(source, key, {'cos': math.cos, 'sin': math.sin, 'array': np.array})
    chain._kernels[key] = kernel
    return kernel


def geometric_jacobian(chain: SerialChain, q) -> np.ndarray:
    """Geometric Jacobian (6, n) of the tool origin in the base frame: rows ``[v; omega]``.

    Units: m/rad (linear rows, revolute joints), 1 (angular rows).

    >>> chain = SerialChain.from_dict({'name': 'planar_2r', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}},
    ...     {'name': 'j2', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}}]})
    >>> J = geometric_jacobian(chain, [0.0, 0.0])
    >>> J.shape, J[1], J[5]  # dy/dq and d(omega_z)/dq of the stretched arm
    ((6, 2), array([2., 1.]), array([1., 1.]))
    """
    return _jacobian_kernel(chain)(chain.check_q(q))


def pose_and_jacobian(chain: SerialChain, q) -> tuple[np.ndarray, np.ndarray]:
    """The tool pose ``T`` (4, 4) and the geometric Jacobian ``J`` (6, n) at ``q``.

    The same values as ``chain.fk(q)`` and ``geometric_jacobian(chain, q)`` from
    one pass over the frames: about the Jacobian's cost alone, where the two
    calls cost nearly twice that (a loop that needs both at the measured joints).

    >>> chain = SerialChain.from_dict({'name': 'planar_2r', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}},
    ...     {'name': 'j2', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}}]})
    >>> T, J = pose_and_jacobian(chain, [0.0, 0.0])
    >>> T[:3, 3], J[1]       # the tool at (2, 0, 0) m; dy/dq
    (array([2., 0., 0.]), array([2., 1.]))
    """
    return _jacobian_kernel(chain, with_pose=True)(chain.check_q(q))


def _rpy_rate_map(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """E with omega = E [roll', pitch', yaw'] for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def _zyz_rate_map(phi: float, theta: float, psi: float) -> np.ndarray:
    """E with omega = E [phi', theta', psi'] for R = Rz(phi) Ry(theta) Rz(psi)."""
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    return np.array([[0.0, -sf, cf * st], [0.0, cf, sf * st], [1.0, 0.0, ct]])


def analytical_jacobian(chain: SerialChain, q, *, representation: str = 'rpy') -> np.ndarray:
    """Analytical Jacobian (6, n): rows ``d[x, y, z, angles]/dq`` of the tool pose.

    ``representation='rpy'``: angles ``(roll, pitch, yaw)`` of
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``; ``'zyz'``: ``(phi, theta, psi)`` of
    ``R = Rz(phi) Ry(theta) Rz(psi)`` (positive branch). It is
    ``[[I, 0], [0, E^-1]] J`` with ``omega = E(angles) d(angles)/dt``; at a
    representation singularity (pitch = +-pi/2, theta = 0 or pi) E is not
    invertible and ``ValueError`` is raised.

    >>> chain = SerialChain.from_dict({'name': 'planar_2r', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}},
    ...     {'name': 'j2', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}}]})
    >>> analytical_jacobian(chain, [0.0, 0.0])[5]  # d(yaw)/dq
    array([1., 1.])
    """
    if representation not in REPRESENTATIONS:
        raise ValueError(f'representation must be one of {REPRESENTATIONS}, '
                         f'got {representation!r}')
    qs = chain.check_q(q)
    J = _jacobian_kernel(chain)(qs)
    R = chain.fk_fast(qs)[:3, :3]
    if representation == 'rpy':
        angles = rot_to_rpy(R)
        gimbal = abs(math.cos(angles[1]))
        E = _rpy_rate_map(*angles)
    else:
        angles = rot_to_zyz(R)
        gimbal = abs(math.sin(angles[1]))
        E = _zyz_rate_map(*angles)
    if gimbal < REPRESENTATION_SINGULAR_TOL:
        raise ValueError(f'analytical_jacobian: {representation} angles {angles} are at their '
                         f'representation singularity; use geometric_jacobian')
    JA = J.copy()
    JA[3:] = np.linalg.solve(E, J[3:])
    return JA


def _matrix(J, name: str = 'J') -> np.ndarray:
    return as_finite_array(J, name, (None, None))


def manipulability(J) -> float:
    """Yoshikawa manipulability ``sqrt(det(J J^T))`` (ERRATA; ``|det J|`` for square J).

    >>> manipulability(np.diag([2.0, 3.0]))
    6.0
    """
    J = _matrix(J)
    return math.sqrt(max(float(np.linalg.det(J @ J.T)), 0.0))


def condition_number(J) -> float:
    """2-norm condition number ``sigma_max / sigma_min`` of ``J`` (inf when singular).

    >>> condition_number(np.diag([2.0, 0.5]))
    4.0
    """
    return condition_number_unchecked(_matrix(J))


def condition_number_unchecked(J: np.ndarray) -> float:
    """``condition_number`` of a finite float matrix, unchecked (for hot loops)."""
    if _svd_values is not None and J.dtype == np.float64 and J.ndim == 2:
        s = _svd_values(J, signature='d->d')
    else:
        s = np.linalg.svd(J, compute_uv=False)
    ratio = float(s[0] / s[-1]) if s[-1] > 0.0 else math.inf
    # LAPACK's rare non-convergence leaves NaN: as good as singular.
    return ratio if ratio == ratio else math.inf


def jacobian_det(J) -> float:
    """Determinant of a square Jacobian; zero exactly at a singularity.

    >>> jacobian_det(np.diag([2.0, 3.0]))
    6.0
    """
    J = _matrix(J)
    if J.shape[0] != J.shape[1]:
        raise ValueError(f'jacobian_det needs a square J, got shape {J.shape}')
    return float(np.linalg.det(J))


def joint_torques(J, wrench) -> np.ndarray:
    """Joint torques (n,) that balance a tool wrench: ``tau = J^T F``.

    ``wrench`` (6,) ``[fx, fy, fz, nx, ny, nz]`` (N, N m) in the base frame at
    the tool origin; torques in N m (N for prismatic joints).

    >>> joint_torques(np.eye(6)[:, :2], [1.0, 2.0, 0.0, 0.0, 0.0, 0.0])
    array([1., 2.])
    """
    J = _matrix(J)
    if J.shape[0] != 6:
        raise ValueError(f'J must have 6 rows, got shape {J.shape}')
    return J.T @ as_finite_array(wrench, 'wrench', (6,))


def ee_twist(J, qdot) -> np.ndarray:
    """Tool twist ``[v; omega]`` (6,) (m/s, rad/s) for joint velocities ``qdot`` (n,).

    >>> ee_twist(np.eye(6)[:, :2], [1.0, 2.0])
    array([1., 2., 0., 0., 0., 0.])
    """
    J = _matrix(J)
    return J @ as_finite_array(qdot, 'qdot', (J.shape[1],))


@dataclass(frozen=True)
class Singularities:
    """Named singularity flags of a spherical-wrist arm, with the measures behind them.

    Measures are dimensionless and 0 exactly at the singularity:
    ``shoulder_measure`` = distance of the wrist centre from the plane through
    z0 spanned by z0 and z1 (that is, from the axis z0 for an arm without
    shoulder offset), over the arm's reach; ``elbow_measure`` = |sin| of the
    angle between upper arm (o1 to o2) and forearm (o2 to the wrist centre)
    seen along z1;
    ``wrist_measure`` = ``|det J22|`` = |sin| of the angle between z3 and z5.
    ``det_j11 det_j22`` is ``det J`` at the wrist centre.
    """

    shoulder: bool
    elbow: bool
    wrist: bool
    shoulder_measure: float
    elbow_measure: float
    wrist_measure: float
    det_j11: float
    det_j22: float

    @property
    def any(self) -> bool:
        """True when any of the three is flagged."""
        return self.shoulder or self.elbow or self.wrist

    @property
    def names(self) -> tuple[str, ...]:
        """The flagged singularities' names, e.g. ``('wrist',)``."""
        return tuple(n for n in ('shoulder', 'elbow', 'wrist') if getattr(self, n))


def singularities(chain: SerialChain, q, *, tol: float = 1e-6) -> Singularities:
    """Shoulder, elbow and wrist singularities of a PUMA-type arm at ``q`` (6,).

    Decoupling: at the wrist centre ``o_c`` (``o4 = o5 = o6``) J12 = 0, so
    ``det J = det J11 det J22`` with ``J11 = [z_{i-1} x (o_c - o_{i-1})]_{i=1..3}``
    and ``J22 = [z3, z4, z5]``. Since z1 || z2 and z0 _|_ z1, det J11 factors
    into a shoulder and an elbow term, which name the arm singularity:

    - shoulder: the wrist centre lies in the plane through z0 spanned by z0 and z1
      (on the axis z0 when there is no shoulder offset d2 + d3);
    - elbow: upper arm and forearm aligned (arm stretched or folded);
    - wrist (ERRATA): z3 and z5 collinear, theta5 = 0 or pi.

    A flag is set when its measure is below ``tol``.

    >>> chain = SerialChain.from_dict({'name': 'arm', 'joints': [
    ...     {'name': f'j{i}', 'type': 'revolute',
    ...      'dh': {'a': a, 'd': d, 'alpha': al * math.pi / 2},
    ...      'limits': {'lower': -3, 'upper': 3}}
    ...     for i, (a, d, al) in enumerate([(0, 0, 1), (0.4, 0, 0), (0, 0, 1),
    ...                                     (0, 0.4, -1), (0, 0, 1), (0, 0.1, 0)])]})
    >>> singularities(chain, [0.0, 0.5, 1.0, 0.0, 0.0, 0.0]).names
    ('wrist',)
    """
    issue = chain.decoupling_issue()
    if issue is not None:
        raise ValueError(f'singularities: chain {chain.name!r} is not decouplable: {issue}')
    frames = chain.fk_all(q)
    z = frames[:, :3, 2]
    o = frames[:, :3, 3]
    o_c = o[4]
    J11 = np.column_stack([np.cross(z[i], o_c - o[i]) for i in range(3)])
    J22 = np.column_stack([z[3], z[4], z[5]])
    det_j11 = float(np.linalg.det(J11))
    det_j22 = float(np.linalg.det(J22))
    a2 = abs(float(chain.a[1]))
    forearm = math.hypot(float(chain.a[2]), float(chain.d[3]))
    shoulder = abs(float(np.dot(o_c - o[0], np.cross(z[1], z[0])))) / (a2 + forearm)
    elbow = abs(float(np.dot(z[1], np.cross(o[2] - o[1], o_c - o[2])))) / (a2 * forearm)
    wrist = abs(det_j22)
    return Singularities(shoulder=shoulder < tol, elbow=elbow < tol, wrist=wrist < tol,
                         shoulder_measure=shoulder, elbow_measure=elbow, wrist_measure=wrist,
                         det_j11=det_j11, det_j22=det_j22)
