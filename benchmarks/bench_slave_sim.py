#!/usr/bin/env python3
"""slave_sim benchmark: real-time factor and CPU share of the node at 1 kHz.

A script, not a test. In one run, side by side:

1. the floor: the same physics without ROS, in its own process: the URDF the
   node generates, PyBullet, the joint servo with gravity compensation and the
   wrist F/T reading, paced at the rate with absolute deadlines
   (robo_teleop.sim + robo_teleop.core, no rclpy);
2. the ``slave_sim`` node (its console script, default parameters but the
   rate), holding with no commands;
3. the node under a 1 kHz ``/slave/joint_command`` stream (the teleop load),
   sent by this script.

For each: real-time factor (simulated seconds per wall second over the
window, from the node's /teleop/status ``sim_time_s``), CPU share of the
process (psutil, percent of one core), the joint_states rate this script
receives, dropped physics steps and the longest tick. Also the free-running
physics + servo speed (how far above real time the floor could go).

The machine is shared: the load average is printed with the figures.

    .venv/bin/python benchmarks/bench_slave_sim.py [--seconds 8] [--rate 1000] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from robo_teleop.ros.runner import use_fastdds_profile  # noqa: E402

VENV_BIN = Path(sys.executable).parent
WARM_UP_S = 3.0
HOME_DEG = (0.0, -55.0, 50.0, 0.0, -75.0, 0.0)


# -- the floor: physics + servo without ROS -------------------------------------------

def peer_loop(seconds: float, rate: float) -> dict:
    """Run the node's physics work paced at ``rate`` for ``seconds``; then free-running."""
    import numpy as np

    from robo_teleop.config.paths import config_path
    from robo_teleop.config.robot import load_chain
    from robo_teleop.config.scene import load_scene
    from robo_teleop.core.kinematics.urdf import chain_to_urdf
    from robo_teleop.core.teleop.joint_servo import EncoderModel, JointServo
    from robo_teleop.nodes.slave_sim import (
        DEFAULT_DAMPING,
        DEFAULT_FRICTION,
        DEFAULT_KD,
        DEFAULT_KP,
    )
    from robo_teleop.sim.arm_sim import ArmSim

    chain = load_chain(config_path('robots/puma560.yaml'))
    dt = 1.0 / rate
    arm = ArmSim(chain_to_urdf(chain, name=chain.name), chain.joint_names, time_step=dt)
    arm.add_scene(load_scene(config_path('scenes/default.yaml')))
    arm.set_friction(DEFAULT_FRICTION, DEFAULT_DAMPING)
    home = np.radians(HOME_DEG)
    arm.reset(home)
    servo = JointServo(kp=DEFAULT_KP, kd=DEFAULT_KD, torque_limit=chain.effort_limit,
                       timeout_s=1e9)
    servo.hold(home)
    encoder = EncoderModel()

    def one_step():
        q = encoder.read(arm.q)
        arm.step(servo.torque(q, arm.qdot, arm.sim_time, arm.gravity_torques(q)))
        arm.read()
        arm.tool_wrench()

    # Paced like the node: a step per period on an absolute schedule.
    cpu0, wall0 = time.process_time(), time.monotonic()
    deadline = wall0
    steps = 0
    while True:
        deadline += dt
        pause = deadline - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        one_step()
        steps += 1
        if time.monotonic() - wall0 >= seconds:
            break
    wall = time.monotonic() - wall0
    cpu = time.process_time() - cpu0
    # Free-running: as fast as it goes.
    n_free = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        for _ in range(100):
            one_step()
        n_free += 100
    free = n_free / (time.monotonic() - t0)
    arm.close()
    return {'real_time_factor': steps * dt / wall, 'cpu_percent': 100.0 * cpu / wall,
            'free_steps_per_s': free}


def run_peer(seconds: float, rate: float) -> dict:
    proc = subprocess.run([sys.executable, __file__, '--peer-loop', str(seconds), str(rate)],
                          capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(proc.stdout.strip().splitlines()[-1])


# -- the node ---------------------------------------------------------------------------

class Observer:
    """This script's ROS side: status and joint_states in, optional 1 kHz commands out."""

    def __init__(self, rate: float) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from robo_teleop.ros.conversions import (
    make_joint_state,
)
        from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

        rclpy.init()
        self.node = rclpy.create_node('bench_slave_sim')
        self.status: list[tuple[float, dict]] = []
        self.states = 0
        self.commanding = False
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(DiagnosticArray, '/teleop/status', self._on_status,
                                      RELIABLE_QOS)
        self.node.create_subscription(JointState, '/slave/joint_states', self._on_state, deep)
        names = [f'joint_{i}' for i in range(1, 7)]
        self._command = make_joint_state(names, [math.radians(v) for v in HOME_DEG])
        self._pub = self.node.create_publisher(JointState, '/slave/joint_command', SENSOR_QOS)
        self.node.create_timer(1.0 / rate, self._send)
        self._executor = EventsExecutor()
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def _on_status(self, msg) -> None:
        for s in msg.status:
            if s.name == '/slave_sim':
                self.status.append((time.monotonic(), {kv.key: kv.value for kv in s.values}))

    def _on_state(self, msg) -> None:
        self.states += 1

    def _send(self) -> None:
        if self.commanding:
            # The drive follows fresh stamps from its command_owner only (set at its start).
            self._command.header.stamp = self.node.get_clock().now().to_msg()
            self._pub.publish(self._command)

    def latest(self) -> tuple[float, dict]:
        deadline = time.monotonic() + 5.0
        n = len(self.status)
        while len(self.status) == n and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.status[-1]

    def close(self) -> None:
        import rclpy
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def measure_node(observer: Observer, proc, seconds: float, *, commanding: bool) -> dict:
    import psutil
    observer.commanding = commanding
    time.sleep(1.0 if commanding else 0.0)
    ps = psutil.Process(proc.pid)
    t0, s0 = observer.latest()
    n0 = observer.states
    ps.cpu_percent()
    time.sleep(seconds)
    cpu = ps.cpu_percent()
    t1, s1 = observer.latest()
    n1 = observer.states
    wall = t1 - t0
    return {
        'real_time_factor': (float(s1['sim_time_s']) - float(s0['sim_time_s'])) / wall,
        'cpu_percent': cpu,
        'joint_states_hz': (n1 - n0) / wall,
        'dropped_steps': int(s1['dropped_steps']) - int(s0['dropped_steps']),
        'late_ticks': int(s1['late_ticks']) - int(s0['late_ticks']),
        'max_tick_ms': float(s1['max_tick_ms']),
        'commands': int(s1['commands']) - int(s0['commands']),
    }


def run_node(seconds: float, rate: float) -> dict[str, dict]:
    observer = Observer(rate)
    exe = VENV_BIN / 'slave_sim'
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'robo_teleop.nodes.slave_sim']
    proc = subprocess.Popen([*cmd, '--ros-args', '-p', f'rate_hz:={rate}',
                             '-p', 'command_owner:=bench_slave_sim'], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20.0
        while not observer.status and time.monotonic() < deadline:
            time.sleep(0.05)
        if not observer.status:
            raise RuntimeError('slave_sim published no status in 20 s')
        time.sleep(WARM_UP_S)
        return {'hold': measure_node(observer, proc, seconds, commanding=False),
                'commanded': measure_node(observer, proc, seconds, commanding=True)}
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=15)
        observer.close()


# -- report ---------------------------------------------------------------------------------

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=8.0, help='measurement window [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='physics rate [Hz]')
    parser.add_argument('--json', type=Path, help='also write the figures to this file')
    parser.add_argument('--peer-loop', nargs=2, type=float, metavar=('SECONDS', 'RATE'),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer_loop:
        print(json.dumps(peer_loop(*args.peer_loop)))
        return 0
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
    use_fastdds_profile()      # every participant on the nodes' profile (ros/runner.py)

    peer = run_peer(args.seconds, args.rate)
    node = run_node(args.seconds, args.rate)
    load = os.getloadavg()
    print(f'slave_sim at {args.rate:g} Hz, {args.seconds:g} s windows; {platform.machine()}, '
          f'{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} (shared machine)')
    print()
    rows = [('physics + servo, no ROS (floor)', peer, None),
            ('slave_sim node, holding', node['hold'], node['hold']),
            ('slave_sim node, 1 kHz commands', node['commanded'], node['commanded'])]
    print('| run | real-time factor | CPU (% of one core) | joint_states received '
          '| dropped steps | longest tick |')
    print('|---|---|---|---|---|---|')
    for label, r, n in rows:
        extra = (f"{n['joint_states_hz']:.0f} Hz | {n['dropped_steps']} | "
                 f"{n['max_tick_ms']:.1f} ms" if n else '- | - | -')
        print(f"| {label} | {r['real_time_factor']:.4f} | {r['cpu_percent']:.1f} % | {extra} |")
    print()
    free = peer['free_steps_per_s']
    print(f'free-running physics + servo: {free:,.0f} steps/s '
          f'({free / args.rate:.0f}x real time at {args.rate:g} Hz)')
    print(f"ROS share of the node's CPU (holding): "
          f"{node['hold']['cpu_percent'] - peer['cpu_percent']:.1f} % of one core")
    if args.json:
        args.json.write_text(json.dumps({'rate_hz': args.rate, 'seconds': args.seconds,
                                         'load_average': load, 'floor': peer, **node},
                                        indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
