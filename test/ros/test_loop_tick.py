"""ros.loop_tick: the loop's schedule, as an rcl timer keeps it (no ROS needed)."""
from __future__ import annotations

import doctest

import pytest

from robo_teleop.ros import loop_tick
from robo_teleop.ros.loop_tick import LoopTick


def test_the_docstring_examples_hold():
    assert doctest.testmod(loop_tick).failed == 0


def test_ticks_keep_the_schedule_and_a_late_one_skips_only_the_missed_periods():
    ran = []
    tick = LoopTick(0.01, lambda: ran.append(tick.due), start=0.0)
    for now in (0.0104, 0.0291, 0.0300, 0.0705):
        tick.run(now=now)
    # 0.0291 was nearly a period late: the next stays on 0.03 (no skip); at 0.0705 the
    # tick due at 0.04 runs, those of 0.05, 0.06 and 0.07 are missed, the next is 0.08.
    assert [round(d, 6) for d in ran] == [0.02, 0.03, 0.04, 0.08]
    assert tick.skipped == 3


def test_a_slow_callback_does_not_count_as_a_missed_tick():
    clock = [0.0]

    def slow():
        clock[0] += 0.009          # most of the 10 ms period

    tick = LoopTick(0.01, slow, start=0.0)
    for k in range(1, 6):
        tick.run(now=k * 0.01 + 0.0005)
    assert tick.skipped == 0 and round(tick.due, 6) == 0.06


@pytest.mark.parametrize('period', [0.0, -0.001, float('nan')])
def test_a_period_that_is_not_positive_is_refused(period):
    with pytest.raises(ValueError, match='period_s must be > 0'):
        LoopTick(period, lambda: None)
