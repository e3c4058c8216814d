#!/usr/bin/env python3
"""Instructions per 1 kHz cycle of the loop's own Python work, counted by callgrind.

    .venv/bin/python benchmarks/bench_cycle_instructions.py [--cycles 1000] [--json FILE]

Timings on this shared VM move 1.5-3x from one hour to the next; instruction
counts do not (valgrind's callgrind counts them whatever else the machine is
doing, the same total for the same binary and inputs). So a change to a hot
path is judged here, and its effect on the loop in ``bench_teleop_loop.py``.
Each workload runs in its own interpreter under ``valgrind --tool=callgrind``
twice, with a warm-up and then ``WARM`` and ``WARM + --cycles`` cycles; the
difference of the two totals over ``--cycles`` is the cost of one cycle, with
the interpreter's start-up and the imports taken out:

- ``controller``: ``TeleopController.step`` in position mode with bilateral
  PD feedback and gravity feed-forward, the master's pose and an ideal slave
  fed in as the node feeds them (``update_master``, ``update_slave``), the hand
  on a 20 mm circle at 0.1 m/s: the controller node's arithmetic per pose;
- ``master``: master_device's cycle, the device world (``DeviceWorld``: the
  simulated device and hand) brought on by 1 ms and read by the driver, then
  the twist, joint state and amplifier commands for a force of 0.6 N
  (``MasterDevice._sample`` and ``_finish``), without the DDS publishes;
- ``master_status``: one of master_device's 10 Hz status messages, built and
  published (no subscriber): work its 1 kHz thread does between two cycles;
- ``fk`` (the peer): one ``SerialChain.fk_fast`` of the PUMA, the FK the
  README's kinematics table times (2.9 us there): a scale for the others.

It also times each natively (median of five batches), which moves with the
machine, for a sense of the instructions' worth here. Needs valgrind (Debian's
package). Not a test: it prints figures (and ``--json``).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WARM = 200            # cycles counted in both runs (their difference is --cycles)
WORKLOADS = ('controller', 'master', 'master_status', 'fk')


def _controller():
    import math

    import numpy as np

    from robo_teleop.config.robot import load_chain
    from robo_teleop.core.teleop.teleop_controller import TeleopConfig, TeleopController
    ctl = TeleopController(load_chain('puma560'), TeleopConfig(feedback='bilateral_pd'))
    ctl.update_slave(np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0]), np.zeros(6))
    T = np.eye(4)
    state = {'t': 0.0}

    def cycle():
        t = state['t'] = state['t'] + 0.001
        T[:3, 3] = 0.02 * (math.cos(5.0 * t) - 1.0), 0.02 * math.sin(5.0 * t), 0.0
        ctl.update_master(T.copy(), None, t, stamp=t)
        result = ctl.step(t, 0.001)
        ctl.update_slave(result.q, result.qd)
    return cycle, lambda: None


def _master():
    import numpy as np
    import rclpy

    from robo_teleop.nodes import master_device
    rclpy.init()
    node = _master.node = master_device.MasterDevice()
    node.world.start_session()                 # the scripted operator starts at once
    node._force_cmd = np.array([0.4, -0.3, 0.3])
    node._watchdog = master_device.WATCHDOG_OK
    state = {'k': 0}

    def cycle():
        # One device cycle as _on_timer runs it with every message published (divisors 1),
        # less the publishes themselves.
        k = state['k'] = state['k'] + 1
        node._sample(0.001)
        node._pose_enc.encode_transform(k, node.driver.handle_pose(node._q))
        v = node._finish()
        node._twist_enc.encode(k, v[:3], v[3:])
        node._joint_enc.encode(k, node._q, node._qd, node._effort)

    def close():
        node.destroy_node()
        rclpy.try_shutdown()
    return cycle, close


def _master_status():
    cycle, close = _master()
    for _ in range(50):
        cycle()
    node = _master.node
    return node._publish_status, close


def _fk():
    import numpy as np

    from robo_teleop.config.robot import load_chain
    chain = load_chain('puma560')
    q = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    return (lambda: chain.fk_fast(q)), lambda: None


def worker(name: str, cycles: int, *, timed: bool) -> None:
    cycle, close = {'controller': _controller, 'master': _master,
                    'master_status': _master_status, 'fk': _fk}[name]()
    try:
        for _ in range(WARM):
            cycle()
        if not timed:
            for _ in range(cycles):
                cycle()
            return
        batches = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(cycles):
                cycle()
            batches.append((time.perf_counter() - start) / cycles)
        print(json.dumps({'us_per_cycle': 1e6 * sorted(batches)[2]}))
    finally:
        close()


def _count(name: str, cycles: int, env: dict) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        # --trace-children: the venv's interpreter re-executes itself once (the ROS
        # wheels' bootstrapper); the count is the last process's, the one that works.
        cmd = ['valgrind', '--tool=callgrind', '--trace-children=yes',
               f'--callgrind-out-file={tmp}/callgrind.%p', sys.executable, __file__,
               '--worker', name, '--cycles', str(cycles)]
        out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                             timeout=1800)
    totals = re.findall(r'Collected : (\d+)', out.stderr)
    if out.returncode != 0 or not totals:
        raise RuntimeError(f'{name} under callgrind failed ({out.returncode}):\n'
                           f'{out.stderr[-2000:]}')
    return int(totals[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cycles', type=int, default=1000)
    ap.add_argument('--only', choices=WORKLOADS, action='append')
    ap.add_argument('--json', type=Path, default=None)
    ap.add_argument('--worker', choices=WORKLOADS, help=argparse.SUPPRESS)
    ap.add_argument('--timed', action='store_true', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.worker, args.cycles, timed=args.timed)
        return 0
    if args.cycles < 10:
        ap.error(f'--cycles must be at least 10, got {args.cycles}')
    if shutil.which('valgrind') is None:
        print('valgrind is not installed (Debian: apt-get install valgrind)', file=sys.stderr)
        return 2
    # A fixed hash seed: string hashing otherwise changes the interpreter's dict layouts,
    # and with them the instructions, from one run to the next.
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONHASHSEED': '0',
           'OPENBLAS_NUM_THREADS': '1',
           'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '143')}
    results = {}
    for name in args.only or WORKLOADS:
        warm = _count(name, 0, env)
        full = _count(name, args.cycles, env)
        timed = subprocess.run([sys.executable, __file__, '--worker', name, '--cycles',
                                str(args.cycles), '--timed'], cwd=ROOT, env=env,
                               capture_output=True, text=True, timeout=600, check=True)
        us = json.loads(timed.stdout.strip().splitlines()[-1])['us_per_cycle']
        results[name] = {'instructions_per_cycle': (full - warm) // args.cycles,
                         'us_per_cycle': us}
    fk = results.get('fk', {}).get('instructions_per_cycle')
    print(f'instructions per cycle, callgrind, {args.cycles} cycles each')
    print(f'{"workload":12s} {"instructions":>13s} {"in FKs":>7s} {"us here":>8s}')
    for name, r in results.items():
        ratio = f'{r["instructions_per_cycle"] / fk:7.1f}' if fk else '      -'
        print(f'{name:12s} {r["instructions_per_cycle"]:13,d} {ratio} {r["us_per_cycle"]:8.1f}')
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
