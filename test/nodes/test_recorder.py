"""recorder node: real DDS traffic into a bag that rosbags and mcap_ros2 read back exactly."""
from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from rclpy.event_handler import QoSSubscriptionEventType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import Collector, wait_until
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from robo_teleop.bag import has_footer, read_bag, recover_bag
from robo_teleop.nodes.recorder import Recorder
from robo_teleop.ros.base_node import StartupError
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

N_JOINT, N_POSE = 120, 80
URDF = '<robot name="puma560"/>'
SETTLE_S = 0.5
TEST_TOPICS = {'/slave/joint_states': 'sensor_msgs/msg/JointState',
               '/master/pose': 'geometry_msgs/msg/PoseStamped',
               '/robot_description': 'std_msgs/msg/String'}


def joint_state(i: int) -> JointState:
    # No effort: the Fast CDR 2 padding case of docs/design.md, "Set-up and environment".
    msg = JointState(name=['joint_1', 'joint_2'], position=[0.01 * i, -1.0], velocity=[2.0, i])
    msg.header.stamp.sec, msg.header.frame_id = i, 'slave_base'
    return msg


def pose(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = 'world'
    msg.pose.position.x, msg.pose.orientation.w = 0.001 * i, 1.0
    return msg


class Graph:
    """The test's publishers on one node: two best-effort streams and a latched String."""

    def __init__(self, context) -> None:
        self.node = Node('test_publishers', context=context)
        self.joints = self.node.create_publisher(JointState, '/slave/joint_states', SENSOR_QOS)
        self.poses = self.node.create_publisher(PoseStamped, '/master/pose', SENSOR_QOS)
        self.description = self.node.create_publisher(String, '/robot_description', LATCHED_QOS)
        self.description.publish(String(data=URDF))     # before any recorder exists
        self.status = Collector(self.node, DiagnosticArray, '/teleop/status', RELIABLE_QOS)

    def wait_for_recorder(self, timeout: float = 15.0) -> None:
        assert wait_until(lambda: self.joints.get_subscription_count() >= 1
                          and self.poses.get_subscription_count() >= 1, timeout), \
            'the recorder did not subscribe to the test topics'
        # The writer sees the reader a moment before the reader accepts the writer's
        # samples; best-effort samples sent in between are lost.
        threading.Event().wait(SETTLE_S)

    def publish(self, n_joint: int = N_JOINT, n_pose: int = N_POSE,
                period: float = 0.002) -> None:
        # A moderate load, paced so the recorder and DDS are never the bottleneck.
        done = threading.Event()
        for i in range(max(n_joint, n_pose)):
            if i < n_joint:
                self.joints.publish(joint_state(i))
            if i < n_pose:
                self.poses.publish(pose(i))
            done.wait(period)

    def recorder_status(self) -> dict[str, str]:
        for msg in reversed(self.status.messages):
            for s in msg.status:
                if s.name == '/recorder':
                    return {kv.key: kv.value for kv in s.values}
        return {}

    def wait_until_recorded(self, counts: dict[str, int], timeout: float = 15.0) -> dict:
        def done():
            status = self.recorder_status()
            return all(status.get(f'received.{t}') == str(n) for t, n in counts.items())
        assert wait_until(done, timeout), f'recorder status: {self.recorder_status()}'
        return self.recorder_status()


class RecorderThread:
    """Spin a Recorder as run_node does: executor loop, then on_shutdown, then destroy."""

    def __init__(self, context, **params) -> None:
        self.node = Recorder(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self._executor = EventsExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self.errors: list[BaseException] = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._executor.spin_once(timeout_sec=0.05)
        except BaseException as exc:   # surfaced by stop()
            self.errors.append(exc)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self.node.on_shutdown()
        self.node.destroy_node()
        if self.errors:
            raise self.errors[0]


@pytest.fixture
def graph(ros_context, spin):
    g = Graph(ros_context)
    spin(g.node)
    return g


def check_bag(folder: Path, expected: dict[str, int]) -> dict[str, list]:
    """Every independent reader agrees with ``expected`` counts; the decoded messages."""
    with Reader(folder) as reader:
        listed = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        raw_counts: dict[str, int] = {}
        for conn, _, _ in reader.messages():
            raw_counts[conn.topic] = raw_counts.get(conn.topic, 0) + 1
    for topic, n in expected.items():
        assert listed[topic] == (TEST_TOPICS[topic], n), topic
    assert raw_counts == {t: n for t, (_, n) in listed.items() if n}
    decoded: dict[str, list] = {}
    for m in read_bag(folder):
        decoded.setdefault(m.topic, []).append(m.msg)
    assert {t: len(v) for t, v in decoded.items()} == raw_counts
    info = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == {t: n for t, (_, n) in listed.items()}
    mcap_file = folder / f'{folder.name}_0.mcap'
    assert has_footer(mcap_file)
    with open(mcap_file, 'rb') as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary.statistics.message_count == info['message_count'] == sum(raw_counts.values())
    assert summary.chunk_indexes, 'no chunks'
    return decoded


def check_values(decoded: dict[str, list], n_joint: int = N_JOINT, n_pose: int = N_POSE) -> None:
    joints = sorted(decoded['/slave/joint_states'], key=lambda m: m.header.stamp.sec)
    assert [m.header.stamp.sec for m in joints] == list(range(n_joint))
    for i, m in enumerate(joints):
        assert (list(m.position), list(m.velocity), list(m.effort), list(m.name),
                m.header.frame_id) == ([0.01 * i, -1.0], [2.0, i], [], ['joint_1', 'joint_2'],
                                       'slave_base')
    xs = sorted(m.pose.position.x for m in decoded['/master/pose'])
    assert xs == [0.001 * i for i in range(n_pose)]
    assert [m.data for m in decoded['/robot_description']] == [URDF]


def test_in_process_recording_is_exact_and_status_says_nothing_dropped(ros_context, graph,
                                                                        tmp_path):
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'))
    try:
        graph.wait_for_recorder()
        graph.publish()
        status = graph.wait_until_recorded({'/slave/joint_states': N_JOINT,
                                            '/master/pose': N_POSE, '/robot_description': 1})
        lost_events = [t.name for t in recorder.node.topics.values()
                       for h in t.subscription.subscription.event_handlers
                       if h.event_type == QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST]
    finally:
        recorder.stop()
    # written: in closed chunks (at most chunk_max_s old); the open chunk's are buffered
    assert int(status['received']) == int(status['written']) + int(status['buffered'])
    assert (status['dropped'], status['full_queues']) == ('0', '0')
    # No message-lost event on any subscription: taking one deadlocks rmw_fastrtps's
    # Jazzy build against the DDS thread that reports a loss (nodes/recorder.py).
    assert 'dds_lost' not in status and not lost_events
    assert 0.0 < float(status['drain_gap_ms_max']) < 5000.0
    decoded = check_bag(tmp_path / 'bag', {'/slave/joint_states': N_JOINT,
                                           '/master/pose': N_POSE, '/robot_description': 1})
    check_values(decoded)
    assert decoded['/teleop/status'], 'the graph status is recorded too'
    # As rosbag2: publish_time is the publisher's source timestamp, log_time the receipt.
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        times = [(m.publish_time, m.log_time) for _, _, m in make_reader(f).iter_messages()]
    assert all(sent <= received for sent, received in times)
    assert sum(sent < received for sent, received in times) > len(times) // 2


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_subprocess_recorder_closes_a_complete_bag_on_signal(graph, node_process, tmp_path,
                                                              sig):
    proc = node_process('recorder', '--ros-args', '-p', f'output:={tmp_path / "bag"}')
    graph.wait_for_recorder(timeout=20.0)
    graph.publish()
    graph.wait_until_recorded({'/slave/joint_states': N_JOINT, '/master/pose': N_POSE,
                               '/robot_description': 1})
    proc.stop_cleanly(sig)
    assert f'bag {tmp_path / "bag"} closed' in proc.output and '0 dropped' in proc.output
    check_values(check_bag(tmp_path / 'bag', {
        '/slave/joint_states': N_JOINT, '/master/pose': N_POSE, '/robot_description': 1}))


def test_sigkill_leaves_complete_chunks_that_recover_into_a_bag(graph, node_process, tmp_path):
    proc = node_process('recorder', '--ros-args', '-p', f'output:={tmp_path / "bag"}',
                        '-p', 'chunk_size:=4096', '-p', 'discovery_period:=0.1')
    graph.wait_for_recorder(timeout=20.0)
    graph.publish()
    graph.wait_until_recorded({'/slave/joint_states': N_JOINT, '/master/pose': N_POSE})
    graph.status.clear()
    assert wait_until(lambda: len(graph.status) >= 3, 5.0)   # a few more flushes
    proc.proc.kill()
    proc.proc.wait(timeout=10)
    folder = tmp_path / 'bag'
    assert not (folder / 'metadata.yaml').exists()
    assert not has_footer(folder / 'bag_0.mcap')
    with pytest.raises(Exception, match='end magic is invalid'):
        Reader(folder / 'bag_0.mcap').open()       # rosbags needs the footer
    partial = list(read_bag(folder, truncated_ok=True))
    kept = recover_bag(folder)
    assert kept == len(partial) > 0
    joints = [m for m in partial if m.topic == '/slave/joint_states']
    # Everything but the chunk being filled survives: 4 KiB is ~30 joint states.
    assert len(joints) > N_JOINT - 40
    with Reader(folder) as reader:
        assert reader.message_count == kept


@contextmanager
def recorder_and_late_node(ros_context, graph, tmp_path):
    """A recorder looking at the graph every 0.1 s, and a node for publishers that come
    (and go) while it runs."""
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'),
                              discovery_period=0.1)
    late = Node('late_publishers', context=ros_context)
    try:
        graph.wait_for_recorder()
        yield recorder, late
    finally:
        recorder.stop()
        late.destroy_node()


def test_new_topics_are_found_while_running_and_qos_follows_the_publishers(
        ros_context, graph, tmp_path):
    with recorder_and_late_node(ros_context, graph, tmp_path) as (recorder, late):
        reliable = late.create_publisher(String, '/trajectory/late', RELIABLE_QOS)
        # Matched in DDS a moment before the recorder's thread lists the topic.
        assert wait_until(lambda: reliable.get_subscription_count() >= 1
                          and '/trajectory/late' in recorder.node.topics, 10.0)
        late_topic = recorder.node.topics['/trajectory/late']
        assert late_topic.reliable
        reliable.publish(String(data='reliable'))
        # A best-effort publisher joins: a reliable subscription would not hear it.
        weak = late.create_publisher(String, '/trajectory/late', SENSOR_QOS)
        assert wait_until(lambda: not late_topic.reliable
                          and weak.get_subscription_count() >= 1
                          and late_topic.subscription.get_publisher_count() >= 2, 10.0)
        threading.Event().wait(SETTLE_S)
        for _ in range(5):
            weak.publish(String(data='best effort'))
            threading.Event().wait(0.01)
        assert wait_until(lambda: late_topic.received >= 6, 10.0)
        assert recorder.node.topics['/robot_description'].transient_local
        assert not recorder.node.topics['/slave/joint_states'].reliable
    data = [m.msg.data for m in read_bag(tmp_path / 'bag') if m.topic == '/trajectory/late']
    assert data == ['reliable'] + ['best effort'] * 5


def test_publishers_leaving_keep_the_subscription(ros_context, graph, tmp_path):
    # The graph shutting down: remaking a subscription for no publisher at all dropped what
    # it had queued (and, 3 s behind on a slow VM, the recorder exited 1).
    with recorder_and_late_node(ros_context, graph, tmp_path) as (recorder, late):
        pub = late.create_publisher(String, '/trajectory/leaving', RELIABLE_QOS)
        assert wait_until(lambda: pub.get_subscription_count() >= 1
                          and '/trajectory/leaving' in recorder.node.topics, 10.0)
        topic = recorder.node.topics['/trajectory/leaving']
        subscription = topic.subscription
        late.destroy_publisher(pub)
        assert wait_until(lambda: topic.publishers == 0, 10.0)
        threading.Event().wait(0.5)                       # several discovery periods
        assert topic.reliable and topic.subscription is subscription


def test_topic_list_and_exclude_regex_select_what_is_recorded(ros_context, graph, tmp_path):
    listed = RecorderThread(ros_context, output=str(tmp_path / 'listed'),
                            topics=['master/pose', '/robot_description'])
    try:
        assert wait_until(lambda: {'/master/pose', '/robot_description'}
                          <= set(listed.node.topics), 10.0)
    finally:
        listed.stop()
    assert set(listed.node.topics) == {'/master/pose', '/robot_description'}
    excluded = RecorderThread(ros_context, output=str(tmp_path / 'excluded'),
                              exclude_regex='/(slave|master)/.*')
    try:
        assert wait_until(lambda: '/robot_description' in excluded.node.topics, 10.0)
    finally:
        excluded.stop()
    assert not any(t.startswith(('/slave/', '/master/')) for t in excluded.node.topics)


def test_with_sim_time_log_times_are_on_the_simulated_clock(ros_context, graph, tmp_path):
    sim_start = 1000.0                      # far from wall time: a mix-up cannot pass
    clock_pub = graph.node.create_publisher(Clock, '/clock', RELIABLE_QOS)
    wall_start, stop = time.monotonic(), threading.Event()

    def run_clock() -> None:                # a simulator at real-time speed
        while not stop.is_set():
            tick = Clock()
            tick.clock.sec, tick.clock.nanosec = divmod(
                round((sim_start + time.monotonic() - wall_start) * 1e9), 10**9)
            clock_pub.publish(tick)
            stop.wait(0.005)

    clock_thread = threading.Thread(target=run_clock, daemon=True)
    clock_thread.start()
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'), use_sim_time=True)
    try:
        assert wait_until(lambda: recorder.node.get_clock().now().nanoseconds > sim_start * 1e9,
                          10.0)
        graph.wait_for_recorder()
        published_from = sim_start + time.monotonic() - wall_start
        graph.publish(n_joint=20, n_pose=0)
        published_until = sim_start + time.monotonic() - wall_start
        graph.wait_until_recorded({'/slave/joint_states': 20})
    finally:
        recorder.stop()
        stop.set()
        clock_thread.join()
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        times = [m.log_time * 1e-9 for _, c, m in make_reader(f).iter_messages()
                 if c.topic == '/slave/joint_states']
    assert len(times) == 20
    # The clock's own steps (5 ms) and the drain's shift allow a little either way.
    assert all(published_from - 0.05 < t < published_until + 0.05 for t in times), \
        (published_from, published_until, times)


def test_a_paused_simulated_clock_does_not_stop_the_recording(ros_context, graph, tmp_path):
    clock_pub = graph.node.create_publisher(Clock, '/clock', RELIABLE_QOS)
    paused = Clock()
    paused.clock.sec = 42
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'), use_sim_time=True)
    try:
        assert wait_until(lambda: clock_pub.publish(paused)
                          or recorder.node.get_clock().now().nanoseconds == 42 * 10**9, 10.0)
        graph.wait_for_recorder()
        graph.publish(n_joint=20, n_pose=0)
        # Read in-process: the node's 10 Hz status runs on the paused clock too.
        assert wait_until(lambda: recorder.node.topics['/slave/joint_states'].written == 20,
                          10.0)
    finally:
        recorder.stop()


def test_samples_a_full_queue_overwrote_are_counted_as_missed(ros_context, graph, tmp_path):
    # A 5-deep queue taken every 0.2 s, 100 samples in 0.1 s: most are overwritten before
    # the drain, which DDS does not report; the publisher's sequence numbers do.
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'), queue_depth=5,
                              drain_period=0.2)
    try:
        graph.wait_for_recorder()
        graph.publish(n_joint=1, n_pose=0)     # the first one sets where counting starts
        topic = recorder.node.topics['/slave/joint_states']
        assert wait_until(lambda: topic.received == 1, 10.0)
        for i in range(1, 100):
            graph.joints.publish(joint_state(i))
            threading.Event().wait(0.001)
        assert wait_until(lambda: topic.received + topic.missed == 100, 10.0), \
            (topic.received, topic.missed)
        assert topic.missed > 30
        assert wait_until(lambda: topic.written == topic.received, 5.0)   # its chunk closed
        assert recorder.node.status_level()[1].endswith(f'{topic.missed} missed')
        # the status says where: drains that found the queue full, 0.2 s apart
        values = recorder.node.status_values()
        assert values['full_queues'] >= 1 and values['full_queues.' + topic.name] >= 1
        assert values['drain_gap_ms_max'] >= 150.0
    finally:
        recorder.stop()
    stamps = [m.msg.header.stamp.sec for m in read_bag(tmp_path / 'bag')
              if m.topic == '/slave/joint_states']
    assert len(stamps) == topic.received and stamps == sorted(stamps)


def test_empty_output_counts_without_writing(ros_context, graph, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    recorder = RecorderThread(ros_context, output='')
    try:
        graph.wait_for_recorder()
        graph.publish(n_joint=50, n_pose=0)
        status = graph.wait_until_recorded({'/slave/joint_states': 50})
    finally:
        recorder.stop()
    assert (status['bag'], status['written'], status['dropped']) == ('', '0', '0')
    assert list(tmp_path.iterdir()) == []


def test_a_failing_disk_is_reported_and_counted_as_dropped(ros_context, graph, tmp_path):
    recorder = RecorderThread(ros_context, output=str(tmp_path / 'bag'), chunk_size=4096)
    try:
        graph.wait_for_recorder()
        recorder.node._bag._file.close()   # what a vanished disk looks like to the writer
        graph.publish()
        status = graph.wait_until_recorded({'/slave/joint_states': N_JOINT})
        assert wait_until(lambda: any(
            s.name == '/recorder' and s.level == DiagnosticStatus.ERROR
            for m in graph.status.messages for s in m.status), 5.0)
    finally:
        recorder.stop()
    status = graph.recorder_status()
    assert 'write_error' in status and int(status['dropped']) > 0
    assert int(status['received']) == int(status['written']) + int(status['dropped'])


# -- bad input -----------------------------------------------------------------------------

def test_refuses_to_overwrite_an_existing_bag(ros_context, node_process, tmp_path):
    folder = tmp_path / 'bag'
    folder.mkdir()
    (folder / 'metadata.yaml').write_text('precious')
    with pytest.raises(StartupError, match='already exists and is not empty'):
        Recorder(context=ros_context, parameter_overrides=[
            Parameter('output', value=str(folder))])
    proc = node_process('recorder', '--ros-args', '-p', f'output:={folder}')
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start' in proc.output and 'already exists and is not empty' in proc.output
    assert 'Traceback' not in proc.output
    assert [p.name for p in folder.iterdir()] == ['metadata.yaml']
    assert (folder / 'metadata.yaml').read_text() == 'precious'


@pytest.mark.parametrize('params, message', [
    ({'output': '{tmp}/a_file/bag'}, 'is not writable'),
    ({'topics': ['all', '/x']}, "'all' cannot be combined"),
    ({'exclude_regex': '('}, 'exclude_regex is not a valid regex'),
    ({'compression': 'gzip'}, "compression must be one of"),
    ({'chunk_size': 10}, r'chunk_size'),
])
def test_bad_configuration_refuses_to_start_with_a_clear_message(
        ros_context, tmp_path, params, message):
    (tmp_path / 'a_file').write_text('not a folder')
    overrides = [Parameter(k, value=v.format(tmp=tmp_path) if isinstance(v, str) else v)
                 for k, v in params.items()]
    with pytest.raises(Exception, match=message):
        Recorder(context=ros_context, parameter_overrides=overrides)


def test_unwritable_output_subprocess_says_why(node_process, tmp_path):
    (tmp_path / 'a_file').write_text('not a folder')
    proc = node_process('recorder', '--ros-args', '-p', f'output:={tmp_path}/a_file/bag')
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start: output: bag folder' in proc.output
    assert 'is not writable' in proc.output and 'Traceback' not in proc.output
