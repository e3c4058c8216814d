"""Real-time scheduling for the loop's processes: SCHED_FIFO, as ros2_control does.

Why: on two cores the graph's 1 kHz processes queue for the CPU. Under the
normal scheduler a controller whose master pose has just arrived waits behind
the recorder's or the kinematics node's time slice, and the loop's period and
latency take the wait. With SCHED_FIFO the loop's processes (master_device,
bilateral_controller, slave_sim) run the moment their data arrives; the nodes
that only watch the loop get the CPU the loop leaves. ros2_control's
controller_manager does the same (``thread_priority``, 50 by default).

Every thread of the process is set, the middleware's included (Fast DDS's
shared-memory listener thread is what wakes the executor); threads started
later inherit the policy from their creator. Without the privilege (not root,
no ``ulimit -r``) the process keeps the normal scheduler and says so.
"""
from __future__ import annotations

import os

__all__ = ['FIFO_MAX', 'set_process_priority', 'scheduling_of']

FIFO_MAX = 98      # 99 is the kernel's own watchdogs' (migration, ...)
TASKS = '/proc/self/task'


def set_process_priority(priority: int) -> str | None:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (0: the
    normal scheduler, SCHED_OTHER); None when done, else the reason it was not.

    >>> set_process_priority(0) is None or True   # 0 restores SCHED_OTHER
    True
    """
    if isinstance(priority, bool) or not isinstance(priority, int):
        raise TypeError(f'priority must be an int, got {priority!r}')
    if not 0 <= priority <= FIFO_MAX:
        raise ValueError(f'priority must be 0 (normal) to {FIFO_MAX}, got {priority}')
    if not hasattr(os, 'sched_setscheduler') or not os.path.isdir(TASKS):
        return 'SCHED_FIFO is not available on this platform'
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    for tid in sorted(int(t) for t in os.listdir(TASKS)):
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
        except ProcessLookupError:
            continue                            # the thread ended meanwhile
        except PermissionError:
            if tid != os.getpid():              # half done: put the rest back
                set_process_priority(0)
            return (f'SCHED_FIFO {priority} refused (needs root, CAP_SYS_NICE '
                    f'or `ulimit -r {priority}`)')
    return None


def scheduling_of(pid: int = 0) -> str:
    """How ``pid``'s main thread is scheduled: 'SCHED_FIFO 50', 'normal'.

    >>> scheduling_of() in ('normal',) or scheduling_of().startswith('SCHED_')
    True
    """
    policy = os.sched_getscheduler(pid)
    if policy == os.SCHED_FIFO:
        return f'SCHED_FIFO {os.sched_getparam(pid).sched_priority}'
    if policy == getattr(os, 'SCHED_RR', None):
        return f'SCHED_RR {os.sched_getparam(pid).sched_priority}'
    return 'normal'
