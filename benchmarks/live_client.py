"""A Foxglove viewer for the loop bench: connects to live_view, subscribes to the channels
the shipped layout's panels show (``config/foxglove_layout.json``: the 3D panel and the
plots; ``--channels all``: every channel it advertises), reads until told.

    .venv/bin/python benchmarks/live_client.py PORT [--channels layout|all|/a,/b]
                                               [--never-read]
    # 'stop' on stdin ends it

Prints ``connected`` once subscribed, then at the end one line: messages and bytes
received, and the channels it subscribed to. ``--never-read``: once subscribed it stops
reading its socket (a stalled client: the server's outbox for it fills and drops).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

import websockets

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
CONNECT_TIMEOUT_S = 30.0
LAYOUT = Path(__file__).resolve().parents[1] / 'config' / 'foxglove_layout.json'


def layout_topics(path: Path = LAYOUT) -> set[str]:
    """Every topic name the layout's panels name (a string, key or value, that starts
    with '/'; names no channel has, such as a node's, match nothing)."""
    found: set[str] = set()

    def walk(value) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(k)         # the 3D panel's topics are the keys of its "topics"
                walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)
        elif isinstance(value, str) and value.startswith('/'):
            found.add(value.split('.', 1)[0])      # a plot's path: /topic.field...
    walk(json.loads(path.read_text()))
    return found


async def view(port: int, wanted: set[str] | None, *, never_read: bool = False) -> None:
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    while True:
        try:
            ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=SUBPROTOCOLS,
                                          max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise SystemExit(f'live_view not listening on port {port}') from None
            await asyncio.sleep(0.2)
    subscribed: set[int] = set()
    messages = nbytes = 0
    stop = asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
    said = False
    while not stop.done():
        try:
            frame = await asyncio.wait_for(ws.recv(), 0.2)
        except asyncio.TimeoutError:
            continue
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get('op') == 'advertise':
                new = [c['id'] for c in msg['channels'] if c['id'] not in subscribed
                       and (wanted is None or c['topic'] in wanted)]
                if not new:
                    continue
                subscribed.update(new)
                await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': cid, 'channelId': cid} for cid in new]}))
                if not said:
                    print('connected', flush=True)
                    said = True
                if never_read:
                    ws.transport.pause_reading()
                    await stop
                    break
        else:
            messages += 1
            nbytes += len(frame)
    await ws.close()
    print(f'viewer: {messages} messages, {nbytes} bytes from {len(subscribed)} channels',
          flush=True)


if __name__ == '__main__':
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('port', type=int)
    ap.add_argument('--channels', default='layout',
                    help="'layout', 'all' or topics separated by commas")
    ap.add_argument('--never-read', action='store_true',
                    help='stop reading once subscribed (a stalled client)')
    args = ap.parse_args()
    wanted = {'layout': layout_topics(), 'all': None}.get(
        args.channels, set(args.channels.split(',')))
    asyncio.run(view(args.port, wanted, never_read=args.never_read))
