"""benchmarks/scheduling_probes.py: the kernel's real-time throttle, read, refused a bad
value untouched, and per CPU from the scheduler's debug file."""
from __future__ import annotations

import doctest
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'benchmarks'))

import scheduling_probes  # noqa: E402
from scheduling_probes import rt_runtime_us, rt_throttled, set_rt_runtime_us  # noqa: E402


def test_the_examples_in_the_docstrings_hold():
    assert doctest.testmod(scheduling_probes).failed == 0


def test_the_kernel_s_realtime_throttle_is_read_and_a_bad_value_is_refused_untouched():
    before = rt_runtime_us()
    assert before is None or before == -1 or 0 < before <= 1_000_000
    for bad in (0, -2, 1_000_001, True, 0.5, '950000'):
        with pytest.raises(ValueError, match='sched_rt_runtime_us must be'):
            set_rt_runtime_us(bad)
    assert rt_runtime_us() == before


# The shape of /sys/kernel/debug/sched/debug (Linux 6.18): a root rt_rq per CPU, and with
# RT_GROUP_SCHED one per cgroup too, which is not the CPU's throttle.
SCHED_DEBUG = """cpu#0
rt_rq[0]:/
  .rt_nr_running                 : 6
  .rt_throttled                  : 1
  .rt_time                       : 950.033310
rt_rq[0]:/system.slice
  .rt_nr_running                 : 0
  .rt_throttled                  : 0
cpu#1
rt_rq[1]:/
  .rt_nr_running                 : 0
  .rt_throttled                  : 0
"""


def test_the_realtime_throttle_is_read_per_cpu_from_the_root_queues_only():
    assert rt_throttled(SCHED_DEBUG) == [True, False]
    cgroup_only = SCHED_DEBUG.replace(': 1\n', ': 0\n').replace(
        '/system.slice\n  .rt_nr_running                 : 0\n  .rt_throttled                  : 0',
        '/system.slice\n  .rt_nr_running                 : 0\n  .rt_throttled                  : 1')
    assert cgroup_only.count(': 1\n') == 1           # a cgroup's queue throttled, no root's
    assert rt_throttled(cgroup_only) == [False, False]
    assert rt_throttled('no scheduler here') is None


def test_an_unreadable_scheduler_debug_file_gives_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr(scheduling_probes, 'SCHED_DEBUG_PATH', str(tmp_path / 'none'))
    assert rt_throttled() is None
