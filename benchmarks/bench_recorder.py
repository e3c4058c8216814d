#!/usr/bin/env python3
"""Recorder overhead: the whole graph at 1 kHz into a bag, against a plain raw subscriber.

    .venv/bin/python benchmarks/bench_recorder.py [--duration 20] [--compression none]

A graph-shaped load (docs/design.md, "Set-up and environment"): eight 1 kHz topics (JointState,
PoseStamped, TwistStamped, WrenchStamped) from four publisher processes, each an
EventsExecutor with one 1 kHz timer, as the real nodes are. Two subscribers run
side by side on the same load, in the same measuring window:

- the real ``recorder`` executable, recording every topic to a bag;
- the peer: a process with ``raw=True`` subscriptions that only counts, the floor
  cost of receiving the same traffic with rclpy.

Publishers publish only inside the window [start, end] (absolute wall time, after
every subscriber has had time to discover them), so published counts are exact
and published - recorded is the true loss. CPU is psutil's user+system time of
each process over the window (100 % = one core). Not a test: it prints figures.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from robo_teleop.ros.runner import use_fastdds_profile  # noqa: E402

RATE_HZ = 1000.0
WARMUP_S = 6.0        # process start (about 1.5 s) plus discovery (up to 3 s measured)
DRAIN_S = 1.0
# Four processes shaped like the graph's 1 kHz publishers: topic -> type.
PUBLISHERS = {
    'master_like': {'/master/pose': 'PoseStamped', '/master/twist': 'TwistStamped',
                    '/master/joint_states': 'JointState'},
    'slave_like': {'/slave/joint_states': 'JointState', '/slave/wrench': 'WrenchStamped'},
    'kinematics_like': {'/slave/ee_pose': 'PoseStamped'},
    'controller_like': {'/slave/joint_command': 'JointState',
                        '/master/force_feedback': 'WrenchStamped'},
}
TOPICS = {t: ty for group in PUBLISHERS.values() for t, ty in group.items()}
TYPE_MODULES = {'JointState': 'sensor_msgs.msg', 'PoseStamped': 'geometry_msgs.msg',
                'TwistStamped': 'geometry_msgs.msg', 'WrenchStamped': 'geometry_msgs.msg'}


def _msg_class(name: str):
    import importlib
    return getattr(importlib.import_module(TYPE_MODULES[name]), name)


def _sleep_until(t: float) -> None:
    while (left := t - time.time()) > 0:
        time.sleep(min(left, 0.5))


# -- child roles --------------------------------------------------------------------------

def run_publisher(group: str, start: float, end: float) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from robo_teleop.ros.qos import SENSOR_QOS

    rclpy.init()
    node = Node(f'bench_{group}')
    pubs, msgs = {}, {}
    for topic, type_name in PUBLISHERS[group].items():
        cls = _msg_class(type_name)
        pubs[topic] = node.create_publisher(cls, topic, SENSOR_QOS)
        msg = cls()
        if type_name == 'JointState':   # six joints, no effort on states: real traffic
            msg.name = [f'joint_{i}' for i in range(1, 7)]
            msg.position, msg.velocity = [0.1] * 6, [0.01] * 6
            if topic == '/slave/joint_command':
                msg.effort = [0.5] * 6
        msgs[topic] = msg
    counts = dict.fromkeys(pubs, 0)

    def tick() -> None:
        now = time.time()
        if not start <= now < end:
            return
        stamp = node.get_clock().now().to_msg()
        for topic, pub in pubs.items():
            msgs[topic].header.stamp = stamp
            pub.publish(msgs[topic])
            counts[topic] += 1

    node.create_timer(1.0 / RATE_HZ, tick)
    executor = EventsExecutor()
    executor.add_node(node)
    while time.time() < end + 0.2:
        executor.spin_once(timeout_sec=0.05)
    print(json.dumps({'published': counts}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def run_counter(end: float) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = Node('bench_raw_counter')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,  # the recorder's depth
                     reliability=ReliabilityPolicy.BEST_EFFORT)
    counts = dict.fromkeys(TOPICS, 0)
    nbytes = dict.fromkeys(TOPICS, 0)

    def counter(topic):
        def on_message(data: bytes) -> None:
            counts[topic] += 1
            nbytes[topic] += len(data)
        return on_message

    for topic, type_name in TOPICS.items():
        node.create_subscription(_msg_class(type_name), topic, counter(topic), qos, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    while time.time() < end + DRAIN_S:
        executor.spin_once(timeout_sec=0.05)
    print(json.dumps({'received': counts, 'bytes': nbytes}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


# -- the benchmark ------------------------------------------------------------------------

def _child(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=ROOT)


def _cpu_seconds(proc) -> float:
    t = proc.cpu_times()
    return t.user + t.system


def _last_json(text: str) -> dict:
    for line in reversed(text.splitlines()):
        if line.startswith('{'):
            return json.loads(line)
    raise RuntimeError(f'no result from child:\n{text}')


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=20.0, help='measuring window [s]')
    p.add_argument('--compression', default='none', choices=('none', 'lz4', 'zstd'))
    p.add_argument('--role', choices=('publisher', 'counter'), help=argparse.SUPPRESS)
    p.add_argument('--group', help=argparse.SUPPRESS)
    p.add_argument('--start', type=float, help=argparse.SUPPRESS)
    p.add_argument('--end', type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == 'publisher':
        run_publisher(args.group, args.start, args.end)
        return 0
    if args.role == 'counter':
        run_counter(args.end)
        return 0

    import psutil
    import yaml

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(150, 230)))
    os.environ['PYTHONUNBUFFERED'] = '1'
    use_fastdds_profile()      # every participant on the nodes' profile (ros/runner.py)
    start = time.time() + WARMUP_S
    end = start + args.duration
    bag = Path(tempfile.mkdtemp(prefix='bench_recorder_')) / 'bag'
    recorder_exe = Path(sys.executable).parent / 'recorder'
    recorder = subprocess.Popen(
        [str(recorder_exe), '--ros-args', '-p', f'output:={bag}',
         '-p', f'compression:={args.compression}'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    counter = _child('--role', 'counter', '--end', str(end))
    publishers = {g: _child('--role', 'publisher', '--group', g, '--start', str(start),
                            '--end', str(end)) for g in PUBLISHERS}
    watched = {'recorder': recorder, 'raw counter (peer)': counter, **publishers}
    ps = {name: psutil.Process(proc.pid) for name, proc in watched.items()}

    _sleep_until(start)
    cpu0 = {name: _cpu_seconds(q) for name, q in ps.items()}
    sys0, wall0 = psutil.cpu_times(), time.monotonic()
    _sleep_until(end)
    cpu1 = {name: _cpu_seconds(q) for name, q in ps.items()}
    sys1, wall = psutil.cpu_times(), time.monotonic() - wall0

    outputs = {g: proc.communicate(timeout=30)[0] for g, proc in publishers.items()}
    counter_out = counter.communicate(timeout=30)[0]
    time.sleep(DRAIN_S)
    recorder.send_signal(signal.SIGINT)
    recorder_out = recorder.communicate(timeout=30)[0]

    published = {t: n for out in outputs.values() for t, n in _last_json(out)['published'].items()}
    peer = _last_json(counter_out)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    written = {t['topic_metadata']['name']: t['message_count']
               for t in info['topics_with_message_count']}
    closed = re.search(r'closed: (\d+) of (\d+) messages on (\d+) topics written, (\d+) dropped, '
                       r'(\d+) missed', recorder_out)
    if closed is None:
        print(recorder_out)
        raise RuntimeError('the recorder did not report closing its bag')
    rec_written, rec_received, rec_topics, rec_dropped, rec_missed = map(
        int, closed.groups())
    bag_bytes = (bag / 'bag_0.mcap').stat().st_size
    busy = lambda a, b: (a.user + a.system) - (b.user + b.system)  # noqa: E731
    machine = 100.0 * busy(sys1, sys0) / wall

    print(f'recorder benchmark: {len(TOPICS)} topics at {RATE_HZ:g} Hz from '
          f'{len(PUBLISHERS)} processes, {args.duration:g} s window, '
          f'compression {args.compression}, {psutil.cpu_count()} cores')
    print(f'\n{"topic":26s} {"published":>10s} {"rate Hz":>8s} {"peer got":>9s} '
          f'{"recorded":>9s} {"lost":>6s}')
    for topic in TOPICS:
        n, got, rec = published[topic], peer['received'][topic], written.get(topic, 0)
        print(f'{topic:26s} {n:10d} {n / args.duration:8.1f} {got:9d} {rec:9d} {n - rec:6d}')
    total_pub = sum(published.values())
    total_rec = sum(written.get(t, 0) for t in TOPICS)
    total_peer = sum(peer['received'].values())
    print(f'{"all 1 kHz topics":26s} {total_pub:10d} {total_pub / args.duration:8.1f} '
          f'{total_peer:9d} {total_rec:9d} {total_pub - total_rec:6d}')
    print(f'\nrecorder: received {rec_received}, written {rec_written}, dropped {rec_dropped}, '
          f'missed (sequence gaps) {rec_missed} '
          f'(all {rec_topics} topics, /rosout and status included)')
    payload = sum(peer['bytes'].values()) / args.duration
    print(f'bag: {bag_bytes / args.duration / 1e6:.2f} MB/s written '
          f'({bag_bytes / 1e6:.1f} MB), payload {payload / 1e6:.2f} MB/s, '
          f'{bag_bytes / max(total_rec, 1):.0f} B per message')
    print(f'\n{"process":26s} {"CPU % (100 = one core)":>24s}')
    for name in watched:
        print(f'{name:26s} {100.0 * (cpu1[name] - cpu0[name]) / wall:24.1f}')
    rec_cpu = 100.0 * (cpu1['recorder'] - cpu0['recorder']) / wall
    peer_cpu = 100.0 * (cpu1['raw counter (peer)'] - cpu0['raw counter (peer)']) / wall
    print(f'{"machine (all processes)":26s} {machine:24.1f}')
    per_msg = 1e6 * wall / 100.0 / max(total_rec, 1)    # us of CPU per message per CPU %
    print(f'\nrecorder overhead over receiving: {rec_cpu - peer_cpu:+.1f} % of a core '
          f'({rec_cpu:.1f} % against the raw counter\'s {peer_cpu:.1f} %); per message '
          f'{per_msg * rec_cpu:.1f} us CPU in all, {per_msg * (rec_cpu - peer_cpu):.1f} us '
          'more than receiving')
    for leftover in bag.iterdir():
        leftover.unlink()
    bag.rmdir()
    bag.parent.rmdir()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
