"""Helpers for node tests: real rclpy nodes over real DDS, no mocks.

- :func:`claim_domain_id` gives this test session a ROS_DOMAIN_ID of its own.
- :class:`Spinner` spins nodes of a private Context in a background thread.
- :class:`Collector` gathers messages of one topic and waits for N of them.
- :class:`NodeProcess` runs a node executable as a subprocess and stops it
  with SIGINT, checking exit code 0 and no traceback.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from robo_teleop.ros.fastdds_shm import clear_orphaned_shm_ports

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
# Best effort like the 1 kHz publishers, but a deep queue: a busy test process must not
# lose the samples it is judging (a depth-1 queue drops whatever it is late for).
DEEP_SENSOR_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT)
DOMAIN_RANGE = range(1, 101)   # 0 is everybody's default; Fast DDS allows up to 232
_domain_lock = None


# Drops the privilege that grants root SCHED_FIFO (util-linux's setpriv): the refused case.
UNPRIVILEGED = ('setpriv', '--inh-caps=-sys_nice', '--bounding-set=-sys_nice')


def fifo_allowed() -> bool:
    """Whether a process started from here may run under SCHED_FIFO (ros.scheduling)."""
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


BANDWIDTH_HOLDER = r'''
import sys, threading
from robo_teleop.ros.scheduling import set_deadline_budget
stop, admitted = threading.Event(), []
def hold():
    try:
        set_deadline_budget(0.9)
        admitted.append(True)
    except OSError:
        admitted.append(False)
    stop.wait()
while not admitted or admitted[-1]:
    n = len(admitted)
    threading.Thread(target=hold, daemon=True).start()
    while len(admitted) == n:
        stop.wait(0.01)
print(sum(admitted), flush=True)
sys.stdin.read()         # holds the bandwidth until its stdin closes
'''


@contextlib.contextmanager
def deadline_bandwidth_held():
    """A process of threads that hold all the SCHED_DEADLINE bandwidth the machine has
    left (0.9 of a CPU each, using none) while the block runs."""
    root = Path(__file__).resolve().parents[1]
    holder = subprocess.Popen([sys.executable, '-c', BANDWIDTH_HOLDER], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              env={**os.environ, 'PYTHONPATH': str(root)})
    try:
        int(holder.stdout.readline())
        yield
    finally:
        holder.stdin.close()
        holder.wait(timeout=10)


def claim_domain_id() -> int:
    """Lock a domain id no other test session on this machine holds, for this process."""
    global _domain_lock
    start = os.getpid() % len(DOMAIN_RANGE)
    for i in range(len(DOMAIN_RANGE)):
        domain = DOMAIN_RANGE[(start + i) % len(DOMAIN_RANGE)]
        f = open(Path(tempfile.gettempdir()) / f'robo_teleop_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            continue
        _domain_lock = f   # held until the process exits
        return domain
    raise RuntimeError('every ROS domain id in the test range is taken')


SLOW_CYCLE_FRACTION = 0.4   # of the 1 ms period: see too_slow_for_1khz


def too_slow_for_1khz(cycle_cost_us: float) -> bool:
    """Whether a node whose own cycle work takes ``cycle_cost_us`` (its status's p50)
    runs on a machine too slow for a 1 kHz bound: over 40 % of the period, any
    preemption costs it cycles. 1 kHz is then the benchmark's question
    (bench_teleop_loop.py) and a test judges the gross failures only (a 500 Hz bug,
    a dead stream). Seen for master_device: 0.3 ms on the usual VM, 0.85 ms on one
    4x slower (2026-12-16), 1.0-1.8 ms on 2026-12-18."""
    slow = cycle_cost_us > SLOW_CYCLE_FRACTION * 1e3
    if slow:
        print(f'cycle cost {cycle_cost_us:.0f} us: this machine is too slow for the 1 kHz '
              'bound; only gross failures are judged')
    return slow


def status_of(collector: Collector, node_name: str) -> dict[str, str]:
    """The newest /teleop/status values of ``node_name`` in ``collector`` ({} if none),
    with its message under '_message'."""
    for msg in reversed(list(collector.messages)):
        for s in msg.status:
            if s.name == f'/{node_name}':
                return {kv.key: kv.value for kv in s.values} | {'_message': s.message}
    return {}


def has_status_from(collector: Collector, node_name: str) -> bool:
    """Whether ``collector`` (of ``/teleop/status``) holds a status of ``/<node_name>``."""
    return any(s.name == f'/{node_name}' for m in collector.messages for s in m.status)


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


class Spinner:
    """Spin the nodes of one Context in a background thread (EventsExecutor)."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self._executor = EventsExecutor(context=context)
        self._nodes: list[Node] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors: list[BaseException] = []

    def add(self, *nodes: Node) -> None:
        if self._thread is not None:
            raise RuntimeError('add nodes before start()')
        for node in nodes:
            self._executor.add_node(node)
            self._nodes.append(node)

    def start(self) -> Spinner:
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except BaseException as exc:   # surfaced by stop()
            self.errors.append(exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._executor.shutdown()
        for node in self._nodes:
            node.destroy_node()
        if self.errors:
            raise self.errors[0]


class Collector:
    """Subscribe to one topic on ``node`` and keep every message (with receive times)."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile | int = 10, *,
                 raw: bool = False) -> None:
        self.messages: list = []       # messages, or their CDR bytes with raw=True
        self.times: list[float] = []
        self._lock = threading.Lock()
        self.subscription = node.create_subscription(msg_type, topic, self._on_msg, qos,
                                                     raw=raw)

    def _on_msg(self, msg) -> None:
        with self._lock:
            self.messages.append(msg)
            self.times.append(time.monotonic())

    def __len__(self) -> int:
        return len(self.messages)

    def wait_for(self, n: int, timeout: float) -> list:
        """Wait for ``n`` messages in all; fail the test with what arrived if they do not."""
        if not wait_until(lambda: len(self.messages) >= n, timeout):
            raise AssertionError(
                f'{self.subscription.topic_name}: {len(self.messages)} of {n} messages '
                f'in {timeout} s')
        with self._lock:
            return list(self.messages)

    def clear(self) -> None:
        with self._lock:
            self.messages.clear()
            self.times.clear()


def topic_names(node: Node) -> set[str]:
    return {name for name, _ in node.get_topic_names_and_types()}


def wait_for_topics(node: Node, topics: Iterable[str], timeout: float) -> None:
    wanted = set(topics)
    if not wait_until(lambda: wanted <= topic_names(node), timeout, period=0.1):
        missing = wanted - topic_names(node)
        raise AssertionError(f'topics not visible after {timeout} s: {sorted(missing)}')


class NodeProcess:
    """A node executable of the venv in its own process, output kept in a file."""

    def __init__(self, executable: str, *args: str, env: dict | None = None) -> None:
        self.executable = executable
        self._log = tempfile.NamedTemporaryFile(
            'w+', prefix=f'{executable}-', suffix='.log', delete=False)
        exe = VENV_BIN / executable
        cmd = [str(exe)] if exe.exists() else [executable]
        self.proc = subprocess.Popen(
            [*cmd, *args], stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})}, cwd=ROOT)

    @property
    def output(self) -> str:
        return Path(self._log.name).read_text(errors='replace')

    def alive(self) -> bool:
        return self.proc.poll() is None

    def discard_log(self) -> None:
        """Remove the output file (a run of the suite left ~500 in /tmp)."""
        self._log.close()
        Path(self._log.name).unlink(missing_ok=True)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Signal the process and wait; the exit code (kills it if it does not stop)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                where = self.stacks()
                self.proc.kill()
                self.proc.wait()
                # Killed while it was still starting, it may have left a half-made port
                # that the next participant (the next test's) would wait on forever.
                time.sleep(1.0)
                clear_orphaned_shm_ports(min_age_s=1.0)
                raise AssertionError(
                    f'{self.executable} ignored {signal.Signals(sig).name} for {timeout} s:\n'
                    + self.output + where) from None
        return self.proc.returncode

    def stacks(self) -> str:
        """Where a process that does not stop is: its Python stacks go to its output
        (runner.py's SIGUSR1), its native ones come from gdb where there is one."""
        self.proc.send_signal(signal.SIGUSR1)
        time.sleep(0.5)
        gdb = shutil.which('gdb')
        if gdb is None:
            return ''
        try:
            native = subprocess.run(
                [gdb, '-p', str(self.proc.pid), '-batch', '-ex', 'thread apply all bt 30'],
                capture_output=True, text=True, timeout=60).stdout
        except subprocess.TimeoutExpired:
            return '\n(gdb took over 60 s)'
        return '\nnative stacks (gdb):\n' + native

    def stop_cleanly(self, sig: int = signal.SIGINT) -> None:
        """Stop it and assert what a user expects of Ctrl-C: exit 0, no traceback."""
        code = self.stop(sig)
        out = self.output
        assert code == 0, f'{self.executable} exited {code}:\n{out}'
        assert 'Traceback' not in out, f'{self.executable} printed a traceback:\n{out}'


def init_context() -> Context:
    clear_orphaned_shm_ports()     # as run_node does: a half-made port would hang this process
    context = Context()
    rclpy.init(context=context)
    return context
