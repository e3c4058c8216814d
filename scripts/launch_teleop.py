#!/usr/bin/env python3
"""Start the robo_teleop graph: each node its own process (ROS 2 launch stands in).

    .venv/bin/python scripts/launch_teleop.py                      # default session
    .venv/bin/python scripts/launch_teleop.py --duration 30 --out runs/demo
    .venv/bin/python scripts/launch_teleop.py --nodes slave_sim,kinematics

Every node gets ``--ros-args --params-file config/nodes/<node>.yaml``; its output
is printed with the node's name in front. Ctrl-C or SIGTERM stops all nodes in
reverse start order (the recorder, started first, stops last) and waits for
them. A node that dies on its own is named and the run exits non-zero.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARAMS_DIR = ROOT / 'config' / 'nodes'
# Start order; shutdown is the reverse, so the recorder sees everything.
NODES = ('recorder', 'slave_sim', 'kinematics', 'trajectory_generator',
         'bilateral_controller', 'master_device')
STOP_TIMEOUT_S = 10.0
PR_SET_PDEATHSIG = 1


class LaunchError(Exception):
    """Bad options: said before anything starts."""


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--nodes', default=','.join(NODES),
                   help=f'comma-separated nodes to start (default: all: {",".join(NODES)})')
    p.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                   help='stop by itself after this long (exit 0 if all went well)')
    p.add_argument('--out', type=Path, default=None, metavar='DIR',
                   help='record to DIR/bag/ and write the report to DIR/report/')
    p.add_argument('--params', action='append', default=[], metavar='NODE=FILE',
                   help='use FILE instead of config/nodes/NODE.yaml (repeatable)')
    return p.parse_args(argv)


def plan(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """Check every option and return (node, command) in start order; raise LaunchError."""
    wanted = [n.strip() for n in args.nodes.split(',') if n.strip()]
    unknown = [n for n in wanted if n not in NODES]
    if unknown:
        raise LaunchError(f'unknown node(s) {", ".join(unknown)}; known: {", ".join(NODES)}')
    if not wanted:
        raise LaunchError('--nodes names no node')
    params = {n: PARAMS_DIR / f'{n}.yaml' for n in wanted}
    for item in args.params:
        node, sep, file = item.partition('=')
        if not sep or node not in NODES:
            raise LaunchError(f'--params {item!r}: expected NODE=FILE with NODE one of '
                              f'{", ".join(NODES)}')
        params[node] = Path(file)
    for node in wanted:
        if not params[node].is_file():
            raise LaunchError(f'params file for {node} not found: {params[node]}')
    if args.duration is not None and not args.duration > 0:
        raise LaunchError(f'--duration must be > 0 seconds, got {args.duration}')
    extra: dict[str, list[str]] = {n: [] for n in wanted}
    if args.out is not None:
        prepare_out(args.out)
        if 'recorder' in extra:
            extra['recorder'] = ['-p', f'output:={(args.out / "bag").resolve()}']
    commands = []
    for node in (n for n in NODES if n in wanted):
        commands.append((node, [*executable(node), '--ros-args',
                                '--params-file', str(params[node]), *extra[node]]))
    return commands


def prepare_out(out: Path) -> None:
    try:
        (out / 'report').mkdir(parents=True, exist_ok=True)
        probe = out / '.write-test'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        raise LaunchError(f'--out folder {out} is not writable: {exc.strerror}') from None


def executable(node: str) -> list[str]:
    """The node's console script next to this Python, or the module as a fallback."""
    exe = Path(sys.executable).parent / node
    return [str(exe)] if exe.exists() else [sys.executable, '-m', f'robo_teleop.nodes.{node}']


def _die_with_parent() -> None:
    # A child must not outlive a launcher that was killed with SIGKILL.
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Graph:
    """The running node processes and their prefixed output."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen] = {}
        self._pumps: list[threading.Thread] = []
        self.stopping = False

    def start(self, node: str, cmd: list[str], env: dict[str, str]) -> None:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=env, cwd=ROOT, start_new_session=True, preexec_fn=_die_with_parent,
            text=True, bufsize=1)
        self.procs[node] = proc
        pump = threading.Thread(target=self._pump, args=(node, proc), daemon=True)
        pump.start()
        self._pumps.append(pump)

    @staticmethod
    def _pump(node: str, proc: subprocess.Popen) -> None:
        width = max(len(n) for n in NODES)
        for line in proc.stdout:
            sys.stdout.write(f'[{node:<{width}}] {line}')
            sys.stdout.flush()

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def stop(self) -> dict[str, int]:
        """SIGINT each node in reverse start order, waiting for each; the exit codes."""
        self.stopping = True
        codes = {}
        for node, proc in reversed(list(self.procs.items())):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    print(f'launch: {node} did not stop in {STOP_TIMEOUT_S} s; killing it',
                          flush=True)
                    proc.kill()
                    proc.wait()
            codes[node] = proc.returncode
        for pump in self._pumps:
            pump.join(timeout=1.0)
        return codes


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        commands = plan(args)
    except LaunchError as exc:
        print(f'launch_teleop: error: {exc}', file=sys.stderr)
        return 2
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'

    stop_requested = threading.Event()

    def on_signal(signum, _frame):
        stop_requested.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    graph = Graph()
    for node, cmd in commands:
        graph.start(node, cmd, env)
    print(f'launch: started {", ".join(graph.procs)} '
          f'(ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")})', flush=True)

    deadline = None if args.duration is None else time.monotonic() + args.duration
    failed: list[tuple[str, int]] = []
    while not stop_requested.is_set():
        if deadline is not None and time.monotonic() >= deadline:
            break
        failed = graph.dead()
        if failed:
            break
        stop_requested.wait(0.1)

    codes = graph.stop()
    for node, code in failed:
        print(f'launch: {node} died unexpectedly with exit code {code}', flush=True)
    bad = {n: c for n, c in codes.items() if c != 0}
    if failed or bad:
        for node, code in bad.items():
            if (node, code) not in failed:
                print(f'launch: {node} exited with code {code}', flush=True)
        return 1
    print('launch: all nodes stopped cleanly', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
