"""The kernel's real-time throttle, read and set for the loop bench.

Under SCHED_FIFO the kernel lets real-time tasks use ``sched_rt_runtime_us`` of
each ``sched_rt_period_us`` (1 s) of a CPU, then stops every real-time task on
that CPU for the rest of the period (up to 50 ms at the default 950000). The
loop bench reads it (:func:`rt_runtime_us`), can switch it off for a run
(:func:`set_rt_runtime_us`) and samples whether it holds a CPU right now
(:func:`rt_throttled`), to tell a throttled cycle from a slow one. The nodes
never touch it; their scheduling is ``robo_teleop.ros.scheduling``'s.

Benchmarks import it as a sibling module (a script's own folder is on its
``sys.path``)::

    from scheduling_probes import rt_runtime_us
"""
from __future__ import annotations

RT_RUNTIME_PATH = '/proc/sys/kernel/sched_rt_runtime_us'
SCHED_DEBUG_PATH = '/sys/kernel/debug/sched/debug'


def rt_runtime_us() -> int | None:
    """The kernel's real-time throttle: how many us of each ``sched_rt_period_us``
    (1 s) real-time tasks may use of a CPU before the kernel stops them there for the
    rest of it (950000 by default; -1: never); None where there is none to read.

    >>> value = rt_runtime_us()
    >>> value is None or value == -1 or value > 0
    True
    """
    try:
        with open(RT_RUNTIME_PATH) as f:
            return int(f.read())
    except (OSError, ValueError):
        return None


def set_rt_runtime_us(value: int) -> None:
    """Set the kernel's real-time throttle (:func:`rt_runtime_us`; root only, for the
    whole machine): -1 or 1..1000000 us. Raises OSError where it is not permitted."""
    if isinstance(value, bool) or not isinstance(value, int) or not (
            value == -1 or 0 < value <= 1_000_000):
        raise ValueError(f'sched_rt_runtime_us must be -1 or 1..1000000, got {value!r}')
    with open(RT_RUNTIME_PATH, 'w') as f:
        f.write(str(value))


def rt_throttled(text: str | None = None) -> list[bool] | None:
    """Per CPU, whether the kernel's real-time throttle (:func:`rt_runtime_us`) holds the
    real-time tasks there right now, from the scheduler's debug file (or its text
    ``text``); None where it cannot be read (it needs root and a mounted debugfs:
    ``mount -t debugfs none /sys/kernel/debug``).

    >>> rt_throttled('rt_rq[0]:/\\n  .rt_nr_running : 3\\n  .rt_throttled : 1\\n'
    ...              'rt_rq[1]:/\\n  .rt_nr_running : 0\\n  .rt_throttled : 0\\n')
    [True, False]
    """
    if text is None:
        try:
            with open(SCHED_DEBUG_PATH) as f:
                text = f.read()
        except OSError:
            return None
    state: dict[int, bool] = {}
    cpu = None
    for line in text.splitlines():
        if line.startswith('rt_rq['):
            # the root group's queue of each CPU ("rt_rq[0]:/"), not a cgroup's
            cpu = int(line[6:line.index(']')]) if line.rstrip().endswith(':/') else None
        elif cpu is not None and line.strip().startswith('.rt_throttled'):
            state[cpu] = line.split(':')[-1].strip() == '1'
            cpu = None
    return [state[c] for c in sorted(state)] if state else None
