"""The CDR codec of the 1 kHz streams: raw message bytes <-> numpy, without rclpy's
message objects.

Turning every 1 kHz message into a Python message object costs more than the
work the loop does with it, so the 1 kHz consumers subscribe with
``raw=True`` and read the few fields they need straight from the CDR bytes,
and the 1 kHz publishers write their bytes themselves. The layout is
little-endian XCDR1, as Fast DDS writes it: offsets count from after the
4-byte encapsulation header, and doubles are 8-aligned there. Anything
unusual (big-endian, other joint names or order) falls back to rclpy's own
deserializer and :mod:`robo_teleop.ros.conversions`, so the fast path changes
speed, never results; readers validate like the message functions do and
raise the same ``ValueError`` s. Truncated or garbage bytes raise ``ValueError``
too, never ``struct.error`` or rclpy's ``RMWError``: a malformed message must
not end a node (docs/design.md, "Bad input and faults"). The fast path pays
nothing for that: one ``try`` around each parse, no length checks.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from robo_teleop.core.math.quaternions import rot_to_quat
from robo_teleop.core.math.validation import all_finite
from robo_teleop.ros.conversions import (
    UNIT_QUAT_TOL,
    joint_state_to_arrays,
    pose_to_arrays,
    stamp_to_sec,
    wrench_to_arrays,
)

__all__ = [
    'JointStateDecoder',
    'JointStateEncoder',
    'PoseStampedEncoder',
    'TwistStampedEncoder',
    'Vector3StampedEncoder',
    'WrenchStampedEncoder',
    'decode_pose_stamped',
    'decode_vector3_stamped',
    'decode_wrench_stamped',
    'encode_clock',
    'encode_diagnostic_status',
    'raw_stamp',
    'raw_stamp_ns',
]

_CDR_LE = b'\x00\x01'


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) & ~(n - 1)


def _malformed(what: str, raw: bytes, exc: Exception) -> ValueError:
    """The one error of truncated or garbage CDR: what it was meant to be, and why not."""
    return ValueError(f'malformed {what} CDR ({len(raw)} bytes): {exc}')


def _deserialize(raw: bytes, msg_type):
    """rclpy's deserializer, its failure on bad bytes (RMWError) as a ValueError."""
    try:
        return deserialize_message(raw, msg_type)
    except (RuntimeError, TypeError) as exc:      # RMWError is a RuntimeError
        raise _malformed(msg_type.__name__, raw, exc) from None


def raw_stamp(raw: bytes) -> Time:
    """header.stamp, exactly, of a raw Header-first message (e.g. JointState)."""
    if raw[:2] != _CDR_LE:
        return _deserialize(raw, JointState).header.stamp
    try:
        sec, nanosec = struct.unpack_from('<iI', raw, 4)
    except struct.error as exc:
        raise _malformed('Header', raw, exc) from None
    return Time(sec=sec, nanosec=nanosec)


def raw_stamp_ns(raw: bytes) -> int:
    """header.stamp of a raw Header-first message as integer nanoseconds."""
    if raw[:2] != _CDR_LE:
        stamp = raw_stamp(raw)
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    try:
        sec, nanosec = struct.unpack_from('<iI', raw, 4)
    except struct.error as exc:
        raise _malformed('Header', raw, exc) from None
    return sec * 1_000_000_000 + nanosec


def _header_end(raw: bytes) -> tuple[float, int]:
    """(stamp seconds, offset after header.frame_id) of a Header-first message."""
    sec, nanosec, length = struct.unpack_from('<iII', raw, 4)
    return sec + nanosec * 1e-9, 12 + length


class _Truncated(ValueError):
    """Doubles past the end of the bytes (numpy's own message does not say so)."""


def _doubles(raw: bytes, offset: int, count: int) -> tuple[np.ndarray, int]:
    start = 4 + offset
    try:
        return np.frombuffer(raw, '<f8', count, start), offset + 8 * count
    except ValueError:
        raise _Truncated(f'{count} doubles at byte {start} run past its end') from None


#: What a parse of bad bytes raises, turned into one ValueError by the decoders.
_PARSE_ERRORS = (struct.error, IndexError, UnicodeDecodeError, _Truncated, OverflowError)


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
            try:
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
            except _PARSE_ERRORS as exc:
                raise _malformed('JointState', raw, exc) from None
        msg = _deserialize(raw, JointState)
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
        msg = _deserialize(raw, PoseStamped)
        return (stamp_to_sec(msg.header.stamp), *pose_to_arrays(msg.pose))
    try:
        stamp, off = _header_end(raw)
        v, _ = _doubles(raw, _align(off, 8), 7)          # x y z, then qx qy qz qw
    except _PARSE_ERRORS as exc:
        raise _malformed('PoseStamped', raw, exc) from None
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
        msg = _deserialize(raw, WrenchStamped)
        return (stamp_to_sec(msg.header.stamp), msg.header.frame_id,
                *wrench_to_arrays(msg.wrench))
    try:
        stamp, off = _header_end(raw)
        (length,) = struct.unpack_from('<I', raw, 12)
        frame_id = raw[16:16 + length - 1].decode()
        v, _ = _doubles(raw, _align(off, 8), 6)
    except _PARSE_ERRORS as exc:
        raise _malformed('WrenchStamped', raw, exc) from None
    if not all_finite(v):
        raise ValueError(f'wrench contains NaN or Inf: force {v[:3]}, torque {v[3:]}')
    return stamp, frame_id, v[:3].copy(), v[3:].copy()


def decode_vector3_stamped(raw: bytes) -> tuple[float, np.ndarray]:
    """Raw geometry_msgs/Vector3Stamped -> (stamp s, vector (3,)); ValueError if malformed
    or not finite."""
    if raw[:2] != _CDR_LE:
        msg = _deserialize(raw, Vector3Stamped)
        v = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        stamp = stamp_to_sec(msg.header.stamp)
    else:
        try:
            stamp, off = _header_end(raw)
            v, _ = _doubles(raw, _align(off, 8), 3)
        except _PARSE_ERRORS as exc:
            raise _malformed('Vector3Stamped', raw, exc) from None
    if not all_finite(v):
        raise ValueError(f'vector contains NaN or Inf: {v}')
    return stamp, v.copy()


# -- raw CDR encoders: the 1 kHz publishers ---------------------------------------------
# Building a message object and letting rclpy convert it costs a 1 kHz publisher
# more than the rest of its cycle; the 1 kHz publishers hand rclpy the CDR bytes instead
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


class Vector3StampedEncoder(_VectorStampedEncoder):
    """(stamp ns, vector (3,)) -> raw geometry_msgs/Vector3Stamped.

    >>> raw = Vector3StampedEncoder('master_base').encode(2_000_000_000, [1.0, 2.0, 0.0])
    >>> decode_vector3_stamped(raw)[1]
    array([1., 2., 0.])
    """

    count = 3

    def encode(self, stamp_ns: int, vector) -> bytes:
        return self._pack(stamp_ns, *vector)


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
