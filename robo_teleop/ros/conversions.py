"""Every message <-> numpy conversion of the graph, in one place.

ROS messages carry quaternions as (x, y, z, w); robo_teleop.core uses
(w, x, y, z). The reordering happens here and nowhere else. Readers of
messages validate what they read (finite values, names, sizes, unit
quaternions) and raise ``ValueError`` with a clear reason; the node turns
that into a rejection (DESIGN.md section 6).
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, PoseStamped, Twist, Wrench, WrenchStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from robo_teleop.core.math.quaternions import quat_to_rot, rot_to_quat
from robo_teleop.core.math.validation import all_finite

UNIT_QUAT_TOL = 1e-3   # a PoseStamped's quaternion farther than this from unit is refused

__all__ = [
    'JointStateDecoder', 'decode_pose_stamped', 'decode_wrench_stamped', 'raw_stamp',
    'JointStateEncoder', 'PoseStampedEncoder', 'TwistStampedEncoder', 'WrenchStampedEncoder',
    'encode_clock', 'encode_diagnostic_status', 'ns_to_stamp', 'raw_stamp_ns',
    'arrays_to_joint_trajectory', 'joint_trajectory_to_arrays', 'sec_to_duration',
    'arrays_to_pose', 'arrays_to_twist', 'arrays_to_wrench', 'joint_state_to_arrays',
    'make_joint_state', 'pose_to_arrays', 'pose_to_transform', 'sec_to_stamp',
    'stamp_to_sec', 'transform_to_pose', 'twist_to_arrays', 'wrench_to_arrays',
]


# -- time ---------------------------------------------------------------------
def stamp_to_sec(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time."""
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def ns_to_stamp(stamp_ns: int) -> Time:
    """Integer nanoseconds (``Clock.now().nanoseconds``) -> builtin_interfaces/Time, exactly."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def sec_to_duration(t: float) -> Duration:
    """Seconds -> builtin_interfaces/Duration."""
    sec = math.floor(t)
    return Duration(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


# -- joint trajectories -----------------------------------------------------------
def arrays_to_joint_trajectory(names: Sequence[str], times, positions, velocities,
                               accelerations) -> JointTrajectory:
    """(K,) times from start (s) and (K, n) knots -> trajectory_msgs/JointTrajectory."""
    msg = JointTrajectory(joint_names=list(names))
    for t, q, qd, qdd in zip(times, positions, velocities, accelerations):
        msg.points.append(JointTrajectoryPoint(
            positions=np.asarray(q, dtype=float).tolist(),
            velocities=np.asarray(qd, dtype=float).tolist(),
            accelerations=np.asarray(qdd, dtype=float).tolist(),
            time_from_start=sec_to_duration(float(t))))
    return msg


def joint_trajectory_to_arrays(msg: JointTrajectory, names: Sequence[str]
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times (K,) s, positions, velocities, accelerations (K, n)) of ``names``, by name.

    Empty velocities or accelerations of a point read as zeros. Raises
    ValueError for no points, other joint names, points of the wrong size or
    NaN/Inf.
    """
    if not msg.points:
        raise ValueError('trajectory has no points')
    got = list(msg.joint_names)
    if sorted(got) != sorted(names):
        raise ValueError(f'trajectory joints {got} are not {list(names)}')
    order = [got.index(n) for n in names]
    n, K = len(got), len(msg.points)
    pos, vel, acc = (np.zeros((K, n)) for _ in range(3))
    times = np.zeros(K)
    for k, pt in enumerate(msg.points):
        for field, out in (('positions', pos), ('velocities', vel), ('accelerations', acc)):
            values = getattr(pt, field)
            if len(values) == 0 and field != 'positions':
                continue
            if len(values) != n:
                raise ValueError(f'point {k} has {len(values)} {field} for {n} joints')
            out[k] = np.asarray(values, dtype=float)[order]
        times[k] = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
        raise ValueError('trajectory contains NaN or Inf')
    return times, pos, vel, acc


# -- joint states -------------------------------------------------------------
def joint_state_to_arrays(msg: JointState, names: Sequence[str], *,
                          require: Sequence[str] = ('position',)
                          ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """(position, velocity, effort) of ``names``, in that order, matched by name.

    A field left empty in the message comes back as None unless it is in
    ``require``. Raises ValueError for unknown or missing names, fields whose
    length differs from ``msg.name``, or NaN/Inf.
    """
    got = list(msg.name)
    if got == list(names):
        index = None                       # the usual case: same order, no reindexing
    else:
        if len(set(got)) != len(got):
            raise ValueError(f'duplicate joint names {got}')
        try:
            index = [got.index(n) for n in names]
        except ValueError:
            missing = [n for n in names if n not in got]
            raise ValueError(f'joint names {got} lack {missing}') from None
    out = []
    for field in ('position', 'velocity', 'effort'):
        values = getattr(msg, field)
        if len(values) == 0:
            if field in require:
                raise ValueError(f'{field} is empty')
            out.append(None)
            continue
        if len(values) != len(got):
            raise ValueError(f'{field} has {len(values)} values for {len(got)} names')
        arr = np.array(values, dtype=float)
        if index is not None:
            arr = arr[index]
        if not all_finite(arr):
            raise ValueError(f'{field} contains NaN or Inf: {arr}')
        out.append(arr)
    return out[0], out[1], out[2]


def make_joint_state(names: Sequence[str], position=None, velocity=None, effort=None, *,
                     stamp: Time | None = None, frame_id: str = '') -> JointState:
    """A JointState with the given arrays (None leaves a field empty)."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = list(names)
    if position is not None:
        msg.position = np.asarray(position, dtype=float).tolist()
    if velocity is not None:
        msg.velocity = np.asarray(velocity, dtype=float).tolist()
    if effort is not None:
        msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


# -- poses ----------------------------------------------------------------------
def pose_to_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Pose -> (position (3,) m, quaternion (4,) w-x-y-z, normalised)."""
    p, o = pose.position, pose.orientation
    position = np.array([p.x, p.y, p.z])
    quat = np.array([o.w, o.x, o.y, o.z])
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat))):
        raise ValueError(f'pose contains NaN or Inf: position {position}, orientation {quat}')
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > UNIT_QUAT_TOL:
        raise ValueError(f'orientation is not a unit quaternion: norm {norm:.6g}')
    return position, quat / norm


def arrays_to_pose(position, quat_wxyz) -> Pose:
    """(position (3,), quaternion w-x-y-z) -> geometry_msgs/Pose."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    w, x, y, z = (float(v) for v in quat_wxyz)
    pose.orientation.w, pose.orientation.x = w, x
    pose.orientation.y, pose.orientation.z = y, z
    return pose


def pose_to_transform(pose: Pose) -> np.ndarray:
    """geometry_msgs/Pose -> homogeneous transform (4, 4)."""
    position, quat = pose_to_arrays(pose)
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(quat, order='wxyz')
    T[:3, 3] = position
    return T


def transform_to_pose(T: np.ndarray) -> Pose:
    """Homogeneous transform (4, 4) -> geometry_msgs/Pose."""
    return arrays_to_pose(T[:3, 3], rot_to_quat(T[:3, :3], order='wxyz'))


# -- twists and wrenches ----------------------------------------------------------
def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _set_xyz(target, values) -> None:
    target.x, target.y, target.z = (float(v) for v in values)


def twist_to_arrays(twist: Twist) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Twist -> (linear (3,) m/s, angular (3,) rad/s); refuses NaN/Inf."""
    v, w = _xyz(twist.linear), _xyz(twist.angular)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        raise ValueError(f'twist contains NaN or Inf: linear {v}, angular {w}')
    return v, w


def arrays_to_twist(linear, angular) -> Twist:
    twist = Twist()
    _set_xyz(twist.linear, linear)
    _set_xyz(twist.angular, angular)
    return twist


def wrench_to_arrays(wrench: Wrench) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Wrench -> (force (3,) N, torque (3,) N m); refuses NaN/Inf."""
    f, n = _xyz(wrench.force), _xyz(wrench.torque)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(n))):
        raise ValueError(f'wrench contains NaN or Inf: force {f}, torque {n}')
    return f, n


def arrays_to_wrench(force, torque) -> Wrench:
    wrench = Wrench()
    _set_xyz(wrench.force, force)
    _set_xyz(wrench.torque, torque)
    return wrench


# -- raw CDR fast paths ----------------------------------------------------------------
# At 1 kHz, turning every JointState into a Python message object costs about
# 70 us per message on this machine; the 1 kHz consumers subscribe with
# raw=True and read the few fields they need straight from the CDR bytes
# (little-endian XCDR1, as Fast DDS writes it; offsets count from after the
# 4-byte encapsulation header, and doubles are 8-aligned there). Anything
# unusual (big-endian, other joint names or order) falls back to rclpy's own
# deserializer, so the fast path changes speed, never results.
_CDR_LE = b'\x00\x01'


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) & ~(n - 1)


def raw_stamp(raw: bytes) -> Time:
    """header.stamp, exactly, of a raw Header-first message (e.g. JointState)."""
    if raw[:2] != _CDR_LE:
        return deserialize_message(raw, JointState).header.stamp
    sec, nanosec = struct.unpack_from('<iI', raw, 4)
    return Time(sec=sec, nanosec=nanosec)


def raw_stamp_ns(raw: bytes) -> int:
    """header.stamp of a raw Header-first message as integer nanoseconds."""
    if raw[:2] != _CDR_LE:
        stamp = raw_stamp(raw)
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    sec, nanosec = struct.unpack_from('<iI', raw, 4)
    return sec * 1_000_000_000 + nanosec


def _header_end(raw: bytes) -> tuple[float, int]:
    """(stamp seconds, offset after header.frame_id) of a Header-first message."""
    sec, nanosec, length = struct.unpack_from('<iII', raw, 4)
    return sec + nanosec * 1e-9, 12 + length


def _doubles(raw: bytes, offset: int, count: int) -> tuple[np.ndarray, int]:
    start = 4 + offset
    return np.frombuffer(raw, '<f8', count, start), offset + 8 * count


def _cdr_string(text: str) -> bytes:
    """A CDR string (length, bytes, NUL) from a 4-aligned offset, padded to the next one."""
    b = text.encode() + b'\x00'
    return struct.pack('<I', len(b)) + b + b'\x00' * (-len(b) % 4)


def _names_cdr(names: Sequence[str]) -> bytes:
    """A string sequence as CDR: count, then each string (length, bytes + NUL, 4-aligned)."""
    return struct.pack('<I', len(names)) + b''.join(_cdr_string(n) for n in names)


class JointStateDecoder:
    """Raw sensor_msgs/JointState bytes -> (stamp s, position, velocity, effort) of ``names``.

    Validates like :func:`joint_state_to_arrays` (same errors); with
    ``strict`` a joint name not in ``names`` is refused too.
    """

    def __init__(self, names: Sequence[str], *, require: Sequence[str] = ('position',),
                 strict: bool = False) -> None:
        self.names = list(names)
        self.require = tuple(require)
        self.strict = strict
        self._names_cdr = _names_cdr(self.names)

    def decode(self, raw: bytes):
        if raw[:2] == _CDR_LE:
            stamp, off = _header_end(raw)
            off = _align(off, 4)
            n = len(self.names)
            if raw[4 + off:4 + off + len(self._names_cdr)] == self._names_cdr:
                off += len(self._names_cdr)
                fields = []
                for field in ('position', 'velocity', 'effort'):
                    off = _align(off, 4)
                    (count,) = struct.unpack_from('<I', raw, 4 + off)
                    off += 4
                    if count == 0:
                        if field in self.require:
                            raise ValueError(f'{field} is empty')
                        fields.append(None)
                        continue
                    if count != n:
                        raise ValueError(f'{field} has {count} values for {n} names')
                    arr, off = _doubles(raw, _align(off, 8), count)
                    if not all_finite(arr):
                        raise ValueError(f'{field} contains NaN or Inf: {arr}')
                    fields.append(arr.copy())
                return (stamp, *fields)
        msg = deserialize_message(raw, JointState)
        if self.strict:
            unknown = [n for n in msg.name if n not in self.names]
            if unknown:
                raise ValueError(f'unknown joint names {unknown}')
        return (stamp_to_sec(msg.header.stamp),
                *joint_state_to_arrays(msg, self.names, require=self.require))


def decode_pose_stamped(raw: bytes) -> tuple[float, np.ndarray, np.ndarray]:
    """Raw geometry_msgs/PoseStamped -> (stamp s, position (3,), quaternion w-x-y-z).

    Validates like :func:`pose_to_arrays` (same errors).
    """
    if raw[:2] != _CDR_LE:
        msg = deserialize_message(raw, PoseStamped)
        return (stamp_to_sec(msg.header.stamp), *pose_to_arrays(msg.pose))
    stamp, off = _header_end(raw)
    v, _ = _doubles(raw, _align(off, 8), 7)          # x y z, then qx qy qz qw
    if not all_finite(v):
        raise ValueError(f'pose contains NaN or Inf: position {v[:3]}, orientation {v[3:]}')
    quat = np.array([v[6], v[3], v[4], v[5]])
    norm = math.sqrt(float(quat @ quat))
    if abs(norm - 1.0) > UNIT_QUAT_TOL:
        raise ValueError(f'orientation is not a unit quaternion: norm {norm:.6g}')
    return stamp, v[:3].copy(), quat / norm


def decode_wrench_stamped(raw: bytes) -> tuple[float, str, np.ndarray, np.ndarray]:
    """Raw geometry_msgs/WrenchStamped -> (stamp s, frame_id, force (3,), torque (3,))."""
    if raw[:2] != _CDR_LE:
        msg = deserialize_message(raw, WrenchStamped)
        return (stamp_to_sec(msg.header.stamp), msg.header.frame_id,
                *wrench_to_arrays(msg.wrench))
    stamp, off = _header_end(raw)
    (length,) = struct.unpack_from('<I', raw, 12)
    frame_id = raw[16:16 + length - 1].decode()
    v, _ = _doubles(raw, _align(off, 8), 6)
    if not all_finite(v):
        raise ValueError(f'wrench contains NaN or Inf: force {v[:3]}, torque {v[3:]}')
    return stamp, frame_id, v[:3].copy(), v[3:].copy()


# -- raw CDR encoders: the 1 kHz publishers ---------------------------------------------
# Building a message object and letting rclpy convert it costs ~10-20 us per
# publish here; the 1 kHz publishers hand rclpy the CDR bytes instead
# (``Publisher.publish`` takes bytes). The encoders write exactly the bytes
# rclpy's own serializer writes (tested byte for byte), so subscribers and
# bags cannot tell the difference. Stamps are integer nanoseconds, as
# ``Clock.now().nanoseconds`` gives them.
_ENCAPSULATION = b'\x00\x01\x00\x00'


def _header_cdr(frame_id: str) -> tuple[bytes, int]:
    """(frame_id as a CDR string, the body offset after the header), stamp not included."""
    b = frame_id.encode() + b'\x00'
    return struct.pack('<I', len(b)) + b, 12 + len(b)


def _pad(offset: int, n: int) -> bytes:
    return b'\x00' * (_align(offset, n) - offset)


def _stamp_cdr(stamp_ns: int) -> bytes:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return struct.pack('<iI', sec, nanosec)


class _VectorStampedEncoder:
    """A Header followed by ``count`` doubles (PoseStamped, TwistStamped, WrenchStamped)."""

    count = 0

    def __init__(self, frame_id: str = '') -> None:
        self.frame_id = frame_id
        head, off = _header_cdr(frame_id)
        self._struct = struct.Struct(f'<4siI{len(head)}s{_align(off, 8) - off}x{self.count}d')
        self._head = head

    def _pack(self, stamp_ns: int, *values: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self._struct.pack(_ENCAPSULATION, sec, nanosec, self._head, *values)


class PoseStampedEncoder(_VectorStampedEncoder):
    """(stamp ns, position (3,) m, quaternion w-x-y-z) -> raw geometry_msgs/PoseStamped.

    >>> enc = PoseStampedEncoder('base')
    >>> raw = enc.encode(1_500_000_000, [0.1, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0])
    >>> decode_pose_stamped(raw)[0]
    1.5
    """

    count = 7

    def encode(self, stamp_ns: int, position, quat_wxyz) -> bytes:
        x, y, z = position
        w, qx, qy, qz = quat_wxyz
        return self._pack(stamp_ns, x, y, z, qx, qy, qz, w)

    def encode_transform(self, stamp_ns: int, T: np.ndarray) -> bytes:
        """The pose of a homogeneous transform (4, 4)."""
        return self.encode(stamp_ns, T[:3, 3], rot_to_quat(T[:3, :3], order='wxyz'))


class TwistStampedEncoder(_VectorStampedEncoder):
    """(stamp ns, linear (3,) m/s, angular (3,) rad/s) -> raw geometry_msgs/TwistStamped."""

    count = 6

    def encode(self, stamp_ns: int, linear, angular) -> bytes:
        return self._pack(stamp_ns, *linear, *angular)


class WrenchStampedEncoder(_VectorStampedEncoder):
    """(stamp ns, force (3,) N, torque (3,) N m) -> raw geometry_msgs/WrenchStamped."""

    count = 6

    def encode(self, stamp_ns: int, force, torque) -> bytes:
        return self._pack(stamp_ns, *force, *torque)


class JointStateEncoder:
    """(stamp ns, position, velocity, effort of ``names``) -> raw sensor_msgs/JointState.

    Each of position, velocity, effort is an (n,) array or None (sent empty).

    >>> enc = JointStateEncoder(['joint_1', 'joint_2'])
    >>> raw = enc.encode(2_000_000_000, np.array([0.1, 0.2]), None, None)
    >>> JointStateDecoder(['joint_1', 'joint_2']).decode(raw)[:2]
    (2.0, array([0.1, 0.2]))
    """

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        self.names = list(names)
        head, off = _header_cdr(frame_id)
        names_cdr = _names_cdr(self.names)
        self._head = head + _pad(off, 4) + names_cdr
        self._body_start = _align(off, 4) + len(names_cdr)
        self._layouts: dict[tuple[bool, bool, bool], tuple[bytes, ...]] = {}

    def _layout(self, present: tuple[bool, bool, bool]) -> tuple[bytes, ...]:
        """The bytes before each field's doubles (padding, count, padding) and at the end."""
        n, off, parts, pending = len(self.names), self._body_start, [], b''
        for has in present:
            pending += _pad(off, 4)
            off = _align(off, 4) + 4
            if has:
                pending += struct.pack('<I', n) + _pad(off, 8)
                off = _align(off, 8) + 8 * n
                parts.append(pending)
                pending = b''
            else:
                pending += struct.pack('<I', 0)
        parts.append(pending)
        return tuple(parts)

    def encode(self, stamp_ns: int, position=None, velocity=None, effort=None) -> bytes:
        fields = (position, velocity, effort)
        present = (position is not None, velocity is not None, effort is not None)
        layout = self._layouts.get(present)
        if layout is None:
            layout = self._layouts[present] = self._layout(present)
        n = len(self.names)
        out = [_ENCAPSULATION, _stamp_cdr(stamp_ns), self._head]
        k = 0
        for values in fields:
            if values is None:
                continue
            arr = np.asarray(values, dtype='<f8')
            if arr.shape != (n,):
                raise ValueError(f'{arr.shape} values for {n} joint names')
            out.append(layout[k])
            out.append(arr.tobytes())
            k += 1
        out.append(layout[k])
        return b''.join(out)


def encode_clock(stamp_ns: int) -> bytes:
    """Stamp ns -> raw rosgraph_msgs/Clock."""
    return _ENCAPSULATION + _stamp_cdr(stamp_ns)


def encode_diagnostic_status(stamp_ns: int, level: bytes | int, name: str, message: str,
                             hardware_id: str, values: Sequence[tuple[str, str]]) -> bytes:
    """One status -> raw diagnostic_msgs/DiagnosticArray (an empty frame_id).

    ``level`` as the message has it (``DiagnosticStatus.WARN``, one byte) or as an int.

    Every node publishes its status at 10 Hz from its 1 kHz thread: built as
    message objects (a KeyValue each) and serialized by rclpy it cost up to
    0.3 ms, enough to push a cycle past the node's real-time budget.

    >>> from diagnostic_msgs.msg import DiagnosticArray
    >>> raw = encode_diagnostic_status(1_500_000_000, 1, '/node', 'slow', 'hw', [('rate', '9')])
    >>> msg = deserialize_message(raw, DiagnosticArray)
    >>> msg.header.stamp.sec, msg.status[0].message, msg.status[0].values[0].value
    (1, 'slow', '9')
    """
    level = level[0] if isinstance(level, bytes) else level
    # The header (an empty frame_id), one status, its level byte padded so that every
    # string starts 4-aligned; no padding after the last string, nothing follows it.
    parts = [_ENCAPSULATION, _stamp_cdr(stamp_ns), _cdr_string(''),
             struct.pack('<IB3x', 1, level),
             _cdr_string(name), _cdr_string(message), _cdr_string(hardware_id),
             struct.pack('<I', len(values))]
    for key, value in values:
        parts.append(_cdr_string(key))
        parts.append(_cdr_string(value))
    if values:      # the last without its padding: its length field, bytes and NUL
        parts[-1] = parts[-1][:5 + len(values[-1][1].encode())]
    return b''.join(parts)
