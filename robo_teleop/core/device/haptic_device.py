"""The haptic master device: a Geomagic Touch class arm with a passive gimbal.

Kinematics (frames: ``master_base`` on the base plate, z up along the base
yaw axis, x forward; REP 103). Joints, all revolute:

    1 base yaw about z_base          (actuated: encoder, capstan, DC motor)
    2 shoulder pitch, + lifts the arm (actuated)
    3 elbow pitch relative to the upper arm, + lifts the forearm (actuated)
    4, 5, 6 gimbal yaw, pitch, roll (passive: potentiometers)

The shoulder sits ``shoulder_height`` above the base plate; the upper arm
(``upper_arm``) and forearm (``forearm``) lengths are in the plane of joint
1. With ``r = l_1 cos q2 + l_2 cos(q2 + q3)`` (the reach) the handle point is

    p = (r cos q1,  r sin q1,  h + l_1 sin q2 + l_2 sin(q2 + q3)).

The handle point (origin of ``master_handle``) is the gimbal centre, where
the three gimbal axes meet: the point a Touch reports and where its force
acts. So the gimbal joints add no linear velocity, three motors suffice for
a 3-D force, and ``J[:3, :3]`` is the positional Jacobian of the actuated
joints. The gimbal zero is chosen so that the handle frame equals
``master_base`` at the home pose: ``R = R_3 R_3(home)^T R_z(q4) R_y(q5) R_x(q6)``
with ``R_3 = R_z(q1) R_y(-(q2 + q3))`` the forearm's orientation; the
stylus points along x_handle. Gimbal pitch +-90 degrees is its singularity
(kept out by the joint limits).

Default numbers (config/devices/touch.yaml): h = 0.13 m, l_1 = l_2 = 0.133 m,
home q = (0, 45, -90) degrees (the arms orthogonal, the Touch's nominal
position), handle at (0.188, 0, 0.130) m. The joint limits are the joint
ranges the box 70 (x) x 160 (y) x 120 (z) mm centred at home needs, plus
two degrees: the box is reachable, a box 25 % longer along any axis is not.

Dynamics of the actuated joints (the Touch is counterbalanced, so no
gravity; velocity-product terms are left out, small at hand speeds):

    M(q) qdd = tau_motor + J^T w_hand - B qd - tau_c sign(qd) + tau_stop

``M = diag(joint_inertia[:3]) + m_handle J_v^T J_v``; the gimbal joints have
their own small diagonal inertia. Integration is semi-implicit: viscous
friction and the joint stops (a stiff spring-damper beyond each limit) are
implicit, so the stiff stops are stable at the device rate; Coulomb friction
may stop a joint but never reverse it (stiction when the load is below it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robo_teleop.core.device.dc_motor import CurrentAmplifier, DCMotor
from robo_teleop.core.device.potentiometer import Potentiometer
from robo_teleop.core.math.validation import (
    all_finite,
    as_finite_array,
    as_finite_scalar,
    as_finite_vector,
)

__all__ = [
    'JOINT_NAMES',
    'DeviceDynamics',
    'DeviceGeometry',
    'TouchParameters',
    'force_to_joint_torques',
    'handle_jacobian',
    'handle_pose',
    'handle_position',
    'handle_position_to_joints',
    'positional_jacobian',
]

JOINT_NAMES = tuple(f'master_joint_{i}' for i in range(1, 7))


@dataclass(frozen=True)
class DeviceGeometry:
    """Link lengths (m) and the actuated home pose (rad) of the device.

    >>> g = DeviceGeometry(shoulder_height=0.13, upper_arm=0.133, forearm=0.133,
    ...                    home=(0.0, math.pi / 4, -math.pi / 2))
    >>> handle_position(g.home, g).round(4)
    array([0.1881, 0.    , 0.13  ])
    """

    shoulder_height: float
    upper_arm: float
    forearm: float
    home: tuple[float, float, float]
    _home_align: np.ndarray = field(init=False, repr=False, compare=False)
    _home_align_rows: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ('shoulder_height', 'upper_arm', 'forearm'):
            value = as_finite_scalar(getattr(self, name), name)
            if value <= 0.0:
                raise ValueError(f'{name} must be > 0 m, got {value}')
        home = tuple(float(x) for x in as_finite_array(self.home, 'home', (3,)))
        object.__setattr__(self, 'home', home)
        object.__setattr__(self, '_home_align', _forearm_rotation(*home).T)
        object.__setattr__(self, '_home_align_rows',
                           tuple(tuple(row) for row in self._home_align.tolist()))

    @property
    def home_joints(self) -> np.ndarray:
        """All six joints (rad) at home: the actuated home and a zero gimbal."""
        return np.array([*self.home, 0.0, 0.0, 0.0])


def _forearm_rotation(q1: float, q2: float, q3: float) -> np.ndarray:
    """``R_z(q1) R_y(-(q2 + q3))``: the forearm frame, x along the forearm."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c, s = math.cos(q2 + q3), math.sin(q2 + q3)
    return np.array([[c1 * c, -s1, -c1 * s],
                     [s1 * c, c1, -s1 * s],
                     [s, 0.0, c]])


def _gimbal_rotation(q4: float, q5: float, q6: float) -> np.ndarray:
    """``R_z(q4) R_y(q5) R_x(q6)``."""
    c4, s4 = math.cos(q4), math.sin(q4)
    c5, s5 = math.cos(q5), math.sin(q5)
    c6, s6 = math.cos(q6), math.sin(q6)
    return np.array([[c4 * c5, c4 * s5 * s6 - s4 * c6, c4 * s5 * c6 + s4 * s6],
                     [s4 * c5, s4 * s5 * s6 + c4 * c6, s4 * s5 * c6 - c4 * s6],
                     [-s5, c5 * s6, c5 * c6]])


def _position(q1: float, q2: float, q3: float, g: DeviceGeometry) -> np.ndarray:
    r = g.upper_arm * math.cos(q2) + g.forearm * math.cos(q2 + q3)
    z = g.shoulder_height + g.upper_arm * math.sin(q2) + g.forearm * math.sin(q2 + q3)
    return np.array([r * math.cos(q1), r * math.sin(q1), z])


def _positional_jacobian(q1: float, q2: float, q3: float, g: DeviceGeometry) -> np.ndarray:
    c1, s1 = math.cos(q1), math.sin(q1)
    l1, l2 = g.upper_arm, g.forearm
    r = l1 * math.cos(q2) + l2 * math.cos(q2 + q3)
    dr2 = -l1 * math.sin(q2) - l2 * math.sin(q2 + q3)
    dr3 = -l2 * math.sin(q2 + q3)
    dz3 = l2 * math.cos(q2 + q3)
    return np.array([[-r * s1, dr2 * c1, dr3 * c1],
                     [r * c1, dr2 * s1, dr3 * s1],
                     [0.0, r, dz3]])



def handle_position(q, geometry: DeviceGeometry) -> np.ndarray:
    """Handle point (3,) (m) in ``master_base`` for the actuated joints ``q`` (3,) (rad).

    >>> g = DeviceGeometry(shoulder_height=0.1, upper_arm=0.1, forearm=0.1, home=(0, 0, 0))
    >>> handle_position([0.0, 0.0, 0.0], g)
    array([0.2, 0. , 0.1])
    """
    q = as_finite_vector(q, 'q', 3)
    return _position(q[0], q[1], q[2], geometry)


def handle_pose(q, geometry: DeviceGeometry) -> np.ndarray:
    """Pose (4, 4) of ``master_handle`` in ``master_base`` for all six joints ``q`` (rad).

    >>> g = DeviceGeometry(shoulder_height=0.13, upper_arm=0.133, forearm=0.133,
    ...                    home=(0.0, math.pi / 4, -math.pi / 2))
    >>> T = handle_pose(g.home_joints, g)
    >>> bool(np.allclose(T[:3, :3], np.eye(3))), T[:3, 3].round(4)
    (True, array([0.1881, 0.    , 0.13  ]))
    """
    q = as_finite_vector(q, 'q', 6)
    T = np.eye(4)
    T[:3, :3] = (_forearm_rotation(q[0], q[1], q[2]) @ geometry._home_align
                 @ _gimbal_rotation(q[3], q[4], q[5]))
    T[:3, 3] = _position(q[0], q[1], q[2], geometry)
    return T


def positional_jacobian(q, geometry: DeviceGeometry) -> np.ndarray:
    """``J_v`` (3, 3): handle-point velocity (m/s) per actuated joint rate (rad/s).

    >>> g = DeviceGeometry(shoulder_height=0.1, upper_arm=0.1, forearm=0.1, home=(0, 0, 0))
    >>> positional_jacobian([0.0, 0.0, 0.0], g) + 0.0   # + 0.0 turns -0. into 0.
    array([[0. , 0. , 0. ],
           [0.2, 0. , 0. ],
           [0. , 0.2, 0.1]])
    """
    q = as_finite_vector(q, 'q', 3)
    return _positional_jacobian(q[0], q[1], q[2], geometry)


def handle_jacobian(q, geometry: DeviceGeometry) -> np.ndarray:
    """Geometric Jacobian (6, 6) of the handle: ``[v; w] = J qd`` in ``master_base``.

    Column i is ``[z_i x (p - o_i); z_i]`` for revolute joint i; the gimbal
    axes pass through the handle point, so their linear rows are zero and
    ``J[:3, :3]`` is :func:`positional_jacobian`.

    >>> g = DeviceGeometry(shoulder_height=0.13, upper_arm=0.133, forearm=0.133,
    ...                    home=(0.0, math.pi / 4, -math.pi / 2))
    >>> J = handle_jacobian(g.home_joints, g)
    >>> J[3:, :].round(3)     # joint axes: z, -y, -y, then the gimbal's z, y, x
    array([[ 0.,  0.,  0.,  0.,  0.,  1.],
           [ 0., -1., -1.,  0.,  1.,  0.],
           [ 1.,  0.,  0.,  1.,  0.,  0.]])
    """
    return _jacobian(as_finite_vector(q, 'q', 6), geometry)


def _jacobian(q: np.ndarray, geometry: DeviceGeometry) -> np.ndarray:
    J = np.zeros((6, 6))
    J[:3, :3] = _positional_jacobian(q[0], q[1], q[2], geometry)
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    J[3:, 0] = (0.0, 0.0, 1.0)
    J[3:, 1] = J[3:, 2] = (s1, -c1, 0.0)
    R = _forearm_rotation(q[0], q[1], q[2]) @ geometry._home_align
    J[3:, 3] = R[:, 2]
    c4, s4 = math.cos(q[3]), math.sin(q[3])
    R4 = R @ np.array([[c4, -s4, 0.0], [s4, c4, 0.0], [0.0, 0.0, 1.0]])
    J[3:, 4] = R4[:, 1]
    c5, s5 = math.cos(q[4]), math.sin(q[4])
    J[3:, 5] = R4 @ np.array([c5, 0.0, -s5])
    return J


def _pose_and_jacobian(q: np.ndarray, g: DeviceGeometry) -> tuple[np.ndarray, np.ndarray]:
    """:func:`handle_pose` and :func:`handle_jacobian` at once for the 1 kHz loop: one set of
    sines and cosines, scalar arithmetic, no validation (``q`` (6,) finite floats)."""
    q1, q2, q3, q4, q5, q6 = q.tolist()
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    c4, s4 = math.cos(q4), math.sin(q4)
    c5, s5 = math.cos(q5), math.sin(q5)
    c6, s6 = math.cos(q6), math.sin(q6)
    l1, l2 = g.upper_arm, g.forearm
    # The forearm rotation (see _forearm_rotation) times the home alignment: R_3 R_3(home)^T.
    (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = g._home_align_rows
    f00, f01, f02 = c1 * c23, -s1, -c1 * s23
    f10, f11, f12 = s1 * c23, c1, -s1 * s23
    f20, f22 = s23, c23
    a00 = f00 * h00 + f01 * h10 + f02 * h20
    a01 = f00 * h01 + f01 * h11 + f02 * h21
    a02 = f00 * h02 + f01 * h12 + f02 * h22
    a10 = f10 * h00 + f11 * h10 + f12 * h20
    a11 = f10 * h01 + f11 * h11 + f12 * h21
    a12 = f10 * h02 + f11 * h12 + f12 * h22
    a20 = f20 * h00 + f22 * h20
    a21 = f20 * h01 + f22 * h21
    a22 = f20 * h02 + f22 * h22
    # The gimbal R_z(q4) R_y(q5) R_x(q6) (see _gimbal_rotation).
    g00, g01, g02 = c4 * c5, c4 * s5 * s6 - s4 * c6, c4 * s5 * c6 + s4 * s6
    g10, g11, g12 = s4 * c5, s4 * s5 * s6 + c4 * c6, s4 * s5 * c6 - c4 * s6
    g20, g21, g22 = -s5, c5 * s6, c5 * c6
    r = l1 * c2 + l2 * c23
    z = g.shoulder_height + l1 * s2 + l2 * s23
    T = np.array([
        [a00 * g00 + a01 * g10 + a02 * g20, a00 * g01 + a01 * g11 + a02 * g21,
         a00 * g02 + a01 * g12 + a02 * g22, r * c1],
        [a10 * g00 + a11 * g10 + a12 * g20, a10 * g01 + a11 * g11 + a12 * g21,
         a10 * g02 + a11 * g12 + a12 * g22, r * s1],
        [a20 * g00 + a21 * g10 + a22 * g20, a20 * g01 + a21 * g11 + a22 * g21,
         a20 * g02 + a21 * g12 + a22 * g22, z],
        [0.0, 0.0, 0.0, 1.0]])
    dr2 = -l1 * s2 - l2 * s23
    dr3 = -l2 * s23
    dz3 = l2 * c23
    # Gimbal axes: z of R_3 R_3(home)^T; y after the yaw; x after yaw and pitch (as _jacobian).
    b0, b1, b2 = c4 * a00 + s4 * a01, c4 * a10 + s4 * a11, c4 * a20 + s4 * a21
    J = np.array([
        [-r * s1, dr2 * c1, dr3 * c1, 0.0, 0.0, 0.0],
        [r * c1, dr2 * s1, dr3 * s1, 0.0, 0.0, 0.0],
        [0.0, r, dz3, 0.0, 0.0, 0.0],
        [0.0, s1, s1, a02, c4 * a01 - s4 * a00, c5 * b0 - s5 * a02],
        [0.0, -c1, -c1, a12, c4 * a11 - s4 * a10, c5 * b1 - s5 * a12],
        [1.0, 0.0, 0.0, a22, c4 * a21 - s4 * a20, c5 * b2 - s5 * a22]])
    return T, J


def handle_position_to_joints(p, geometry: DeviceGeometry) -> np.ndarray:
    """Actuated joints (3,) (rad) that put the handle at ``p`` (3,) (m): closed form, elbow up.

    Base yaw from the direction of ``p``, then the planar two-link solution
    with the forearm bent down (``q3 <= 0``), as on the device. Raises
    ``ValueError`` if ``p`` is out of reach or on the base axis.

    >>> g = DeviceGeometry(shoulder_height=0.13, upper_arm=0.133, forearm=0.133,
    ...                    home=(0.0, math.pi / 4, -math.pi / 2))
    >>> np.degrees(handle_position_to_joints([0.18809, 0.0, 0.13], g)).round(2)
    array([  0.,  45., -90.])
    """
    p = as_finite_array(p, 'p', (3,))
    r = math.hypot(p[0], p[1])
    if r < 1e-9:
        raise ValueError(f'p is on the base yaw axis (yaw undefined): {p}')
    l1, l2 = geometry.upper_arm, geometry.forearm
    dz = p[2] - geometry.shoulder_height
    cos_q3 = (r * r + dz * dz - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= cos_q3 <= 1.0:
        raise ValueError(f'p is out of reach of the device: {p} '
                         f'(distance {math.hypot(r, dz):.4f} m from the shoulder)')
    q3 = -math.acos(cos_q3)
    q2 = math.atan2(dz, r) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
    return np.array([math.atan2(p[1], p[0]), q2, q3])


def force_to_joint_torques(J, F) -> np.ndarray:
    """Joint torques ``tau = J^T F`` (statics) for a force or wrench ``F`` at the handle.

    ``J`` (3, n) with a force (3,) (N), or (6, n) with a wrench (6,) (N, N m).

    >>> force_to_joint_torques([[0.0, 0.0], [0.2, 0.0], [0.0, 0.1]], [1.0, 2.0, 3.0])
    array([0.4, 0.3])
    """
    J = as_finite_array(J, 'J', (None, None))
    F = as_finite_array(F, 'F', (J.shape[0],))
    if J.shape[0] not in (3, 6):
        raise ValueError(f'J must have 3 or 6 rows (force or wrench), got {J.shape}')
    return J.T @ F


class _Fields:
    """Reads a nested config dict, naming the full path of a missing, bad or unknown field."""

    def __init__(self, d, path: str) -> None:
        if not isinstance(d, dict):
            raise ValueError(f'device config: {path or "top level"} must be a mapping, '
                             f'got {type(d).__name__}')
        self.d, self.path = d, path
        self._read: set = set()
        self._subs: list[_Fields] = []

    def refuse_unknown(self) -> None:
        """Raise on a key no reader asked for (a misspelling would go unnoticed)."""
        unknown = sorted(str(k) for k in self.d if k not in self._read)
        if unknown:
            raise ValueError(f'device config: unknown field(s) '
                             f'{", ".join(self._name(k) for k in unknown)}')
        for sub in self._subs:
            sub.refuse_unknown()

    def _name(self, key: str) -> str:
        return f'{self.path}.{key}' if self.path else key

    def sub(self, key: str) -> _Fields:
        sub = _Fields(self._raw(key), self._name(key))
        self._subs.append(sub)
        return sub

    def _raw(self, key: str):
        if key not in self.d:
            raise ValueError(f'device config: missing field {self._name(key)}')
        self._read.add(key)
        return self.d[key]

    def scalar(self, key: str, *, minimum: float | None = 0.0, strict: bool = True) -> float:
        name = self._name(key)
        value = self._raw(key)
        try:
            x = as_finite_scalar(value, name)
        except ValueError as exc:
            raise ValueError(f'device config: {exc}') from None
        if minimum is not None and (x <= minimum if strict else x < minimum):
            raise ValueError(f'device config: {name} must be {">" if strict else ">="} '
                             f'{minimum}, got {x}')
        return x

    def array(self, key: str, shape, *, minimum: float | None = None,
              strict: bool = False) -> np.ndarray:
        name = self._name(key)
        value = self._raw(key)
        try:
            arr = as_finite_array(value, name, shape)
        except ValueError as exc:
            raise ValueError(f'device config: {exc}') from None
        if minimum is not None and np.any(arr <= minimum if strict else arr < minimum):
            raise ValueError(f'device config: {name} must be all {">" if strict else ">="} '
                             f'{minimum}, got {arr.tolist()}')
        arr.setflags(write=False)
        return arr

    def integer(self, key: str, lo: int, hi: int) -> int:
        value = self._raw(key)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(f'device config: {self._name(key)} must be an integer in '
                             f'[{lo}, {hi}], got {value!r}')
        return value


@dataclass(frozen=True)
class TouchParameters:
    """The device data table (config/devices/touch.yaml), SI units; build with :meth:`from_dict`.

    Arrays of three are per actuated joint, of six per joint (gimbal last).
    ``joint_inertia`` includes each motor's reflected rotor inertia
    ``N^2 J_rotor``.
    """

    geometry: DeviceGeometry
    joint_limits: np.ndarray          # (6, 2) rad, [lower, upper]
    cycles_per_rev: float             # motor encoder, cycles per motor revolution
    counter_bits: int
    capstan_radius: np.ndarray        # (3,) m
    drum_radius: np.ndarray           # (3,) m
    transmission_efficiency: float
    motor_direction: np.ndarray       # (3,) +-1: motor angle = direction * N * joint angle
    motor: DCMotor
    amplifier: CurrentAmplifier
    potentiometers: tuple[Potentiometer, Potentiometer, Potentiometer]
    joint_inertia: np.ndarray         # (6,) kg m^2
    handle_mass: float                # kg, at the handle point
    viscous_friction: np.ndarray      # (6,) N m s/rad
    coulomb_friction: np.ndarray      # (6,) N m
    stop_stiffness: float             # N m/rad
    stop_damping: float               # N m s/rad
    peak_force: float                 # N
    max_stiffness: float              # N/m, the stiffest virtual spring the device renders stably
    max_damping: float                # N s/m, the most virtual damping it renders stably
    rate_hz: float
    velocity_cutoff_hz: float

    @property
    def ratio(self) -> np.ndarray:
        """Capstan reductions ``N = r_drum / r_capstan`` (3,)."""
        return self.drum_radius / self.capstan_radius

    @property
    def home_position(self) -> np.ndarray:
        """Handle point (3,) (m) at the home pose: the workspace centre."""
        return handle_position(self.geometry.home, self.geometry)

    @property
    def max_joint_torque(self) -> np.ndarray:
        """Joint torques (3,) (N m) at the amplifier's current limit: ``eta N k_t i_max``."""
        return (self.transmission_efficiency * self.ratio * self.motor.k_t
                * self.amplifier.current_limit)

    @classmethod
    def from_dict(cls, d: dict) -> TouchParameters:
        """Parse the device table; a missing, bad or unknown field raises ``ValueError``
        naming it (every field is required; limits and rates must be > 0)."""
        top = _Fields(d, '')
        g = top.sub('geometry')
        geometry = DeviceGeometry(
            shoulder_height=g.scalar('shoulder_height'), upper_arm=g.scalar('upper_arm'),
            forearm=g.scalar('forearm'), home=tuple(g.array('home', (3,))))
        limits = top.array('joint_limits', (6, 2))
        bad = np.flatnonzero(limits[:, 1] <= limits[:, 0])
        if bad.size:
            raise ValueError(f'device config: joint_limits[{bad[0]}] must be [lower, upper] '
                             f'with upper > lower, got {limits[bad[0]].tolist()}')
        home = geometry.home_joints
        outside = np.flatnonzero((home < limits[:, 0]) | (home > limits[:, 1]))
        if outside.size:
            raise ValueError(f'device config: geometry.home joint {outside[0]} '
                             f'({home[outside[0]]:.4f} rad) is outside '
                             f'joint_limits[{outside[0]}]')
        enc = top.sub('encoder')
        tr = top.sub('transmission')
        direction = tr.array('motor_direction', (3,))
        if not np.all(np.abs(direction) == 1.0):
            raise ValueError(f'device config: transmission.motor_direction must be +1 or -1 '
                             f'per joint, got {direction.tolist()}')
        efficiency = tr.scalar('efficiency')
        if efficiency > 1.0:
            raise ValueError(f'device config: transmission.efficiency must be in (0, 1], '
                             f'got {efficiency}')
        m = top.sub('motor')
        a = top.sub('amplifier')
        p = top.sub('potentiometer')
        pot_ranges = p.array('angle_range', (3, 2))
        pots = []
        for i, (lo, hi) in enumerate(pot_ranges):
            if not hi > lo:
                raise ValueError(f'device config: potentiometer.angle_range[{i}] must be '
                                 f'[min, max] with max > min, got {[lo, hi]}')
            if limits[3 + i, 0] < lo or limits[3 + i, 1] > hi:
                raise ValueError(f'device config: joint_limits[{3 + i}] must lie inside '
                                 f'potentiometer.angle_range[{i}] (the pot cannot read '
                                 f'beyond its track)')
            pots.append(Potentiometer(angle_min=float(lo), angle_max=float(hi),
                                      v_in=p.scalar('v_in'), v_ref=p.scalar('v_ref'),
                                      bits=p.integer('adc_bits', 1, 32),
                                      noise_std=p.scalar('noise_std', strict=False)))
        dyn = top.sub('dynamics')
        params = cls(
            geometry=geometry,
            joint_limits=limits,
            cycles_per_rev=enc.scalar('cycles_per_rev'),
            counter_bits=enc.integer('counter_bits', 8, 62),
            capstan_radius=tr.array('capstan_radius', (3,), minimum=0.0, strict=True),
            drum_radius=tr.array('drum_radius', (3,), minimum=0.0, strict=True),
            transmission_efficiency=efficiency,
            motor_direction=direction,
            motor=DCMotor(resistance=m.scalar('resistance'),
                          inductance=m.scalar('inductance', strict=False),
                          k_t=m.scalar('k_t'), k_v=m.scalar('k_v')),
            amplifier=CurrentAmplifier(r_sense=a.scalar('r_sense'),
                                       current_limit=a.scalar('current_limit'),
                                       supply_voltage=a.scalar('supply_voltage'),
                                       loop_gain=a.scalar('loop_gain', strict=False)),
            potentiometers=tuple(pots),
            joint_inertia=dyn.array('joint_inertia', (6,), minimum=0.0, strict=True),
            handle_mass=dyn.scalar('handle_mass', strict=False),
            viscous_friction=dyn.array('viscous_friction', (6,), minimum=0.0),
            coulomb_friction=dyn.array('coulomb_friction', (6,), minimum=0.0),
            stop_stiffness=dyn.scalar('stop_stiffness'),
            stop_damping=dyn.scalar('stop_damping', strict=False),
            peak_force=top.scalar('peak_force'),
            max_stiffness=top.scalar('max_stiffness'),
            max_damping=top.scalar('max_damping'),
            rate_hz=top.scalar('rate_hz'),
            velocity_cutoff_hz=top.scalar('velocity_cutoff_hz'),
        )
        top.refuse_unknown()
        return params


class DeviceDynamics:
    """Joint-space dynamics of the device, stepped with the measured ``dt``.

    State: joint angles :attr:`q` (6,) (rad) and rates :attr:`qd` (6,) (rad/s).
    Steps longer than ``max_step`` are split (the hand force and motor
    torques are held over the step).

    >>> from robo_teleop.config.device import load_device_config
    >>> dev = DeviceDynamics(load_device_config())     # at home, at rest
    >>> x0 = dev.handle_pose()[:3, 3].copy()
    >>> dev.step(0.1)                                  # no force: it stays (counterbalanced)
    >>> bool(np.allclose(dev.handle_pose()[:3, 3], x0))
    True
    >>> dev.step(0.1, hand_force=[0.0, 1.0, 0.0])      # the hand pushes 1 N along y for 0.1 s
    >>> dy = dev.handle_pose()[1, 3] - x0[1]
    >>> bool(0.05 < dy < 0.15)                         # m: the handle is light
    True
    """

    def __init__(self, params: TouchParameters, q=None, *, max_step: float | None = None) -> None:
        self.params = params
        self.q = (params.geometry.home_joints if q is None
                  else as_finite_array(q, 'q', (6,)).copy())
        self.qd = np.zeros(6)
        self.max_step = 1.0 / params.rate_hz if max_step is None else float(max_step)
        if not self.max_step > 0.0:
            raise ValueError(f'max_step must be > 0 s, got {max_step}')
        self._lo = params.joint_limits[:, 0]
        self._hi = params.joint_limits[:, 1]
        self._inertia = np.diag(params.joint_inertia)
        # Scalars for the 1 kHz step (numpy calls on 3-vectors cost more than the arithmetic).
        self._limits = params.joint_limits.tolist()
        self._inertia_list = params.joint_inertia.tolist()
        self._viscous = params.viscous_friction.tolist()
        self._coulomb = params.coulomb_friction.tolist()
        self._kinematics_key: bytes | None = None
        self._kinematics: tuple[np.ndarray, np.ndarray] | None = None

    def pose_and_jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """Handle pose (4, 4) and Jacobian (6, 6) now, evaluated once per state (read only:
        the same arrays are returned until :attr:`q` changes)."""
        key = self.q.tobytes()
        if key != self._kinematics_key:
            if not all_finite(self.q):
                raise ValueError(f'q contains NaN or Inf: {self.q}')
            T, J = _pose_and_jacobian(self.q, self.params.geometry)
            T.setflags(write=False)
            J.setflags(write=False)
            self._kinematics, self._kinematics_key = (T, J), key
        return self._kinematics

    def handle_pose(self) -> np.ndarray:
        """Pose (4, 4) of the handle now."""
        return self.pose_and_jacobian()[0].copy()

    def handle_twist(self) -> np.ndarray:
        """Handle twist ``[v; w]`` (6,) (m/s, rad/s) now: ``J qd``."""
        return self.pose_and_jacobian()[1] @ self.qd

    def step(self, dt: float, *, motor_torques=(0.0, 0.0, 0.0), hand_force=(0.0, 0.0, 0.0),
             hand_torque=(0.0, 0.0, 0.0)) -> None:
        """Advance ``dt`` s (> 0) under joint torques from the motors (3,) (N m, at the joints),
        and a force (3,) (N) and torque (3,) (N m) the hand applies at the handle."""
        dt = as_finite_scalar(dt, 'dt')
        if dt <= 0.0:
            raise ValueError(f'dt must be > 0 s, got {dt}')
        tau_m = as_finite_array(motor_torques, 'motor_torques', (3,))
        wrench = np.concatenate([as_finite_array(hand_force, 'hand_force', (3,)),
                                 as_finite_array(hand_torque, 'hand_torque', (3,))])
        n = max(1, math.ceil(dt / self.max_step - 1e-9))
        for _ in range(n):
            self.step_unchecked(dt / n, tau_m, wrench)

    def step_unchecked(self, h: float, tau_m: np.ndarray, wrench: np.ndarray) -> None:
        """One integration step for the hot path, no validation and no splitting:
        ``0 < h <= max_step``, ``tau_m`` three finite floats (a sequence or array) and the
        hand ``wrench`` (6,) a finite float array.

        The matrix form, ``(M + h B + h^2 K) qd' = M qd + h (tau - K over)``, with
        ``M = diag(I) + m J_v^T J_v`` coupling only the arm joints, written out: the
        gimbal rows are scalar and the arm block is a 3 x 3 solved by Cramer's rule.
        """
        p = self.params
        J = self.pose_and_jacobian()[1]
        tau = (J.T @ wrench).tolist()
        t0, t1, t2 = tau_m
        tau[0] += t0
        tau[1] += t1
        tau[2] += t2
        q = self.q.tolist()
        qd = self.qd.tolist()
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = J[:3, :3].tolist()
        m = p.handle_mass
        inertia = self._inertia_list
        # M = diag(I) + m J_v^T J_v, symmetric
        m00 = inertia[0] + m * (a0 * a0 + b0 * b0 + c0 * c0)
        m11 = inertia[1] + m * (a1 * a1 + b1 * b1 + c1 * c1)
        m22 = inertia[2] + m * (a2 * a2 + b2 * b2 + c2 * c2)
        m01 = m * (a0 * a1 + b0 * b1 + c0 * c1)
        m02 = m * (a0 * a2 + b0 * b2 + c0 * c2)
        m12 = m * (a1 * a2 + b1 * b2 + c1 * c2)
        diag_m = [m00, m11, m22, *inertia[3:]]
        # Stops: a spring-damper beyond each limit, implicit like the viscous friction.
        lhs = [0.0] * 6          # the diagonal h b + h^2 k
        rhs = [0.0] * 6          # h (tau - k over), M qd added below
        for i in range(6):
            lo, hi = self._limits[i]
            over = q[i] - hi if q[i] > hi else (q[i] - lo if q[i] < lo else 0.0)
            b = self._viscous[i]
            if over != 0.0:
                k = p.stop_stiffness
                lhs[i] = h * (b + p.stop_damping) + h * h * k
                rhs[i] = h * (tau[i] - k * over)
            else:
                lhs[i] = h * b
                rhs[i] = h * tau[i]
        u, v, w = qd[0], qd[1], qd[2]
        r0 = m00 * u + m01 * v + m02 * w + rhs[0]
        r1 = m01 * u + m11 * v + m12 * w + rhs[1]
        r2 = m02 * u + m12 * v + m22 * w + rhs[2]
        d0, d1, d2 = m00 + lhs[0], m11 + lhs[1], m22 + lhs[2]
        # Cramer's rule on the symmetric arm block (positive definite: M is, and h B + h^2 K >= 0)
        k00 = d1 * d2 - m12 * m12
        k01 = m02 * m12 - m01 * d2
        k02 = m01 * m12 - m02 * d1
        k11 = d0 * d2 - m02 * m02
        k12 = m01 * m02 - d0 * m12
        k22 = d0 * d1 - m01 * m01
        det = d0 * k00 + m01 * k01 + m02 * k02
        new = [(k00 * r0 + k01 * r1 + k02 * r2) / det,
               (k01 * r0 + k11 * r1 + k12 * r2) / det,
               (k02 * r0 + k12 * r1 + k22 * r2) / det]
        for i in range(3, 6):
            mi = inertia[i]
            new.append((mi * qd[i] + rhs[i]) / (mi + lhs[i]))
        # Coulomb friction can stop a joint within the step but not reverse it.
        coulomb = self._coulomb
        for i in range(6):
            x = new[i]
            slow = h * coulomb[i] / diag_m[i]
            new[i] = math.copysign(max(abs(x) - slow, 0.0), x) if x != 0.0 else 0.0
        self.qd = np.array(new)
        self.q = np.array([q[i] + h * new[i] for i in range(6)])
