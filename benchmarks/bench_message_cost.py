#!/usr/bin/env python3
"""What one 1 kHz message costs the CPU, sent and received between rclpy processes.

    .venv/bin/python benchmarks/bench_message_cost.py [--seconds 8] [--json FILE]

The whole graph publishes eight streams at 1 kHz and delivers them about fifteen
times a millisecond (the recorder takes all eight): on a small machine that
traffic, more than the nodes' own arithmetic, decides whether 1 kHz fits. This
measures its unit costs with one stream, sensor_msgs/JointState CDR bytes at
1 kHz (the slave's state), in four phases of ``--seconds`` each:

- ``ticks``: the publisher's 1 kHz loop without the publish call (what waking a
  thread a thousand times a second costs here);
- ``alone``: the publisher with no reader, the peer the others are read against
  (the publish call and the 1 kHz wake-ups, no delivery);
- ``dispatched``: one reader whose raw subscription an EventsExecutor dispatches to
  an empty callback, spun as ``ros.runner`` spins a node (how the controller takes
  /master/pose and kinematics /slave/joint_states);
- ``polled``: one reader that takes what came every 10 ms (``ros.polled``, a queue
  of 1,000 as the recorder's; how it takes its topics);
- ``both``: the two readers at once.

Each process's CPU (user + system, all its threads, DDS's included) is counted
inside the same window of wall time and divided by the messages of the window
(us per message); the publisher's extra CPU over ``alone`` is what delivering
costs the sender. Not a test: it prints figures (and ``--json``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from robo_teleop.ros.runner import use_fastdds_profile  # noqa: E402

SETTLE_S = 4.0          # discovery and matching before each phase's window opens
PHASES = {'ticks': (), 'alone': (), 'dispatched': ('dispatched',), 'polled': ('polled',),
          'both': ('dispatched', 'polled')}

# argv: role, window start, window end (time.time()), readers the publisher waits for,
# whether it publishes ('publish') or only ticks
CHILD = r'''
import json, sys, time
import numpy as np, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future
from sensor_msgs.msg import JointState
from robo_teleop.ros.cdr import (
    JointStateEncoder,
)
from robo_teleop.ros.polled import PolledSubscription
from robo_teleop.ros.qos import SENSOR_QOS
# The polled reader keeps a second of the stream between takes, as the recorder does.
QUEUED_QOS = rclpy.qos.QoSProfile(depth=1000, reliability=SENSOR_QOS.reliability)
role, start, end, readers = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
publish = sys.argv[5] == 'publish'
rclpy.init()
node = rclpy.create_node(f'bench_message_cost_{role}')
count = [0]
def sleep_until(t):
    while (left := t - time.time()) > 0:
        time.sleep(min(left, 0.05))
if role == 'publisher':
    pub = node.create_publisher(JointState, 'bench_message_cost', SENSOR_QOS)
    encoder, q = JointStateEncoder([f'joint_{i}' for i in range(1, 7)]), np.zeros(6)
    while pub.get_subscription_count() < readers and time.time() < start:
        time.sleep(0.05)
    matched = pub.get_subscription_count()
    sleep_until(start)
    cpu0, calls, k = time.process_time(), [], 0
    while (now := time.time()) < end:
        raw = encoder.encode(time.time_ns(), q, q, None)
        t = time.perf_counter()
        if publish:
            pub.publish(raw)
        calls.append(time.perf_counter() - t)
        k += 1
        sleep_until(start + k * 1e-3)
    cpu, count[0] = time.process_time() - cpu0, k
    calls.sort()
    extra = {'matched': matched, 'publish_call_us_p50': 1e6 * calls[len(calls) // 2]}
elif role == 'dispatched':
    def on_message(_raw):
        count[0] += 1
    node.create_subscription(JointState, 'bench_message_cost', on_message, SENSOR_QOS, raw=True)
    executor, never = EventsExecutor(), Future()
    executor.add_node(node)
    while (left := start - time.time()) > 0:
        executor.spin_until_future_complete(never, timeout_sec=min(left, 0.05))
    cpu0, count[0] = time.process_time(), 0
    while (left := end - time.time()) > 0:
        executor.spin_until_future_complete(never, timeout_sec=min(left, 0.05))
    cpu, extra = time.process_time() - cpu0, {}
else:
    sub = PolledSubscription(node, JointState, 'bench_message_cost', QUEUED_QOS)
    sleep_until(start)
    sub.take_all()
    cpu0, k = time.process_time(), 0
    while time.time() < end:
        k += 1
        sleep_until(start + k * 0.01)
        count[0] += len(sub.take_all())
    cpu, extra = time.process_time() - cpu0, {}
print(json.dumps({'role': role, 'cpu_s': cpu, 'messages': count[0], **extra}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def run_phase(readers: tuple[str, ...], seconds: float, env: dict, *,
              publish: bool = True) -> dict[str, dict]:
    start = time.time() + SETTLE_S
    end = start + seconds
    roles = [*readers, 'publisher']
    what = 'publish' if publish else 'tick'
    procs = [subprocess.Popen([sys.executable, '-c', CHILD, role, str(start), str(end),
                               str(len(readers)), what], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, text=True) for role in roles]
    out = {}
    for role, proc in zip(roles, procs):
        text, _ = proc.communicate(timeout=SETTLE_S + seconds + 60)
        if proc.returncode != 0:
            raise SystemExit(f'bench_message_cost: the {role} process failed ({proc.returncode})')
        out[role] = json.loads(text.strip().splitlines()[-1])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=8.0, help='each phase\'s window')
    ap.add_argument('--json', type=Path, default=None, help='also write the figures here')
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error(f'--seconds must be > 0, got {args.seconds}')
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '143')}
    use_fastdds_profile(env)
    print(f'bench_message_cost: {os.cpu_count()} cores, sensor_msgs/JointState at 1 kHz, '
          f'{args.seconds:g} s a phase; CPU per message (us), all of each process\'s threads')
    results = {}
    for phase, readers in PHASES.items():
        results[phase] = run_phase(readers, args.seconds, env, publish=phase != 'ticks')
        pub = results[phase]['publisher']
        if pub['matched'] != len(readers):
            print(f'  {phase}: the publisher matched {pub["matched"]} of {len(readers)} readers')
    base = results['alone']['publisher']
    base_us = 1e6 * base['cpu_s'] / base['messages']
    print(f'  {"phase":12s} {"publisher":>10s} {"+ over alone":>13s} {"publish call p50":>17s}'
          f' {"dispatched reader":>18s} {"polled reader":>14s}')
    for phase, figures in results.items():
        pub = figures['publisher']
        pub_us = 1e6 * pub['cpu_s'] / pub['messages']
        figures['publisher']['cpu_us_per_message'] = pub_us
        row = f'  {phase:12s} {pub_us:10.1f} {pub_us - base_us:+13.1f} ' \
              f'{pub["publish_call_us_p50"]:17.1f}'
        for role in ('dispatched', 'polled'):
            reader = figures.get(role)
            if reader is None or not reader['messages']:
                row += f' {"-":>{18 if role == "dispatched" else 14}s}'
                continue
            reader['cpu_us_per_message'] = us = 1e6 * reader['cpu_s'] / reader['messages']
            got = reader['messages'] / pub['messages']
            row += f' {f"{us:.1f} ({100 * got:.0f} %)":>{18 if role == "dispatched" else 14}s}'
        print(row)
    print('  (the readers\' % is the share of the published messages they counted)')
    if args.json is not None:
        args.json.write_text(json.dumps({'seconds': args.seconds, 'cores': os.cpu_count(),
                                         'phases': results}, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
