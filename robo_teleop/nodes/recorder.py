"""Records every topic of the graph, raw CDR, into a rosbag2 MCAP folder.

As ``ros2 bag record -a -s mcap`` does: every ``discovery_period`` it
subscribes to each new topic with a publisher (``topics: [all]`` or the listed
names, minus hidden topics and ``exclude_regex``), with the QoS that matches
every publisher (:func:`~robo_teleop.ros.graph.adapted_qos`, remade when a
weaker publisher joins). Subscriptions are ``raw=True``: the bytes are written
as the wire carried them. They are polled (``ros.polled``): DDS queues each
topic (``queue_depth``) and every ``drain_period`` the node takes them all,
merges them in receive order and writes them; a callback per message would
cost most of its CPU. log_time is the middleware's receive time, publish_time
the publisher's source timestamp, as rosbag2 writes them.

Counted per topic: received, written, ``dropped`` (received, not written),
``missed`` (gaps in a single publisher's sequence numbers: samples lost on the
way or overwritten in a full queue, which DDS does not report), ``full_queues``
and ``drain_gap_ms_max``. The subscriptions take no QoS message-lost event:
in Jazzy's rmw_fastrtps taking one while a DDS thread reports a loss can
deadlock the two (ros2/rmw_fastrtps#890); the sequence gaps count the same
losses. SIGINT/SIGTERM close the bag (last chunk, summary, footer,
metadata.yaml); after a SIGKILL ``robo_teleop.bag.recover_bag`` repairs it.

Durability: a chunk closes at ``chunk_size`` or once its first message is
``chunk_max_s`` old, so a SIGKILL or power loss loses at most that much; with
``fsync`` each closed chunk and metadata.yaml are on the disk first. Only
messages in closed chunks count as ``written``; those of the open chunk are
``buffered``. A write error (a full disk) stops the recording: the bag is cut
back to its last closed chunk and ended there (``BagWriter.abort``), the
messages lost count as ``dropped``, and the process exits
``EXIT_WRITE_FAILED`` (3), not 0.
"""
from __future__ import annotations

import re
import signal
import time
from dataclasses import dataclass
from operator import itemgetter

from rclpy.clock import Clock, ClockType
from rclpy.expand_topic_name import expand_topic_name
from rclpy.logging import get_logger
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from robo_teleop.bag import COMPRESSIONS, DEFAULT_CHUNK_SIZE, BagWriter, qos_to_dict
from robo_teleop.ros.base_node import ERROR, OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.graph import adapted_qos, is_hidden, message_class
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import EXIT_OK, run_node

NODE_NAME = 'recorder'
ALL_TOPICS = 'all'
EXIT_WRITE_FAILED = 3
#: Kept free in the bag folder until a write fails: room to end the bag and write
#: metadata.yaml on a full disk.
RESERVE_BYTES = 256 * 1024


@dataclass
class RecordedTopic:
    """One topic being recorded, and its counters."""

    name: str
    type_name: str
    channel: int | None = None
    subscription: object = None
    reliable: bool = True
    transient_local: bool = False
    publishers: int = 0
    received: int = 0
    written: int = 0
    bytes: int = 0
    missed: int = 0
    full_queues: int = 0      # drains that found its queue full: samples overwritten there
    last_sequence: int = 0


class Recorder(TeleopNode):
    """Records every topic of the graph, raw CDR, into a rosbag2 MCAP folder."""

    PARAMETERS = (
        Param('output', '', 'bag folder to write (empty: do not record, just count)',
              read_only=True),
        Param('topics', [ALL_TOPICS], "topics to record ('all': every topic of the graph)",
              read_only=True),
        Param('exclude_regex', '', 'topics whose whole name matches this are not recorded',
              read_only=True),
        Param('compression', 'none', 'MCAP chunk compression', choices=COMPRESSIONS,
              read_only=True),
        Param('chunk_size', DEFAULT_CHUNK_SIZE, 'MCAP chunk size', 'B',
              range=(4096, 64 * 2**20), read_only=True),
        Param('queue_depth', 1000, 'subscription queue per topic (keep last; 1 s at 1 kHz)',
              'messages',
              range=(1, 10000), read_only=True),
        Param('discovery_period', 0.5, 'how often the graph is polled for new topics', 's',
              range=(0.05, 10.0), read_only=True),
        Param('drain_period', 0.01, 'how often the queued messages are written', 's',
              range=(0.001, 0.2), read_only=True),
        Param('chunk_max_s', 0.25, 'a chunk closes once its first message is this old, '
              'whatever its size: what a kill or power loss can lose', 's',
              range=(0.01, 60.0), read_only=True),
        Param('fsync', True, 'fsync each closed chunk and metadata.yaml (durable on the '
              'disk before it counts as written)', read_only=True),
    )

    def __init__(self, *, stop_on_failure: bool = False, **node_kwargs) -> None:
        """``stop_on_failure``: a write error ends the process (SIGTERM to itself, which
        ros.runner's handler turns into a clean stop); :func:`main` asks for it."""
        self._stop_on_failure = stop_on_failure
        self.failed = False
        super().__init__(NODE_NAME, **node_kwargs)
        self._wanted = self._wanted_topics(self.param('topics'))
        try:
            self._exclude = re.compile(self.param('exclude_regex')) \
                if self.param('exclude_regex') else None
        except re.error as exc:
            raise StartupError(f'exclude_regex is not a valid regex: {exc}') from None
        self._depth = self.param('queue_depth')
        self._last_drain: float | None = None
        self._drain_gap_max = 0.0     # s: the longest the queues went untaken
        self.topics: dict[str, RecordedTopic] = {}
        self._refused: set[str] = set()
        self._write_error = ''
        self._closed = False
        self._bag: BagWriter | None = None
        output = self.param('output')
        if output:
            try:
                self._bag = BagWriter(output, chunk_size=self.param('chunk_size'),
                                      compression=self.param('compression'),
                                      chunk_max_s=self.param('chunk_max_s'),
                                      fsync=self.param('fsync'), reserve_bytes=RESERVE_BYTES)
            except ValueError as exc:
                raise StartupError(f'output: {exc}') from None
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        # On the steady clock: a paused or slow simulated clock must not stop the recording.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(self.param('discovery_period'), self._discover,
                                                  clock=steady)
        self._drain_timer = self.create_timer(self.param('drain_period'), self._drain,
                                              clock=steady)
        where = self._bag.folder if self._bag else '(nowhere: counting only)'
        self.get_logger().info(f'recording to {where}')
        self._discover()

    def _wanted_topics(self, topics: list) -> set[str] | None:
        if not isinstance(topics, list) or not all(isinstance(t, str) and t for t in topics):
            raise StartupError(f"topics must be ['all'] or a list of topic names, got {topics!r}")
        if ALL_TOPICS in topics:
            if len(topics) > 1:
                raise StartupError(f"topics: 'all' cannot be combined with names, got {topics}")
            return None
        try:
            return {expand_topic_name(t, self.get_name(), self.get_namespace()) for t in topics}
        except Exception as exc:   # rclpy raises its own validation errors
            raise StartupError(f'topics: {exc}') from None

    # -- discovery ------------------------------------------------------------------------
    def _selected(self, topic: str) -> bool:
        if self._wanted is not None:
            return topic in self._wanted
        if is_hidden(topic):
            return False
        return not (self._exclude and self._exclude.fullmatch(topic))

    def _discover(self) -> None:
        if self._closed:
            return
        for name, types in self.get_topic_names_and_types():
            recorded = self.topics.get(name)
            if recorded is not None:
                self._follow_publishers(recorded)
            elif name not in self._refused and self._selected(name):
                self._start(name, types)
        if self._bag is not None and not self._write_error:
            try:
                self._bag.flush()
            except Exception as exc:
                self._on_write_error(exc)

    def _refuse(self, topic: str, reason: str) -> None:
        self._refused.add(topic)
        self.reject('topic', f'{topic} not recorded: {reason}')

    def _start(self, name: str, types: list[str]) -> None:
        if len(types) != 1:
            self._refuse(name, f'it has several types {types}')
            return
        infos = self.get_publishers_info_by_topic(name)
        if not infos:
            return    # no publisher yet, so no QoS to match: look again next period
        type_name = types[0]
        try:
            msg_type = message_class(type_name)
            recorded = RecordedTopic(name, type_name, publishers=len(infos))
            if self._bag is not None:
                recorded.channel = self._bag.add_topic(
                    name, type_name,
                    offered_qos_profiles=[qos_to_dict(i.qos_profile) for i in infos],
                    type_hash=str(infos[0].topic_type_hash))
        except ValueError as exc:
            self._refuse(name, str(exc))
            return
        self._subscribe(recorded, msg_type, [i.qos_profile for i in infos])
        self.topics[name] = recorded      # listed once it has its subscription

    def _subscribe(self, recorded: RecordedTopic, msg_type, publisher_qos: list) -> None:
        qos = adapted_qos(publisher_qos, self._depth)
        recorded.reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        recorded.transient_local = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        recorded.subscription = self.create_polled_subscription(
            msg_type, recorded.name, qos, raw=True)

    def _follow_publishers(self, recorded: RecordedTopic) -> None:
        """Weaken the subscription's QoS if a publisher that needs it has joined."""
        count = self.count_publishers(recorded.name)
        joined = count > recorded.publishers
        recorded.publishers = count
        if not joined:
            # One left (the graph shutting down): the subscription still matches the rest.
            # Remaking it then, for no publisher at all, would drop the messages it had queued.
            return
        qos = [i.qos_profile for i in self.get_publishers_info_by_topic(recorded.name)]
        wanted = adapted_qos(qos, self._depth)
        if ((wanted.reliability == ReliabilityPolicy.BEST_EFFORT and recorded.reliable)
                or (wanted.durability == DurabilityPolicy.VOLATILE
                    and recorded.transient_local)):
            self.get_logger().info(
                f'{recorded.name}: a publisher offers weaker QoS, resubscribing '
                f'{wanted.reliability.name.lower()} {wanted.durability.name.lower()}')
            self._drain()     # what the old subscription has queued
            self.destroy_polled_subscription(recorded.subscription)
            self._subscribe(recorded, message_class(recorded.type_name), qos)

    # -- the hot path -----------------------------------------------------------------------
    def _drain(self) -> None:
        """Take every queued message of every topic and write them in receive order."""
        if self._closed:
            return
        now = time.monotonic()
        if self._last_drain is not None:
            self._drain_gap_max = max(self._drain_gap_max, now - self._last_drain)
        self._last_drain = now
        batch = []
        for recorded in self.topics.values():
            taken = recorded.subscription.take_all()
            if not taken:
                continue
            if len(taken) >= self._depth:
                recorded.full_queues += 1
            recorded.received += len(taken)
            recorded.bytes += sum(len(data) for data, _ in taken)
            self._count_missed(recorded, taken)
            batch.extend((info['received_timestamp'], info['source_timestamp'], recorded, data)
                         for data, info in taken)
        if self._bag is None or self._write_error:
            return
        bag = self._bag
        try:
            if batch:
                batch.sort(key=itemgetter(0))
                # The receive stamps are system time; with sim time they move onto the
                # node's clock.
                shift = (self.get_clock().now().nanoseconds - time.time_ns()
                         if self._sim_time else 0)
                for received_ns, sent_ns, recorded, data in batch:
                    # max: before a simulated clock starts it reads 0; MCAP times are unsigned
                    bag.write(recorded.channel, data, max(received_ns + shift, 0),
                              max(sent_ns + shift, 0))
            bag.close_chunk_if_due(now)
        except Exception as exc:   # disk full, I/O error: say it once, count the rest
            self._on_write_error(exc)
        self._count_written()

    def _count_written(self) -> None:
        committed = self._bag.committed
        for recorded in self.topics.values():
            recorded.written = committed.get(recorded.channel, 0)

    def _on_write_error(self, exc: Exception) -> None:
        self._write_error = f'{type(exc).__name__}: {exc}'
        self.failed = True
        self._count_written()
        self.get_logger().error(
            f'writing {self._bag.path} failed, recording stopped: {self._write_error}')
        if self._stop_on_failure:
            signal.raise_signal(signal.SIGTERM)     # the runner stops; on_shutdown ends the bag

    @staticmethod
    def _count_missed(recorded: RecordedTopic, taken: list) -> None:
        # A writer numbers its samples 1, 2, 3, ...: with a single publisher, a gap is a
        # sample that never got here. With several, their numbers interleave: not counted.
        if recorded.subscription.get_publisher_count() != 1:
            recorded.last_sequence = 0
            return
        last = recorded.last_sequence
        for _, info in taken:
            sequence = info['publication_sequence_number']
            if sequence is None:
                continue
            if last and sequence > last + 1:
                recorded.missed += sequence - last - 1
            last = sequence      # lower: a new writer (a restarted node) counts from 1 again
        recorded.last_sequence = last

    # -- status -----------------------------------------------------------------------------
    def totals(self) -> dict[str, int]:
        """received, written (in closed chunks: in the file), buffered (in the open chunk),
        dropped (received, neither written nor buffered: lost) and missed."""
        received = sum(t.received for t in self.topics.values())
        written = sum(t.written for t in self.topics.values())
        buffered = self._bag.pending if self._bag is not None else 0
        return {'received': received, 'written': written, 'buffered': buffered,
                'dropped': received - written - buffered if self._bag is not None else 0,
                'missed': sum(t.missed for t in self.topics.values())}

    def status_values(self) -> dict[str, object]:
        values: dict[str, object] = {
            'bag': str(self._bag.folder) if self._bag else '',
            'topics': len(self.topics), **self.totals(),
            'bag_bytes': self._bag.bytes_written if self._bag and not self._bag.closed else 0,
            'drain_gap_ms_max': self._drain_gap_max * 1e3,
            'full_queues': sum(t.full_queues for t in self.topics.values()),
        }
        counts = self._bag.counts if self._bag is not None and not self._bag.failed else {}
        for t in self.topics.values():
            values[f'received.{t.name}'] = t.received
            kept = counts.get(t.channel, t.written)     # written or buffered
            if self._bag is not None and t.received != kept:
                values[f'dropped.{t.name}'] = t.received - kept
            if t.missed:
                values[f'missed.{t.name}'] = t.missed
            if t.full_queues:
                values[f'full_queues.{t.name}'] = t.full_queues
        if self._write_error:
            values['write_error'] = self._write_error
        return values

    def status_level(self) -> tuple[int, str]:
        if self._write_error:
            return ERROR, f'writing the bag failed: {self._write_error}'
        totals = self.totals()
        if totals['dropped'] or totals['missed']:
            return WARN, f"{totals['dropped']} messages dropped, {totals['missed']} missed"
        verb = 'recording' if self._bag else 'counting'
        return OK, f'{verb} {len(self.topics)} topics'

    def on_shutdown(self) -> None:
        """Close the bag: last chunk, summary, footer, metadata.yaml."""
        if self._closed:
            return
        self._drain()
        self._closed = True
        totals = self.totals()
        # The context is shut down by now: a logger that is not the node's does not try /rosout.
        log = get_logger(f'{self.get_name()}.bag')
        if self._bag is None:
            log.info(f"counted {totals['received']} messages on "
                                   f'{len(self.topics)} topics (not recording)')
            return
        if self._write_error:
            try:
                kept = self._bag.abort()
            except Exception as exc:
                log.error(f'the bag {self._bag.folder} could not be ended after the write '
                          f'error ({exc}): robo_teleop.bag.recover_bag() may repair it')
                return
            self._count_written()
            totals = self.totals()
            log.error(f'recorder failed: {self._write_error}; bag {self._bag.folder} ended '
                      f'at its last complete chunk: {kept} of {totals["received"]} messages '
                      f'written, {totals["dropped"]} lost')
            return
        try:
            self._bag.close()
        except Exception as exc:
            self.failed = True
            self._write_error = f'{type(exc).__name__}: {exc}'
            log.error(f'recorder failed: closing {self._bag.path} failed: {exc}')
            return
        self._count_written()
        totals = self.totals()
        level = log.warning if totals['dropped'] or totals['missed'] else log.info
        level(f"bag {self._bag.folder} closed: {totals['written']} of {totals['received']} "
              f"messages on {len(self.topics)} topics written, {totals['dropped']} dropped, "
              f"{totals['missed']} missed (sequence gaps)")


def main(args=None) -> int:
    made: list[Recorder] = []

    def make() -> Recorder:
        made.append(Recorder(stop_on_failure=True))
        return made[-1]

    code = run_node(make, NODE_NAME, args)
    if code == EXIT_OK and made and made[0].failed:
        return EXIT_WRITE_FAILED
    return code


if __name__ == '__main__':
    raise SystemExit(main())
