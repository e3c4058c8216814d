"""The subprotocol front: old Foxglove clients through it to a real foxglove-sdk server."""
from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading
import time

import foxglove
import pytest

from robo_teleop.ros.foxglove_compat import (
    LEGACY_SUBPROTOCOL,
    SDK_SUBPROTOCOL,
    SubprotocolFront,
    offered_subprotocols,
    rewrite_request,
    rewrite_response,
)

websockets = pytest.importorskip('websockets')

REQUEST = (b'GET / HTTP/1.1\r\nHost: localhost:8765\r\nUpgrade: websocket\r\n'
           b'Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n'
           b'Sec-WebSocket-Version: 13\r\n')


def test_only_a_request_offering_the_old_name_alone_is_rewritten():
    old = REQUEST + b'sec-websocket-protocol:  foxglove.websocket.v1 \r\n\r\n'
    head, translated = rewrite_request(old)
    assert translated and offered_subprotocols(head) == [SDK_SUBPROTOCOL]
    assert head.startswith(REQUEST) and head.endswith(b'\r\n\r\n')
    for offered in (b'foxglove.websocket.v1, foxglove.sdk.v1', b'foxglove.sdk.v1.1',
                    b'foxglove.sdk.v1', b'something.else'):
        request = REQUEST + b'Sec-WebSocket-Protocol: ' + offered + b'\r\n\r\n'
        assert rewrite_request(request) == (request, False)
    # the header given twice (RFC 6455 allows it): both lines count
    twice = (REQUEST + b'Sec-WebSocket-Protocol: x.y\r\n'
             b'Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n')
    assert offered_subprotocols(twice) == ['x.y', LEGACY_SUBPROTOCOL]
    head, translated = rewrite_request(twice)
    assert translated and offered_subprotocols(head) == [SDK_SUBPROTOCOL]
    with pytest.raises(ValueError, match='empty line'):
        rewrite_request(REQUEST)


def test_the_answer_names_the_old_subprotocol_and_a_refusal_is_left_alone():
    ok = (b'HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\n'
          b'Sec-WebSocket-Protocol: foxglove.sdk.v1\r\nSec-WebSocket-Accept: abc=\r\n\r\n')
    assert rewrite_response(ok) == ok.replace(b'foxglove.sdk.v1', b'foxglove.websocket.v1')
    refused = b'HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n'
    assert rewrite_response(refused) == refused


@pytest.fixture
def servers():
    """A foxglove-sdk server with one JSON channel, and the front before it."""
    context = foxglove.Context()
    channel = foxglove.Channel('/chatter', message_encoding='json', context=context)
    server = foxglove.start_server(name='compat test', host='127.0.0.1', port=0,
                                   context=context)
    rejected: list[str] = []
    front = SubprotocolFront('127.0.0.1', 0, server.port, on_reject=rejected.append)
    stop = threading.Event()

    def feed() -> None:
        i = 0
        while not stop.wait(0.02):
            channel.log(json.dumps({'i': i}).encode())
            i += 1

    threading.Thread(target=feed, daemon=True).start()
    yield server, front, rejected
    stop.set()
    front.stop()
    server.stop()


async def _session(port: int, subprotocols: list[str]) -> tuple[str, list[dict], list]:
    """Connect, read serverInfo and advertise, subscribe to /chatter, take 3 messages."""
    async with websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=subprotocols,
                                  open_timeout=5) as ws:
        ops, data = [], []
        deadline = time.monotonic() + 5.0
        while len(data) < 3 and time.monotonic() < deadline:
            frame = await asyncio.wait_for(ws.recv(), 5.0)
            if isinstance(frame, str):
                msg = json.loads(frame)
                ops.append(msg)
                if msg['op'] == 'advertise':
                    (chan,) = [c for c in msg['channels'] if c['topic'] == '/chatter']
                    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                        {'id': 7, 'channelId': chan['id']}]}))
            else:
                opcode, sub, _ = struct.unpack_from('<BIQ', frame)
                data.append((opcode, sub, json.loads(bytes(frame[13:]))))
        return ws.subprotocol, ops, data


def test_an_old_client_through_the_front_speaks_the_same_protocol_as_a_new_one(servers):
    server, front, _ = servers
    old = asyncio.run(_session(front.port, [LEGACY_SUBPROTOCOL]))
    new = asyncio.run(_session(server.port, [SDK_SUBPROTOCOL]))     # straight to the SDK
    assert old[0] == LEGACY_SUBPROTOCOL and new[0] == SDK_SUBPROTOCOL
    for _, ops, data in (old, new):
        assert [m['op'] for m in ops[:2]] == ['serverInfo', 'advertise'], ops
        (chan,) = ops[1]['channels']
        assert {'id', 'topic', 'encoding', 'schemaName', 'schema'} <= set(chan), chan
        assert chan['encoding'] == 'json'
        assert len(data) == 3 and all(op == 1 and sub == 7 for op, sub, _ in data), data
        assert [d['i'] for *_, d in data] == sorted(d['i'] for *_, d in data)
    # the same ops and fields either way: only the subprotocol's name differs
    assert set(old[1][0]) == set(new[1][0]) and old[1][1]['channels'][0].keys() == \
        new[1][1]['channels'][0].keys()
    assert front.translated == 1
    # a current client through the front is passed as it is
    assert asyncio.run(_session(front.port, [SDK_SUBPROTOCOL]))[0] == SDK_SUBPROTOCOL
    assert front.translated == 1 and front.connections == 2


def test_the_sdk_alone_refuses_the_old_name_and_the_front_refuses_unknown_ones(servers):
    server, front, _ = servers
    for port, offered in ((server.port, LEGACY_SUBPROTOCOL), (front.port, 'some.other.v1')):
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            asyncio.run(_session(port, [offered]))
        assert refused.value.response.status_code == 400


def test_a_client_without_a_handshake_is_closed_and_the_front_goes_on(servers):
    _, front, rejected = servers
    with socket.create_connection(('127.0.0.1', front.port), timeout=5.0) as s:
        s.sendall(b'\x16\x03\x01 not http at all')
        s.shutdown(socket.SHUT_WR)
        assert s.recv(100) == b''       # closed, nothing answered
    assert rejected and 'no WebSocket handshake' in rejected[0]
    assert asyncio.run(_session(front.port, [LEGACY_SUBPROTOCOL]))[0] == LEGACY_SUBPROTOCOL


def test_a_port_in_use_is_refused_at_once(servers):
    server, front, _ = servers
    with pytest.raises(OSError):
        SubprotocolFront('127.0.0.1', front.port, server.port)
