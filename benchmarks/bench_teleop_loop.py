#!/usr/bin/env python3
"""The whole teleop loop at 1 kHz: rates, jitter, latency, tracking and CPU per node.

    .venv/bin/python benchmarks/bench_teleop_loop.py [--seconds 60]
                                                     [--nodes loop|graph|controller]
                                                     [--json FILE]

Starts master_device (scripted session, looped), bilateral_controller and
slave_sim -- plus kinematics and the recorder with ``--nodes graph`` -- each
its own process, as the launch script does, and records the loop's topics to
a temporary bag (the recorder always runs; with ``--nodes loop`` it records
only the loop's own topics). ``--nodes controller`` runs the controller
alone between a light 1 kHz stand-in for the master and an ideal slave (see
FEEDER): the controller's own figures when the machine has room. Figures
come from the bag (robo_teleop.report): the controller's own run-long cycle
rate, period and latency (its last /teleop/status), the command rate and
spacing as the recorder received them, master stamp -> command latency at
the recorder and at slave_sim, tracking error.
CPU per process comes from psutil. The nodes run with config/realtime.yaml's
scheduling (master_device, bilateral_controller and slave_sim SCHED_FIFO where
the OS grants it, their main threads SCHED_DEADLINE with its ``realtime_budget``,
ros.scheduling; each node's is printed), as the launch's ``--realtime on`` runs
them; ``--no-budget`` runs the main threads under SCHED_FIFO too,
``--no-realtime`` every node under the normal scheduler (the launch's default on
fewer than 4 cores).

The peer in the same run: a bare rclpy process with a 1 kHz timer and nothing
else (EventsExecutor, as every node) under the normal scheduler, whose period
statistics are what this machine allows any 1 kHz Python loop at that moment
without real-time priority. Before the nodes
start, a busy loop alone measures the machine's own stalls (a VM that
deschedules a process for tens of milliseconds now and then): the time it
lost in gaps over 2 ms and its longest gap, the floor under "no cycle over
5 ms" that no process here can beat. Two figures say how fast the machine is
at the moment: one FK (the interpreter's speed, against the README's) and a
JointState round trip between two fresh rclpy processes (a wake-up across
processes, against docs/design.md's "Set-up and environment" 0.22 ms): the loop's cost per cycle
follows the second more than the first.

The machine's room: the graph's CPU (its processes' sum, % of one core, out of
``100 * cores``) and the machine's idle and steal from /proc/stat over the same
window (% of all cores), the rest split into the graph, the peer and probe, and
everything else (this script, other users). A user beside the graph: once every
stream has a publisher, benchmarks/user_probe.py (a plain rclpy subscriber,
typed messages, best effort depth 100, ``rclpy.spin_once``, normal scheduler, the
user's environment without the graph's Fast DDS profile unless
``--probe-profile``) subscribes to every 1 kHz-class stream; per stream the bench
prints its discovery time and its receive rate over the window against what the
graph published over that window -- the bag's messages whose publish (source)
stamp falls inside, plus the samples the recorder counted missed (sequence gaps):
the publishers' output as one reader saw it, not what that reader happened to
keep. The issue's targets: >= 95 % of each stream, discovery within 3 s.
``--no-probe`` runs without it.
"""
from __future__ import annotations

import argparse
import atexit
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scheduling_probes import (  # noqa: E402
    RT_RUNTIME_PATH,
    rt_runtime_us,
    rt_throttled,
    set_rt_runtime_us,
)

from robo_teleop.config.paths import config_path  # noqa: E402
from robo_teleop.report import (  # noqa: E402
    RUN_LONG_NODES,
    compute_metrics,
    last_status,
    load_series,
)
from robo_teleop.ros.runner import use_fastdds_profile  # noqa: E402
from robo_teleop.ros.scheduling import steal_ms_since, steal_s_per_cpu  # noqa: E402

BIN = Path(sys.executable).parent
LONG_GAP_S = 0.005      # the teleop issue's longest cycle
LOOP_TOPICS = ['/master/pose', '/master/force_feedback', '/slave/joint_command',
               '/slave/joint_states', '/slave/ee_pose',
               '/teleop/status']   # 10 Hz: slave_sim's latency figures

PEER = r'''
import sys, time, rclpy, json
from rclpy.experimental import EventsExecutor
rclpy.init(); node = rclpy.create_node('bench_peer_timer'); stamps = []
node.create_timer(1.0 / float(sys.argv[2]), lambda: stamps.append(time.monotonic()))
ex = EventsExecutor(); ex.add_node(node)
settle = time.monotonic() + 2.0             # joined and discovered before the run
while time.monotonic() < settle:
    ex.spin_once(timeout_sec=0.05)
stamps.clear()
print('ready', flush=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
import numpy as np
p = np.diff(stamps) * 1e3
print(json.dumps({'rate_hz': 1e3 / p.mean(), 'period_p99_ms': float(np.percentile(p, 99)),
                  'period_max_ms': float(p.max()),
                  'periods_over_5ms': int((p > 5 * 1e3 / float(sys.argv[2])).sum())}))
'''

# The end of a stand-in process's script: serve its node until SIGINT.
SPIN_UNTIL_SIGINT = r'''
ex = EventsExecutor(); ex.add_node(node)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.05)
except KeyboardInterrupt:
    pass
'''

# The machine's cost of a wake-up across processes, before any node runs: a JointState
# round trip between two rclpy processes (EventsExecutor, CDR bytes, as the nodes), which
# The design (docs/design.md, "Set-up and environment") measured 0.22 ms median,
# 0.55 ms p99 when the project began.
ECHO = r'''
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from robo_teleop.ros.qos import SENSOR_QOS
rclpy.init(); node = rclpy.create_node('bench_echo')
pong = node.create_publisher(JointState, 'bench/pong', SENSOR_QOS)
node.create_subscription(JointState, 'bench/ping', pong.publish, SENSOR_QOS, raw=True)
''' + SPIN_UNTIL_SIGINT
PING = r'''
import json, sys, time, numpy as np, rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from robo_teleop.ros.cdr import (
    JointStateEncoder,
)
from robo_teleop.ros.qos import SENSOR_QOS
rclpy.init(); node = rclpy.create_node('bench_ping')
ping = node.create_publisher(JointState, 'bench/ping', SENSOR_QOS)
back = []
node.create_subscription(JointState, 'bench/pong', lambda raw: back.append(time.perf_counter()),
                         SENSOR_QOS, raw=True)
ex = EventsExecutor(); ex.add_node(node)
enc = JointStateEncoder([f'joint_{i}' for i in range(1, 7)])
q = np.zeros(6)
end = time.monotonic() + 10.0
while time.monotonic() < end and not (ping.get_subscription_count() and back):
    ping.publish(enc.encode(0, q, q, q))        # until the echo answers: discovered
    ex.spin_once(timeout_sec=0.05)
rtt = []
for _ in range(int(sys.argv[1])):
    back.clear(); sent = time.perf_counter()
    ping.publish(enc.encode(0, q, q, q))
    while not back and time.perf_counter() - sent < 0.1:
        ex.spin_once(timeout_sec=0.01)
    if back:
        rtt.append(back[0] - sent)
    time.sleep(0.005)
r = np.asarray(rtt) * 1e3
print(json.dumps({'samples': len(r), 'median_ms': float(np.median(r)) if len(r) else None,
                  'p99_ms': float(np.percentile(r, 99)) if len(r) else None}))
'''
DESIGN_ROUND_TRIP_MS = (0.22, 0.55)     # median, p99: docs/design.md, "Set-up and environment"


def machine_round_trip(env: dict, pings: int = 500) -> dict:
    """The JointState round trip between two fresh rclpy processes (see ECHO, PING)."""
    echo = subprocess.Popen([sys.executable, '-c', ECHO], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, '-c', PING, str(pings)], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=60).stdout
    finally:
        echo.send_signal(2)
        echo.wait(timeout=30)
    return json.loads(out.strip().splitlines()[-1])


# --nodes controller: the controller alone, between a light stand-in for the
# master (a 1 kHz circle of poses) and an ideal slave (its joint states are the
# last command, at once): what the controller itself holds when the machine has
# room, measured from the same bag the same way.
FEEDER = r'''
import math, sys, time, rclpy, numpy as np
from rclpy.experimental import EventsExecutor
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from robo_teleop.ros.cdr import (
    JointStateDecoder,
    JointStateEncoder,
    PoseStampedEncoder,
)
from robo_teleop.ros.qos import SENSOR_QOS
rclpy.init(); node = rclpy.create_node('bench_feeder')
names = [f'joint_{i}' for i in range(1, 7)]
q = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
pose_pub = node.create_publisher(PoseStamped, 'master/pose', SENSOR_QOS)
joint_pub = node.create_publisher(JointState, 'slave/joint_states', SENSOR_QOS)
pose_enc, joint_enc = PoseStampedEncoder('master_base'), JointStateEncoder(names)
dec = JointStateDecoder(names)
state = {'q': q}
def on_command(raw):
    state['q'] = dec.decode(raw)[1]
node.create_subscription(JointState, 'slave/joint_command', on_command, SENSOR_QOS, raw=True)
t0 = time.monotonic(); unit = np.array([1.0, 0.0, 0.0, 0.0])
def tick():
    t = time.monotonic() - t0
    w = 0.1 / 0.02                                   # 0.1 m/s on a 2 cm circle
    p = 0.02 * np.array([math.cos(w * t) - 1.0, math.sin(w * t), 0.0])
    now = node.get_clock().now().nanoseconds
    pose_pub.publish(pose_enc.encode(now, p, unit))
    joint_pub.publish(joint_enc.encode(now, state['q'], np.zeros(6), None))
node.create_timer(1.0 / float(sys.argv[1]), tick)
''' + SPIN_UNTIL_SIGINT


def machine_stalls(seconds: float = 3.0) -> dict[str, float]:
    """Gaps a busy loop alone sees: the machine's own stalls, before any node runs."""
    gaps, end = [], time.monotonic() + seconds
    last = time.monotonic()
    while last < end:
        now = time.monotonic()
        if now - last > 0.002:
            gaps.append(now - last)
        last = now
    return {'seconds': seconds, 'lost_percent': 100.0 * sum(gaps) / seconds,
            'gaps_over_5ms': sum(g > 0.005 for g in gaps),
            'max_gap_ms': 1e3 * max(gaps, default=0.0)}


class ThrottleCount:
    """The kernel's real-time throttles per CPU while it runs, sampled every
    ``period_s`` (:func:`scheduling_probes.rt_throttled`; a read costs
    ~0.5 ms, so 25 Hz is ~1 % of a core). A throttle lasts from the moment the CPU's
    real-time tasks used up their runtime to the end of that second, up to 50 ms
    at the default: consecutive throttled samples are one. ``counts`` is None where
    the kernel's debug file cannot be read."""

    def __init__(self, period_s: float = 0.04) -> None:
        self.period_s = period_s
        first = rt_throttled()
        self.counts = None if first is None else [0] * len(first)
        self._previous = first or []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)
        if self.counts is not None:
            self._thread.start()

    def _run(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            now = rt_throttled() or []
            for cpu, (was, is_) in enumerate(zip(self._previous, now)):
                self.counts[cpu] += is_ and not was
            self._previous = now

    def stop(self) -> list[int] | None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        return self.counts


README_FK_US = 2.9   # the README's kinematics figure, on the VM of its teleop table


def machine_speed() -> dict[str, float]:
    """How fast this machine runs our Python at the moment: one forward kinematics
    of the PUMA (best of 7 x 2000), against the README's figure. A VM that is
    3x slower today makes every node's cycle 3x longer, whatever the code."""
    import timeit

    import numpy as np

    from robo_teleop.config.robot import load_chain
    chain = load_chain(config_path('robots/puma560.yaml'))
    q = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    fk_us = min(timeit.repeat(lambda: chain.fk(q), number=2000, repeat=7)) / 2000 * 1e6
    return {'fk_us': fk_us, 'slower_than_readme': fk_us / README_FK_US}


def reset_statistics(client_node, nodes: list[str]) -> list[str]:
    """Call ``/<node>/reset_statistics`` on each: their run-long figures then cover the
    measured run only, not the start-up. The nodes that answered."""
    import rclpy
    from std_srvs.srv import Trigger
    clients = {n: client_node.create_client(Trigger, f'/{n}/reset_statistics') for n in nodes}
    futures = {n: c.call_async(Trigger.Request()) for n, c in clients.items()
               if c.wait_for_service(timeout_sec=5.0)}
    for future in futures.values():
        rclpy.spin_until_future_complete(client_node, future, timeout_sec=5.0)
    return [n for n, f in futures.items() if f.done() and f.result().success]


def free_port() -> int:
    """A TCP port nothing listens on now (for live_view's server)."""
    import socket
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def node_command(exe: str, *args: str, realtime: bool = True, budget: bool = True
                 ) -> list[str]:
    # Real-time is opt-in (config/realtime.yaml), as the launch's --realtime on adds it.
    rt = ('--params-file', 'config/realtime.yaml') if realtime else ()
    fifo = () if budget else ('-p', 'realtime_budget:=0.0')
    return [str(BIN / exe), '--ros-args', '--params-file', f'config/nodes/{exe}.yaml', *rt,
            *args, *fifo]


def throttle_off(restore: int | None) -> None:
    """The kernel's real-time throttle off until this process exits (restored then, on
    SIGINT and SIGTERM too): a machine-wide setting."""
    try:
        set_rt_runtime_us(-1)
    except OSError as exc:
        raise SystemExit(f'--no-rt-throttle: cannot set {RT_RUNTIME_PATH} ({exc}); '
                         'it needs root') from None
    if restore is not None and restore != -1:
        atexit.register(set_rt_runtime_us, restore)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))   # so that atexit runs


def machine_ticks() -> list[float] | None:
    """/proc/stat's first line, the whole machine since boot in clock ticks: user, nice,
    system, idle, iowait, irq, softirq, steal (guest time is inside user); None without."""
    try:
        with open('/proc/stat') as f:
            return [float(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None


def machine_shares(before: list[float] | None, after: list[float] | None) -> dict | None:
    """Between two :func:`machine_ticks`: the machine's idle (idle and iowait), steal (the
    VM's host ran something else on the vCPUs) and busy, each in % of all cores' time."""
    if not before or not after:
        return None
    d = [b - a for a, b in zip(before, after)]
    total = sum(d)
    if total <= 0:
        return None
    idle, steal = d[3] + d[4], d[7]
    return {'idle_percent': 100.0 * idle / total, 'steal_percent': 100.0 * steal / total,
            'busy_percent': 100.0 * (total - idle - steal) / total, 'ticks': total}


# The 1 kHz-class streams each kind of run publishes: the user probe's topics.
PROBE_TOPICS = {
    'graph': ('/master/pose', '/master/twist', '/master/joint_states',
              '/master/force_feedback', '/slave/joint_command', '/slave/joint_states',
              '/slave/wrench', '/slave/ee_pose'),
    'loop': ('/master/pose', '/master/twist', '/master/joint_states',
             '/master/force_feedback', '/slave/joint_command', '/slave/joint_states',
             '/slave/wrench'),                                  # no kinematics: no ee pose
    'controller': ('/master/pose', '/master/force_feedback', '/slave/joint_command',
                   '/slave/joint_states'),                      # the feeder and the controller
}
PROBE_SHARE_TARGET = 95.0       # % of each stream's published rate (issue 24)
PROBE_DISCOVERY_TARGET_S = 3.0


def wait_for_publishers(node, topics, timeout_s: float = 20.0) -> list[str]:
    """Wait until each topic has a publisher (the graph is up, as a user would find it);
    the topics still without one at the timeout."""
    end = time.monotonic() + timeout_s
    while True:
        missing = [t for t in topics if not node.count_publishers(t)]
        if not missing or time.monotonic() >= end:
            return missing
        time.sleep(0.1)


def published_in_window(bag: Path, series: dict, topics, since: float, until: float
                        ) -> dict[str, dict | None]:
    """What the graph published on each topic in [since, until] (s, system time), as the
    recorder saw it: the bag's messages whose publish time (the writer's source stamp)
    falls inside, plus the recorder's own count of the samples it missed there (gaps in
    the writer's sequence numbers, its ``missed.<topic>`` status, whose 10 Hz steps bound
    the window's ends to 0.1 s). None for a topic the bag does not record."""
    from mcap.reader import make_reader

    from robo_teleop.bag import bag_files, complete_records, has_footer
    lo, hi = int(since * 1e9), int(until * 1e9)
    counts = dict.fromkeys(topics, 0)
    recorded = set()
    for file in bag_files(bag):
        if has_footer(file):
            with open(file, 'rb') as f:
                reader = make_reader(f)
                if (summary := reader.get_summary()) is not None:
                    recorded.update(c.topic for c in summary.channels.values())
                for _, channel, message in reader.iter_messages(topics=list(topics)):
                    recorded.add(channel.topic)
                    if lo <= message.publish_time <= hi:
                        counts[channel.topic] += 1
        else:
            for _, channel, message in complete_records(file):
                recorded.add(channel.topic)
                if channel.topic in counts and lo <= message.publish_time <= hi:
                    counts[channel.topic] += 1
    history = series.get('_status_history', {}).get('recorder', [])

    def missed(topic: str, at: float) -> int:
        before = [v for t, v in history if t <= at]
        return int(float(before[-1].get(f'missed.{topic}', 0))) if before else 0

    seconds = until - since
    out: dict[str, dict | None] = {}
    for topic in topics:
        if topic not in recorded:
            out[topic] = None
            continue
        gaps = missed(topic, until) - missed(topic, since)
        out[topic] = {'in_bag': counts[topic], 'missed_by_recorder': gaps,
                      'rate_hz': (counts[topic] + gaps) / seconds if seconds > 0 else None}
    return out


def pose_stamp_gaps(series: dict, since: float, until: float) -> dict | None:
    """Gaps over 5 ms between the stamps of the master poses received in [since, until]
    (the bag's receive clock): where the master itself, not the controller, stood still."""
    pose = series.get('/master/pose')
    if not pose or not len(pose.get('stamp', ())):
        return None
    inside = (pose['t'] >= since) & (pose['t'] <= until)
    gaps = np.diff(np.sort(pose['stamp'][inside]))
    return {'over_5ms': int((gaps > LONG_GAP_S).sum()),
            'max_ms': float(gaps.max() * 1e3) if gaps.size else 0.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--nodes', choices=('loop', 'graph', 'controller'), default='graph')
    ap.add_argument('--aux-divisor', type=int, default=1,
                    help='publish the streams the loop does not read (master twist and joint '
                         'states, slave wrench, ee pose) every Nth cycle (1: DESIGN rates)')
    ap.add_argument('--rate-hz', type=float, default=1000.0,
                    help="every loop node's rate (master, controller, slave, the peer timer); "
                         'the targets are judged at 1000 only. On a VM N times slower than '
                         "the README's, 1000/N Hz loads each cycle as 1 kHz loads it there")
    ap.add_argument('--no-realtime', action='store_true',
                    help='every node under the normal scheduler (default: their params '
                         "config/realtime.yaml's realtime_priority, granted or not)")
    ap.add_argument('--no-budget', action='store_true',
                    help="every node's main thread under SCHED_FIFO like its other threads "
                         "(default: config/realtime.yaml's realtime_budget, SCHED_DEADLINE)")
    ap.add_argument('--no-rt-throttle', action='store_true',
                    help='root: the kernel\'s real-time throttle off for the run '
                         '(kernel.sched_rt_runtime_us -1, restored after): real-time tasks '
                         'that used 950 ms of a CPU in a second are otherwise stopped there '
                         'for the rest of it')
    ap.add_argument('--no-probe', action='store_true',
                    help='no user probe (benchmarks/user_probe.py: a plain rclpy subscriber '
                         'on every 1 kHz-class stream, started once the graph is up)')
    ap.add_argument('--probe-profile', action='store_true',
                    help="the user probe with the graph's Fast DDS profile "
                         "(config/fastdds_profile.xml); default: the user's own environment")
    ap.add_argument('--live', action='store_true',
                    help='run live_view beside the graph with a viewer (benchmarks/'
                         'live_client.py), as a user watching in Foxglove')
    ap.add_argument('--live-channels', default='layout',
                    help="what the viewer subscribes to: the shipped layout's panels "
                         "(config/foxglove_layout.json, 'layout'), every channel ('all') "
                         'or the topics named, separated by commas')
    ap.add_argument('--live-never-read', action='store_true',
                    help='the viewer stops reading once subscribed (a stalled client)')
    ap.add_argument('--json', type=Path, default=None)
    ap.add_argument('--keep-bag', type=Path, default=None, metavar='DIR',
                    help='record into DIR (a new folder) and keep it; default: a temporary one')
    args = ap.parse_args()
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '142')}
    user_env = dict(env)           # the probe's: what a user's shell has, no graph profile
    use_fastdds_profile(env)       # the peer, the feeder and this process as the nodes
    stalls = machine_stalls()
    speed = machine_speed()
    speed['round_trip'] = machine_round_trip(env)
    rt_runtime = rt_runtime_us()
    if args.no_rt_throttle:
        throttle_off(rt_runtime)
    work = Path(tempfile.mkdtemp(prefix='bench_teleop_'))
    bag = args.keep_bag or work / 'bag'
    topics = ['all'] if args.nodes == 'graph' else LOOP_TOPICS
    node = functools.partial(node_command, realtime=not args.no_realtime,
                             budget=not args.no_budget)
    commands = {'recorder': node('recorder', '-p', f'output:={bag}', '-p',
                                 f'topics:=[{",".join(topics)}]')}
    rate = ('-p', f'rate_hz:={args.rate_hz}')
    if args.nodes == 'controller':
        commands['bilateral_controller'] = node('bilateral_controller', *rate)
        commands['feeder'] = [sys.executable, '-c', FEEDER, str(args.rate_hz)]
    else:
        n = args.aux_divisor
        commands['slave_sim'] = node('slave_sim', '-p', 'scene:=scenes/empty.yaml',
                                     '-p', f'wrench_divisor:={n}', *rate)
        commands['bilateral_controller'] = node('bilateral_controller', *rate)
        if args.nodes == 'graph':
            commands['kinematics'] = node('kinematics', '-p', f'ee_pose_divisor:={n}')
        commands['master_device'] = node('master_device', '-p', 'loop_session:=true',
                                         '-p', f'aux_divisor:={n}', *rate)
    live_port = None
    if args.live:
        live_port = free_port()
        commands['live_view'] = node('live_view', '-p', f'port:={live_port}')
    procs = {}
    for name, cmd in commands.items():
        procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL)
        time.sleep(0.3)
    # Every participant joins before the run and leaves after it: one joining or
    # leaving the domain now and then stalls a node for ~0.33 s (measured, README).
    os.environ.update(env)
    import rclpy
    rclpy.init()
    client_node = rclpy.create_node('bench_teleop_loop')
    probe = probe_handle = None
    probe_topics = PROBE_TOPICS[args.nodes]
    if not args.no_probe:
        # A user starts their node once the graph is up (every stream has a publisher),
        # before the run: its joining the domain is not inside the measured window.
        not_up = wait_for_publishers(client_node, probe_topics)
        probe_started = time.monotonic()
        probe = subprocess.Popen(
            [sys.executable, str(ROOT / 'benchmarks' / 'user_probe.py'), '--window', 'stdin',
             '--topics', ','.join(probe_topics)],
            cwd=ROOT, env=env if args.probe_profile else user_env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        line = probe.stdout.readline()
        if not line.startswith('discovered '):
            raise SystemExit('the user probe did not start')
        probe_wait_s = time.monotonic() - probe_started
        probe_handle = psutil.Process(probe.pid)
    viewer = None
    if live_port is not None:
        viewer = subprocess.Popen([sys.executable, str(ROOT / 'benchmarks' / 'live_client.py'),
                                   str(live_port), '--channels', args.live_channels,
                                   *(['--never-read'] if args.live_never_read else [])],
                                  cwd=ROOT, env=user_env,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if viewer.stdout.readline().strip() != 'connected':
            raise SystemExit('the live viewer did not connect')
    peer = subprocess.Popen([sys.executable, '-c', PEER, str(args.seconds), str(args.rate_hz)],
                            cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True)
    time.sleep(4.0)                                   # discovery and settling
    if peer.stdout.readline().strip() != 'ready':
        raise SystemExit('the bare-timer peer did not start')
    reset = reset_statistics(client_node, [n for n in RUN_LONG_NODES if n in procs])
    measured_from = time.time()     # the bag's receive clock: the recorder's system time
    handles = {n: psutil.Process(p.pid) for n, p in procs.items()}
    handles['peer_timer'] = psutil.Process(peer.pid)
    for h in [*handles.values(), probe_handle]:
        if h is not None:
            h.cpu_percent(None)
    if probe is not None:
        try:
            probe.stdin.write('start\n')
            probe.stdin.flush()
        except BrokenPipeError:
            pass                                      # it died: no result below
    ticks_from = machine_ticks()
    steal_from = steal_s_per_cpu()
    throttles = ThrottleCount()
    time.sleep(args.seconds)
    cpu = {n: h.cpu_percent(None) for n, h in handles.items()}
    probe_cpu = probe_handle.cpu_percent(None) if probe_handle is not None else None
    machine = machine_shares(ticks_from, machine_ticks())
    steal_ms = steal_ms_since(steal_from)
    throttle_counts = throttles.stop()
    measured_until = time.time()
    peer_stats = json.loads(peer.communicate(timeout=30)[0].strip().splitlines()[-1])
    probe_out = None
    if probe is not None:
        lines = probe.communicate('stop\n', timeout=30)[0].strip().splitlines()
        probe_out = json.loads(lines[-1]) if lines and lines[-1].startswith('{') else None
        if probe_out is None:
            print(f'the user probe gave no result (exit {probe.returncode})', file=sys.stderr)
    viewer_line = None
    if viewer is not None:
        viewer_line = viewer.communicate('stop\n', timeout=30)[0].strip().splitlines()[-1]
    client_node.destroy_node()
    rclpy.try_shutdown()
    for name in reversed(list(procs)):               # the recorder last: a complete bag
        procs[name].send_signal(2)
        procs[name].wait(timeout=30)
    series = load_series(bag)
    probe_result = None
    if probe_out is not None:
        since = probe_out.get('window_from', measured_from)
        until = probe_out.get('window_until', measured_until)
        published = published_in_window(bag, series, probe_topics, since, until)
        streams = {}
        for topic, got in probe_out['topics'].items():
            sent = published.get(topic)
            sent_hz = sent['rate_hz'] if sent else None
            share = (100.0 * got['rate_hz'] / sent_hz
                     if sent_hz and got['rate_hz'] is not None else None)
            disc = got['discovery_s']
            streams[topic] = {
                'discovery_s': disc, 'first_message_s': got['first_message_s'],
                'received': got['received'], 'received_hz': got['rate_hz'],
                'published': sent, 'published_hz': sent_hz, 'received_percent': share,
                # None: not judged, the bag does not record the topic (--nodes loop)
                'ok': None if sent is None else (
                    share is not None and share >= PROBE_SHARE_TARGET
                    and disc is not None and disc <= PROBE_DISCOVERY_TARGET_S)}
        probe_result = {
            'streams': streams, 'cpu_percent': probe_cpu,
            'startup_s': probe_out['startup_s'], 'depth': probe_out['depth'],
            'executor': probe_out['executor'], 'fastdds_profile': probe_out['fastdds_profile'],
            'window_s': probe_out.get('window_s'), 'started_until_discovered_s': probe_wait_s,
            'topics_without_publisher_at_start': not_up,
            'published_from': 'the bag: messages whose publish (source) stamp falls in the '
                              "probe's window, plus the recorder's missed samples there",
            'targets': {'received_percent_min': PROBE_SHARE_TARGET,
                        'discovery_s_max': PROBE_DISCOVERY_TARGET_S}}
    shutil.rmtree(work)
    scheduling = {n: s.get('scheduling', '?') for n, s in last_status(series).items()
                  if n in procs}
    if args.keep_bag:
        print(f'bag kept in {bag}; run from {measured_from:.3f} to {measured_until:.3f} '
              '(receive clock)')
    metrics = compute_metrics(series, since=measured_from, until=measured_until)
    master_gaps = pose_stamp_gaps(series, measured_from, measured_until)
    if args.nodes == 'controller':
        # The stand-in slave is not a servo: tool tracking is not a figure of this run.
        for key in ('tracking_rms_mm', 'tracking_max_mm'):
            metrics.pop(key, None)
        (metrics.get('targets') or {}).pop('tracking_rms_mm', None)
    # What decides whether 1 kHz fits: CPU time per cycle, summed over the loop's processes.
    loop_hz = metrics.get('controller_rate_hz')
    cycle_us = {n: c * 1e4 / loop_hz for n, c in cpu.items()
                if n not in ('peer_timer', 'feeder')} if loop_hz else {}
    graph_cpu = sum(c for n, c in cpu.items() if n in procs)
    result = {
        'seconds': args.seconds, 'nodes': args.nodes, 'aux_divisor': args.aux_divisor,
        'rate_hz': args.rate_hz, 'cpu_us_per_cycle': cycle_us,
        'statistics_restarted': reset, 'scheduling': scheduling,
        'cpu_percent': cpu,
        'cpu_total_percent': sum(cpu.values()), 'cores': psutil.cpu_count(),
        # The graph: the processes this bench started for it (not the peer, not the probe).
        'graph_cpu_percent': graph_cpu,
        'graph_cpu_share_percent': graph_cpu / psutil.cpu_count(),
        'machine_cpu': machine,
        'user_probe': probe_result,
        'live_view': {'cpu_percent': cpu.get('live_view'), 'viewer': viewer_line,
                      'channels': args.live_channels,
                      'never_read': args.live_never_read}
        if args.live else None,
        'loop': {k: metrics.get(k) for k in (
            'loop_rate_hz', 'loop_period_p50_ms', 'loop_period_p99_ms', 'loop_period_max_ms',
            'controller_rate_hz', 'controller_period_p50_ms', 'controller_period_p99_ms',
            'controller_period_max_ms', 'controller_periods_over_5ms',
            'controller_latency_p50_ms', 'controller_latency_p99_ms',
            'latency_p50_ms', 'latency_p99_ms', 'slave_command_latency_p50_ms',
            'slave_command_latency_p99_ms', 'slave_state_latency_p50_ms',
            'slave_state_latency_p99_ms', 'tracking_rms_mm', 'tracking_max_mm')},
        'rates_hz': metrics.get('rates_hz'),
        'master_pose_stamp_gaps': master_gaps,
        'peer_bare_1khz_timer': peer_stats,
        'machine_stalls_busy_loop_alone': stalls,
        'machine_speed': speed,
        'steal_ms_per_cpu': steal_ms,
        'rt_runtime_us': -1 if args.no_rt_throttle else rt_runtime,
        'rt_throttles_per_cpu': throttle_counts,
        'targets': metrics.get('targets'),
    }
    if args.live:
        print(f'\nlive_view beside the graph: {cpu.get("live_view", 0.0):.1f} % of a core; '
              f'{viewer_line}')
    print(f'\nteleop loop, {args.nodes}, aux divisor {args.aux_divisor}, {args.seconds:.0f} s, '
          f'{psutil.cpu_count()} cores, load {os.getloadavg()[0]:.2f}')
    print(f'{"figure":28s} {"ours":>10s} {"bare timer":>11s} {"target":>8s}')
    rows = [('rate [Hz], own clock', 'controller_rate_hz', 'rate_hz', '>= 950'),
            ('period p99 [ms], own clock', 'controller_period_p99_ms', 'period_p99_ms', ''),
            ('period max [ms], own clock', 'controller_period_max_ms', 'period_max_ms', '<= 5'),
            ('cycles over 5 ms, own clock', 'controller_periods_over_5ms', 'periods_over_5ms',
             '0'),
            ('rate [Hz], recorder', 'loop_rate_hz', None, ''),
            ('period p99 [ms], recorder', 'loop_period_p99_ms', None, ''),
            ('period max [ms], recorder', 'loop_period_max_ms', None, ''),
            ('latency p50 [ms], sent', 'controller_latency_p50_ms', None, '<= 1'),
            ('latency p99 [ms], sent', 'controller_latency_p99_ms', None, '<= 2.5'),
            ('latency p50 [ms], recorder', 'latency_p50_ms', None, ''),
            ('latency p99 [ms], recorder', 'latency_p99_ms', None, ''),
            ('latency p50 [ms], slave_sim', 'slave_command_latency_p50_ms', None, '<= 1'),
            ('latency p99 [ms], slave_sim', 'slave_command_latency_p99_ms', None, '<= 2.5'),
            ('-> joint state p50 [ms]', 'slave_state_latency_p50_ms', None, ''),
            ('-> joint state p99 [ms]', 'slave_state_latency_p99_ms', None, ''),
            ('tracking RMS [mm]', 'tracking_rms_mm', None, '<= 2')]
    for label, ours, peer_key, target in rows:
        value = result['loop'].get(ours)
        peer_value = peer_stats.get(peer_key) if peer_key else None
        ours_s = '-' if value is None else f'{value:.3f}'
        peer_s = '' if peer_value is None else f'{peer_value:.3f}'
        print(f'{label:28s} {ours_s:>10s} {peer_s:>11s} {target:>8s}')
    print(f'own clock: the controller\'s cycles, '
          f'{"over the run" if "bilateral_controller" in reset else "over its whole life"}, '
          'the bare timer\'s over the run; recorder: the spacing of the commands it received '
          'during the run')
    print('latency: master stamp -> command sent by the controller, received by the recorder, '
          'by slave_sim, and -> the publication of the first slave joint state computed with it')
    if master_gaps:
        print(f'master_device\'s poses (their stamps, as the recorder received them): '
              f'{master_gaps["over_5ms"]} gaps over 5 ms, longest {master_gaps["max_ms"]:.1f} ms: '
              'the controller cycles once per pose, so its cycles over 5 ms beyond these '
              'stood still on its side (the pose\'s delivery, or the controller)')
    print(f'machine alone (busy loop, {stalls["seconds"]:.0f} s before the nodes): '
          f'{stalls["lost_percent"]:.1f} % of wall time lost in stalls over 2 ms, '
          f'{stalls["gaps_over_5ms"]} over 5 ms, longest {stalls["max_gap_ms"]:.0f} ms')
    print(f'machine speed: one FK {speed["fk_us"]:.1f} us, {speed["slower_than_readme"]:.1f}x '
          f"the README's {README_FK_US} us")
    print(f'machine during the run: the VM\'s host took {sum(steal_ms):.0f} ms of CPU from it '
          f'(steal, /proc/stat, 10 ms ticks: ' + ', '.join(f'cpu{i} {v:.0f}'
                                                        for i, v in enumerate(steal_ms))
          + '): a vCPU it takes stands still, with whatever runs or waits on it')
    if (rt := speed['round_trip'])['samples']:
        print(f'machine wake-ups: JointState round trip between two processes, before the '
              f'nodes, median {rt["median_ms"]:.2f} ms, p99 {rt["p99_ms"]:.2f} ms '
              f'({rt["samples"]} pings; the design: {DESIGN_ROUND_TRIP_MS[0]} / '
              f'{DESIGN_ROUND_TRIP_MS[1]} ms)')
    if args.no_rt_throttle:
        throttle = f'off for the run ({rt_runtime} before and after)'
    elif rt_runtime in (None, -1):
        throttle = str(rt_runtime)
    else:
        throttle = f'{rt_runtime} us of each second per CPU (--no-rt-throttle: off)'
    print(f'kernel real-time throttle (kernel.sched_rt_runtime_us): {throttle}')
    if throttle_counts is None:
        print('throttles during the run: not seen (the kernel\'s scheduler debug file needs '
              'root and debugfs: mount -t debugfs none /sys/kernel/debug)')
    else:
        print(f'throttles during the run: {sum(throttle_counts)} (' + ', '.join(
            f'cpu{i} {n}' for i, n in enumerate(throttle_counts))
            + f'; sampled at {1.0 / throttles.period_s:.0f} Hz): '
            'each stops every real-time task on that CPU for the rest of its second, '
            'up to 50 ms')
    print('scheduling (last status): ' + ', '.join(f'{n} {v}' for n, v in scheduling.items())
          + '; the bare timer: other')
    print('CPU % of one core: ' + ', '.join(f'{n} {c:.0f}' for n, c in cpu.items()))
    print(f'CPU total {result["cpu_total_percent"]:.0f} % of {100 * psutil.cpu_count()} %')
    cores = psutil.cpu_count()
    print(f'graph CPU ({", ".join(procs)}): {graph_cpu:.0f} % of one core, '
          f'{graph_cpu / cores:.1f} % of the machine\'s {100 * cores} %')
    if machine:
        ours = (sum(cpu.values()) + (probe_cpu or 0.0)) / cores
        print(f'machine over the run (/proc/stat, % of all cores): idle '
              f'{machine["idle_percent"]:.1f} ({machine["idle_percent"] * cores:.0f} % of one '
              f'core left), steal '
              f'{machine["steal_percent"]:.1f}, busy {machine["busy_percent"]:.1f}: the graph '
              f'{graph_cpu / cores:.1f}, peer and probe '
              f'{ours - graph_cpu / cores:.1f}, everything else (this script, other users) '
              f'{machine["busy_percent"] - ours:.1f}')
    if cycle_us:
        print(f'CPU per loop cycle [us] at {result["loop"]["controller_rate_hz"]:.0f} Hz: '
              + ', '.join(f'{n} {us:.0f}' for n, us in cycle_us.items())
              + f', loop {sum(cycle_us.values()):.0f} (1 kHz on 2 cores: at most 2000)')
    judged = args.rate_hz == 1000.0
    if not judged:
        print(f'targets not judged: they are for 1 kHz, this run is {args.rate_hz:g} Hz')
    for key, check in (metrics.get('targets') or {}).items() if judged else ():
        print(f'  {"PASS" if check["ok"] else "FAIL"} {key}: {check["value"]:.3f} '
              f'(bound {check["bound"]})')
    if probe_result:
        pr = probe_result
        print(f'\nuser probe (benchmarks/user_probe.py: typed messages, best effort depth '
              f'{pr["depth"]}, {pr["executor"]}, normal scheduler; Fast DDS profile '
              f'{pr["fastdds_profile"] or "none"}): started once the graph was up, '
              f'{pr["startup_s"]:.2f} s to its subscriptions, CPU {probe_cpu:.0f} % of one core')
        print(f'{"stream":24s} {"discovery [s]":>13s} {"received [Hz]":>13s} '
              f'{"published [Hz]":>14s} {"received [%]":>12s}')
        def f(v, spec):
            return '-' if v is None else format(v, spec)
        for topic, st in pr['streams'].items():
            print(f'{topic:24s} {f(st["discovery_s"], ".2f"):>13s} '
                  f'{f(st["received_hz"], ".1f"):>13s} {f(st["published_hz"], ".1f"):>14s} '
                  f'{f(st["received_percent"], ".1f"):>12s}')
        print('discovery: from the probe\'s subscription to its first matched publisher; '
              'published: the recorder\'s bag, messages whose publish (source) stamp falls in '
              'the probe\'s window, plus the samples the recorder counted missed there')
        for topic, st in pr['streams'].items():
            if st['ok'] is None:
                print(f'  not judged: user probe {topic}: not recorded in this run, its '
                      f'published rate unknown; discovery {f(st["discovery_s"], ".2f")} s')
                continue
            print(f'  {"PASS" if st["ok"] else "FAIL"} user probe {topic}: '
                  f'{f(st["received_percent"], ".1f")} % of published (bound >= '
                  f'{PROBE_SHARE_TARGET:g}), discovery {f(st["discovery_s"], ".2f")} s '
                  f'(bound <= {PROBE_DISCOVERY_TARGET_S:g})')
    print(json.dumps(result, indent=2, default=float))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=float) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
