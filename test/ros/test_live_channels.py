"""ros.live_channels' watch of the clients' connections, on real loopback sockets."""
from __future__ import annotations

import socket

from robo_teleop.ros import live_channels
from robo_teleop.ros.live_channels import SCAN_PERIOD_S, STALL_S, ClientWatch


def _server() -> socket.socket:
    listener = socket.socket()
    listener.bind(('127.0.0.1', 0))
    listener.listen(4)
    return listener


def test_a_connection_is_listed_once_then_read_through_its_descriptor(monkeypatch):
    listener = _server()
    port = listener.getsockname()[1]
    client = socket.create_connection(('127.0.0.1', port))
    served, _ = listener.accept()
    watch = ClientWatch(port, backlog=8)
    watch.poll(now=0.0)
    assert watch.clients == 1 and watch.error == ''
    scans = []
    real_scan = watch._scan
    monkeypatch.setattr(watch, '_scan', lambda now: (scans.append(now), real_scan(now)))
    served.sendall(b'x' * 1000)
    client.recv(1000)
    watch.poll(now=0.1)
    (conn,) = watch.connections.values()
    assert scans == [] and conn.acked > 0        # read without listing the connections
    watch.poll(now=SCAN_PERIOD_S + 0.01)
    assert scans == [SCAN_PERIOD_S + 0.01]       # listed again after a period
    # a closed connection is seen at the next poll, not a period later
    served.close()
    client.close()
    watch.poll(now=SCAN_PERIOD_S + 0.2)
    assert watch.clients == 0 and len(scans) == 2
    listener.close()


def test_a_descriptor_taken_by_another_socket_is_not_read_as_the_old_client():
    listener = _server()
    port = listener.getsockname()[1]
    client = socket.create_connection(('127.0.0.1', port))
    served, _ = listener.accept()
    other = socket.socket()             # its peer is no client of ours
    assert live_channels._socket_state(other.fileno(), socket.AF_INET,
                                       peer=client.getsockname()[:2]) is None
    assert live_channels._socket_state(served.fileno(), socket.AF_INET,
                                       peer=client.getsockname()[:2]) is not None
    for s in (other, served, client, listener):
        s.close()


def test_a_client_that_stops_reading_is_stalled_and_what_follows_its_outbox_is_dropped():
    listener = _server()
    port = listener.getsockname()[1]
    client = socket.create_connection(('127.0.0.1', port))
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    served, _ = listener.accept()
    served.setblocking(False)
    try:
        while True:                     # fill the client's window and our send queue
            served.send(b'x' * 65536)
    except BlockingIOError:
        pass
    watch = ClientWatch(port, backlog=8)
    watch.poll(now=0.0)
    watch.poll(now=STALL_S + 0.1)
    assert watch.stalled == 1
    watch.forwarded(10)
    assert watch.dropped == 2           # 8 fit the outbox
    for s in (served, client, listener):
        s.close()
