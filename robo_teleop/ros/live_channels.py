"""What live_view forwards over the Foxglove WebSocket protocol, and how much of it.

- :class:`ForwardedTopic`: one ROS topic as a Foxglove channel, raw CDR with its
  ``ros2msg`` schema (``robo_teleop.bag.message_definition``, the recorder's), fed from a
  polled raw subscription (``ros.polled``) and throttled: at each forwarding tick the
  newest message of each publisher goes out, the rest is counted as ``skipped``. A
  best-effort stream is taken with keep-last 1, so a 1 kHz topic costs DDS's receive and
  30 takes a second, nothing per message in Python. A topic no client watches is not
  subscribed at all (a latched one aside, kept for the clients to come): an unread
  reader would still cost each of its 1 kHz publishers a delivery per message.
- :class:`ClientWatch`: the Foxglove SDK bounds each client's outbox
  (``message_backlog_size``) and drops the oldest message when it is full, but does not
  say so. The watch reads the kernel's state of each client's TCP connection (send queue,
  bytes acknowledged): a connection whose queue is full and that has acknowledged nothing
  for ``STALL_S`` is stalled, and what is forwarded to it after its outbox has filled is
  counted as dropped. The SDK does not tell which connection is which client, so that
  count takes every channel with a subscriber: exact for one client or clients that
  subscribe alike, an upper bound otherwise.
- :func:`link_transforms`, :func:`scene_entities`, :func:`fixture_entities`,
  :func:`force_arrow`: the arm, the scene, the virtual fixtures and the contact force as
  ``foxglove.messages`` for the 3D panel. Link frames are
  the URDF's (``core.kinematics.urdf``): ``link_i`` is DH frame ``i`` moved back by
  ``link_transform(chain, i - 1)``, from the core FK, no tf2.
"""
from __future__ import annotations

import fcntl
import math
import os
import socket
import struct
import termios
import time
from dataclasses import dataclass, field

import foxglove
import numpy as np
import psutil
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from robo_teleop.bag import MESSAGE_ENCODING, SCHEMA_ENCODING, message_definition
from robo_teleop.core.kinematics import SerialChain, link_transform
from robo_teleop.core.math.quaternions import rot_to_quat
from robo_teleop.core.math.transforms import transform_inverse
from robo_teleop.core.planning.scene import Box, Scene
from robo_teleop.core.teleop import (
    BoxShape,
    CylinderShape,
    Fixture,
    LineShape,
    PlaneShape,
    SphereShape,
)
from robo_teleop.ros.graph import adapted_qos

__all__ = [
    'ClientWatch',
    'ForwardedTopic',
    'fixture_entities',
    'force_arrow',
    'link_transforms',
    'scene_entities',
]

#: Keep-last depth of a reliable topic's subscription (status: every node's at 10 Hz).
RELIABLE_DEPTH = 10
#: A connection that acknowledged nothing this long with a full send queue is stalled.
STALL_S = 0.5
#: ... and "full" means at least this much waiting in the kernel for the client.
STALL_MIN_QUEUE_B = 16 * 1024
#: How often the process's connections are listed (new clients are seen this late).
SCAN_PERIOD_S = 1.0
_TCP_INFO_LEN = 232
_BYTES_ACKED_OFFSET = 120    # struct tcp_info: tcpi_bytes_acked (u64), Linux >= 4.1


@dataclass
class ForwardedTopic:
    """One ROS topic forwarded as a Foxglove channel (raw CDR, ros2msg schema)."""

    name: str
    type_name: str
    channel: foxglove.Channel
    msg_type: type | None = None
    subscription: object = None     # None while no client watches it
    publisher_qos: list = field(default_factory=list)
    unwatched_since: float | None = None
    publishers: int = 0
    reliable: bool = True
    latched: bool = False
    received: int = 0       # taken from DDS
    forwarded: int = 0      # logged on the channel (to every subscribed client)
    skipped: int = 0        # published, not forwarded: older than a newer one at the tick
    last_sequence: int = 0
    latest: bytes | None = None    # a latched topic's last message, for new subscribers
    latest_time: int = 0

    @classmethod
    def open(cls, node, name: str, type_name: str, msg_type, publisher_qos: list,
             context: foxglove.Context) -> ForwardedTopic:
        """Advertise ``name`` and, if it is latched, subscribe ``node`` to it (QoS
        matching its publishers; the others when watched, :meth:`watch`).
        ValueError if the type's ``.msg`` files are not installed."""
        schema = foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING,
                                 data=message_definition(type_name).encode())
        channel = foxglove.Channel(name, schema=schema, message_encoding=MESSAGE_ENCODING,
                                   context=context)
        topic = cls(name, type_name, channel, msg_type, publishers=len(publisher_qos))
        topic.publishers_changed(node, publisher_qos)
        if topic.latched:
            topic.subscribe(node)
        return topic

    def publishers_changed(self, node, publisher_qos: list) -> None:
        """Take the publishers' QoS; a subscription that no longer matches them all is
        made again (as the recorder's: a weaker reader matches every writer)."""
        resubscribe = self.subscription is not None and self.wants(publisher_qos)
        self.publisher_qos = list(publisher_qos)
        probe = adapted_qos(publisher_qos, 1)
        self.reliable = probe.reliability == ReliabilityPolicy.RELIABLE
        self.latched = probe.durability == DurabilityPolicy.TRANSIENT_LOCAL
        if resubscribe:
            self.unsubscribe(node)
            self.subscribe(node)

    def subscribe(self, node) -> None:
        # Best effort: the streams, newest wins, keep last 1. Reliable: a few per publisher.
        qos = adapted_qos(self.publisher_qos, RELIABLE_DEPTH if self.reliable else 1)
        self.subscription = node.create_polled_subscription(self.msg_type, self.name, qos,
                                                            raw=True)

    def unsubscribe(self, node) -> None:
        if self.subscription is not None:
            node.destroy_polled_subscription(self.subscription)
        self.subscription = None
        self.last_sequence = 0      # the gap while unsubscribed is not a skip

    def watch(self, node, watched: bool, now: float, *, hold_s: float) -> None:
        """Subscribe while ``watched`` (a client takes the channel, or what is drawn from
        it); unsubscribe ``hold_s`` after the last watcher left (a layout switching
        panels re-subscribes at once). A latched topic stays subscribed."""
        if watched or self.latched:
            self.unwatched_since = None
            if self.subscription is None:
                self.subscribe(node)
        elif self.subscription is not None:
            if self.unwatched_since is None:
                self.unwatched_since = now
            elif now - self.unwatched_since >= hold_s:
                self.unsubscribe(node)
                self.unwatched_since = None

    def wants(self, publisher_qos: list) -> bool:
        """Whether a publisher that joined needs a weaker subscription (as the recorder)."""
        probe = adapted_qos(publisher_qos, 1)
        return ((probe.reliability == ReliabilityPolicy.BEST_EFFORT and self.reliable)
                or (probe.durability == DurabilityPolicy.VOLATILE and self.latched))

    def take(self) -> list[tuple[bytes, dict]]:
        """This tick's messages to forward: the newest one per publisher (of what DDS
        queued since the last tick), oldest first; the others are counted as skipped."""
        if self.subscription is None:
            return []
        taken = self.subscription.take_all()
        if not taken:
            return []
        self.received += len(taken)
        keep = max(1, self.publishers)
        chosen = taken[-keep:]
        self.skipped += len(taken) - len(chosen)
        if self.publishers == 1:
            # keep-last 1 overwrote what came between two ticks: the sequence gaps say how many
            last = self.last_sequence
            for _, info in taken:
                sequence = info['publication_sequence_number']
                if sequence is None:
                    continue
                if last and sequence > last + 1:
                    self.skipped += sequence - last - 1
                last = sequence
            self.last_sequence = last
        else:
            self.last_sequence = 0
        if self.latched:
            self.latest, info = chosen[-1]
            self.latest_time = info['received_timestamp']
        return chosen

    def forward(self, data: bytes, log_time: int) -> None:
        self.channel.log(data, log_time=log_time)
        self.forwarded += 1

    def close(self, node) -> None:
        self.unsubscribe(node)
        self.channel.close()


# -- the clients' connections ---------------------------------------------------------------

@dataclass
class _Connection:
    fd: int = -1
    family: int = socket.AF_INET
    acked: int = -1
    queued: int = 0
    since: float = 0.0          # when it last made progress
    stalled: bool = False
    owed: int = 0               # forwarded while stalled, not yet beyond the outbox
    dropped: int = 0


@dataclass
class ClientWatch:
    """The clients' TCP connections to the server on ``port``, from the kernel.

    Listing the process's connections reads every TCP socket of the machine and every
    descriptor of the process (DDS has many): that is done once per ``SCAN_PERIOD_S``;
    between, each known connection is read through its own descriptor (a few syscalls)."""

    port: int
    backlog: int
    connections: dict[tuple, _Connection] = field(default_factory=dict)
    dropped_closed: int = 0     # drops of connections since closed
    error: str = ''
    scanned: float = -math.inf  # when the connections were last listed

    def poll(self, now: float | None = None) -> None:
        """Read every connection's send queue and acknowledged bytes; list the
        connections again when ``SCAN_PERIOD_S`` has passed or one of them closed."""
        now = time.monotonic() if now is None else now
        if now - self.scanned >= SCAN_PERIOD_S:
            self._scan(now)
            return
        for key, conn in list(self.connections.items()):
            state = _socket_state(conn.fd, conn.family, peer=key)
            if state is None:       # closed (its descriptor may be another socket's now)
                self._scan(now)
                return
            self._update(conn, state, now)

    def _scan(self, now: float) -> None:
        self.scanned = now
        seen = set()
        try:
            conns = psutil.Process().net_connections('tcp')
        except (psutil.Error, OSError) as exc:
            self.error = f'cannot list connections: {exc}'
            return
        for c in conns:
            if c.status != psutil.CONN_ESTABLISHED or not c.raddr or c.laddr.port != self.port:
                continue
            key = (c.raddr.ip, c.raddr.port)
            state = _socket_state(c.fd, c.family, peer=key)
            if state is None:
                continue
            seen.add(key)
            conn = self.connections.setdefault(key, _Connection(since=now))
            conn.fd, conn.family = c.fd, c.family
            self._update(conn, state, now)
        for key in set(self.connections) - seen:
            self.dropped_closed += self.connections.pop(key).dropped

    @staticmethod
    def _update(conn: _Connection, state: tuple[int, int], now: float) -> None:
        acked, queued = state
        if acked != conn.acked or queued < STALL_MIN_QUEUE_B:
            conn.since, conn.stalled = now, False
            conn.owed = 0
        elif now - conn.since >= STALL_S:
            conn.stalled = True
        conn.acked, conn.queued = acked, queued

    def forwarded(self, count: int) -> None:
        """``count`` messages went out on channels with subscribers: a stalled connection's
        outbox takes the first ``backlog`` of them, the SDK drops one old message for
        each after that."""
        if not count:
            return
        for conn in self.connections.values():
            if not conn.stalled:
                continue
            room = max(0, self.backlog - conn.owed)
            conn.owed += count
            conn.dropped += max(0, count - room)

    @property
    def clients(self) -> int:
        return len(self.connections)

    @property
    def stalled(self) -> int:
        return sum(c.stalled for c in self.connections.values())

    @property
    def dropped(self) -> int:
        return self.dropped_closed + sum(c.dropped for c in self.connections.values())


def _socket_state(fd: int, family, *, peer: tuple) -> tuple[int, int] | None:
    """(bytes acknowledged, bytes in the send queue) of this process's socket ``fd``, if
    it is still the connection to ``peer`` (ip, port)."""
    if fd is None or fd < 0:
        return None
    try:
        with socket.socket(family, socket.SOCK_STREAM, fileno=os.dup(fd)) as sock:
            if sock.getpeername()[:2] != peer:
                return None
            info = sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, _TCP_INFO_LEN)
            queued = struct.unpack('i', fcntl.ioctl(sock.fileno(), termios.TIOCOUTQ,
                                                    b'\0' * 4))[0]
    except OSError:
        return None     # closed meanwhile
    if len(info) < _BYTES_ACKED_OFFSET + 8:
        return None
    (acked,) = struct.unpack_from('<Q', info, _BYTES_ACKED_OFFSET)
    return acked, queued


# -- the 3D panel -------------------------------------------------------------------------

def _timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(sec=stamp_ns // 10**9, nsec=stamp_ns % 10**9)


def _pose(T: np.ndarray) -> tuple[Vector3, Quaternion]:
    x, y, z, w = rot_to_quat(T[:3, :3], order='xyzw').tolist()
    px, py, pz = (float(v) for v in T[:3, 3])
    return Vector3(x=px, y=py, z=pz), Quaternion(x=x, y=y, z=z, w=w)


def _link_offsets_inverse(chain: SerialChain) -> np.ndarray:
    """(n, 4, 4): ``link_transform(chain, i)^-1``, fixed per chain: made once."""
    key = (tuple(chain.a), tuple(chain.alpha), tuple(chain.d), tuple(chain.theta_offset))
    found = _OFFSETS_INVERSE.get(key)
    if found is None:
        found = _OFFSETS_INVERSE[key] = np.stack(
            [transform_inverse(link_transform(chain, i)) for i in range(chain.n)])
    return found


_OFFSETS_INVERSE: dict[tuple, np.ndarray] = {}


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    """(k, 4, 4) rigid transforms inverted, ``[[R^T, -R^T p], [0, 1]]``."""
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[:, :3, :3], 1, 2)
    out[:, :3, :3] = Rt
    out[:, :3, 3] = -np.einsum('kij,kj->ki', Rt, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def link_transforms(chain: SerialChain, q, stamp_ns: int, *, world: str, base: str,
                    tool: str) -> FrameTransforms:
    """The URDF's frames at joint values ``q``: ``world`` -> ``base`` (identity: slave_base
    is DH frame 0, docs/design.md), ``base`` -> ``link_1`` -> ... -> ``link_n`` ->
    ``tool``, each in its URDF parent, as robot_state_publisher would send them."""
    frames = chain.fk_all(q, include_tool=True)         # DH 0..n, then the tool, in base
    links = frames[1:chain.n + 1] @ _link_offsets_inverse(chain)
    parents = np.concatenate([np.eye(4)[None], links])
    children = np.concatenate([links, frames[-1][None]])
    relative = _rigid_inverse(parents) @ children
    stamp = _timestamp(stamp_ns)
    out = [FrameTransform(timestamp=stamp, parent_frame_id=world, child_frame_id=base,
                          translation=Vector3(x=0.0, y=0.0, z=0.0),
                          rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))]
    names = [base, *(f'link_{i + 1}' for i in range(chain.n)), tool]
    for parent, child, T in zip(names[:-1], names[1:], relative):
        translation, rotation = _pose(T)
        out.append(FrameTransform(timestamp=stamp, parent_frame_id=parent,
                                  child_frame_id=child, translation=translation,
                                  rotation=rotation))
    return FrameTransforms(transforms=out)


def scene_entities(scene: Scene, stamp_ns: int, frame_id: str) -> SceneUpdate:
    """One entity per obstacle of ``scene`` (walls as their boxes), named, lasting forever."""
    stamp, entities = _timestamp(stamp_ns), []
    for body in scene.bodies():
        r, g, b, a = (float(c) for c in body.colour)
        colour = Color(r=r, g=g, b=b, a=a)
        T = np.eye(4)
        T[:3, 3] = body.position
        if isinstance(body, Box):
            T[:3, :3] = body.rotation
            position, orientation = _pose(T)
            sx, sy, sz = (float(v) for v in body.size)
            shapes = {'cubes': [CubePrimitive(pose=Pose(position=position,
                                                        orientation=orientation),
                                              size=Vector3(x=sx, y=sy, z=sz), color=colour)]}
        else:
            position, orientation = _pose(T)
            d = 2.0 * float(body.radius)
            shapes = {'spheres': [SpherePrimitive(pose=Pose(position=position,
                                                            orientation=orientation),
                                                  size=Vector3(x=d, y=d, z=d), color=colour)]}
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame_id, id=f'scene/{body.name}',
                                    lifetime=Duration(sec=0, nsec=0), frame_locked=True,
                                    **shapes))
    return SceneUpdate(entities=entities)


#: Fixtures as drawn: translucent, red for what must not be entered, green for guides.
FIXTURE_COLOURS = {'forbidden': (1.0, 0.25, 0.2, 0.35), 'guide': (0.2, 0.85, 0.35, 0.6)}
#: A plane (an unbounded half-space) as a square slab this wide and thick, its face on the
#: plane and its body on the forbidden side; a line guide as a segment this long each way.
PLANE_SIDE_M = 1.0
PLANE_THICKNESS_M = 0.002
LINE_HALF_LENGTH_M = 0.5
LINE_THICKNESS_PX = 3.0


def _with_z_along(axis) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``axis``."""
    z = np.asarray(axis, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _primitive_pose(position, rotation=None) -> Pose:
    T = np.eye(4)
    T[:3, 3] = position
    if rotation is not None:
        T[:3, :3] = rotation
    p, q = _pose(T)
    return Pose(position=p, orientation=q)


def fixture_entities(fixtures, stamp_ns: int, frame_id: str, *, hidden=()) -> SceneUpdate:
    """One entity ``fixture/<name>`` per fixture (their geometry already in ``frame_id``):
    boxes as cubes, spheres, capped cylinders, planes as a thin square slab
    (``PLANE_SIDE_M``) on the forbidden side, line guides as a segment; translucent, coloured
    by kind (``FIXTURE_COLOURS``). ``hidden`` names fixtures to delete instead (the
    master's while the controller does not map the hand). ValueError for a shape it does
    not know."""
    stamp, entities = _timestamp(stamp_ns), []
    for f in fixtures:
        if not isinstance(f, Fixture):
            raise ValueError(f'not a Fixture: {f!r}')
        colour = Color(**dict(zip('rgba', FIXTURE_COLOURS[f.kind])))
        shape = f.shape
        if isinstance(shape, BoxShape):
            sx, sy, sz = (float(v) for v in shape.size)
            prims = {'cubes': [CubePrimitive(pose=_primitive_pose(shape.centre, shape.rotation),
                                             size=Vector3(x=sx, y=sy, z=sz), color=colour)]}
        elif isinstance(shape, SphereShape):
            d = 2.0 * float(shape.radius)
            prims = {'spheres': [SpherePrimitive(pose=_primitive_pose(shape.centre),
                                                 size=Vector3(x=d, y=d, z=d), color=colour)]}
        elif isinstance(shape, CylinderShape):
            d = 2.0 * float(shape.radius)
            prims = {'cylinders': [CylinderPrimitive(
                pose=_primitive_pose(shape.centre, shape.rotation),
                size=Vector3(x=d, y=d, z=float(shape.length)), bottom_scale=1.0, top_scale=1.0,
                color=colour)]}
        elif isinstance(shape, PlaneShape):
            n = np.asarray(shape.normal, dtype=float)
            centre = np.asarray(shape.point, dtype=float) - 0.5 * PLANE_THICKNESS_M * n
            prims = {'cubes': [CubePrimitive(pose=_primitive_pose(centre, _with_z_along(n)),
                                             size=Vector3(x=PLANE_SIDE_M, y=PLANE_SIDE_M,
                                                          z=PLANE_THICKNESS_M),
                                             color=colour)]}
        elif isinstance(shape, LineShape):
            p, d = np.asarray(shape.point, dtype=float), np.asarray(shape.direction, dtype=float)
            ends = [p - LINE_HALF_LENGTH_M * d, p + LINE_HALF_LENGTH_M * d]
            prims = {'lines': [LinePrimitive(
                type=LinePrimitiveLineType.LineStrip, pose=_primitive_pose(np.zeros(3)),
                thickness=LINE_THICKNESS_PX, scale_invariant=True,
                points=[Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in ends],
                color=colour)]}
        else:
            raise ValueError(f'fixture {f.name!r}: no drawing for shape {shape!r}')
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame_id, id=f'fixture/{f.name}',
                                    lifetime=Duration(sec=0, nsec=0), frame_locked=True,
                                    **prims))
    deletions = [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId,
                                     id=f'fixture/{name}') for name in hidden]
    return SceneUpdate(deletions=deletions, entities=entities)


#: The contact arrow: metres per newton (slave_sim's markers use the same), and the least
#: force drawn.
ARROW_M_PER_N = 0.01
ARROW_MIN_N = 0.5
_ARROW_ID = 'contact_force'


def force_arrow(force, stamp_ns: int, frame_id: str) -> SceneUpdate:
    """An arrow from the origin of ``frame_id`` (the tool) along ``force`` (N, in that
    frame), ``ARROW_M_PER_N`` long per newton; a deletion below ``ARROW_MIN_N``."""
    f = np.asarray(force, dtype=float)
    magnitude = float(np.linalg.norm(f))
    stamp = _timestamp(stamp_ns)
    if not math.isfinite(magnitude) or magnitude < ARROW_MIN_N:
        return SceneUpdate(deletions=[SceneEntityDeletion(
            timestamp=stamp, type=SceneEntityDeletionType.MatchingId, id=_ARROW_ID)])
    x = f / magnitude                         # the arrow points along its pose's +x
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    position, orientation = _pose(T)
    length = magnitude * ARROW_M_PER_N
    arrow = ArrowPrimitive(pose=Pose(position=position, orientation=orientation),
                           shaft_length=0.8 * length, shaft_diameter=0.01,
                           head_length=0.2 * length, head_diameter=0.02,
                           color=Color(r=1.0, g=0.8, b=0.0, a=1.0))
    return SceneUpdate(entities=[SceneEntity(
        timestamp=stamp, frame_id=frame_id, id=_ARROW_ID, lifetime=Duration(sec=0, nsec=0),
        frame_locked=True, arrows=[arrow])])
