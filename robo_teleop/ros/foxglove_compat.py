"""A front for the Foxglove SDK's WebSocket server that older clients can connect to.

foxglove-sdk 0.30's server accepts only the subprotocol ``foxglove.sdk.v1`` (and
``foxglove.sdk.v1.1``, which changes how schemas are advertised) and answers HTTP 400
to a client that offers only ``foxglove.websocket.v1``: Lichtblick before its
``foxglove.sdk.v1`` support, older Foxglove Studio builds, many scripts. It has no option
to accept the old name. ``foxglove.sdk.v1`` is the same protocol under a new name
(Foxglove's stance; Lichtblick added it by adding the name): the same JSON ops
(``serverInfo``, ``advertise``, ``subscribe``, ``unsubscribe``, ``status``) and binary
frames (``messageData``: opcode 1, subscription id u32, log time u64, payload).

So :class:`SubprotocolFront` listens on the public address and pipes each connection's
bytes to the SDK server on a loopback port. Only the handshake is touched: a request
that offers ``foxglove.websocket.v1`` and none of the SDK's names goes upstream offering
``foxglove.sdk.v1``, and the answer comes back naming ``foxglove.websocket.v1``. The
handshake's accept key depends only on the client's key, and no WebSocket frame names
the subprotocol, so the bytes after it go through untouched, both ways: nothing is
parsed, re-framed or re-masked, compression and pings stay end to end. Other requests
(current clients, requests the SDK refuses) pass unchanged.

The front keeps the SDK's bounded outbox the only place a slow client's messages pile
up: it reads from the SDK only as fast as the client takes (asyncio's flow control, and
a small receive buffer on the loopback socket), so a client that never reads stalls the
SDK's connection, whose outbox drops the oldest (``ros.live_channels.ClientWatch``).
"""
from __future__ import annotations

import asyncio
import re
import socket
import threading
from collections.abc import Callable

__all__ = [
    'LEGACY_SUBPROTOCOL',
    'SDK_SUBPROTOCOL',
    'SubprotocolFront',
    'rewrite_request',
    'rewrite_response',
]

LEGACY_SUBPROTOCOL = 'foxglove.websocket.v1'
SDK_SUBPROTOCOL = 'foxglove.sdk.v1'
#: The names the SDK's server accepts: a client offering any of them needs no translation.
SDK_SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.sdk.v1.1')
#: Longest handshake head read (a browser's is under 2 KiB), and how long a client has to
#: send it: past either the connection is closed.
MAX_HEAD_B = 16 * 1024
HEAD_TIMEOUT_S = 10.0
CHUNK_B = 64 * 1024
#: The loopback socket's receive buffer: what the kernel holds between the SDK and the front
#: for a client that does not read, beyond the SDK's outbox (which counts its drops).
UPSTREAM_RCVBUF_B = 128 * 1024

_PROTOCOL_HEADER = re.compile(rb'^sec-websocket-protocol[ \t]*:(.*)$', re.IGNORECASE)
_END = b'\r\n\r\n'


def _split_head(head: bytes) -> list[bytes]:
    if not head.endswith(_END):
        raise ValueError('a handshake head ends with an empty line')
    return head[:-len(_END)].split(b'\r\n')


def offered_subprotocols(head: bytes) -> list[str]:
    """The subprotocols a WebSocket upgrade request offers, in order (every
    ``Sec-WebSocket-Protocol`` line, comma-separated)."""
    offered = []
    for line in _split_head(head)[1:]:
        if m := _PROTOCOL_HEADER.match(line):
            offered += [p.strip().decode('latin-1') for p in m.group(1).split(b',') if p.strip()]
    return offered


def rewrite_request(head: bytes) -> tuple[bytes, bool]:
    """(the request head to send upstream, whether it was translated). A request offering
    ``foxglove.websocket.v1`` and none of :data:`SDK_SUBPROTOCOLS` offers
    ``foxglove.sdk.v1`` instead; any other goes unchanged. ValueError if ``head`` is not
    a whole head (it must end with an empty line)."""
    offered = offered_subprotocols(head)
    if LEGACY_SUBPROTOCOL not in offered or any(p in offered for p in SDK_SUBPROTOCOLS):
        return head, False
    lines = _split_head(head)
    kept = [line for line in lines[1:] if not _PROTOCOL_HEADER.match(line)]
    lines = [lines[0], *kept, b'Sec-WebSocket-Protocol: ' + SDK_SUBPROTOCOL.encode()]
    return b'\r\n'.join(lines) + _END, True


def rewrite_response(head: bytes) -> bytes:
    """The SDK's answer to a translated request, as the client expects it: the
    subprotocol it chose named ``foxglove.websocket.v1``. A refusal (no such header) is
    left as it is."""
    lines = _split_head(head)
    out = [lines[0]]
    for line in lines[1:]:
        m = _PROTOCOL_HEADER.match(line)
        if m and m.group(1).strip().decode('latin-1') == SDK_SUBPROTOCOL:
            line = b'Sec-WebSocket-Protocol: ' + LEGACY_SUBPROTOCOL.encode()
        out.append(line)
    return b'\r\n'.join(out) + _END


class SubprotocolFront:
    """Listens on ``host:port`` and relays every connection to the SDK's server on
    ``127.0.0.1:upstream_port``, translating old clients' handshakes (module doc).

    ``on_reject(reason)`` hears of connections closed before a handshake (no head in
    time, a head too long), ``on_info(text)`` of each client; both from the front's
    thread. The socket is bound in the constructor, so a port in use raises OSError
    there; :meth:`stop` closes it and every relayed connection."""

    def __init__(self, host: str, port: int, upstream_port: int, *,
                 on_reject: Callable[[str], None] = lambda reason: None,
                 on_info: Callable[[str], None] = lambda text: None) -> None:
        self.upstream_port = upstream_port
        self.on_reject, self.on_info = on_reject, on_info
        self.connections = 0        # accepted so far
        self.translated = 0         # of which spoke foxglove.websocket.v1 only
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
        family, _, _, _, address = infos[0]
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind(address)
            self._sock.listen(64)
            self._sock.setblocking(False)
        except OSError:
            self._sock.close()
            raise
        self.port = self._sock.getsockname()[1]
        self._loop = asyncio.new_event_loop()
        self._tasks: set[asyncio.Task] = set()
        self._server: asyncio.AbstractServer | None = None
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name='foxglove-front', daemon=True)
        self._thread.start()
        self._started.wait(5.0)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._serve, sock=self._sock, limit=CHUNK_B))
        self._started.set()
        self._loop.run_forever()

    def stop(self) -> None:
        """Close the listening socket and every relayed connection; idempotent."""
        if not self._thread.is_alive():
            return

        async def close() -> None:
            if self._server is not None:
                self._server.close()
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            self._loop.stop()

        asyncio.run_coroutine_threadsafe(close(), self._loop)
        self._thread.join(5.0)
        if not self._thread.is_alive():
            self._loop.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._tasks.add(task)
        self.connections += 1
        peer = writer.get_extra_info('peername')
        upstream_writer = None
        try:
            try:
                head = await asyncio.wait_for(reader.readuntil(_END), HEAD_TIMEOUT_S)
                if len(head) > MAX_HEAD_B:
                    raise ValueError
            except (asyncio.TimeoutError, asyncio.IncompleteReadError,
                    asyncio.LimitOverrunError, ValueError, ConnectionError):
                self.on_reject(f'client {peer} sent no WebSocket handshake: closed')
                return
            head, translated = rewrite_request(head)
            up = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            up.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UPSTREAM_RCVBUF_B)
            up.setblocking(False)
            try:
                await self._loop.sock_connect(up, ('127.0.0.1', self.upstream_port))
            except OSError:
                up.close()
                raise
            upstream_reader, upstream_writer = await asyncio.open_connection(
                sock=up, limit=CHUNK_B)
            upstream_writer.write(head)
            answer = await asyncio.wait_for(upstream_reader.readuntil(_END), HEAD_TIMEOUT_S)
            if translated:
                self.translated += 1
                answer = rewrite_response(answer)
            writer.write(answer)
            self.on_info(f'client {peer[0]}:{peer[1]} '
                         f'({LEGACY_SUBPROTOCOL}, relayed as {SDK_SUBPROTOCOL})' if translated
                         else f'client {peer[0]}:{peer[1]}')
            # Each pipe closes its writer when it ends, which ends the other one.
            await asyncio.gather(_pipe(reader, upstream_writer),
                                 _pipe(upstream_reader, writer), return_exceptions=True)
        except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError,
                asyncio.LimitOverrunError) as exc:
            self.on_info(f'client {peer}: relay ended ({exc.__class__.__name__})')
        finally:
            for w in (writer, upstream_writer):
                if w is not None:
                    w.close()
            self._tasks.discard(task)


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Copy until EOF, no faster than ``writer``'s peer takes it (drain), then pass the
    EOF on; the other direction's end closes both."""
    try:
        while data := await reader.read(CHUNK_B):
            writer.write(data)
            await writer.drain()
        if writer.can_write_eof():
            writer.write_eof()
    finally:
        # One side gone: the WebSocket is over; wake the other pipe by closing its writer.
        writer.close()
