"""Test session set-up: a private ROS domain, localhost-only DDS, ROS fixtures.

The environment is set at import time, before anything initialises rclpy, so
in-process nodes and every subprocess this session starts share the domain.
"""
from __future__ import annotations

import faulthandler
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_harness import (  # noqa: E402
    NodeProcess,
    Spinner,
    claim_domain_id,
    init_context,
)

from robo_teleop.ros.runner import use_fastdds_profile  # noqa: E402

os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
# Child processes' output should arrive line by line, and tests must not need a display.
os.environ['PYTHONUNBUFFERED'] = '1'
os.environ['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
os.environ.pop('DISPLAY', None)
# The test's own participants on the nodes' Fast DDS profile too (ros/runner.py).
use_fastdds_profile()


@pytest.fixture(scope='session')
def puma():
    """The PUMA 560 chain from config/ (immutable: one for the whole session)."""
    from robots import PUMA
    return PUMA


# pytest-timeout (pytest.ini) interrupts a test with SIGALRM, which Python only acts on
# between bytecodes: a thread stuck in C holding the GIL never gets there. faulthandler's
# watchdog is a C thread: it prints every stack and ends the run, which then fails with
# the place it hung instead of taking CI's whole time limit.
HARD_LIMIT_S = 720.0
_real_stderr = None


def pytest_configure(config):
    # Capture is off while pytest configures: fd 2 is the terminal (or CI's log) here,
    # not the capture file that an exiting process would take with it.
    global _real_stderr
    _real_stderr = os.fdopen(os.dup(2), 'w')


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    faulthandler.dump_traceback_later(HARD_LIMIT_S, exit=True, file=_real_stderr)
    try:
        return (yield)
    finally:
        faulthandler.cancel_dump_traceback_later()


# CI keeps only the log, and a test that passes on its rerun shows there as one RERUN
# line: why its first attempt failed is the one clue to a flake, so it is printed too.
RERUN_REASON_LINES = 12
# A node that would not stop (ros_harness.NodeProcess.stop): its Python stacks end its
# output, before gdb's native ones, which alone say little (seen: only gdb's tail shown).
STUCK_STACK_LINES = 60
GDB_HEADER = 'native stacks (gdb):'
_rerun_reasons: list[tuple[str, str]] = []


def rerun_reason(text: str) -> str:
    """What to print of a first attempt's failure: its error's first line, and its last
    lines, or for a node that would not stop, the Python stacks before gdb's."""
    lines = [line for line in text.splitlines() if line.strip()]
    cut = next((i for i, line in enumerate(lines)
                if line.startswith('E ') and GDB_HEADER in line), None)
    body = (lines[-RERUN_REASON_LINES:] if cut is None
            else lines[max(0, cut - STUCK_STACK_LINES):cut])
    head = next((line for line in lines if line.startswith('E ')), None)
    return '\n'.join(([head] if head is not None and head not in body else []) + body)


def pytest_runtest_logreport(report):
    if report.outcome == 'rerun' and report.longrepr is not None:
        _rerun_reasons.append((report.nodeid, rerun_reason(report.longreprtext)))


def pytest_terminal_summary(terminalreporter):
    if _rerun_reasons:
        terminalreporter.section('why the reruns failed first')
        for nodeid, reason in _rerun_reasons:
            terminalreporter.write_line(f'{nodeid}:\n{reason}\n')


@pytest.fixture
def ros_context():
    """A private rclpy Context for in-process nodes, shut down after the test."""
    context = init_context()
    yield context
    context.try_shutdown()


@pytest.fixture
def spin(ros_context):
    """Start spinning nodes in the background: ``spin(node_a, node_b)``."""
    spinners: list[Spinner] = []

    def start(*nodes):
        spinner = Spinner(ros_context)
        spinner.add(*nodes)
        spinners.append(spinner.start())
        return spinner

    yield start
    for spinner in spinners:
        spinner.stop()


@pytest.fixture
def node_process():
    """Start node executables as subprocesses; each must stop cleanly on SIGINT."""
    started: list[NodeProcess] = []

    def start(executable: str, *args: str, env: dict | None = None) -> NodeProcess:
        proc = NodeProcess(executable, *args, env=env)
        started.append(proc)
        return proc

    yield start
    # In reverse start order, as the launch script does (a controller stops before the
    # slave it commands); every one even when one fails to stop cleanly: a 1 kHz node
    # left running takes a third of a core from every test after it.
    failures = []
    for proc in reversed(started):
        if proc.alive():
            try:
                proc.stop_cleanly()
            except AssertionError as exc:
                failures.append(exc)
        if not proc.alive():
            proc.discard_log()
    if failures:
        raise failures[0]
