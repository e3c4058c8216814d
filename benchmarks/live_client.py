"""A Foxglove viewer for the loop bench: connects to live_view, subscribes to every
channel it advertises (as the 3D panel and plots of a layout would), reads until told.

    .venv/bin/python benchmarks/live_client.py PORT     # 'stop' on stdin ends it

Prints ``connected`` once subscribed, then at the end one line: messages and bytes
received, and the channels it subscribed to.
"""
from __future__ import annotations

import asyncio
import json
import sys
import time

import websockets

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
CONNECT_TIMEOUT_S = 30.0


async def view(port: int) -> None:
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
                new = [c['id'] for c in msg['channels'] if c['id'] not in subscribed]
                subscribed.update(new)
                await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': cid, 'channelId': cid} for cid in new]}))
                if not said:
                    print('connected', flush=True)
                    said = True
        else:
            messages += 1
            nbytes += len(frame)
    await ws.close()
    print(f'viewer: {messages} messages, {nbytes} bytes from {len(subscribed)} channels',
          flush=True)


if __name__ == '__main__':
    asyncio.run(view(int(sys.argv[1])))
