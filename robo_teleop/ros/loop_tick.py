"""A node's fixed-rate loop, ticked by the process's main thread instead of a timer.

An rclpy timer under the EventsExecutor runs in a thread of its own: at each
tick that thread wakes (several times per tick), queues an event, and wakes
the main thread, which runs the callback. With more 1 kHz processes than
cores every wake-up waits for a core, so each 1 kHz timer of the loop
(master_device, slave_sim) costs the machine thousands of wake-ups a second
beyond the ticks themselves, and other processes' preemptions with them.

:class:`LoopTick` keeps the schedule (ticks at start + k periods; a tick
later than a whole period skips the missed ones, as an rcl timer does) and
:func:`robo_teleop.ros.runner.run_node` runs it: between ticks the main thread
waits in the executor (``spin_once`` up to the next tick), so services,
status and parameter events are served meanwhile, and at the tick's time it
runs the callback itself: one wake-up per tick, in the thread that does the
work.

A node declares the loop with :meth:`robo_teleop.ros.base_node.TeleopNode.create_loop_timer`,
which also makes an ordinary rclpy timer: a node spun any other way (a
test's executor, a user's own) still ticks. ``run_node`` takes the loop
over (:meth:`~robo_teleop.ros.base_node.TeleopNode.take_loop_tick` cancels that timer).
"""
from __future__ import annotations

import time
from collections.abc import Callable


class LoopTick:
    """Ticks every ``period_s`` (s) on the monotonic clock, the first one period after
    ``start`` (default: now).

    >>> ticks = []
    >>> tick = LoopTick(0.001, lambda: ticks.append(1), start=10.0)
    >>> tick.due
    10.001
    >>> tick.run(now=10.0012)       # on time: the next is one period on
    >>> round(tick.due, 6), tick.skipped
    (10.002, 0)
    >>> tick.run(now=10.0045)       # 2.5 periods late: this one runs, two are missed
    >>> round(tick.due, 6), tick.skipped, len(ticks)
    (10.005, 2, 2)
    """

    def __init__(self, period_s: float, callback: Callable[[], None], *,
                 start: float | None = None) -> None:
        if not period_s > 0.0:
            raise ValueError(f'period_s must be > 0, got {period_s}')
        self.period_s = float(period_s)
        self.callback = callback
        start = time.monotonic() if start is None else start
        self.due = start + self.period_s              # monotonic time of the next tick
        self.skipped = 0                              # ticks missed by a late one

    def run(self, *, now: float | None = None) -> None:
        """Run the callback for the tick that is due and schedule the next (``now``:
        the monotonic time, read here when not given)."""
        now = time.monotonic() if now is None else now
        # The schedule moves on before the callback runs, from the tick's start: a callback
        # that takes most of a period must not make the next tick look missed.
        self.due += self.period_s
        if self.due <= now:
            missed = int((now - self.due) / self.period_s) + 1
            self.skipped += missed
            self.due += missed * self.period_s
        self.callback()
