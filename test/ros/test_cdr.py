"""The CDR codec of the 1 kHz streams: the same answers as rclpy's own (de)serializer."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.ros.conversions import (
    arrays_to_pose,
    arrays_to_twist,
    arrays_to_wrench,
    joint_state_to_arrays,
    make_joint_state,
    pose_to_arrays,
    pose_to_transform,
)

NAMES = [f'joint_{i}' for i in range(1, 7)]
finite = st.floats(-10, 10, allow_nan=False)



# -- raw CDR fast paths: the same answers as rclpy's own deserializer ---------------
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from robo_teleop.ros.cdr import (  # noqa: E402
    JointStateDecoder,
    decode_pose_stamped,
    decode_wrench_stamped,
)

frame_ids = st.text(alphabet='abcdefghij_/', max_size=13)


@given(frame_ids, st.integers(0, 2**31 - 1), st.integers(0, 999_999_999),
       st.lists(finite, min_size=6, max_size=6), st.booleans(), st.booleans(),
       st.permutations(NAMES))
def test_joint_state_decoder_equals_rclpy(frame, sec, nsec, values, with_vel, with_eff, order):
    msg = make_joint_state(order, values, values if with_vel else None,
                           values if with_eff else None, frame_id=frame)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    stamp, pos, vel, eff = JointStateDecoder(NAMES).decode(serialize_message(msg))
    want = joint_state_to_arrays(msg, NAMES)
    assert stamp == pytest.approx(sec + nsec * 1e-9)
    np.testing.assert_array_equal(pos, want[0])
    for got, ref in ((vel, want[1]), (eff, want[2])):
        assert (got is None) == (ref is None)
        if ref is not None:
            np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize('msg, reason', [
    (make_joint_state(NAMES, position=[0, 0, math.nan, 0, 0, 0]), 'position contains NaN'),
    (make_joint_state(NAMES, velocity=np.zeros(6)), 'position is empty'),
    (make_joint_state(NAMES[:5], position=np.zeros(5)), r"lack \['joint_6'\]"),
    (make_joint_state(NAMES, position=np.zeros(6), velocity=np.zeros(3)),
     'velocity has 3 values for 6 names'),
])
def test_joint_state_decoder_refuses_like_the_slow_path(msg, reason):
    with pytest.raises(ValueError, match=reason):
        JointStateDecoder(NAMES).decode(serialize_message(msg))


@given(frame_ids, st.lists(finite, min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
           lambda q: np.linalg.norm(q) > 0.1))
def test_pose_and_wrench_decoders_equal_rclpy(frame, p, q):
    q = np.array(q) / np.linalg.norm(q)
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose = arrays_to_pose(p, q)
    _, pos, quat = decode_pose_stamped(serialize_message(msg))
    want_p, want_q = pose_to_arrays(msg.pose)
    np.testing.assert_allclose(pos, want_p, rtol=0, atol=0)
    np.testing.assert_allclose(quat, want_q, atol=1e-15)
    w = WrenchStamped()
    w.header.frame_id = frame
    w.wrench = arrays_to_wrench(p, p[::-1])
    _, got_frame, f, n = decode_wrench_stamped(serialize_message(w))
    assert got_frame == frame
    np.testing.assert_array_equal(np.r_[f, n], np.r_[p, p[::-1]])


def test_pose_and_wrench_decoders_refuse_nan_and_non_unit():
    msg = PoseStamped()
    msg.pose = arrays_to_pose([0, 0, 0], [2, 0, 0, 0])
    with pytest.raises(ValueError, match='not a unit quaternion'):
        decode_pose_stamped(serialize_message(msg))
    msg.pose = arrays_to_pose([math.nan, 0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match='pose contains NaN'):
        decode_pose_stamped(serialize_message(msg))
    w = WrenchStamped()
    w.wrench.force.y = math.inf
    with pytest.raises(ValueError, match='wrench contains NaN'):
        decode_wrench_stamped(serialize_message(w))


# -- raw CDR encoders: what rclpy's deserializer (and a strict reader) reads back -------
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from robo_teleop.ros.cdr import (  # noqa: E402
    JointStateEncoder,
    PoseStampedEncoder,
    TwistStampedEncoder,
    WrenchStampedEncoder,
    encode_clock,
    encode_diagnostic_status,
    raw_stamp_ns,
)
from robo_teleop.ros.conversions import (  # noqa: E402
    ns_to_stamp,
)

STRICT = get_typestore(Stores.ROS2_JAZZY)   # rosbags' CDR reader: no stray bytes allowed
stamps_ns = st.integers(0, 2**31 * 10**9 - 1)


@given(frame_ids, stamps_ns, st.lists(finite, min_size=6, max_size=6), st.booleans(),
       st.booleans(), st.booleans(), st.integers(1, 6))
def test_joint_state_encoder_reads_back_as_the_message(frame, stamp, values, with_pos,
                                                       with_vel, with_eff, n):
    names = [f'j{"x" * k}' for k in range(n)]   # names of every length mod 4
    arrays = [np.array(values[:n]) if on else None for on in (with_pos, with_vel, with_eff)]
    raw = JointStateEncoder(names, frame).encode(stamp, *arrays)
    want = make_joint_state(names, *arrays, frame_id=frame)
    want.header.stamp = ns_to_stamp(stamp)
    assert deserialize_message(raw, JointState) == want
    strict = STRICT.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert list(strict.name) == names and strict.header.frame_id == frame
    assert raw_stamp_ns(raw) == stamp


@given(frame_ids, stamps_ns, st.lists(finite, min_size=6, max_size=6))
def test_stamped_vector_encoders_read_back_as_the_messages(frame, stamp, v):
    quat = np.array([0.5, 0.5, -0.5, 0.5])
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp = frame, ns_to_stamp(stamp)
    msg.pose = arrays_to_pose(v[:3], quat)
    assert deserialize_message(PoseStampedEncoder(frame).encode(stamp, v[:3], quat),
                               PoseStamped) == msg
    T = pose_to_transform(msg.pose)
    back = deserialize_message(PoseStampedEncoder(frame).encode_transform(stamp, T), PoseStamped)
    np.testing.assert_allclose(pose_to_transform(back.pose), T, atol=1e-12)
    tw = TwistStamped()
    tw.header = msg.header
    tw.twist = arrays_to_twist(v[:3], v[3:])
    assert deserialize_message(TwistStampedEncoder(frame).encode(stamp, v[:3], v[3:]),
                               TwistStamped) == tw
    w = WrenchStamped()
    w.header = msg.header
    w.wrench = arrays_to_wrench(v[:3], v[3:])
    raw = WrenchStampedEncoder(frame).encode(stamp, v[:3], v[3:])
    assert deserialize_message(raw, WrenchStamped) == w
    STRICT.deserialize_cdr(raw, 'geometry_msgs/msg/WrenchStamped')
    assert deserialize_message(encode_clock(stamp), Clock).clock == ns_to_stamp(stamp)


# every length mod 4, characters of 1-4 UTF-8 bytes; no NUL (it ends a CDR string), no
# lone surrogates (not UTF-8)
texts = st.text(st.characters(blacklist_characters='\x00', blacklist_categories=('Cs',)),
                max_size=9)


@given(stamps_ns, st.sampled_from([DiagnosticStatus.OK, DiagnosticStatus.WARN,
                                   DiagnosticStatus.ERROR, 3]),
       texts, texts, texts, st.lists(st.tuples(texts, texts), max_size=5))
def test_diagnostic_status_encoder_reads_back_as_the_message(stamp, level, name, message,
                                                             hardware_id, values):
    raw = encode_diagnostic_status(stamp, level, name, message, hardware_id, values)
    status = DiagnosticStatus(level=level if isinstance(level, bytes) else bytes((level,)),
                              name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=v) for k, v in values])
    want = DiagnosticArray(status=[status])
    want.header.stamp = ns_to_stamp(stamp)
    assert deserialize_message(raw, DiagnosticArray) == want
    # rclpy's own bytes are as long (its padding is not zeroed, so not the same bytes)
    assert len(raw) == len(serialize_message(want))
    strict = STRICT.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
    assert [(kv.key, kv.value) for kv in strict.status[0].values] == values


def test_joint_state_encoder_refuses_a_wrong_length():
    with pytest.raises(ValueError, match=r'\(5,\) values for 6 joint names'):
        JointStateEncoder(NAMES).encode(0, np.zeros(5))


# -- malformed bytes: a ValueError with a reason, never struct.error or RMWError ----------
from robo_teleop.ros.cdr import (  # noqa: E402
    raw_stamp,
)

_DECODERS = {
    'joint_state': JointStateDecoder(NAMES).decode,
    'joint_command': JointStateDecoder(NAMES, strict=True).decode,
    'pose': decode_pose_stamped,
    'wrench': decode_wrench_stamped,
    'raw_stamp': raw_stamp,
    'raw_stamp_ns': raw_stamp_ns,
}


def _valid(kind: str) -> bytes:
    if kind in ('pose', 'raw_stamp', 'raw_stamp_ns'):
        return PoseStampedEncoder('base').encode(1_000, [0.1, 0.2, 0.3], [1.0, 0, 0, 0])
    if kind == 'wrench':
        return WrenchStampedEncoder('slave_ee').encode(1_000, [1, 2, 3], [0, 0, 0])
    return JointStateEncoder(NAMES).encode(1_000, np.zeros(6), np.zeros(6), np.zeros(6))


@pytest.mark.parametrize('kind', sorted(_DECODERS))
@pytest.mark.parametrize('cut', [0, 1, 2, 4, 8, 12, 15, 16, 20, 40, -9, -1])
def test_truncated_cdr_is_a_value_error(kind, cut):
    raw = _valid(kind)[:cut]
    if kind.startswith('raw_stamp') and len(raw) >= 12:
        return      # the stamp is all there: read
    with pytest.raises(ValueError, match='malformed|empty|values for'):
        _DECODERS[kind](raw)


@pytest.mark.parametrize('kind', sorted(_DECODERS))
@given(st.binary(max_size=200), st.booleans())
def test_garbage_cdr_is_a_value_error_or_a_message(kind, garbage, little_endian_header):
    raw = (b'\x00\x01\x00\x00' + garbage) if little_endian_header else garbage
    try:
        _DECODERS[kind](raw)
    except ValueError as exc:
        assert str(exc)
    # any other exception fails the test: a node would die of it


def test_truncated_pose_says_why():
    with pytest.raises(ValueError, match=r'malformed PoseStamped CDR \(12 bytes\)'):
        decode_pose_stamped(_valid('pose')[:12])
    with pytest.raises(ValueError, match=r'malformed PoseStamped CDR \(40 bytes\).*past'):
        decode_pose_stamped(_valid('pose')[:40])
