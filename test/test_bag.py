"""robo_teleop.bag: rosbag2 MCAP folders that independent readers open and decode.

Independent checks: the ``rosbags`` library (its own MCAP reader, metadata
parser and msg parser), ``mcap``'s reader with CRC validation, and
``mcap_ros2``'s decoder, against messages serialized by rclpy (the bytes DDS
carries). No ROS graph is needed.
"""
from __future__ import annotations

import array
import importlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk, Footer
from mcap.stream_reader import StreamReader
from rclpy.duration import Duration, Infinite
from rclpy.qos import HistoryPolicy, LivelinessPolicy, QoSProfile
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from robo_teleop.bag import (
    DEFINITION_SEPARATOR,
    BagWriter,
    has_footer,
    message_definition,
    qos_profiles_to_yaml,
    qos_to_dict,
    read_bag,
    recover_bag,
)
from robo_teleop.ros.qos import LATCHED_QOS, SENSOR_QOS

SHARE = Path(sys.prefix) / 'share'
INFINITE = {'sec': 9223372036, 'nsec': 854775807}   # rmw's RMW_DURATION_INFINITE


def _joint_state(i: int) -> JointState:
    # Empty trailing effort: Fast CDR 2 pads after it; the bag must keep those bytes.
    msg = JointState(name=['joint_1', 'joint_2'], position=[0.1 * i, -0.2], velocity=[1.5, i])
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = i, 7 * i, 'slave_base'
    return msg


def _pose(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = 'world'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.5, -0.25 * i, 1e-3
    msg.pose.orientation.w, msg.pose.orientation.z = 0.6, 0.8
    return msg


def _write_sample_bag(folder: Path, **kw) -> dict[str, list]:
    """A bag of 30 JointStates, 20 PoseStampeds, one latched String: {topic: [(msg, cdr, t)]}."""
    sent: dict[str, list] = {'/slave/joint_states': [], '/master/pose': [],
                             '/robot_description': []}
    with BagWriter(folder, **kw) as bag:
        channels = {
            '/slave/joint_states': bag.add_topic(
                '/slave/joint_states', 'sensor_msgs/msg/JointState',
                offered_qos_profiles=[qos_to_dict(SENSOR_QOS)]),
            '/master/pose': bag.add_topic(
                '/master/pose', 'geometry_msgs/msg/PoseStamped',
                offered_qos_profiles=[qos_to_dict(SENSOR_QOS)]),
            '/robot_description': bag.add_topic(
                '/robot_description', 'std_msgs/msg/String',
                offered_qos_profiles=[qos_to_dict(LATCHED_QOS)])}

        def write(topic, msg, t):
            # Serialized once: the padding Fast CDR 2 leaves is uninitialised memory.
            data = serialize_message(msg)
            bag.write(channels[topic], data, t)
            sent[topic].append((msg, data, t))

        t = 1_700_000_000_000_000_000
        write('/robot_description', String(data='<robot name="puma"/>'), t)
        for i in range(30):
            t += 1_000_000
            write('/slave/joint_states', _joint_state(i), t)
            if i % 3 != 2:
                write('/master/pose', _pose(i), t + 1)
    return sent


def _same(ros_msg, decoded) -> bool:
    """Field-by-field equality of an rclpy message and an mcap_ros2 decoded one."""
    if hasattr(ros_msg, 'get_fields_and_field_types'):
        return all(_same(getattr(ros_msg, f), getattr(decoded, f))
                   for f in ros_msg.get_fields_and_field_types())
    if isinstance(ros_msg, (list, tuple, array.array, np.ndarray)):
        decoded = list(decoded)
        return len(ros_msg) == len(decoded) and all(
            _same(a, b) for a, b in zip(ros_msg, decoded))
    if isinstance(ros_msg, bytes) and len(ros_msg) == 1:    # byte fields
        return ros_msg[0] == (decoded if isinstance(decoded, int) else decoded[0])
    if isinstance(ros_msg, (float, np.floating)):
        return float(ros_msg) == float(decoded)
    return ros_msg == decoded


# -- schemas ---------------------------------------------------------------------------------

@pytest.mark.parametrize('type_name, nested', [
    ('sensor_msgs/msg/JointState', ['std_msgs/Header', 'builtin_interfaces/Time']),
    ('geometry_msgs/msg/PoseStamped', [
        'geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
        'std_msgs/Header', 'builtin_interfaces/Time']),
    ('diagnostic_msgs/msg/DiagnosticArray', [
        'diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue', 'std_msgs/Header',
        'builtin_interfaces/Time']),
    ('std_msgs/msg/String', []),
])
def test_schema_is_the_msg_text_then_each_nested_type_once_as_rosbag2_orders_them(
        type_name, nested):
    # Order as rosbag2's MessageDefinitionCache: sorted dependencies, depth first, each once.
    text = message_definition(type_name)
    sections = text.split('\n' + DEFINITION_SEPARATOR)
    package, _, name = type_name.split('/')
    assert sections[0] == (SHARE / package / 'msg' / f'{name}.msg').read_text()
    assert [s.split('\n', 1)[0] for s in sections[1:]] == [f'MSG: {n}' for n in nested]
    for section, dep in zip(sections[1:], nested):
        dep_package, dep_name = dep.split('/')
        assert section.split('\n', 1)[1] == (
            SHARE / dep_package / 'msg' / f'{dep_name}.msg').read_text()


def test_rosbags_parses_the_schema_into_the_same_types():
    types = get_types_from_msg(message_definition('geometry_msgs/msg/PoseStamped'),
                               'geometry_msgs/msg/PoseStamped')
    assert set(types) == {'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/Pose',
                          'geometry_msgs/msg/Point', 'geometry_msgs/msg/Quaternion',
                          'std_msgs/msg/Header', 'builtin_interfaces/msg/Time'}


ALL_TYPES = sorted(f'{p.parent.parent.name}/msg/{p.stem}' for p in SHARE.glob('*/msg/*.msg'))


def test_every_installed_message_type_decodes_from_its_schema(tmp_path):
    # Default-constructed messages of all ~150 installed types: fixed arrays,
    # nested arrays of messages, constants, byte and char fields.
    assert len(ALL_TYPES) > 100
    sent = {}
    with BagWriter(tmp_path / 'all') as bag:
        for i, type_name in enumerate(ALL_TYPES):
            package, _, name = type_name.split('/')
            msg = getattr(importlib.import_module(f'{package}.msg'), name)()
            topic = f'/t{i}'
            bag.write(bag.add_topic(topic, type_name), serialize_message(msg), i + 1)
            sent[topic] = msg
    decoded = {m.topic: m.msg for m in read_bag(tmp_path / 'all')}
    assert decoded.keys() == sent.keys()
    bad = [ALL_TYPES[int(t[2:])] for t in sent if not _same(sent[t], decoded[t])]
    assert bad == []


def test_unknown_or_malformed_type_names_are_refused():
    with pytest.raises(ValueError, match=r"'no_such_pkg/msg/Thing': no no_such_pkg/msg/Thing"):
        message_definition('no_such_pkg/msg/Thing')
    with pytest.raises(ValueError, match='not of the form pkg/msg/Type'):
        message_definition('JointState')


# -- QoS -------------------------------------------------------------------------------------

def test_qos_is_written_as_rosbag2_v9_and_rosbags_reads_it_back():
    unset = {'sec': 0, 'nsec': 0}      # rmw's "default" duration
    assert qos_to_dict(SENSOR_QOS) == {
        'history': 'keep_last', 'depth': 1, 'reliability': 'best_effort',
        'durability': 'volatile', 'deadline': unset, 'lifespan': unset,
        'liveliness': 'system_default', 'liveliness_lease_duration': unset,
        'avoid_ros_namespace_conventions': False}
    # What discovery reports for a publisher: infinite durations, unknown history.
    offered = QoSProfile(depth=0, history=HistoryPolicy.UNKNOWN, deadline=Infinite,
                         lifespan=Duration(seconds=10), liveliness=LivelinessPolicy.AUTOMATIC)
    d = qos_to_dict(offered)
    assert (d['history'], d['deadline'], d['lifespan'], d['liveliness']) == (
        'unknown', INFINITE, {'sec': 10, 'nsec': 0}, 'automatic')
    latched, discovered = parse_qos(qos_profiles_to_yaml([qos_to_dict(LATCHED_QOS), d]))
    assert (latched.reliability.name, latched.durability.name, latched.history.name,
            latched.depth) == ('RELIABLE', 'TRANSIENT_LOCAL', 'KEEP_LAST', 1)
    assert (discovered.history.name, discovered.deadline.sec, discovered.deadline.nsec,
            discovered.liveliness.name) == ('UNKNOWN', INFINITE['sec'], INFINITE['nsec'],
                                            'AUTOMATIC')


# -- writing and reading ---------------------------------------------------------------------

def test_rosbags_lists_every_topic_type_count_and_the_exact_bytes(tmp_path):
    sent = _write_sample_bag(tmp_path / 'bag')
    with Reader(tmp_path / 'bag') as reader:
        got = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert got == {'/slave/joint_states': ('sensor_msgs/msg/JointState', 30),
                       '/master/pose': ('geometry_msgs/msg/PoseStamped', 20),
                       '/robot_description': ('std_msgs/msg/String', 1)}
        assert reader.message_count == 51
        raw = {}
        for conn, stamp, data in reader.messages():
            raw.setdefault(conn.topic, []).append((bytes(data), stamp))
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert qos['/slave/joint_states'].reliability.name == 'BEST_EFFORT'
    assert qos['/robot_description'].durability.name == 'TRANSIENT_LOCAL'
    for topic, items in sent.items():   # what the wire carried, padding bytes included
        assert raw[topic] == [(data, t) for _, data, t in items]
    # Documented in docs/design.md, "Set-up and environment": rosbags' strict decoder
    # refuses the padding after an empty trailing sequence, so decoding is mcap_ros2's job.
    store = get_typestore(Stores.ROS2_JAZZY)
    with pytest.raises(Exception, match='size mismatch'):
        store.deserialize_cdr(raw['/slave/joint_states'][0][0], 'sensor_msgs/msg/JointState')
    assert store.deserialize_cdr(raw['/master/pose'][3][0], 'geometry_msgs/msg/PoseStamped') \
        .pose.position.y == -0.25 * 4


def test_mcap_ros2_decodes_every_message_to_the_values_published(tmp_path):
    sent = _write_sample_bag(tmp_path / 'bag')
    got: dict[str, list] = {}
    for m in read_bag(tmp_path / 'bag'):
        got.setdefault(m.topic, []).append((m.msg, m.log_time_ns))
    assert got.keys() == sent.keys()
    for topic in sent:
        assert [t for _, t in got[topic]] == [t for _, _, t in sent[topic]]
        assert all(_same(a, b) for (a, _, _), (b, _) in zip(sent[topic], got[topic]))
    js = got['/slave/joint_states'][4][0]
    assert (list(js.position), list(js.effort), js.header.frame_id) == ([0.4, -0.2], [],
                                                                         'slave_base')


@pytest.mark.parametrize('compression', ['none', 'lz4'])
def test_file_is_chunked_with_crcs_summary_statistics_and_footer(tmp_path, compression):
    _write_sample_bag(tmp_path / 'bag', chunk_size=1024, compression=compression)
    path = tmp_path / 'bag' / 'bag_0.mcap'
    with open(path, 'rb') as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) > 3
    assert all(c.uncompressed_crc != 0 for c in chunks)
    assert {c.compression for c in chunks} == {'' if compression == 'none' else compression}
    footer = records[-1]
    assert isinstance(footer, Footer) and footer.summary_crc != 0 and footer.summary_start > 0
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        header = reader.get_header()
        assert sum(1 for _ in reader.iter_messages()) == 51   # every chunk CRC checked
    assert header.profile == 'ros2'
    by_topic = {summary.channels[cid].topic: n
                for cid, n in summary.statistics.channel_message_counts.items()}
    assert by_topic == {'/slave/joint_states': 30, '/master/pose': 20, '/robot_description': 1}
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count == len(chunks)
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    channel = next(c for c in summary.channels.values() if c.topic == '/master/pose')
    assert channel.message_encoding == 'cdr'
    assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == [qos_to_dict(SENSOR_QOS)]


def test_metadata_yaml_matches_the_file(tmp_path):
    sent = _write_sample_bag(tmp_path / 'bag')
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    info = info['rosbag2_bagfile_information']
    assert (info['version'], info['storage_identifier'], info['ros_distro']) == (
        9, 'mcap', 'jazzy')
    assert info['relative_file_paths'] == ['bag_0.mcap']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {k: len(v) for k, v in sent.items()}
    times = [t for items in sent.values() for _, _, t in items]
    assert info['message_count'] == info['files'][0]['message_count'] == 51
    assert info['starting_time']['nanoseconds_since_epoch'] == min(times)
    assert info['duration']['nanoseconds'] == max(times) - min(times)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        [record] = [m for m in make_reader(f).iter_metadata() if m.name == 'rosbag2']
    assert yaml.safe_load(record.metadata['serialized_metadata']) == info


def test_zstd_needs_zstandard_or_says_so(tmp_path):
    try:
        import zstandard  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="'zstd' needs the zstandard module"):
            BagWriter(tmp_path / 'z', compression='zstd')
        assert not (tmp_path / 'z').exists()
    else:
        _write_sample_bag(tmp_path / 'z', compression='zstd')
        with Reader(tmp_path / 'z') as reader:
            assert reader.message_count == 51
        assert sum(1 for _ in read_bag(tmp_path / 'z')) == 51


def test_an_empty_bag_is_still_a_valid_bag(tmp_path):
    with BagWriter(tmp_path / 'empty') as bag:
        bag.add_topic('/x', 'std_msgs/msg/String')
    with Reader(tmp_path / 'empty') as reader:
        assert [(c.topic, c.msgcount) for c in reader.connections] == [('/x', 0)]
    assert list(read_bag(tmp_path / 'empty')) == []


# -- bad input -------------------------------------------------------------------------------

def test_refuses_to_overwrite_an_existing_bag(tmp_path):
    _write_sample_bag(tmp_path / 'bag')
    before = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    with pytest.raises(ValueError, match='already exists and is not empty'):
        BagWriter(tmp_path / 'bag')
    assert (tmp_path / 'bag' / 'bag_0.mcap').read_bytes() == before
    (tmp_path / 'fresh').mkdir()      # an empty folder (made by a launcher) is fine
    BagWriter(tmp_path / 'fresh').close()


def test_unwritable_or_non_folder_output_is_refused(tmp_path):
    (tmp_path / 'file').write_text('x')
    with pytest.raises(ValueError, match='exists and is not a folder'):
        BagWriter(tmp_path / 'file')
    with pytest.raises(ValueError, match='is not writable'):
        BagWriter(tmp_path / 'file' / 'bag')


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="compression must be one of"):
        BagWriter(tmp_path / 'a', compression='gzip')
    with pytest.raises(ValueError, match='chunk_size must be a positive'):
        BagWriter(tmp_path / 'b', chunk_size=0)
    with BagWriter(tmp_path / 'c') as bag:
        bag.add_topic('/x', 'std_msgs/msg/String')
        with pytest.raises(ValueError, match="topic '/x' is already in the bag"):
            bag.add_topic('/x', 'std_msgs/msg/String')
        with pytest.raises(ValueError, match='fully qualified'):
            bag.add_topic('x', 'std_msgs/msg/String')


def test_read_bag_of_nothing_says_so(tmp_path):
    with pytest.raises(ValueError, match='does not exist'):
        list(read_bag(tmp_path / 'missing'))
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ValueError, match='neither metadata.yaml nor .mcap'):
        list(read_bag(tmp_path / 'empty'))


# -- a killed recorder -----------------------------------------------------------------------

@pytest.fixture(scope='module')
def complete_bag(tmp_path_factory) -> tuple[Path, list]:
    folder = tmp_path_factory.mktemp('complete') / 'bag'
    _write_sample_bag(folder, chunk_size=1024)
    return folder / 'bag_0.mcap', [(m.topic, m.log_time_ns) for m in read_bag(folder)]


@settings(max_examples=25, deadline=None)
@given(cut=st.floats(0.0, 0.999))
def test_a_truncated_file_yields_a_prefix_and_recovers_into_a_complete_bag(
        complete_bag, tmp_path_factory, cut):
    # What SIGKILL leaves: the file cut anywhere, no footer, no metadata.yaml.
    path, everything = complete_bag
    data = path.read_bytes()
    folder = tmp_path_factory.mktemp('cut') / 'bag'
    folder.mkdir()
    (folder / 'bag_0.mcap').write_bytes(data[:int(cut * len(data))])
    assert not has_footer(folder / 'bag_0.mcap')
    with pytest.raises(ValueError, match='no MCAP footer'):
        list(read_bag(folder))
    partial = [(m.topic, m.log_time_ns) for m in read_bag(folder, truncated_ok=True)]
    # The sample was written in log-time order, so complete chunks are a prefix of it.
    assert partial == everything[:len(partial)]
    assert recover_bag(folder) == len(partial)
    assert (folder / 'bag_0.mcap.truncated').read_bytes() == data[:int(cut * len(data))]
    with Reader(folder) as reader:
        assert reader.message_count == len(partial)
        assert sum(1 for _ in reader.messages()) == len(partial)
    shutil.rmtree(folder.parent)


def test_complete_chunks_survive_the_cut(complete_bag, tmp_path):
    # Cut just before the summary: every message is in a complete chunk.
    path, everything = complete_bag
    with open(path, 'rb') as f:
        footer = [r for r in StreamReader(f, emit_chunks=True).records
                  if isinstance(r, Footer)][0]
    folder = tmp_path / 'bag'
    folder.mkdir()
    (folder / 'bag_0.mcap').write_bytes(path.read_bytes()[:footer.summary_start])
    assert [(m.topic, m.log_time_ns) for m in read_bag(folder, truncated_ok=True)] == everything


# -- durability (issue 25 item 7) ---------------------------------------------------------
def _header_cdr(i: int) -> bytes:
    from std_msgs.msg import Header
    msg = Header()
    msg.stamp.nanosec = i
    return serialize_message(msg)


def _stamps(folder: Path) -> list[int]:
    return [m.msg.stamp.nanosec for m in read_bag(folder)]


def test_a_chunk_closes_by_time_and_only_closed_chunks_count(tmp_path):
    bag = BagWriter(tmp_path / 'b', chunk_max_s=0.05, fsync=True, reserve_bytes=4096)
    ch = bag.add_topic('/h', 'std_msgs/msg/Header')
    bag.write(ch, _header_cdr(1), 1)
    assert (bag.committed[ch], bag.pending) == (0, 1)
    assert not bag.close_chunk_if_due(bag._chunk_opened + 0.01)
    assert bag.close_chunk_if_due(bag._chunk_opened + 0.06)
    assert (bag.committed[ch], bag.pending) == (1, 0)
    assert [m.msg.stamp.nanosec for m in read_bag(bag.path, truncated_ok=True)] == [1]
    bag.write(ch, _header_cdr(2), 2)
    bag.close()
    assert sorted(p.name for p in (tmp_path / 'b').iterdir()) == ['b_0.mcap', 'metadata.yaml']
    assert _stamps(tmp_path / 'b') == [1, 2]


def test_a_failed_write_ends_the_bag_at_its_last_chunk_in_place(tmp_path):
    bag = BagWriter(tmp_path / 'b', chunk_size=4096, reserve_bytes=4096)
    ch = bag.add_topic('/h', 'std_msgs/msg/Header')
    for i in range(300):
        bag.write(ch, _header_cdr(i), i)
    kept_before = bag.committed[ch]
    assert 0 < kept_before < 300
    bag._file.write(b'half a chunk')       # what a failing write leaves behind
    bag.failed = OSError(28, 'No space left on device')
    assert bag.abort() == kept_before
    assert has_footer(bag.path) and not (tmp_path / 'b' / '.reserve').exists()
    assert _stamps(tmp_path / 'b') == list(range(kept_before))
    with Reader(tmp_path / 'b') as reader:           # rosbags scans a summary-less file
        assert reader.message_count == kept_before
        assert sum(1 for _ in reader.messages()) == kept_before


def test_recover_in_place_when_there_is_no_room_for_a_copy(tmp_path, monkeypatch):
    from robo_teleop import bag as bagmod
    writer = bagmod.BagWriter(tmp_path / 'b', chunk_size=4096)
    ch = writer.add_topic('/h', 'std_msgs/msg/Header')
    for i in range(300):
        writer.write(ch, _header_cdr(i), i)
    kept = writer.committed[ch]
    writer._file.flush()                     # killed: no footer, no metadata.yaml

    def full(*_a, **_k):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(bagmod, '_recover_by_copy', full)
    assert bagmod.recover_bag(tmp_path / 'b') == kept
    assert _stamps(tmp_path / 'b') == list(range(kept))
