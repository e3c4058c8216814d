"""live_view: a real WebSocket client against the real node, over real DDS.

The client speaks the Foxglove WebSocket protocol (``websockets``) under its old name
only, ``foxglove.websocket.v1``, as older Foxglove Studio and Lichtblick builds do: the
SDK's server refuses that name, the node's front (``ros.foxglove_compat``) takes it.
"""
from __future__ import annotations

import asyncio
import json
import math
import re
import socket
import struct
import threading
import time

import foxglove.messages as fm
import numpy as np
import psutil
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from ros_harness import Collector, has_status_from, wait_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from robo_teleop.config.paths import config_dir
from robo_teleop.config.robot import load_chain
from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.core.teleop import BoxShape, Fixture, LineShape, PlaneShape
from robo_teleop.nodes import live_view
from robo_teleop.ros.conversions import make_mapping
from robo_teleop.ros.graph import message_class
from robo_teleop.ros.live_channels import (
    FIXTURE_COLOURS,
    LINE_HALF_LENGTH_M,
    PLANE_SIDE_M,
    PLANE_THICKNESS_M,
    fixture_entities,
)
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS

websockets = pytest.importorskip('websockets')

SUBPROTOCOLS = ['foxglove.websocket.v1']
MAX_RATE_HZ = 20.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


# -- a minimal protobuf reader, for the 3D channels (no protobuf package here) -------------

def _varint(data: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def pb_fields(data: bytes) -> dict[int, list]:
    """Field number -> values (ints, 8-byte/4-byte chunks, or nested bytes)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = data[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(data, i)
            value, i = data[i:i + n], i + n
        elif wire == 5:
            value, i = data[i:i + 4], i + 4
        else:
            raise ValueError(f'wire type {wire}')
        out.setdefault(number, []).append(value)
    return out


def _doubles(data: bytes, n: int) -> list[float]:
    f = pb_fields(data)
    return [struct.unpack('<d', f[k][0])[0] if k in f else 0.0 for k in range(1, n + 1)]


def decode_frame_transforms(data: bytes) -> list[dict]:
    """foxglove.FrameTransforms: transforms=1; FrameTransform: timestamp=1, parent=2,
    child=3, translation=4 (x y z), rotation=5 (x y z w)."""
    out = []
    for raw in pb_fields(data).get(1, []):
        f = pb_fields(raw)
        ts = pb_fields(f[1][0]) if 1 in f else {}
        out.append({
            'stamp_ns': ts.get(1, [0])[0] * 10**9 + ts.get(2, [0])[0],
            'parent': f.get(2, [b''])[0].decode(), 'child': f.get(3, [b''])[0].decode(),
            'translation': _doubles(f[4][0], 3) if 4 in f else [0.0] * 3,
            'rotation': _doubles(f[5][0], 4) if 5 in f else [0.0] * 4})
    return out


def _pose_matrix(raw: bytes) -> np.ndarray:
    """foxglove.Pose: position=1 (x y z), orientation=2 (x y z w; absent: identity)."""
    f = pb_fields(raw)
    T = np.eye(4)
    T[:3, 3] = _doubles(f[1][0], 3) if 1 in f else [0.0] * 3
    x, y, z, w = _doubles(f[2][0], 4) if 2 in f else [0.0, 0.0, 0.0, 1.0]
    T[:3, :3] = quat_to_rot(np.array([w, x, y, z]))
    return T


#: SceneEntity's primitive fields -> (the name used here, the primitive's size field)
_PRIMITIVES = {8: 'cubes', 9: 'spheres', 10: 'cylinders', 11: 'lines'}


def decode_scene_update(data: bytes) -> dict:
    """foxglove.SceneUpdate: deletions=1 (id=3), entities=2; SceneEntity: frame_id=2, id=3,
    cubes=8, spheres=9, cylinders=10 (pose=1, size=2, colour: 3, a cylinder's 5), lines=11
    (points=5, colour=6). Primitive colours are r g b a = 1..4."""
    f = pb_fields(data)
    out = {'deleted': [pb_fields(d)[3][0].decode() for d in f.get(1, [])], 'entities': {}}
    for raw in f.get(2, []):
        e = pb_fields(raw)
        entity = {'frame_id': e[2][0].decode()}
        for number, name in _PRIMITIVES.items():
            for prim in e.get(number, []):
                p = pb_fields(prim)
                colour_field = {10: 5, 11: 6}.get(number, 3)
                item = {'pose': _pose_matrix(p[1][0] if number != 11 else p[2][0]),
                        'colour': _doubles(p[colour_field][0], 4)}
                if number == 11:
                    item['points'] = [_doubles(q, 3) for q in p[5]]
                else:
                    item['size'] = _doubles(p[2][0], 3)
                entity.setdefault(name, []).append(item)
        out['entities'][e[3][0].decode()] = entity
    return out


def test_the_protobuf_reader_reads_what_the_sdk_encodes():
    msg = fm.FrameTransforms(transforms=[fm.FrameTransform(
        timestamp=fm.Timestamp(sec=3, nsec=7), parent_frame_id='a', child_frame_id='b',
        translation=fm.Vector3(x=1.5, y=-2.0, z=0.25),
        rotation=fm.Quaternion(x=0.0, y=0.6, z=0.0, w=0.8))])
    (t,) = decode_frame_transforms(msg.encode())
    assert t == {'stamp_ns': 3 * 10**9 + 7, 'parent': 'a', 'child': 'b',
                 'translation': [1.5, -2.0, 0.25], 'rotation': [0.0, 0.6, 0.0, 0.8]}


# -- the client ---------------------------------------------------------------------------

class Client:
    """A Foxglove WebSocket client: advertisements in, subscriptions out, messages kept."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.channels: dict[str, dict] = {}     # topic -> advertised channel
        self.by_sub: dict[int, str] = {}         # subscription id -> topic
        self.messages: dict[str, list] = {}      # topic -> [(receive time, log time, bytes)]
        self.statuses: list[dict] = []

    @classmethod
    async def connect(cls, port: int, **kwargs) -> Client:
        ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=SUBPROTOCOLS,
                                      max_size=None, **kwargs)
        assert ws.subprotocol == SUBPROTOCOLS[0]
        return cls(ws)

    def handle(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg['op'] == 'advertise':
                self.channels.update({c['topic']: c for c in msg['channels']})
            elif msg['op'] == 'status':
                self.statuses.append(msg)
            return
        if frame[0] == 1:       # messageData: opcode, subscription id, log time, payload
            sub, log_time = struct.unpack_from('<IQ', frame, 1)
            self.messages.setdefault(self.by_sub[sub], []).append(
                (time.monotonic(), log_time, bytes(frame[13:])))

    async def read_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self.handle(await asyncio.wait_for(self.ws.recv(), left))
            except asyncio.TimeoutError:
                return

    async def wait_for_topics(self, topics, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels) and time.monotonic() < deadline:
            await self.read_for(0.2)
        missing = set(topics) - set(self.channels)
        assert not missing, f'not advertised in {timeout} s: {missing}'

    async def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub = len(self.by_sub) + 1
            self.by_sub[sub] = topic
            subs.append({'id': sub, 'channelId': self.channels[topic]['id']})
        await self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))


def live_view_status(collector: Collector) -> dict[str, str]:
    """The latest /live_view status values."""
    for msg in reversed(collector.messages):
        for s in msg.status:
            if s.name == '/live_view':
                return {kv.key: kv.value for kv in s.values}
    return {}


@pytest.fixture
def status(ros_context, spin):
    probe = Node('live_view_probe', context=ros_context)
    collector = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    return collector


def start_live_view(node_process, status, *params: str):
    port = free_port()
    args = ['--ros-args', '-p', f'port:={port}', '-p', f'max_rate_hz:={MAX_RATE_HZ}']
    for p in params:
        args += ['-p', p]
    proc = node_process('live_view', *args)
    assert wait_until(lambda: has_status_from(status, 'live_view'), 20.0), proc.output
    return proc, port


# -- the tests ----------------------------------------------------------------------------

def test_forwards_the_graph_throttled_as_cdr_and_the_arm_as_its_fk(node_process, status):
    node_process('slave_sim')
    assert wait_until(lambda: has_status_from(status, 'slave_sim'), 20.0)
    proc, port = start_live_view(node_process, status)
    chain = load_chain('puma560')
    graph = ['/slave/joint_states', '/slave/joint_states_throttle', '/slave/wrench',
             '/robot_description', '/teleop/status', '/visualization/markers']
    ours = ['/live_view/transforms', '/live_view/scene', '/live_view/contact_force']

    async def session() -> Client:
        client = await Client.connect(port)
        await client.wait_for_topics(graph + ours, timeout=10.0)
        await client.subscribe('/slave/joint_states', '/slave/joint_states_throttle',
                               '/live_view/transforms', '/robot_description',
                               '/live_view/scene', '/teleop/status')
        await client.read_for(0.5)          # the subscription settles
        client.settled = time.monotonic()
        await client.read_for(4.0)
        await client.ws.close()
        return client

    client = asyncio.run(session())
    for topic in graph:
        c = client.channels[topic]
        assert (c['encoding'], c['schemaEncoding']) == ('cdr', 'ros2msg'), c
        assert c['schemaName'].count('/') == 2 and 'MSG: ' in c['schema'] or \
            topic == '/robot_description', c
    for topic in ours:
        assert client.channels[topic]['encoding'] == 'protobuf'

    # at most max_rate_hz (+10 %) of a 1 kHz stream, and each one a whole JointState
    states = [m for m in client.messages['/slave/joint_states'] if m[0] >= client.settled]
    span = states[-1][0] - states[0][0]
    assert span > 3.0, len(states)
    assert (len(states) - 1) / span <= MAX_RATE_HZ * 1.1, (len(states), span)
    assert len(states) >= 0.5 * MAX_RATE_HZ * span    # and not starved either
    by_stamp = {}      # the arm is drawn from the thinned joint states
    for _, _, data in (*client.messages['/slave/joint_states'],
                       *client.messages['/slave/joint_states_throttle']):
        msg = deserialize_message(data, JointState)
        assert list(msg.name) == list(chain.joint_names)
        assert all(math.isfinite(v) for v in (*msg.position, *msg.velocity, *msg.effort))
        by_stamp[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = \
            np.array(msg.position)

    # every CDR payload decodes into its advertised type
    for topic in ('/teleop/status', '/robot_description'):
        assert client.messages.get(topic), topic
        for _, _, data in client.messages[topic]:
            deserialize_message(data, message_class(client.channels[topic]['schemaName']))
    urdf = deserialize_message(client.messages['/robot_description'][0][2], String).data
    assert '<robot' in urdf and 'link name="link_6"' in urdf
    assert client.messages.get('/live_view/scene')

    # the link frames are the core FK of the joint states they came from
    matched = 0
    for _, _, data in client.messages['/live_view/transforms']:
        transforms = decode_frame_transforms(data)
        q = by_stamp.get(transforms[0]['stamp_ns'])
        if q is None:
            continue        # its joint state was one the client's subscription skipped
        matched += 1
        poses = {'world': np.eye(4)}
        for t in transforms:
            T = np.eye(4)
            x, y, z, w = t['rotation']
            T[:3, :3] = quat_to_rot(np.array([w, x, y, z]))
            T[:3, 3] = t['translation']
            poses[t['child']] = poses[t['parent']] @ T
        assert [t['child'] for t in transforms] == [
            'slave_base', *(f'link_{i}' for i in range(1, 7)), 'slave_ee']
        np.testing.assert_allclose(poses['slave_ee'], chain.fk(q), atol=1e-9)
        frames = chain.fk_all(q)
        for i in range(1, 7):       # link_i's z axis is joint i's axis, through DH origin i-1
            np.testing.assert_allclose(poses[f'link_{i}'][:3, 2], frames[i - 1][:3, 2],
                                       atol=1e-9)
            np.testing.assert_allclose(poses[f'link_{i}'][:3, 3], frames[i - 1][:3, 3],
                                       atol=1e-9)
    assert matched >= 10, matched
    values = live_view_status(status)
    assert int(values['forwarded']) > 0 and int(values['skipped']) > 0, values
    assert int(values['legacy_clients']) >= 1, values      # it spoke foxglove.websocket.v1
    proc.stop_cleanly()


def test_bad_clients_are_answered_and_the_node_goes_on(node_process, status, ros_context):
    proc, port = start_live_view(node_process, status)
    pub_node = Node('live_view_feed', context=ros_context)
    pub = pub_node.create_publisher(String, '/live_view_test/chatter', RELIABLE_QOS)

    async def session() -> Client:
        bad = await Client.connect(port)
        await bad.read_for(0.5)
        await bad.ws.send('{"op": "subscribe", "subscriptions": [')      # malformed JSON
        await bad.ws.send('not json at all')
        await bad.ws.send(json.dumps({'op': 'subscribe',
                                      'subscriptions': [{'id': 1, 'channelId': 99999}]}))
        await bad.ws.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [12345]}))
        await bad.ws.send(b'\x07garbage')
        await bad.read_for(1.0)
        await bad.ws.close()
        good = await Client.connect(port)
        await good.wait_for_topics(['/live_view_test/chatter'], timeout=10.0)
        await good.subscribe('/live_view_test/chatter')
        await good.read_for(0.5)
        for i in range(5):
            pub.publish(String(data=f'still here {i}'))
            await good.read_for(0.2)
        await good.ws.close()
        return bad, good

    pub.publish(String(data='hello'))
    bad, good = asyncio.run(session())
    assert len(bad.statuses) >= 2, bad.statuses      # the SDK answered the bad ones
    received = [deserialize_message(d, String).data
                for _, _, d in good.messages['/live_view_test/chatter']]
    assert 'still here 4' in received, received
    assert proc.alive()
    assert wait_until(lambda: int(live_view_status(status).get('rejected.client', 0)) >= 1,
                      5.0), live_view_status(status)
    pub_node.destroy_node()
    proc.stop_cleanly()


def test_only_watched_topics_are_subscribed(node_process, status, ros_context, spin):
    proc, port = start_live_view(node_process, status)
    feed = Node('live_view_lazy_feed', context=ros_context)
    stream = feed.create_publisher(String, '/live_view_test/stream', RELIABLE_QOS)
    latched = feed.create_publisher(String, '/live_view_test/latched', LATCHED_QOS)
    latched.publish(String(data='kept for later clients'))
    ticks = feed.create_timer(0.02, lambda: stream.publish(String(data='tick')))
    spin(feed)

    async def session() -> Client:
        client = await Client.connect(port)
        await client.wait_for_topics(['/live_view_test/stream', '/live_view_test/latched'],
                                     timeout=10.0)
        await client.read_for(1.0)
        # advertised, and nobody watches the stream: no reader on it, only on the latched
        unwatched = stream.get_subscription_count(), latched.get_subscription_count()
        await client.subscribe('/live_view_test/stream')
        await client.read_for(1.5)
        watched = stream.get_subscription_count()
        await client.ws.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [1]}))
        await client.read_for(live_view.UNWATCHED_HOLD_S + 1.5)
        left = stream.get_subscription_count()
        await client.ws.close()
        return client, unwatched, watched, left

    client, unwatched, watched, left = asyncio.run(session())
    assert unwatched == (0, 1), unwatched
    assert watched == 1 and len(client.messages.get('/live_view_test/stream', [])) >= 5
    assert left == 0, 'the subscription outlived its watcher'
    assert int(live_view_status(status)['subscribed']) >= 1     # the latched one
    # The spinner still runs the feed: its timer stops here, the node goes with the
    # spinner and the context (destroyed now, a tick under way would publish on it).
    ticks.cancel()
    proc.stop_cleanly()


def test_a_client_that_never_reads_costs_bounded_memory_and_its_drops_are_counted(
        node_process, status, ros_context):
    backlog = 16
    proc, port = start_live_view(node_process, status, f'client_backlog:={backlog}')
    feed = Node('live_view_load', context=ros_context)
    pub = feed.create_publisher(String, '/live_view_test/load', RELIABLE_QOS)
    payload = String(data='x' * 200_000)        # 200 kB at 50 Hz, forwarded at 20 Hz: 4 MB/s
    stop = threading.Event()

    def publish() -> None:
        while not stop.wait(0.02):
            pub.publish(payload)

    threading.Thread(target=publish, daemon=True).start()
    live = psutil.Process(proc.proc.pid)

    async def session() -> list[int]:
        # A client with a small receive buffer that subscribes, then never reads again.
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(('127.0.0.1', port))
        client = await Client.connect(port, sock=sock, max_queue=1)
        await client.wait_for_topics(['/live_view_test/load'], timeout=10.0)
        await client.subscribe('/live_view_test/load', *(
            t for t in client.channels if t.startswith(('/slave', '/teleop'))))
        client.ws.transport.pause_reading()     # never reads from here on
        await asyncio.sleep(1.0)
        rss = []
        for _ in range(6):
            rss.append(live.memory_info().rss)
            await asyncio.sleep(1.0)
        await client.ws.close()
        return rss

    try:
        rss = asyncio.run(session())
    finally:
        stop.set()
    # 5 s at 4 MB/s into an unbounded outbox would be 20 MB; the backlog holds 3.2 MB
    growth = (max(rss[2:]) - rss[0]) / 2**20
    assert growth < 12.0, f'RSS grew {growth:.1f} MiB: {[r // 2**20 for r in rss]}'
    assert proc.alive()
    values = live_view_status(status)
    assert int(values.get('dropped', 0)) > 0, values
    assert int(values.get('forwarded', 0)) > backlog, values
    feed.destroy_node()
    proc.stop_cleanly()


# -- the fixtures in the 3D scene -----------------------------------------------------------

FIXTURES_YAML = """
name: live_view_test
fixtures:
  - {name: box, shape: box, kind: forbidden, frame: slave_base, stiffness: 400.0, damping: 2.0,
     pose: {position: [0.5, 0.05, 0.09], rpy: [0.0, 0.0, 0.3]}, size: [0.1, 0.2, 0.05]}
  - {name: ball, shape: sphere, kind: forbidden, frame: slave_base, stiffness: 400.0,
     damping: 2.0, pose: {position: [0.3, 0.3, 0.2]}, radius: 0.04}
  - {name: post, shape: cylinder, kind: forbidden, frame: slave_base, stiffness: 400.0,
     damping: 2.0, pose: {position: [0.2, -0.3, 0.1], rpy: [1.5707963, 0.0, 0.0]},
     radius: 0.02, length: 0.3}
  - {name: rail, shape: line, kind: guide, frame: slave_base, stiffness: 200.0, damping: 4.0,
     pose: {position: [0.404, -0.150, 0.092], direction: [0.0, 1.0, 0.0]}}
  - {name: wall, shape: plane, kind: forbidden, frame: master_base, stiffness: 400.0,
     damping: 2.0, pose: {position: [0.2, 0.0, 0.13], normal: [-1.0, 0.0, 0.0]}}
"""


def test_fixtures_are_drawn_by_shape_and_kind_in_their_frame():
    box = Fixture(shape=BoxShape(centre=[0.5, 0.0, 0.1], size=[0.1, 0.2, 0.3]),
                  kind='forbidden', frame='slave_base', stiffness=1.0, damping=0.0, name='b')
    wall = Fixture(shape=PlaneShape(point=[0.2, 0.0, 0.1], normal=[0.0, 0.6, 0.8]),
                   kind='forbidden', frame='slave_base', stiffness=1.0, damping=0.0, name='w')
    rail = Fixture(shape=LineShape(point=[0.4, 0.0, 0.1], direction=[1.0, 0.0, 0.0]),
                   kind='guide', frame='slave_base', stiffness=1.0, damping=0.0, name='r')
    update = decode_scene_update(fixture_entities([box, wall, rail], 5, 'slave_base',
                                                  hidden=['gone']).encode())
    assert update['deleted'] == ['fixture/gone']
    assert set(update['entities']) == {'fixture/b', 'fixture/w', 'fixture/r'}
    (cube,) = update['entities']['fixture/b']['cubes']
    np.testing.assert_allclose(cube['pose'][:3, 3], [0.5, 0.0, 0.1])
    np.testing.assert_allclose(cube['size'], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(cube['colour'], FIXTURE_COLOURS['forbidden'])
    assert cube['colour'][3] < 1.0                          # translucent
    # the plane: a thin slab, its face on the plane, its body on the forbidden side
    (slab,) = update['entities']['fixture/w']['cubes']
    n = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(slab['pose'][:3, 2], n, atol=1e-12)
    np.testing.assert_allclose(slab['pose'][:3, 3] + 0.5 * PLANE_THICKNESS_M * n,
                               [0.2, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(slab['size'], [PLANE_SIDE_M, PLANE_SIDE_M, PLANE_THICKNESS_M])
    (line,) = update['entities']['fixture/r']['lines']
    np.testing.assert_allclose(line['points'], [[0.4 - LINE_HALF_LENGTH_M, 0.0, 0.1],
                                                [0.4 + LINE_HALF_LENGTH_M, 0.0, 0.1]])
    np.testing.assert_allclose(line['colour'], FIXTURE_COLOURS['guide'])
    assert FIXTURE_COLOURS['guide'] != FIXTURE_COLOURS['forbidden']
    with pytest.raises(ValueError, match='not a Fixture'):
        fixture_entities([object()], 0, 'slave_base')


def test_fixtures_in_the_scene_follow_the_controllers_mapping(node_process, status, ros_context,
                                                               tmp_path):
    path = tmp_path / 'fixtures.yaml'
    path.write_text(FIXTURES_YAML)
    proc, port = start_live_view(node_process, status, f'fixtures:={path}')
    feed = Node('live_view_mapping', context=ros_context)
    mapping_pub = feed.create_publisher(Float64MultiArray, '/teleop/mapping', LATCHED_QOS)
    scale, offset = 2.0, np.array([0.1, -0.2, 0.05])

    async def session() -> list[tuple[str, dict]]:
        client = await Client.connect(port)
        await client.wait_for_topics(['/live_view/fixtures'], timeout=10.0)
        await client.subscribe('/live_view/fixtures')
        steps = []
        for label, msg in (('unmapped', None),
                           ('engaged', make_mapping(scale, offset, True)),
                           ('bad', Float64MultiArray(data=[1.0, 2.0])),
                           ('clutched', make_mapping(scale, offset, False))):
            if msg is not None:
                mapping_pub.publish(msg)
            client.messages.pop('/live_view/fixtures', None)
            await client.read_for(1.5)          # the mapping's update, or the periodic one
            updates = [decode_scene_update(d) for *_, d in client.messages.get(
                '/live_view/fixtures', [])]
            assert updates, label
            steps.append((label, updates[-1]))
        await client.ws.close()
        return steps

    steps = dict(asyncio.run(session()))
    slave = {'fixture/box', 'fixture/ball', 'fixture/post', 'fixture/rail'}
    for label, update in steps.items():
        assert slave <= set(update['entities']), (label, update)
        assert all(e['frame_id'] == 'slave_base' for e in update['entities'].values())
    box = steps['unmapped']['entities']['fixture/box']['cubes'][0]
    np.testing.assert_allclose(box['pose'][:3, 3], [0.5, 0.05, 0.09])
    np.testing.assert_allclose(box['size'], [0.1, 0.2, 0.05])
    assert 'spheres' in steps['unmapped']['entities']['fixture/ball']
    (post,) = steps['unmapped']['entities']['fixture/post']['cylinders']
    np.testing.assert_allclose(post['size'], [0.04, 0.04, 0.3])
    np.testing.assert_allclose(post['pose'][:3, 2], [0.0, -1.0, 0.0], atol=1e-6)  # rolled +90
    assert 'lines' in steps['unmapped']['entities']['fixture/rail']
    # the master's wall: hidden until mapped, then at x_s = scale x_m - offset
    assert 'fixture/wall' in steps['unmapped']['deleted']
    assert 'fixture/wall' not in steps['unmapped']['entities']
    (slab,) = steps['engaged']['entities']['fixture/wall']['cubes']
    point = scale * np.array([0.2, 0.0, 0.13]) - offset
    n = np.array([-1.0, 0.0, 0.0])
    np.testing.assert_allclose(slab['pose'][:3, 2], n, atol=1e-12)
    np.testing.assert_allclose(slab['pose'][:3, 3] + 0.5 * PLANE_THICKNESS_M * n, point,
                               atol=1e-12)
    # a bad mapping changes nothing and is counted; clutched hides the wall again
    np.testing.assert_allclose(steps['bad']['entities']['fixture/wall']['cubes'][0]['pose'],
                               slab['pose'])
    assert 'fixture/wall' in steps['clutched']['deleted']
    values = live_view_status(status)
    assert wait_until(lambda: int(live_view_status(status).get('rejected.teleop/mapping', 0))
                      >= 1, 5.0), values
    assert live_view_status(status)['fixtures'] == '5'
    feed.destroy_node()
    proc.stop_cleanly()


def test_a_bad_fixture_file_stops_the_node_naming_it(node_process, tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('fixtures:\n  - {shape: box, kind: guide, frame: slave_base}\n')
    proc = node_process('live_view', '--ros-args', '-p', f'port:={free_port()}',
                        '-p', f'fixtures:={path}')
    assert proc.proc.wait(20.0) == 1
    assert 'fixtures:' in proc.output and 'bad.yaml' in proc.output, proc.output


# -- the layout ------------------------------------------------------------------------------

LAYOUT = config_dir() / 'foxglove_layout.json'
_STEP = re.compile(r'\.(\w+)(\[[^\]]*\])?(?:\{(\w+)==("[^"]*"|-?[\d.]+)\})?')


def _field_type(cls, field: str) -> str:
    types = cls.get_fields_and_field_types()
    assert field in types, f'{cls.__name__} has no field {field!r}: {sorted(types)}'
    return types[field]


def _check_message_path(path: str, channels: dict) -> tuple[str, list[tuple[str, str]]]:
    """Resolve a Foxglove message path against the advertised channel's ROS type: every
    field exists, arrays are indexed, filters name fields of the element, the end is a
    number or a string. (topic, [(filter field, value)])."""
    topics = [t for t in channels if path.startswith(t + '.')]
    assert topics, f'{path}: no advertised topic'
    topic = max(topics, key=len)
    rest, filters = path[len(topic):], []
    cls = message_class(channels[topic]['schemaName'])
    kind = None
    while rest:
        m = _STEP.match(rest)
        assert m, f'{path}: cannot read {rest!r}'
        field, index, filter_field, filter_value = m.groups()
        assert cls is not None, f'{path}: {field} below a primitive'
        kind = _field_type(cls, field)
        element = re.sub(r'^sequence<(.*?)(, \d+)?>$|\[\d+\]$', r'\1', kind) or kind
        assert (element != kind) == (index is not None), f'{path}: {field} is {kind}'
        cls = None
        if '/' in element:
            package, name = element.split('/')
            cls = message_class(f'{package}/msg/{name}')
        if filter_field:
            assert cls is not None, f'{path}: filter on {element}'
            _field_type(cls, filter_field)
            filters.append((filter_field, filter_value.strip('"')))
        rest = rest[m.end():]
    assert cls is None and kind is not None, f'{path} ends on a message'
    return topic, filters


def test_the_layout_is_a_foxglove_layout_of_what_the_server_advertises(node_process, status):
    layout = json.loads(LAYOUT.read_text())
    # the layout format Foxglove's and Lichtblick's "Import layout" take
    assert set(layout) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig',
                           'layout'}

    def leaves(node) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert node['direction'] in ('row', 'column') and 0 < node['splitPercentage'] < 100
        return leaves(node['first']) + leaves(node['second'])

    panels = leaves(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    kinds = {p.split('!')[0] for p in panels}
    assert kinds == {'3D', 'Plot', 'DiagnosticStatusPanel'}, kinds

    for node in ('slave_sim', 'kinematics', 'master_device', 'bilateral_controller'):
        node_process(node)
    for node in ('slave_sim', 'bilateral_controller'):
        assert wait_until(lambda n=node: has_status_from(status, n), 30.0), node
    proc, port = start_live_view(node_process, status)
    config = layout['configById']
    three = config['3D!arm']
    plots = {p: c for p, c in config.items() if p.startswith('Plot!')}
    needed = set(three['topics']) | {three['layers']['urdf']['topic'],
                                     config['DiagnosticStatusPanel!status']['topicToRender']}
    for c in plots.values():
        needed |= {s['value'].split('.')[0] for s in c['paths']}

    async def session() -> Client:
        client = await Client.connect(port)
        await client.wait_for_topics(needed, timeout=20.0)
        await client.subscribe('/teleop/status', '/live_view/transforms')
        await client.read_for(2.0)
        await client.ws.close()
        return client

    client = asyncio.run(session())
    # 3D: the arm's frames, the URDF, the scene, fixtures and arrow, following slave_base
    assert three['followTf'] == 'slave_base' and three['followMode'] == 'follow-pose'
    assert {'/live_view/transforms', '/live_view/scene', '/live_view/fixtures',
            '/live_view/contact_force'} <= set(three['topics'])
    assert three['layers']['urdf']['layerId'] == 'foxglove.Urdf'
    assert three['layers']['urdf']['sourceType'] == 'topic'
    frames = {t['child'] for _, _, d in client.messages['/live_view/transforms']
              for t in decode_frame_transforms(d)}
    assert three['followTf'] in frames, frames
    # plots: every path resolves on its channel's type; the status keys they pick exist
    statuses: dict[str, dict[str, str]] = {}
    for _, _, data in client.messages['/teleop/status']:
        for s in deserialize_message(data, DiagnosticArray).status:
            statuses[s.name] = {kv.key: kv.value for kv in s.values}
    titles = set()
    for panel, c in plots.items():
        titles.add(c['title'])
        assert c['paths'], panel
        for series in c['paths']:
            topic, filters = _check_message_path(series['value'], client.channels)
            if topic == '/teleop/status':
                (_, name), (_, key) = filters
                assert key in statuses.get(name, {}), (series['value'], statuses.get(name))
                float(statuses[name][key])
    assert any('Tracking error' in t for t in titles) and any('Forces' in t for t in titles)
    assert any('Loop rate' in t for t in titles)
    assert config['DiagnosticStatusPanel!status']['selectedName'] in statuses
    proc.stop_cleanly()
