"""live_view: a real WebSocket client against the real node, over real DDS.

The client speaks the Foxglove WebSocket protocol (``websockets``), offering both names
of its subprotocol: ``foxglove.websocket.v1`` and ``foxglove.sdk.v1``, the only one the
foxglove-sdk 0.30 server accepts (the same protocol under its new name).
"""
from __future__ import annotations

import asyncio
import json
import math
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
from std_msgs.msg import String

from robo_teleop.config.robot import load_chain
from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.ros.graph import message_class
from robo_teleop.ros.qos import RELIABLE_QOS

websockets = pytest.importorskip('websockets')

SUBPROTOCOLS = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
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
    graph = ['/slave/joint_states', '/slave/wrench', '/robot_description', '/teleop/status',
             '/visualization/markers']
    ours = ['/live_view/transforms', '/live_view/scene', '/live_view/contact_force']

    async def session() -> Client:
        client = await Client.connect(port)
        await client.wait_for_topics(graph + ours, timeout=10.0)
        await client.subscribe('/slave/joint_states', '/live_view/transforms',
                               '/robot_description', '/live_view/scene', '/teleop/status')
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
    by_stamp = {}
    for _, _, data in client.messages['/slave/joint_states']:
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


def test_a_client_that_never_reads_costs_bounded_memory_and_its_drops_are_counted(
        node_process, status, ros_context):
    backlog = 32
    proc, port = start_live_view(node_process, status, f'client_backlog:={backlog}')
    feed = Node('live_view_load', context=ros_context)
    pub = feed.create_publisher(String, '/live_view_test/load', RELIABLE_QOS)
    payload = String(data='x' * 100_000)        # 100 kB at 50 Hz, forwarded at 20 Hz: 2 MB/s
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
        await asyncio.sleep(2.0)
        rss = []
        for _ in range(10):
            rss.append(live.memory_info().rss)
            await asyncio.sleep(1.0)
        await client.ws.close()
        return rss

    try:
        rss = asyncio.run(session())
    finally:
        stop.set()
    # 10 s at 2 MB/s into an unbounded outbox would be 20 MB; the backlog holds 3.2 MB
    growth = (max(rss[2:]) - rss[0]) / 2**20
    assert growth < 12.0, f'RSS grew {growth:.1f} MiB: {[r // 2**20 for r in rss]}'
    assert proc.alive()
    values = live_view_status(status)
    assert int(values.get('dropped', 0)) > 0, values
    assert int(values.get('forwarded', 0)) > backlog, values
    feed.destroy_node()
    proc.stop_cleanly()
