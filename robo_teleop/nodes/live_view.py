"""The graph live in Foxglove (or Lichtblick): a Foxglove WebSocket server on ``host:port``.

Every topic of the graph (hidden ones and ``exclude_regex`` aside) is a channel, found
every ``discovery_period`` as the recorder finds them: the raw CDR as it arrived, with
its ``ros2msg`` schema, each topic at most ``max_rate_hz`` per publisher (the newest
wins; ``ros.live_channels``), subscribed only while a client watches it or what is drawn
from it (latched topics always). Three channels of its own draw the arm for the 3D panel:
``/live_view/transforms`` (foxglove.FrameTransforms of the URDF's links, from the core FK
of ``/slave/joint_states_throttle``, slave_sim's thinned joint states, so the view reads
no 1 kHz stream), ``/live_view/scene`` (the ``scene``'s obstacles) and
``/live_view/contact_force`` (the force on the tool, ``/slave/wrench``, as an arrow), and
``/live_view/fixtures`` (the ``fixtures`` file's virtual fixtures in ``slave_base``: the
``master_base`` ones through the controller's ``teleop/mapping`` while it maps the hand).
The URDF is ``/robot_description``, forwarded like any topic and sent again to each
client that subscribes to it. How to open it: docs/live_view.md.

The SDK's server listens on a loopback port of its own; ``host:port`` is a front
(``ros.foxglove_compat``) that relays each connection to it, so clients that speak the
protocol under its old name, ``foxglove.websocket.v1``, connect as well as current ones.

Each client's outbox holds ``client_backlog`` messages; a client that does not read loses
the oldest, counted on status as ``dropped`` (ros.live_channels says how). Bad clients
(malformed JSON, unknown channel ids) are answered by the SDK, logged here and counted as
``rejected.client``; the node and the graph go on.
"""
from __future__ import annotations

import logging
import math
import re
import threading
import time

import foxglove
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.websocket import ServerListener
from rclpy.clock import Clock, ClockType
from rclpy.logging import get_logger
from std_msgs.msg import Float64MultiArray

from robo_teleop.config.fixtures import load_fixtures
from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain
from robo_teleop.config.scene import load_scene
from robo_teleop.ros.base_node import OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import JointStateDecoder, decode_wrench_stamped, raw_stamp_ns
from robo_teleop.ros.conversions import mapping_to_arrays
from robo_teleop.ros.foxglove_compat import SubprotocolFront
from robo_teleop.ros.graph import is_hidden, message_class
from robo_teleop.ros.live_channels import (
    ClientWatch,
    ForwardedTopic,
    fixture_entities,
    force_arrow,
    link_transforms,
    scene_entities,
)
from robo_teleop.ros.params import Param
from robo_teleop.ros.qos import LATCHED_QOS
from robo_teleop.ros.runner import run_node

NODE_NAME = 'live_view'
WORLD_FRAME, BASE_FRAME, TOOL_FRAME = 'world', 'slave_base', 'slave_ee'
# The arm is drawn from slave_sim's thinned joint states: the view reads no 1 kHz stream.
JOINT_STATES, WRENCH = '/slave/joint_states_throttle', '/slave/wrench'
TRANSFORMS_TOPIC = '/live_view/transforms'
SCENE_TOPIC = '/live_view/scene'
CONTACT_TOPIC = '/live_view/contact_force'
FIXTURES_TOPIC = '/live_view/fixtures'
MASTER_FRAME = 'master_base'
#: Where the SDK's own server listens: the front (host:port) is the way in.
SDK_HOST = '127.0.0.1'
SCENE_PERIOD_S = 1.0          # the obstacles again, for clients that came later
WATCH_PERIOD_S = 0.1          # the clients' connections read from the kernel
UNWATCHED_HOLD_S = 2.0        # a topic's subscription outlives its last watcher this long


class _Listener(ServerListener):
    """Notes which channels a client subscribed to (from the SDK's threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.new_subscriptions: set[int] = set()

    def on_subscribe(self, client, channel) -> None:
        with self.lock:
            self.new_subscriptions.add(channel.id)

    def take(self) -> set[int]:
        with self.lock:
            ids, self.new_subscriptions = self.new_subscriptions, set()
        return ids


class _SdkLog(logging.Handler):
    """The SDK's log (Python logging, from its threads) into the node's: warnings and
    errors are a client's doing (bad JSON, unknown ids, a full outbox) and count as
    rejections."""

    def __init__(self, node: TeleopNode) -> None:
        super().__init__(logging.INFO)
        self.node: TeleopNode | None = node

    def emit(self, record: logging.LogRecord) -> None:
        node = self.node
        if node is None:
            return
        try:
            text = record.getMessage()
            if record.levelno >= logging.WARNING:
                node.reject('client', text)
            else:
                node.get_logger().info(f'foxglove: {text}')
        except Exception:   # noqa: BLE001 - the SDK's thread must never see our failure
            pass


class LiveView(TeleopNode):
    """A Foxglove WebSocket server with every topic of the graph and the arm in 3D."""

    PARAMETERS = (
        Param('host', '127.0.0.1', 'address the WebSocket server binds (127.0.0.1: this '
              'machine only; 0.0.0.0: every interface, unauthenticated)', read_only=True),
        Param('port', 8765, 'WebSocket server port (0: any free port, named on status)',
              range=(0, 65535), read_only=True),
        Param('max_rate_hz', 30.0, 'most messages forwarded per topic and publisher a '
              'second (the newest wins)', 'Hz', range=(0.1, 1000.0), read_only=True),
        Param('client_backlog', 256, "messages buffered per client; when a client's is "
              'full the oldest is dropped', 'messages', range=(16, 65536), read_only=True),
        Param('robot', 'robots/puma560.yaml', 'robot DH table for the link frames, '
              'relative to config/', read_only=True),
        Param('scene', 'scenes/default.yaml', 'scene file drawn as obstacles, relative to '
              'config/', read_only=True),
        Param('exclude_regex', '', 'topics whose whole name matches this are not forwarded',
              read_only=True),
        Param('discovery_period', 0.5, 'how often the graph is polled for new topics', 's',
              range=(0.05, 10.0), read_only=True),
        Param('fixtures', '', "virtual fixtures drawn, relative to config/ ('': none); "
              "master_base ones through the controller's teleop/mapping (use the file "
              'master_device and bilateral_controller have)', read_only=True),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self._chain = load_chain(config_path(self.param('robot')))
        except ValueError as exc:
            raise StartupError(f'robot: {exc}') from None
        try:
            self._scene = load_scene(config_path(self.param('scene')))
        except ValueError as exc:
            raise StartupError(f'scene: {exc}') from None
        try:
            pattern = self.param('exclude_regex')
            self._exclude = re.compile(pattern) if pattern else None
        except re.error as exc:
            raise StartupError(f'exclude_regex is not a valid regex: {exc}') from None
        try:
            # Only drawn here: no device limits to check them against (the device does that).
            fixtures = (load_fixtures(self.param('fixtures'), max_stiffness=math.inf,
                                      max_damping=math.inf)
                        if self.param('fixtures') else ())
        except (OSError, ValueError) as exc:
            raise StartupError(f'fixtures: {exc}') from None
        self._fixtures_slave = tuple(f for f in fixtures if f.frame == BASE_FRAME)
        self._fixtures_master = tuple(f for f in fixtures if f.frame == MASTER_FRAME)
        self._mapping: tuple[float, tuple[float, ...]] | None = None    # (scale, offset)
        self._fixture_updates = 0
        self._joints = JointStateDecoder(self._chain.joint_names)
        self.topics: dict[str, ForwardedTopic] = {}
        self._refused: set[str] = set()
        self._transforms_sent = self._arrows_sent = 0
        self._fox = foxglove.Context()
        self._sdk_log = _route_sdk_log(self)
        self._listener = _Listener()
        self._transforms = FrameTransformsChannel(TRANSFORMS_TOPIC, context=self._fox)
        self._scene_channel = SceneUpdateChannel(SCENE_TOPIC, context=self._fox)
        self._contact = SceneUpdateChannel(CONTACT_TOPIC, context=self._fox)
        self._fixtures_channel = SceneUpdateChannel(FIXTURES_TOPIC, context=self._fox)
        if self._fixtures_master:
            self.create_subscription(Float64MultiArray, 'teleop/mapping', self._on_mapping,
                                     LATCHED_QOS)
        backlog = self.param('client_backlog')
        self._watch = ClientWatch(0, backlog)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.param('discovery_period'), self._discover, clock=steady)
        self.create_timer(1.0 / self.param('max_rate_hz'), self._forward, clock=steady)
        self.create_timer(SCENE_PERIOD_S, self._send_scene, clock=steady)
        self.create_timer(WATCH_PERIOD_S, self._watch.poll, clock=steady)
        # Last: nothing after it may fail, or the server would outlive a node that did not start.
        host, port = self.param('host'), self.param('port')
        try:
            self._server = foxglove.start_server(
                name='robo_teleop live_view', host=SDK_HOST, port=0,
                context=self._fox, server_listener=self._listener,
                message_backlog_size=backlog)
        except Exception as exc:    # the SDK raises its own errors
            self._sdk_log.node = None
            raise StartupError(f'cannot start the Foxglove server: {exc}') from None
        try:
            self._front = SubprotocolFront(
                host, port, self._server.port,
                on_reject=lambda reason: self.reject('client', reason),
                on_info=lambda text: self.get_logger().info(text))
        except OSError as exc:      # port in use, an address this machine does not have
            self._server.stop()
            self._sdk_log.node = None
            raise StartupError(f'cannot serve on {host}:{port}: {exc}') from None
        # The SDK's end of each relayed connection is the one whose outbox fills and drops.
        self._watch.port = self._server.port
        self.port = self._front.port
        self.url = f'ws://{host}:{self.port}'
        self.get_logger().info(
            f'serving {self.url} (Foxglove WebSocket): every topic at most '
            f'{self.param("max_rate_hz"):g} Hz, scene {self._scene.name!r}, '
            f'{len(fixtures)} fixture(s)')
        self._discover()

    # -- discovery (as the recorder's) ---------------------------------------------------------
    def _selected(self, topic: str) -> bool:
        return not is_hidden(topic) and not (self._exclude and self._exclude.fullmatch(topic))

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            topic = self.topics.get(name)
            if topic is not None:
                self._follow_publishers(topic)
            elif name not in self._refused and self._selected(name):
                self._start(name, types)

    def _start(self, name: str, types: list[str]) -> None:
        if len(types) != 1:
            self._refused.add(name)
            self.reject('topic', f'{name} not forwarded: it has several types {types}')
            return
        infos = self.get_publishers_info_by_topic(name)
        if not infos:
            return      # no publisher yet, so no QoS to match: look again next period
        try:
            self.topics[name] = ForwardedTopic.open(
                self, name, types[0], message_class(types[0]),
                [i.qos_profile for i in infos], self._fox)
        except ValueError as exc:
            self._refused.add(name)
            self.reject('topic', f'{name} not forwarded: {exc}')

    def _follow_publishers(self, topic: ForwardedTopic) -> None:
        count = self.count_publishers(topic.name)
        joined, topic.publishers = count > topic.publishers, count
        if not joined:
            return
        topic.publishers_changed(
            self, [i.qos_profile for i in self.get_publishers_info_by_topic(topic.name)])

    # -- forwarding, at max_rate_hz ------------------------------------------------------------
    def _watched(self, topic: ForwardedTopic) -> bool:
        if topic.name == JOINT_STATES and self._transforms.has_sinks():
            return True
        if topic.name == WRENCH and self._contact.has_sinks():
            return True
        return topic.channel.has_sinks()

    def _forward(self) -> None:
        resend = self._listener.take()
        sent = 0
        now = time.monotonic()
        for topic in self.topics.values():
            topic.watch(self, self._watched(topic), now, hold_s=UNWATCHED_HOLD_S)
            chosen = topic.take()
            # The 3D channels whether or not anyone takes their sources: a 3D panel
            # subscribes to the transforms, not to the joint states.
            if chosen and topic.name == JOINT_STATES:
                self._send_transforms(*chosen[-1])
            elif chosen and topic.name == WRENCH:
                self._send_arrow(*chosen[-1])
            if not topic.channel.has_sinks():
                continue
            if not chosen and topic.latched and topic.latest is not None \
                    and topic.channel.id() in resend:
                chosen = [(topic.latest, {'received_timestamp': topic.latest_time})]
            for data, info in chosen:
                topic.forward(data, info['received_timestamp'])
            sent += len(chosen)
        if self._scene_channel.id() in resend:
            self._send_scene()
        if self._fixtures_channel.id() in resend:
            self._send_fixtures()
        self._watch.forwarded(sent)

    def _send_transforms(self, data: bytes, info: dict) -> None:
        if not self._transforms.has_sinks():
            return
        try:
            _, q, _, _ = self._joints.decode(data)
            stamp_ns = raw_stamp_ns(data)
        except ValueError as exc:
            self.reject('joint_states', str(exc))
            return
        self._transforms.log(link_transforms(self._chain, q, stamp_ns, world=WORLD_FRAME,
                                             base=BASE_FRAME, tool=TOOL_FRAME),
                             log_time=info['received_timestamp'])
        self._transforms_sent += 1

    def _send_arrow(self, data: bytes, info: dict) -> None:
        if not self._contact.has_sinks():
            return
        try:
            _, frame_id, force, _ = decode_wrench_stamped(data)
            stamp_ns = raw_stamp_ns(data)
        except ValueError as exc:
            self.reject('wrench', str(exc))
            return
        self._contact.log(force_arrow(force, stamp_ns, frame_id or TOOL_FRAME),
                          log_time=info['received_timestamp'])
        self._arrows_sent += 1

    def _send_scene(self) -> None:
        if self._scene_channel.has_sinks():
            self._scene_channel.log(scene_entities(self._scene, time.time_ns(), WORLD_FRAME))
        self._send_fixtures()

    # -- fixtures ------------------------------------------------------------------------------
    def _on_mapping(self, msg: Float64MultiArray) -> None:
        try:
            scale, offset, engaged = mapping_to_arrays(msg)
        except ValueError as exc:
            self.reject('teleop/mapping', f'{exc}; the master fixtures stay as drawn')
            return
        mapping = (scale, tuple(offset.tolist())) if engaged else None
        if mapping != self._mapping:
            self._mapping = mapping
            self._send_fixtures()

    def _send_fixtures(self) -> None:
        """The fixtures in slave_base: the master's mapped as the controller maps the hand
        now, deleted while it does not (clutched, rate mode, not engaged)."""
        if not (self._fixtures_slave or self._fixtures_master) \
                or not self._fixtures_channel.has_sinks():
            return
        shown, hidden = list(self._fixtures_slave), []
        mapping = self._mapping
        for f in self._fixtures_master:
            if mapping is None:
                hidden.append(f.name)
            else:
                shown.append(f.in_frame(BASE_FRAME, mu=mapping[0], offset=mapping[1]))
        self._fixtures_channel.log(fixture_entities(shown, time.time_ns(), BASE_FRAME,
                                                    hidden=hidden))
        self._fixture_updates += 1

    # -- status ----------------------------------------------------------------------------------
    def status_values(self) -> dict[str, object]:
        forwarded = sum(t.forwarded for t in self.topics.values())
        values: dict[str, object] = {
            'url': self.url, 'clients': self._watch.clients,
            'stalled_clients': self._watch.stalled, 'topics': len(self.topics),
            'subscribed': sum(t.subscription is not None for t in self.topics.values()),
            'received': sum(t.received for t in self.topics.values()),
            'forwarded': forwarded,
            'skipped': sum(t.skipped for t in self.topics.values()),
            'dropped': self._watch.dropped,
            'transforms_sent': self._transforms_sent, 'arrows_sent': self._arrows_sent,
            'legacy_clients': self._front.translated,
            'fixtures': len(self._fixtures_slave) + len(self._fixtures_master),
            'fixture_updates': self._fixture_updates,
        }
        if self._fixtures_master:
            values['master_fixtures_mapped'] = self._mapping is not None
        if self._watch.error:
            values['watch_error'] = self._watch.error
        for t in self.topics.values():
            if t.forwarded:
                values[f'forwarded.{t.name}'] = t.forwarded
        return values

    def status_level(self) -> tuple[int, str]:
        if self._watch.stalled:
            return WARN, (f'{self._watch.stalled} client(s) not reading: '
                          f'{self._watch.dropped} messages dropped')
        return OK, f'serving {self.url} to {self._watch.clients} client(s)'

    def on_shutdown(self) -> None:
        # The context is still valid here (ros.runner); the SDK's threads stop with the server.
        self._sdk_log.node = None
        self._front.stop()
        self._server.stop()
        get_logger(f'{NODE_NAME}.server').info(
            f'stopped: {sum(t.forwarded for t in self.topics.values())} messages forwarded, '
            f'{self._watch.dropped} dropped for slow clients')


def _route_sdk_log(node: TeleopNode) -> _SdkLog:
    """Send the SDK's log (Rust ``tracing`` through Python logging) to the node's."""
    handler = _SdkLog(node)
    sdk = logging.getLogger('foxglove')
    sdk.setLevel(logging.INFO)
    sdk.propagate = False
    sdk.handlers = [handler]
    foxglove.set_log_level(logging.INFO)    # before the server: only the first call counts
    return handler


def main(args=None) -> int:
    return run_node(LiveView, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
