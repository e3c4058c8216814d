#!/usr/bin/env python3
"""A user beside the graph: a plain rclpy subscriber on every 1 kHz-class stream.

    .venv/bin/python benchmarks/user_probe.py [--seconds 10] [--depth 100]
                                              [--topics /master/pose,...] [--window stdin]

What someone who writes their first node against the running graph gets: one
process, typed messages (not ``raw``), sensor-data QoS (best effort, keep last
``--depth``), ``rclpy.spin_once`` on the default executor (a SingleThreadedExecutor)
under the normal scheduler, a callback that only counts. Per topic it reports the
seconds from its subscription's creation until it matched a publisher
(``discovery_s``) and until the first message arrived, and the messages per second it
received over the window. ``startup_s`` is the process's own start (imports,
``rclpy.init``, the node) before the subscriptions existed.

The window: by default, once every topic has a publisher (or after
``--discovery-timeout``) and ``--settle`` seconds more, ``--seconds`` of counting.
With ``--window stdin`` (the loop bench, bench_teleop_loop.py) it prints
``discovered {json}`` when every topic has a publisher (or at the timeout) and counts
between a ``start`` and a ``stop`` line on its stdin, so that its window is the
bench's; the result is the last line of its stdout, as JSON.

It takes the environment it is given: ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE
and, when set, Fast DDS's profile (FASTRTPS_DEFAULT_PROFILES_FILE); the bench passes
the one the user started it with, without the graph's config/fastdds_profile.xml
unless asked.
"""
from __future__ import annotations

import time

STARTED = time.monotonic()      # before the imports: a user's process starts here

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

#: The graph's 1 kHz-class streams (docs/design.md, "Interfaces") and their types.
STREAMS = {
    '/master/pose': 'geometry_msgs/msg/PoseStamped',
    '/master/twist': 'geometry_msgs/msg/TwistStamped',
    '/master/joint_states': 'sensor_msgs/msg/JointState',
    '/master/force_feedback': 'geometry_msgs/msg/WrenchStamped',
    '/slave/joint_command': 'sensor_msgs/msg/JointState',
    '/slave/joint_states': 'sensor_msgs/msg/JointState',
    '/slave/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/slave/ee_pose': 'geometry_msgs/msg/PoseStamped',
}


def message_class(type_name: str):
    """'pkg/msg/Name' -> the message class."""
    import importlib
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class Window:
    """The counting window's two ends, each (wall time, monotonic, counts then)."""

    def __init__(self) -> None:
        self.start: tuple[float, float, list[int]] | None = None
        self.stop: tuple[float, float, list[int]] | None = None
        self.closed = threading.Event()

    def mark(self, which: str, counts: list[int]) -> None:
        end = (time.time(), time.monotonic(), list(counts))
        if which == 'start' and self.start is None:
            self.start = end
        elif which == 'stop' and self.start is not None and self.stop is None:
            self.stop = end
            self.closed.set()

    def follow_stdin(self, counts: list[int]) -> None:
        """Marks the ends as the lines ``start`` and ``stop`` arrive (a thread)."""
        for line in sys.stdin:
            self.mark(line.strip(), counts)
            if self.closed.is_set():
                return
        self.mark('stop', counts)                 # stdin closed: the window ends here
        self.closed.set()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0,
                    help='the window without --window stdin')
    ap.add_argument('--topics', default=','.join(STREAMS),
                    help='comma-separated, among: ' + ', '.join(STREAMS))
    ap.add_argument('--depth', type=int, default=100, help='each subscription\'s keep-last depth')
    ap.add_argument('--discovery-timeout', type=float, default=10.0)
    ap.add_argument('--settle', type=float, default=1.0,
                    help='seconds between discovery and the window, without --window stdin')
    ap.add_argument('--window', choices=('own', 'stdin'), default='own')
    args = ap.parse_args()
    topics = [t for t in args.topics.split(',') if t]
    unknown = [t for t in topics if t not in STREAMS]
    if unknown:
        ap.error(f'not a 1 kHz-class stream of the graph: {", ".join(unknown)}')

    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node('user_probe')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=args.depth,
                     reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
    counts = [0] * len(topics)
    first: list[float | None] = [None] * len(topics)

    def counter(i: int):
        def on_message(_msg) -> None:
            counts[i] += 1
            if first[i] is None:
                first[i] = time.monotonic()
        return on_message

    created = time.monotonic()
    subs = [node.create_subscription(message_class(STREAMS[t]), t, counter(i), qos)
            for i, t in enumerate(topics)]
    startup_s = created - STARTED
    discovered: list[float | None] = [None] * len(topics)
    window = Window()
    if args.window == 'stdin':
        threading.Thread(target=window.follow_stdin, args=(counts,), daemon=True).start()
    announced = False
    next_check = settle_until = created
    while rclpy.ok() and not window.closed.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)
        now = time.monotonic()
        if not announced and now >= next_check:           # ~100 graph queries a second
            next_check = now + 0.01
            for i, sub in enumerate(subs):
                if discovered[i] is None and sub.get_publisher_count():
                    discovered[i] = now - created
            if all(d is not None for d in discovered) \
                    or now - created >= args.discovery_timeout:
                announced = True
                if args.window == 'stdin':
                    print('discovered ' + json.dumps(dict(zip(topics, discovered))),
                          flush=True)
                else:
                    settle_until = now + args.settle
        if args.window == 'own' and announced:
            if window.start is None and now >= settle_until:
                window.mark('start', counts)
            elif window.start is not None and now >= window.start[1] + args.seconds:
                window.mark('stop', counts)

    result: dict = {'startup_s': startup_s, 'depth': args.depth,
                    'executor': 'rclpy.spin_once (SingleThreadedExecutor)',
                    'fastdds_profile': os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'),
                    'topics': {}}
    if window.start is not None and window.stop is not None:
        (t0, m0, c0), (t1, m1, c1) = window.start, window.stop
        result.update(window_from=t0, window_until=t1, window_s=m1 - m0)
    else:
        c0 = c1 = [0] * len(topics)
        m0 = m1 = 0.0
    for i, topic in enumerate(topics):
        received = c1[i] - c0[i]
        result['topics'][topic] = {
            'type': STREAMS[topic], 'discovery_s': discovered[i],
            'first_message_s': None if first[i] is None else first[i] - created,
            'received': received, 'rate_hz': received / (m1 - m0) if m1 > m0 else None}
    node.destroy_node()
    rclpy.try_shutdown()
    if args.window == 'own':
        print(f'user probe: {len(topics)} topics, depth {args.depth}, '
              f'started in {startup_s:.2f} s, window {result.get("window_s", 0):.1f} s')
        for topic, r in result['topics'].items():
            d = '-' if r['discovery_s'] is None else f'{r["discovery_s"]:.2f}'
            rate = '-' if r['rate_hz'] is None else f'{r["rate_hz"]:.0f}'
            print(f'  {topic:24s} discovered {d:>5s} s  {rate:>6s} msg/s')
    print(json.dumps(result), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
