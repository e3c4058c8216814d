"""ros.realtime: SCHED_FIFO for every thread of a process, or a reason and no change.

Each case runs in a child process: the test process itself must stay under the
normal scheduler.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from robo_teleop.ros.realtime import FIFO_MAX, scheduling_of, set_process_priority

CHILD = r'''
import os, sys, threading
from robo_teleop.ros.realtime import set_process_priority, scheduling_of
started = threading.Event(); stop = threading.Event()
def worker():
    started.set(); stop.wait()
t = threading.Thread(target=worker); t.start(); started.wait()
reason = set_process_priority(int(sys.argv[1]))
late = threading.Thread(target=lambda: print('late', scheduling_of(threading.get_native_id())))
late.start(); late.join()
print('reason', reason)
for tid in sorted(int(x) for x in os.listdir('/proc/self/task')):
    print('thread', scheduling_of(tid))
stop.set(); t.join()
'''


def run_child(priority: int) -> list[str]:
    out = subprocess.run([sys.executable, '-c', CHILD, str(priority)], capture_output=True,
                         text=True, timeout=90, check=True).stdout
    return out.splitlines()


def fifo_permitted() -> bool:
    """Whether this machine lets a process run SCHED_FIFO 50, asked of util-linux's chrt."""
    if shutil.which('chrt') is None:
        return os.geteuid() == 0
    return subprocess.run(['chrt', '-f', '50', 'true'], capture_output=True).returncode == 0


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='SCHED_FIFO is Linux here')
def test_every_thread_and_every_later_one_runs_fifo_or_the_reason_says_why():
    lines = run_child(50)
    threads = [line.split(' ', 1)[1] for line in lines if line.startswith('thread')]
    assert len(threads) >= 2                  # the main thread and the worker
    if fifo_permitted():
        assert 'reason None' in lines
        assert threads == ['SCHED_FIFO 50'] * len(threads)
        assert 'late SCHED_FIFO 50' in lines   # a thread started later inherits it
    else:
        assert any(line.startswith('reason SCHED_FIFO 50 refused') for line in lines)
        assert threads == ['normal'] * len(threads)   # refused: nothing changed


def test_priority_zero_is_the_normal_scheduler():
    lines = run_child(0)
    assert 'reason None' in lines
    assert {line for line in lines if line.startswith('thread')} == {'thread normal'}


@pytest.mark.parametrize('bad, error', [(-1, ValueError), (FIFO_MAX + 1, ValueError),
                                        (True, TypeError), (50.0, TypeError), ('50', TypeError)])
def test_a_bad_priority_is_refused_and_changes_nothing(bad, error):
    before = scheduling_of()
    with pytest.raises(error, match='priority must be'):
        set_process_priority(bad)
    assert scheduling_of() == before == 'normal'
