"""ros.scheduling: SCHED_FIFO for every thread of a process, all or nothing, in a process of
its own (never this test process)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import UNPRIVILEGED, deadline_bandwidth_held, fifo_allowed

from robo_teleop.ros.scheduling import (
    MAX_BUDGET,
    MAX_PRIORITY,
    MIN_BUDGET,
    SCHED_DEADLINE,
    CpuShareWatch,
    check_budget,
    check_priority,
    deadline_budget,
    machine_cpu_times,
    process_scheduling,
    set_realtime_priority,
    steal_s_per_cpu,
)

ROOT = Path(__file__).resolve().parents[2]

PROBE = r'''
import json, os, sys, threading
from robo_teleop.ros.scheduling import (
    deadline_budget, process_scheduling, set_realtime_priority, thread_policy)
def policies():     # (policy, priority, deadline budget) of each thread, as a set
    return sorted({(thread_policy(int(t)), os.sched_getparam(int(t)).sched_priority,
                    deadline_budget(int(t))) for t in os.listdir('/proc/self/task')})
stop = threading.Event()
workers = [threading.Thread(target=stop.wait) for _ in range(3)]   # as DDS's threads
for w in workers:
    w.start()
out = {'before': policies()}
try:
    set_realtime_priority(int(sys.argv[1]), budget=float(sys.argv[2]))
    out['error'] = None
except OSError as exc:
    out['error'] = str(exc)
out['after'], out['scheduling'] = policies(), process_scheduling()
late = threading.Thread(target=lambda: out.__setitem__('late', os.sched_getscheduler(0)))
late.start(); late.join()
set_realtime_priority(0)          # always allowed: back to the normal scheduler
out['reset'] = policies()
stop.set()
print(json.dumps(out))
'''


def run_probe(priority: int, *, budget: float = 0.0, prefix: tuple[str, ...] = ()) -> dict:
    proc = subprocess.run([*prefix, sys.executable, '-c', PROBE, str(priority), str(budget)],
                          env={**os.environ, 'PYTHONPATH': str(ROOT)},
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


OTHER = [[os.SCHED_OTHER, 0, None]]


@pytest.mark.parametrize('bad', [-1, MAX_PRIORITY + 1, 99, True, 1.5, '10', None])
def test_a_bad_priority_is_refused_and_nothing_changes(bad):
    before = process_scheduling()
    assert check_priority(bad) is not None
    with pytest.raises(ValueError, match='realtime_priority must be'):
        set_realtime_priority(bad)
    assert process_scheduling() == before


@pytest.mark.parametrize('good', [0, 1, MAX_PRIORITY])
def test_the_range_is_0_to_98(good):
    assert check_priority(good) is None


def test_every_thread_gets_the_priority_and_threads_started_later_inherit_it():
    if not fifo_allowed():
        pytest.skip('this machine grants no SCHED_FIFO (the refused case is tested below)')
    out = run_probe(20)
    assert out['error'] is None and out['before'] == OTHER
    assert out['after'] == [[os.SCHED_FIFO, 20, None]]     # all four threads
    assert out['scheduling'] == 'fifo 20' and out['late'] == os.SCHED_FIFO
    assert out['reset'] == OTHER


def test_refused_it_raises_permission_error_and_leaves_every_thread_as_it_was():
    prefix: tuple[str, ...] = ()
    if fifo_allowed():
        if shutil.which(UNPRIVILEGED[0]) is None:
            pytest.skip('SCHED_FIFO is granted here and setpriv is missing to refuse it')
        prefix = UNPRIVILEGED
    out = run_probe(20, prefix=prefix)
    assert out['error'] and 'not permitted' in out['error']
    assert out['after'] == out['before'] == OTHER and out['scheduling'] == 'other'


@pytest.mark.parametrize('bad', [-0.1, 0.01, MAX_BUDGET + 0.01, 1.0, True, '0.5', None])
def test_a_bad_budget_is_refused_and_nothing_changes(bad):
    before = process_scheduling()
    assert check_budget(bad) is not None
    with pytest.raises(ValueError, match='realtime_budget must be'):
        set_realtime_priority(1, budget=bad)
    assert process_scheduling() == before and deadline_budget() is None


@pytest.mark.parametrize('good', [0, 0.0, MIN_BUDGET, 0.5, MAX_BUDGET])
def test_a_budget_is_0_or_a_share_of_a_cpu(good):
    assert check_budget(good) is None


def test_with_a_budget_the_main_thread_runs_under_sched_deadline_and_the_others_fifo():
    if not fifo_allowed():
        pytest.skip('this machine grants no real-time scheduling')
    out = run_probe(20, budget=0.1)
    if out['error'] and 'no room' in out['error']:
        pytest.skip(f'the machine\'s deadline bandwidth is taken: {out["error"]}')
    assert out['error'] is None, out['error']
    assert out['after'] == [[os.SCHED_FIFO, 20, None], [SCHED_DEADLINE, 0, pytest.approx(0.1)]]
    assert out['scheduling'] == 'deadline 100/1000 us'
    assert out['late'] == os.SCHED_OTHER          # a deadline thread's children: normal
    assert out['reset'] == OTHER


def test_a_budget_the_machine_has_no_room_for_is_refused_and_nothing_changes():
    if not fifo_allowed():
        pytest.skip('this machine grants no real-time scheduling')
    with deadline_bandwidth_held():
        out = run_probe(20, budget=0.5)
    assert out['error'] and 'no room' in out['error'], out['error']
    assert out['after'] == out['before'] and out['scheduling'] == 'other'


def test_the_watch_needs_its_windows_in_a_row_over_a_bound():
    watch = CpuShareWatch(limit=0.8, idle_floor=0.05, window_s=1.0, windows=2,
                          start=(0.0, 0.0, (0.0, 0.0)))
    idle_half = [(100.0 * k, 200.0 * k) for k in range(1, 8)]   # the machine half idle
    assert not watch.over(1.0, 0.9, idle_half[0])               # one window over
    assert not watch.over(2.0, 1.5, idle_half[1])               # 60 %: the run restarts
    assert not watch.over(3.0, 2.4, idle_half[2])
    assert watch.due == 4.0
    assert not watch.over(3.5, 2.9, idle_half[2])               # mid-window: not judged
    assert watch.over(4.0, 3.3, idle_half[3]) and watch.share == pytest.approx(0.9)
    assert watch.reason == 'the process used 90 % of a core, the machine was 50 % idle'


def test_a_machine_with_no_idle_cpu_gives_the_priority_back_however_little_the_process_uses():
    watch = CpuShareWatch(limit=0.8, idle_floor=0.05, window_s=1.0, windows=2,
                          start=(0.0, 0.0, (0.0, 0.0)))
    assert not watch.over(1.0, 0.3, (4.0, 200.0))               # 2 % idle
    assert watch.over(2.0, 0.6, (8.0, 400.0)) and watch.idle == pytest.approx(0.02)
    # unreadable /proc/stat: only the process's own share counts
    blind = CpuShareWatch(start=(0.0, 0.0, None))
    assert not blind.over(1.0, 0.3, None) and not blind.over(2.0, 0.6, None)


def test_the_watch_begins_after_its_grace():
    watch = CpuShareWatch(limit=0.8, idle_floor=0.05, window_s=1.0, windows=1, grace_s=5.0,
                          start=(0.0, 0.0, None))
    assert watch.due == 5.0
    assert not watch.over(2.0, 2.0, None) and not watch.over(4.9, 4.9, None)   # start-up
    assert not watch.over(5.0, 5.0, None)            # the first window begins here
    assert watch.due == 6.0
    assert watch.over(6.0, 5.95, None) and watch.share == pytest.approx(0.95)


def test_the_machine_cpu_times_are_idle_and_total_ticks():
    times = machine_cpu_times()
    assert times is not None and 0.0 <= times[0] <= times[1]


def test_the_host_s_steal_is_counted_per_vcpu_and_never_goes_back():
    first = steal_s_per_cpu()
    second = steal_s_per_cpu()
    assert len(first) == len(second) > 0
    assert all(0.0 <= a <= b for a, b in zip(first, second))


def test_proc_stat_text_the_machine_cannot_read_gives_nothing():
    assert machine_cpu_times('cpu  oops') is None
    assert machine_cpu_times('') is None
    assert steal_s_per_cpu('cpu0 1 2 3') == []
