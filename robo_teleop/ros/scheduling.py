"""Real-time (SCHED_FIFO, SCHED_DEADLINE) scheduling for the teleop loop's processes.

With more 1 kHz processes than cores, the normal scheduler makes a woken
process wait for a core behind whichever other process holds it: the pose that
master_device sampled reaches the controller late, and a pose the controller
had no core for is overwritten by the next one (depth 1). ros2_control's
controller manager answers this the same way: its update loop asks for
SCHED_FIFO (its ``thread_priority``, 50) and warns when the OS refuses.

A node's ``realtime_priority`` parameter (TeleopNode; 0: the normal
scheduler) is applied by :func:`robo_teleop.ros.runner.run_node` to every
thread of the node's process, the DDS threads included (a pose is received
on one of them before the main thread sees it). The loop's three processes
ask for it in ``config/nodes``, in the loop's order: master_device first (its
sample on time), bilateral_controller next (it answers each pose at once),
slave_sim last (its physics steps on time); all three, since a process of the
loop left under the normal scheduler falls behind the other two. Kinematics
keeps the normal scheduler (it buffers, and nothing in the loop reads it).
The recorder asks for a priority above the loop's: it needs a small share of
a core, but a message it had no CPU to take is lost from the bag for good.
Its DDS threads share its priority: below the loop, its drain would wait on
their queue while the loop holds the CPUs (a priority inversion).

With ``realtime_budget`` too (0.05-0.9 of a CPU), a node's main thread runs under
SCHED_DEADLINE instead, its other threads under SCHED_FIFO as before: the kernel's
constant-bandwidth server gives it that much of every 1 ms and makes a thread that
overran wait for the rest of its period, where under SCHED_FIFO the kernel's
real-time throttle stops every real-time task on a CPU for up to 50 ms once they
have had 950 ms of a second. The kernel admits budgets only while they fit (95 % of
each CPU, less its fair server's 5 %: 1.8 on 2 cores, which the params files' four
budgets fill); refused, the node runs under SCHED_FIFO, says why, and asks again
once a second. The cost is the latency's tail: a DDS thread under SCHED_FIFO waits
while deadline threads hold every CPU.

Needs root, CAP_SYS_NICE or an rtprio limit (``ulimit -r``,
``/etc/security/limits.conf``); refused, the node warns and runs normally.

Real-time processes that take more CPU than the machine has to spare (a
machine slower than usual, the whole graph on two cores, a bug) starve every
normal process: a starved recorder loses messages, and a node can wait in Fast
DDS's shared-memory transport on a lock a starved process holds. So a node
gives the priority back, with a warning and on its status, once its process
has used more than ``REALTIME_CPU_LIMIT`` of a core, or the machine has had
less than ``MACHINE_IDLE_FLOOR`` of its CPU idle, over ``REALTIME_WINDOWS``
windows of ``REALTIME_WINDOW_S`` in a row (:class:`CpuShareWatch`, at the
status rate); and it runs its shutdown under the normal scheduler.
"""
from __future__ import annotations

import ctypes
import errno
import functools
import os
import platform
import sys

MAX_PRIORITY = 98      # 99 is left to the kernel's own threads (migration, watchdog)
# A loop process at 1 kHz uses well under a whole core; one near it has no room left
# for its own cycle, and the normal processes beside it none either.
REALTIME_CPU_LIMIT = 0.8
MACHINE_IDLE_FLOOR = 0.02
REALTIME_WINDOW_S = 1.0
REALTIME_WINDOWS = 10
# SCHED_DEADLINE (Linux's constant-bandwidth server): a thread gets its budget of every
# period, and a thread that overruns it waits for the rest of that period, where under
# SCHED_FIFO the kernel's real-time throttle stops every real-time task on the CPU for
# up to 50 ms once they have had 950 ms of a second.
DEADLINE_PERIOD_NS = 1_000_000      # one 1 kHz cycle
# Under 50 us a Python loop's cycle cannot fit; over 0.9 a thread would leave its CPU
# nothing of a period (and the kernel admits 0.95 at most).
MIN_BUDGET, MAX_BUDGET = 0.05, 0.9
SCHED_DEADLINE = 6                  # sched(7); os has no name for it
SCHED_RESET_ON_FORK = 0x40000000    # the flag bit sched_getscheduler may add to a policy
_FLAG_RESET_ON_FORK = 0x01          # a deadline thread may not start deadline threads
_FLAG_RECLAIM = 0x02                # GRUB: also run on what other deadline threads leave
# sched_setattr, sched_getattr; None where SCHED_DEADLINE is not known
_SCHED_ATTR_NR = ({'x86_64': (314, 315), 'aarch64': (274, 275)}.get(platform.machine())
                  if sys.platform.startswith('linux') else None)
# Other processes starting up (imports, discovery) take the idle CPU for seconds: the
# watch begins this long after the priority is applied.
REALTIME_GRACE_S = 5.0


def process_threads() -> list[int]:
    """The thread ids of this process (Linux: ``/proc/self/task``), main thread first."""
    pid = os.getpid()
    tids = sorted(int(t) for t in os.listdir('/proc/self/task'))
    return [pid] + [t for t in tids if t != pid]


def check_priority(priority) -> str | None:
    """Why ``priority`` is not a realtime_priority (an int in 0..98), or None."""
    if isinstance(priority, bool) or not isinstance(priority, int):
        return f'realtime_priority must be an integer, got {priority!r}'
    if not 0 <= priority <= MAX_PRIORITY:
        return f'realtime_priority must be in [0, {MAX_PRIORITY}], got {priority}'
    return None


def check_budget(budget) -> str | None:
    """Why ``budget`` is not a realtime_budget (a share of a CPU, 0 or 0.05..0.9), or None.

    >>> check_budget(0.5) is None, check_budget(0.01)
    (True, 'realtime_budget must be 0 or in [0.05, 0.9] (a share of each 1000 us), got 0.01')
    """
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not (
            budget == 0 or MIN_BUDGET <= budget <= MAX_BUDGET):
        return (f'realtime_budget must be 0 or in [{MIN_BUDGET:g}, {MAX_BUDGET:g}] '
                f'(a share of each {DEADLINE_PERIOD_NS // 1000} us), got {budget!r}')
    return None


def set_realtime_priority(priority: int, *, budget: float = 0.0) -> None:
    """Run every thread of this process under SCHED_FIFO at ``priority`` (1-98), or
    under the normal scheduler (SCHED_OTHER) for 0; with a ``budget`` (a share of a
    CPU, 0.05-0.9) and a priority, the main thread instead under SCHED_DEADLINE with
    that share of every ``DEADLINE_PERIOD_NS`` (:func:`set_deadline_budget`).

    Threads started later inherit it from the thread that starts them (from a
    deadline main thread: the normal scheduler). Raises ValueError for a bad priority
    or budget, PermissionError when the OS refuses it (no privilege, no rtprio limit)
    and OSError when the machine's deadline bandwidth has no room for the budget, in
    every case with nothing changed; OSError where the OS has no SCHED_FIFO.

    >>> set_realtime_priority(0)          # the normal scheduler: always allowed
    >>> process_scheduling()
    'other'
    """
    reason = check_priority(priority) or check_budget(budget)
    if reason:
        raise ValueError(reason)
    if not hasattr(os, 'sched_setscheduler'):
        raise OSError('this OS has no SCHED_FIFO (os.sched_setscheduler)')
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    # (tid, old policy, old priority, old deadline budget)
    done: list[tuple[int, int, int, float | None]] = []
    main = os.getpid()
    try:
        for tid in process_threads():
            try:
                old = (thread_policy(tid), os.sched_getparam(tid).sched_priority,
                       deadline_budget(tid))
                if tid == main and priority and budget:
                    # Straight from one budget to the other: the kernel admits only the
                    # difference, and the thread runs under no other policy in between.
                    set_deadline_budget(budget, tid=tid)
                else:
                    os.sched_setscheduler(tid, policy, os.sched_param(priority))
            except ProcessLookupError:               # a thread that ended meanwhile
                continue
            done.append((tid, *old))
    except OSError:
        for tid, old_policy, old_priority, old_budget in done:   # all or nothing
            try:
                if old_budget is not None:
                    set_deadline_budget(old_budget, tid=tid)
                else:
                    os.sched_setscheduler(tid, old_policy, os.sched_param(old_priority))
            except OSError:
                pass
        raise


def adopt_new_threads(priority: int) -> int:
    """Give SCHED_FIFO ``priority`` to the threads of this process, the main one aside,
    that run under the normal scheduler: those a deadline main thread started since
    (a deadline thread cannot pass its policy on). Returns how many it moved.

    >>> adopt_new_threads(0)              # 0: nothing to give
    0
    """
    if not priority:
        return 0
    moved = 0
    for tid in process_threads()[1:]:
        try:
            if thread_policy(tid) == os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
                moved += 1
        except OSError:                   # ended meanwhile, or refused: left as it is
            continue
    return moved


def thread_policy(tid: int) -> int:
    """Thread ``tid``'s scheduling policy (``os.SCHED_*``, :data:`SCHED_DEADLINE`),
    without the reset-on-fork flag.

    >>> thread_policy(0) == os.SCHED_OTHER   # this doctest runs under the normal scheduler
    True
    """
    return os.sched_getscheduler(tid) & ~SCHED_RESET_ON_FORK


class _SchedAttr(ctypes.Structure):
    # struct sched_attr, include/uapi/linux/sched/types.h (SCHED_ATTR_SIZE_VER0)
    _fields_ = [('size', ctypes.c_uint32), ('sched_policy', ctypes.c_uint32),
                ('sched_flags', ctypes.c_uint64), ('sched_nice', ctypes.c_int32),
                ('sched_priority', ctypes.c_uint32), ('sched_runtime', ctypes.c_uint64),
                ('sched_deadline', ctypes.c_uint64), ('sched_period', ctypes.c_uint64)]


def set_deadline_budget(budget: float, *, tid: int = 0) -> None:
    """Run thread ``tid`` (0: the calling one) under SCHED_DEADLINE with ``budget`` (a
    share of a CPU, 0.05-0.9) of every ``DEADLINE_PERIOD_NS``, reclaiming what other
    deadline threads leave idle; threads it starts get the normal scheduler.

    The kernel admits the budget only while the deadline threads' budgets together
    fit in ``sched_rt_runtime_us`` of each CPU (less its fair server's share): refused,
    OSError (EBUSY) with the thread as it was; PermissionError without privilege.

    >>> set_deadline_budget(1.5)
    Traceback (most recent call last):
    ...
    ValueError: realtime_budget must be 0 or in [0.05, 0.9] (a share of each 1000 us), got 1.5
    """
    reason = check_budget(budget)
    if reason or not budget:
        raise ValueError(reason or 'a deadline budget must be > 0')
    if _SCHED_ATTR_NR is None:
        raise OSError(errno.ENOSYS, f'SCHED_DEADLINE is not known here ({sys.platform} '
                      f'{platform.machine()}; Linux on x86_64 or aarch64 has it)')
    runtime = round(budget * DEADLINE_PERIOD_NS)
    attr = _SchedAttr(ctypes.sizeof(_SchedAttr), SCHED_DEADLINE,
                      _FLAG_RESET_ON_FORK | _FLAG_RECLAIM, 0, 0,
                      runtime, DEADLINE_PERIOD_NS, DEADLINE_PERIOD_NS)
    if _libc().syscall(_SCHED_ATTR_NR[0], tid, ctypes.byref(attr), 0) != 0:
        code = ctypes.get_errno()
        if code == errno.EBUSY:
            raise OSError(code, f'SCHED_DEADLINE refused {runtime // 1000} us of every '
                          f'{DEADLINE_PERIOD_NS // 1000} us: the machine\'s deadline '
                          'bandwidth has no room for it (other deadline threads hold it)')
        if code == errno.EPERM:
            raise PermissionError(code, os.strerror(code))
        raise OSError(code, f'SCHED_DEADLINE: {os.strerror(code)}')


def deadline_budget(tid: int = 0) -> float | None:
    """Thread ``tid``'s (0: the calling one's) SCHED_DEADLINE budget as a share of its
    period, or None for a thread under another policy (or where there is none).

    >>> deadline_budget() is None         # this doctest runs under the normal scheduler
    True
    """
    if _SCHED_ATTR_NR is None:
        return None
    attr = _SchedAttr()
    if _libc().syscall(_SCHED_ATTR_NR[1], tid, ctypes.byref(attr), ctypes.sizeof(attr),
                       0) != 0:
        return None
    if attr.sched_policy != SCHED_DEADLINE or not attr.sched_period:
        return None
    return attr.sched_runtime / attr.sched_period


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _proc_stat() -> str | None:
    try:
        with open('/proc/stat') as f:
            return f.read()
    except OSError:
        return None


def machine_cpu_times(stat: str | None = None) -> tuple[float, float] | None:
    """The whole machine's (idle, total) CPU time since boot, in clock ticks, from
    ``/proc/stat`` (or its text ``stat``), the total without steal (time a VM's host
    gave the vCPUs to something else: there was no CPU to be idle on); None where there
    is none.

    >>> machine_cpu_times('cpu  100 0 50 800 10 0 0 40 0 0')   # 40 ticks stolen
    (810.0, 960.0)
    """
    stat = _proc_stat() if stat is None else stat
    try:
        # user nice system idle iowait irq softirq steal
        fields = [float(v) for v in stat.split('\n', 1)[0].split()[1:9]]
        return fields[3] + fields[4], sum(fields) - fields[7]
    except (AttributeError, ValueError, IndexError):
        return None


def steal_s_per_cpu(stat: str | None = None) -> list[float]:
    """CPU time (s) the VM's host took from each vCPU since boot, ``/proc/stat``'s (or its
    text ``stat``'s) steal: a vCPU it takes stands still, with whatever runs or waits on
    it, while the guest's clock runs on; zeros on bare metal, [] where there is none.

    >>> steal_s_per_cpu('cpu  1 2 3 4 5 6 7 300\\ncpu0 1 2 3 4 5 6 7 100\\n'
    ...                 'cpu1 1 2 3 4 5 6 7 200')
    [1.0, 2.0]
    """
    stat = _proc_stat() if stat is None else stat
    try:
        lines = [ln.split() for ln in stat.splitlines()
                 if ln.startswith('cpu') and ln[3:4].isdigit()]
        return [float(fields[8]) / os.sysconf('SC_CLK_TCK') for fields in lines]
    except (AttributeError, ValueError, IndexError):
        return []


def steal_ms_since(start: list[float]) -> list[float]:
    """Steal (ms) per vCPU since ``start`` (an earlier :func:`steal_s_per_cpu`)."""
    return [1e3 * (now - then) for now, then in zip(steal_s_per_cpu(), start)]


class CpuShareWatch:
    """Whether a real-time process should give its priority back: over ``windows``
    windows of ``window_s`` in a row, it used more than ``limit`` of one core (CPU s
    per wall s), or the machine had less than ``idle_floor`` of its CPU idle (normal
    processes are then starved by the real-time ones).

    ``start`` and each call give (monotonic s, process CPU s, machine_cpu_times()); the
    first window begins at the first call at or after ``start``'s time plus ``grace_s``.

    >>> watch = CpuShareWatch(limit=0.8, idle_floor=0.05, window_s=1.0, windows=2,
    ...                       start=(0.0, 0.0, (0.0, 0.0)))
    >>> watch.over(1.0, 0.5, (50.0, 200.0))       # 50 % of a core, a quarter idle
    False
    >>> watch.over(2.0, 1.4, (52.0, 400.0))       # 90 % of a core, 1 % idle
    False
    >>> watch.over(3.0, 2.3, (53.0, 600.0)), watch.reason
    (True, 'the process used 90 % of a core, the machine was 0 % idle')
    """

    def __init__(self, *, limit: float = REALTIME_CPU_LIMIT,
                 idle_floor: float = MACHINE_IDLE_FLOOR, window_s: float = REALTIME_WINDOW_S,
                 windows: int = REALTIME_WINDOWS, grace_s: float = 0.0,
                 start: tuple) -> None:
        self.limit, self.idle_floor = limit, idle_floor
        self.window_s, self.windows = window_s, windows
        self._begin = start[0] + grace_s if grace_s > 0 else None
        self._mark = start                 # where the window began
        self._over = 0                     # windows in a row over a bound
        self.share = 0.0                   # the last whole window's CPU share of a core
        self.idle = 1.0                    # ... and the machine's idle fraction
        self.reason = ''

    @property
    def due(self) -> float:
        """The monotonic time (s) before which :meth:`over` has nothing new to judge."""
        return self._begin if self._begin is not None else self._mark[0] + self.window_s

    def over(self, wall: float, cpu: float, machine: tuple[float, float] | None) -> bool:
        """Account up to ``wall``; whether the bounds were exceeded ``windows`` times
        in a row."""
        if self._begin is not None:
            if wall < self._begin:
                return False
            self._begin, self._mark = None, (wall, cpu, machine)
            return False
        wall0, cpu0, machine0 = self._mark
        if wall - wall0 < self.window_s:
            return self._over >= self.windows
        self.share = (cpu - cpu0) / (wall - wall0)
        if machine is not None and machine0 is not None and machine[1] > machine0[1]:
            self.idle = (machine[0] - machine0[0]) / (machine[1] - machine0[1])
        self._mark = (wall, cpu, machine)
        if self.share > self.limit or self.idle < self.idle_floor:
            self._over += 1
            self.reason = (f'the process used {self.share * 100:.0f} % of a core, the '
                           f'machine was {self.idle * 100:.0f} % idle')
        else:
            self._over = 0
        return self._over >= self.windows


def process_scheduling() -> str:
    """This process's main thread's scheduling: ``'fifo <priority>'``, ``'rr <priority>'``,
    ``'deadline <budget>/<period> us'``, ``'other'``, ``'batch'`` or ``'idle'``."""
    if not hasattr(os, 'sched_getscheduler'):
        return 'other'
    pid = os.getpid()
    policy = thread_policy(pid)
    if policy == SCHED_DEADLINE:
        budget = deadline_budget(pid) or 0.0
        return f'deadline {budget * DEADLINE_PERIOD_NS / 1000:.0f}/{DEADLINE_PERIOD_NS // 1000} us'
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        name = 'fifo' if policy == os.SCHED_FIFO else 'rr'
        return f'{name} {os.sched_getparam(pid).sched_priority}'
    return {os.SCHED_BATCH: 'batch', os.SCHED_IDLE: 'idle'}.get(policy, 'other')
