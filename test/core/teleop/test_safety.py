"""Command limits: box, joint limits with margin, velocity limits, singularity slow-down."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.teleop.safety import (
    Watchdog,
    WorkspaceBox,
    clamp_to_limits_with_margin,
    limit_joint_step,
    singularity_speed_scale,
    trajectory_points_reason,
)

q6 = st.lists(st.floats(-5, 5), min_size=6, max_size=6).map(np.array)


@given(q6, q6, st.floats(1e-4, 0.01))
def test_joint_step_never_exceeds_velocity_limit(q_des, q_prev, dt):
    v_max = np.array([2.0, 1.9, 2.6, 4.4, 3.8, 4.2])
    q, _ = limit_joint_step(q_des, q_prev, v_max=v_max, dt=dt)
    assert np.all(np.abs(q - q_prev) <= v_max * dt + 1e-12)
    # and never overshoots the target
    assert np.all(np.abs(q - q_des) <= np.abs(q_prev - q_des) + 1e-12)


@given(q6)
def test_margin_clamp_stays_inside(q):
    lower, upper = -np.full(6, 2.0), np.full(6, 2.0)
    c, clamped = clamp_to_limits_with_margin(q, lower, upper, 0.1)
    assert np.all(c >= lower + 0.1) and np.all(c <= upper - 0.1)
    assert clamped == bool(np.any(np.abs(q) > 1.9))


def test_box_clamp_reports_what_it_did():
    box = WorkspaceBox([0.2, -0.5, 0.0], [0.8, 0.5, 1.0])
    inside = np.array([0.5, 0.0, 0.5])
    assert box.clamp(inside) == (pytest.approx(inside), False)
    p, clamped = box.clamp(np.array([0.9, -0.6, 0.5]))
    assert clamped and np.allclose(p, [0.8, -0.5, 0.5])


@given(st.lists(st.floats(-0.1, 1.1), min_size=3, max_size=3))     # about 1 in 5 inside
def test_box_clamp_is_np_clip_inside_and_out(p):
    # Inside the box it answers on floats, outside with numpy: the same either way,
    # and never the caller's own array back.
    box = WorkspaceBox([0.2, -0.5, 0.0], [0.8, 0.5, 1.0])
    p = np.array(p)
    clipped, boxed = box.clamp(p)
    expected = np.clip(p, box.lower, box.upper)
    np.testing.assert_array_equal(clipped, expected)
    assert boxed == bool((expected != p).any())
    assert clipped is not p


def test_singularity_scale_is_monotone_and_stops():
    conds = np.linspace(1, 40, 200)
    s = [singularity_speed_scale(c, slow_at=17, stop_at=30) for c in conds]
    assert all(a >= b for a, b in zip(s, s[1:]))
    assert s[0] == 1.0 and s[-1] == 0.0
    assert singularity_speed_scale(np.inf, slow_at=17, stop_at=30) == 0.0


def test_watchdog_goes_stale_after_timeout():
    w = Watchdog(0.05)
    w.feed(10.0)
    assert not w.stale(10.049) and w.stale(10.0501)


@pytest.mark.parametrize('call, match', [
    (lambda: WorkspaceBox([0, 0, 0], [1, -1, 1]), 'lower .* must be < upper'),
    (lambda: Watchdog(0.0), 'timeout must be > 0'),
    (lambda: singularity_speed_scale(1.0, slow_at=30, stop_at=17), 'must be <'),
    (lambda: limit_joint_step(np.zeros(2), np.zeros(2), v_max=np.ones(2), dt=-1e-3),
     'dt must be >= 0'),
])
def test_bad_input_is_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_trajectory_points_name_the_first_point_outside_the_limits():
    lower, upper = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    points = np.array([[0.0, 0.0], [0.5, 2.5], [1.5, 0.0], [0.0, 0.0]])
    reason = trajectory_points_reason(points, lower=lower, upper=upper, names=('a', 'b'))
    assert reason == 'trajectory point 1: joint b at 2.5 rad is outside its limits [-2, 2]'
    assert trajectory_points_reason(points[[0, 3]], lower=lower, upper=upper) == ''
    # velocities only with their limits; zeros (points that carry none) pass
    v_max = np.array([1.0, 1.0])
    ok = points[[0, 3]]
    assert trajectory_points_reason(ok, np.zeros((2, 2)), lower=lower, upper=upper,
                                    v_max=v_max) == ''
    assert 'point 0: joint 1 at -1.2 rad/s' in trajectory_points_reason(
        ok, [[-1.2, 0.0], [0.0, 0.0]], lower=lower, upper=upper, v_max=v_max)
    assert 'outside' in trajectory_points_reason([[np.nan, 0.0]], lower=lower, upper=upper)
