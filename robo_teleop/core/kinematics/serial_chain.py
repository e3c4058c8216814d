"""Serial chains in standard Denavit-Hartenberg form (course notes, "Forward kinematics").

Link ``i`` is described by ``(a_i, alpha_i, d_i, theta_i)`` and its homogeneous
transform is (ERRATA.md: the notes misprint the second row)::

    A_i = Rot_z(theta_i) Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i)
        = [[c_t, -s_t c_a,  s_t s_a, a c_t],
           [s_t,  c_t c_a, -c_t s_a, a s_t],
           [0,    s_a,      c_a,     d    ],
           [0,    0,        0,       1    ]]

A revolute joint drives ``theta_i = q_i + theta_offset_i``; a prismatic joint
drives ``d_i + q_i``. The tool pose in the chain's base frame is
``T = base A_1 ... A_n tool``, where ``base`` is the pose of DH frame 0 in the
base frame and ``tool`` the pose of the tool frame in DH frame n.

Speed: ``SerialChain`` writes its forward kinematics out as straight-line
Python for its own DH table when it is built (a small symbolic pass folds the
exact zeros and ones of ``alpha in {0, +-pi/2}``, ``a = 0``, ``d = 0`` and an
identity base away), so one pose costs a few microseconds of scalar ``math``
and a batch is the same code run on numpy columns.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from robo_teleop.core.kinematics import codegen as cg
from robo_teleop.core.math.rotations import rpy_to_rot
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'JOINT_TYPES',
    'SerialChain',
    'dh_transform',
]

JOINT_TYPES = ('revolute', 'prismatic')

#: Rows per chunk in the batch kernels: keeps the temporaries in cache.
_BATCH_CHUNK = 4096


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Standard DH link transform ``A_i`` (4, 4) (ERRATA matrix); angles rad, lengths m.

    >>> A = dh_transform(math.pi / 2, 0.1, 0.2, 0.0)
    >>> A[:3, 3].round(12)  # a along the rotated x axis, d along z
    array([0. , 0.2, 0.1])
    """
    theta = as_finite_scalar(theta, 'theta')
    d = as_finite_scalar(d, 'd')
    a = as_finite_scalar(a, 'a')
    alpha = as_finite_scalar(alpha, 'alpha')
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _kinematics_kernels(chain: SerialChain) -> dict[str, Callable]:
    """Compile the chain's FK kernels: scalar pose, all frames, batch."""
    scalar_ns = {'cos': math.cos, 'sin': math.sin, 'array': np.array}
    batch_ns = {'cos': np.cos, 'sin': np.sin}

    def pose_tuple(em):
        pose = cg.flat_pose(*cg.symbolic_frames(chain, em)[-1])
        return '(' + ', '.join(cg.code(e) for e in pose) + ')'

    def pose_matrix(em):
        entries = ', '.join(cg.code(e) for e in cg.flat_pose(*cg.symbolic_frames(chain, em)[-1]))
        return f'array([{entries}, {cg.HOMOGENEOUS_ROW}]).reshape(4, 4)'

    def all_frames(em):
        frames = cg.symbolic_frames(chain, em)
        entries = ', '.join(
            ', '.join(cg.code(e) for e in cg.flat_pose(R, p)) + ', ' + cg.HOMOGENEOUS_ROW
            for R, p in frames)
        return f'array([{entries}]).reshape({len(frames)}, 4, 4)'

    def batch_pose(em):
        R, p = cg.symbolic_frames(chain, em)[-1]
        return [(f':, {k}, {j}', e) for k in range(3) for j, e in enumerate((*R[k], p[k]))]

    def batch_rows(em):
        return list(enumerate(cg.flat_pose(*cg.symbolic_frames(chain, em)[-1])))

    return {
        'pose_tuple': cg.compile_source(cg.scalar_source(chain, 'fk_tuple', pose_tuple),
                               'fk_tuple', scalar_ns),
        'pose_matrix': cg.compile_source(cg.scalar_source(chain, 'fk_fast', pose_matrix),
                                'fk_fast', scalar_ns),
        'all_frames': cg.compile_source(cg.scalar_source(chain, 'fk_all', all_frames),
                               'fk_all', scalar_ns),
        # out (N, 4, 4) from Qt (n, N), and out (12, N) row-major entries as rows.
        'batch_pose': cg.compile_source(cg.batch_source(chain, 'fk_batch', batch_pose),
                                        'fk_batch', batch_ns),
        'batch_rows': cg.compile_source(cg.batch_source(chain, 'fk_rows', batch_rows),
                                        'fk_rows', batch_ns),
    }


# --- the chain ---------------------------------------------------------------

def _field(mapping: Mapping, key: str, where: str):
    if not isinstance(mapping, Mapping):
        raise ValueError(f'{where} must be a mapping, got {type(mapping).__name__}')
    if key not in mapping:
        raise ValueError(f'missing field {where}.{key}')
    return mapping[key]


_ROBOT_KEYS = frozenset(('name', 'joints', 'base', 'tool', 'collision'))
_JOINT_KEYS = frozenset(('name', 'type', 'dh', 'limits', 'link', 'home'))
_DH_KEYS = frozenset(('a', 'd', 'alpha', 'theta_offset'))
_LIMIT_KEYS = frozenset(('lower', 'upper', 'velocity', 'effort'))
_LINK_KEYS = frozenset(('mass', 'com', 'inertia'))
_POSE_KEYS = frozenset(('xyz', 'rpy'))


def _known(mapping, keys: frozenset, where: str) -> None:
    """Refuse a key not in ``keys``: a misspelled optional field would silently default."""
    if not isinstance(mapping, Mapping):
        return      # _field says what it should be
    unknown = sorted(str(k) for k in mapping if k not in keys)
    if unknown:
        raise ValueError(f'{where}: unknown field(s) {", ".join(unknown)} '
                         f'(known: {", ".join(sorted(keys))})')


def _number(mapping: Mapping, key: str, where: str, default: float | None = None) -> float:
    if default is not None and (not isinstance(mapping, Mapping) or key not in mapping):
        return default
    value = _field(mapping, key, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{where}.{key} must be a number, got {value!r}')
    return as_finite_scalar(value, f'{where}.{key}')


def _vector(mapping: Mapping, key: str, where: str, n: int, default=None) -> np.ndarray:
    if default is not None and (not isinstance(mapping, Mapping) or key not in mapping):
        return np.array(default, dtype=float)
    value = _field(mapping, key, where)
    if (not isinstance(value, Sequence) or isinstance(value, str)
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
        raise ValueError(f'{where}.{key} must be a list of {n} numbers, got {value!r}')
    return as_finite_array(value, f'{where}.{key}', (n,))


def _pose_from_dict(value, where: str) -> np.ndarray:
    """``{'xyz': [m], 'rpy': [rad]}`` (R = Rz(yaw) Ry(pitch) Rx(roll)) to (4, 4)."""
    T = np.eye(4)
    if value is None:
        return T
    _known(value, _POSE_KEYS, where)
    T[:3, 3] = _vector(value, 'xyz', where, 3, default=(0.0, 0.0, 0.0))
    T[:3, :3] = rpy_to_rot(*_vector(value, 'rpy', where, 3, default=(0.0, 0.0, 0.0)))
    return T


def _inertia_matrix(values: np.ndarray) -> np.ndarray:
    """``[Ixx, Iyy, Izz, Ixy, Iyz, Ixz]`` to the symmetric (3, 3) tensor."""
    ixx, iyy, izz, ixy, iyz, ixz = values
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _frozen(arr) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class SerialChain:
    """An n-joint serial chain in standard DH form, with limits and link inertia.

    All arrays are read-only float64, SI units (m, rad, kg, kg m^2, N m, rad/s;
    m and m/s for prismatic joints). ``mass[i]``, ``com[i]`` (3,) and
    ``inertia[i]`` (3, 3, about the centre of mass) describe link ``i + 1`` in
    DH frame ``i + 1``, as in Corke's tables.

    Besides the validated methods, a chain carries ``fk_fast(q)``: the same
    pose as ``fk`` with no input checks (``q`` any length-n sequence of finite
    floats), for hot loops.

    >>> chain = SerialChain.from_dict({'name': 'planar_2r', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}},
    ...     {'name': 'j2', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0}}]})
    >>> chain.fk([0.0, math.pi / 2])[:3, 3].round(12)
    array([1., 1., 0.])
    """

    name: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    theta_offset: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    base: np.ndarray = field(default_factory=lambda: _frozen(np.eye(4)))
    tool: np.ndarray = field(default_factory=lambda: _frozen(np.eye(4)))

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for name in ('a', 'd', 'alpha', 'theta_offset', 'lower', 'upper',
                     'velocity_limit', 'effort_limit', 'mass'):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
            if getattr(self, name).shape != (n,):
                raise ValueError(f'{name} must have shape ({n},), got {getattr(self, name).shape}')
        for name, shape in (('com', (n, 3)), ('inertia', (n, 3, 3)),
                            ('base', (4, 4)), ('tool', (4, 4))):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
            if getattr(self, name).shape != shape:
                raise ValueError(f'{name} must have shape {shape}, got {getattr(self, name).shape}')
        bad = [t for t in self.joint_types if t not in JOINT_TYPES]
        if bad or len(self.joint_types) != n:
            raise ValueError(f'joint_types must be {n} of {JOINT_TYPES}, got {self.joint_types}')
        if np.any(self.lower > self.upper):
            raise ValueError(f'joint limits: lower > upper for {self.lower} / {self.upper}')
        kernels = _kinematics_kernels(self)
        object.__setattr__(self, 'fk_fast', kernels['pose_matrix'])
        object.__setattr__(self, '_kernels', kernels)

    # --- construction ---------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping, *, require_limits: bool = False) -> SerialChain:
        """Build a chain from a plain dict in SI units (the robot YAML after unit conversion).

        Layout: ``name``; ``joints``, a list of mappings with ``name``,
        ``type`` ('revolute' | 'prismatic'), ``dh: {a, d, alpha,
        theta_offset?}``, ``limits: {lower, upper, velocity?, effort?}``,
        ``link?: {mass, com: [3], inertia: [Ixx, Iyy, Izz, Ixy, Iyz, Ixz]}``;
        optional ``base`` and ``tool`` as ``{xyz: [3], rpy: [3]}``. Fields
        marked ? default to 0 (inf for velocity and effort limits; with
        ``require_limits``, as a robot file is read, they must be given). A
        velocity or effort limit must be > 0. A missing, ill-typed or unknown
        field (a misspelled ``velocty`` would otherwise mean "unlimited")
        raises ``ValueError`` naming it. A joint's ``home`` and the robot's
        ``collision`` block are the config layer's (``load_home_q``, ``load_link_radii``)
        and are let through.

        >>> SerialChain.from_dict({'name': 'x', 'joints': [{'name': 'j1', 'type': 'revolute'}]})
        Traceback (most recent call last):
        ...
        ValueError: missing field joints[0].dh
        """
        _known(data, _ROBOT_KEYS, 'robot')
        name = _field(data, 'name', 'robot')
        if not isinstance(name, str):
            raise ValueError(f'robot.name must be a string, got {name!r}')
        joints = _field(data, 'joints', 'robot')
        if not isinstance(joints, Sequence) or isinstance(joints, str) or not joints:
            raise ValueError(f'robot.joints must be a non-empty list, got {joints!r}')
        cols: dict[str, list] = {k: [] for k in (
            'joint_names', 'joint_types', 'a', 'd', 'alpha', 'theta_offset', 'lower', 'upper',
            'velocity_limit', 'effort_limit', 'mass', 'com', 'inertia')}
        for i, joint in enumerate(joints):
            where = f'joints[{i}]'
            jname = _field(joint, 'name', where)
            jtype = _field(joint, 'type', where)
            if not isinstance(jname, str):
                raise ValueError(f'{where}.name must be a string, got {jname!r}')
            if jtype not in JOINT_TYPES:
                raise ValueError(f'{where}.type must be one of {JOINT_TYPES}, got {jtype!r}')
            _known(joint, _JOINT_KEYS, where)
            dh = _field(joint, 'dh', where)
            limits = _field(joint, 'limits', where)
            link = joint.get('link', {})
            _known(dh, _DH_KEYS, f'{where}.dh')
            _known(limits, _LIMIT_KEYS, f'{where}.limits')
            _known(link, _LINK_KEYS, f'{where}.link')
            cols['joint_names'].append(jname)
            cols['joint_types'].append(jtype)
            for key in ('a', 'd', 'alpha'):
                cols[key].append(_number(dh, key, f'{where}.dh'))
            cols['theta_offset'].append(_number(dh, 'theta_offset', f'{where}.dh', 0.0))
            for key in ('lower', 'upper'):
                cols[key].append(_number(limits, key, f'{where}.limits'))
            if cols['lower'][-1] > cols['upper'][-1]:
                raise ValueError(f'{where}.limits: lower {cols["lower"][-1]} > upper '
                                 f'{cols["upper"][-1]}')
            for key, col in (('velocity', 'velocity_limit'), ('effort', 'effort_limit')):
                value = _number(limits, key, f'{where}.limits',
                                None if require_limits else math.inf)
                if not value > 0:
                    raise ValueError(f'{where}.limits.{key} must be > 0, got {value}')
                cols[col].append(value)
            cols['mass'].append(_number(link, 'mass', f'{where}.link', 0.0))
            if cols['mass'][-1] < 0:
                raise ValueError(f'{where}.link.mass must be >= 0, got {cols["mass"][-1]}')
            cols['com'].append(_vector(link, 'com', f'{where}.link', 3, (0.0, 0.0, 0.0)))
            cols['inertia'].append(_inertia_matrix(
                _vector(link, 'inertia', f'{where}.link', 6, (0.0,) * 6)))
        if len(set(cols['joint_names'])) != len(cols['joint_names']):
            raise ValueError(f'robot.joints: joint names must be unique, got {cols["joint_names"]}')
        return cls(name=name, joint_names=tuple(cols.pop('joint_names')),
                   joint_types=tuple(cols.pop('joint_types')),
                   base=_pose_from_dict(data.get('base'), 'base'),
                   tool=_pose_from_dict(data.get('tool'), 'tool'),
                   **{k: np.array(v, dtype=float) for k, v in cols.items()})

    # --- queries --------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def __repr__(self) -> str:
        return f'SerialChain({self.name!r}, n={self.n})'

    def check_q(self, q, name: str = 'q') -> list[float]:
        """Validate joint values ``q`` (n,) and return them as a list of floats.

        >>> SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j', 'type': 'prismatic',
        ...     'dh': {'a': 0, 'd': 0, 'alpha': 0}, 'limits': {'lower': 0, 'upper': 1}}]}
        ...     ).check_q([float('nan')])
        Traceback (most recent call last):
        ...
        ValueError: q contains NaN or Inf: [nan]
        """
        if type(q) is np.ndarray and q.shape == (self.n,) and q.dtype == np.float64:
            vals = q.tolist()
            # A non-finite entry makes the sum non-finite.
            if math.isfinite(sum(vals)):
                return vals
        return as_finite_array(q, name, (self.n,)).tolist()

    def decoupling_issue(self) -> str | None:
        """Why kinematic decoupling does not apply to this chain, or None when it does.

        Decoupling (closed-form IK, the J11/J22 singularity split) needs a
        PUMA-type arm: six revolute joints, ``z0 _|_ z1`` (alpha1 = +-pi/2),
        ``z1 || z2`` (alpha2 = 0), alpha3 = +-pi/2, ``a2 != 0``, and a
        spherical wrist (alpha4, alpha5 = +-pi/2, a4 = a5 = d5 = 0: z3, z4, z5
        meet at the wrist centre, the origin of frame 4).

        >>> SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j', 'type': 'prismatic',
        ...     'dh': {'a': 0, 'd': 0, 'alpha': 0}, 'limits': {'lower': 0, 'upper': 1}}]}
        ...     ).decoupling_issue()
        'needs 6 joints, got 1'
        """
        if self.n != 6:
            return f'needs 6 joints, got {self.n}'
        if any(t != 'revolute' for t in self.joint_types):
            return f'needs 6 revolute joints, got {self.joint_types}'
        cos_alpha = [cg.snap(math.cos(x)) for x in self.alpha]
        for i in (0, 2, 3, 4):
            if cos_alpha[i] != 0.0:
                return f'needs alpha{i + 1} = +-pi/2, got {self.alpha[i]}'
        if cg.snap(math.sin(self.alpha[1])) != 0.0 or cos_alpha[1] != 1.0:
            return f'needs alpha2 = 0, got {self.alpha[1]}'
        if self.a[1] == 0.0:
            return 'needs a2 != 0'
        if self.a[2] == 0.0 and self.d[3] == 0.0:
            return 'needs a3 or d4 != 0 (a forearm)'
        if self.a[3] != 0.0 or self.a[4] != 0.0 or self.d[4] != 0.0:
            return 'needs a spherical wrist: a4 = a5 = d5 = 0'
        return None

    def within_limits(self, q, *, tol: float = 0.0) -> bool:
        """True when every joint value of ``q`` (n,) is within its limits (+- ``tol``).

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.within_limits([0.5]), chain.within_limits([1.5])
        (True, False)
        """
        q = np.asarray(self.check_q(q))
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def clamp_to_limits(self, q) -> np.ndarray:
        """``q`` (n,) with every joint value clipped into its limits.

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.clamp_to_limits([1.5])
        array([1.])
        """
        return np.clip(np.asarray(self.check_q(q)), self.lower, self.upper)

    # --- forward kinematics ---------------------------------------------------

    def fk(self, q) -> np.ndarray:
        """Tool pose ``T = base A_1(q_1) ... A_n(q_n) tool`` (4, 4) in the base frame.

        ``q`` (n,): rad for revolute joints, m for prismatic ones.

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0.5, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.fk([0.25])[:3, 3]
        array([0.  , 0.  , 0.75])
        """
        return self.fk_fast(self.check_q(q))

    def fk_all(self, q, *, include_tool: bool = False) -> np.ndarray:
        """Every DH frame 0..n in the base frame, (n+1, 4, 4); with the tool frame last
        when ``include_tool`` (n+2, 4, 4). Frame 0 is ``base``.

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0.5, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.fk_all([0.25]).shape, chain.fk_all([0.25], include_tool=True).shape
        ((2, 4, 4), (3, 4, 4))
        """
        frames = self._kernels['all_frames'](self.check_q(q))
        return frames if include_tool else frames[:-1]

    def fk_batch(self, Q) -> np.ndarray:
        """Tool poses (N, 4, 4) for joint values ``Q`` (N, n), vectorised.

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0.5, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.fk_batch([[0.0], [0.25]])[:, 2, 3]
        array([0.5 , 0.75])
        """
        Q = as_finite_array(Q, 'Q', (None, self.n))
        return self.fk_batch_fast(Q)

    def fk_batch_fast(self, Q: np.ndarray) -> np.ndarray:
        """``fk_batch`` without input checks: ``Q`` a finite float array (N, n).

        >>> chain = SerialChain.from_dict({'name': 'p', 'joints': [{'name': 'j',
        ...     'type': 'prismatic', 'dh': {'a': 0, 'd': 0.5, 'alpha': 0},
        ...     'limits': {'lower': 0, 'upper': 1}}]})
        >>> chain.fk_batch_fast(np.zeros((3, 1))).shape
        (3, 4, 4)
        """
        N = Q.shape[0]
        out = np.empty((N, 4, 4))
        out[:, 3, :] = (0.0, 0.0, 0.0, 1.0)
        kernel = self._kernels['batch_pose']
        for start in range(0, N, _BATCH_CHUNK):
            stop = min(start + _BATCH_CHUNK, N)
            kernel(np.ascontiguousarray(Q[start:stop].T), out[start:stop])
        return out
