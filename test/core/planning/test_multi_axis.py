"""Tests for robo_teleop.core.planning.multi_axis: synchronisation, splines, sampling, points."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.planning.multi_axis import (
    JointSpaceTrajectory,
    knots_to_trajectory,
    min_duration,
    profiles_to_trajectory,
    sample_trajectory,
    synchronized_profiles,
    to_points,
    via_point_spline,
)
from robo_teleop.core.planning.profiles import (
    PROFILES,
    cubic_profile,
    linear_profile,
    lspb_profile,
    make_profile,
    min_time_profile,
    quintic_profile,
)

limits = st.floats(0.1, 10.0)
moves = st.floats(0.01, 5.0).flatmap(lambda d: st.sampled_from([d, -d]))


def peaks(traj: JointSpaceTrajectory, samples: int = 4001):
    """Dense max |qd| and max |qdd| per joint."""
    t = np.linspace(traj.t0, traj.tf, samples)
    _, qd, qdd = sample_trajectory(traj, t)
    return np.max(np.abs(qd), axis=0), np.max(np.abs(qdd), axis=0)


def shortest_profile(kind: str, dq: float, v_max: float, a_max: float):
    """The profile of ``kind`` over dq in min_duration's time, built independently."""
    T = min_duration(kind, dq, v_max, a_max)
    if kind == 'min_time':
        return min_time_profile(0.0, dq, v_max=v_max, a_max=a_max)
    if kind == 'lspb':
        return lspb_profile(0.0, dq, 0.0, T, acceleration=a_max)
    return make_profile(kind, 0.0, dq, 0.0, T)


# --- min_duration ----------------------------------------------------------------

@settings(max_examples=200)
@given(st.sampled_from(PROFILES), moves, limits, limits)
def test_min_duration_is_within_the_limits_and_tight(kind, dq, v_max, a_max):
    p = shortest_profile(kind, dq, v_max, a_max)
    traj = profiles_to_trajectory([p])
    vpk, apk = (x[0] for x in peaks(traj))
    assert vpk <= v_max * (1 + 1e-9)
    if kind != 'linear':
        assert apk <= a_max * (1 + 1e-9)
    # Tight: the dense peaks reach a limit (to the grid's resolution), so any
    # shorter duration of the same shape would break it.
    reached = max(vpk / v_max, 0.0 if kind == 'linear' else apk / a_max)
    assert reached >= 1 - 1e-5


def test_min_duration_formulas_on_known_values():
    # cubic: 1.5 dq / T = v and 6 dq / T^2 = a; quintic: 15/8 and 10/sqrt(3).
    assert min_duration('cubic', 2.0, v_max=1.0, a_max=100.0) == pytest.approx(3.0)
    assert min_duration('cubic', 2.0, v_max=100.0, a_max=3.0) == pytest.approx(2.0)
    assert min_duration('quintic', 2.0, v_max=1.0, a_max=100.0) == pytest.approx(3.75)
    assert min_duration('quintic', 3.0, v_max=100.0, a_max=10 / math.sqrt(3)) == \
        pytest.approx(math.sqrt(3.0))
    assert min_duration('linear', -2.0, v_max=4.0) == pytest.approx(0.5)
    # trapezoid: 2/1 + 1/2; triangle: 2 sqrt(0.5/2).
    assert min_duration('lspb', 2.0, 1.0, 2.0) == pytest.approx(2.5)
    assert min_duration('min_time', 0.5, 1.0, 2.0) == pytest.approx(1.0)
    np.testing.assert_allclose(min_duration('cubic', [0.0, 1.0], 1.0, [6.0, 24.0]), [0.0, 1.5])


@pytest.mark.parametrize('args, kw, match', [
    (('septic', 1.0, 1.0, 1.0), {}, r"unknown profile 'septic'; known profiles: linear"),
    (('cubic', 1.0, 1.0), {}, r'cubic needs a_max'),
    (('cubic', 1.0, 0.0, 1.0), {}, r'v_max must be > 0'),
    (('quintic', 1.0, 1.0, -1.0), {}, r'a_max must be > 0'),
    (('cubic', math.nan, 1.0, 1.0), {}, r'dq contains NaN or Inf'),
])
def test_min_duration_rejects_bad_input(args, kw, match):
    with pytest.raises(ValueError, match=match):
        min_duration(*args, **kw)


# --- synchronised profiles -------------------------------------------------------

@st.composite
def joint_moves(draw):
    n = draw(st.integers(1, 6))
    q0 = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n)))
    dq = np.array(draw(st.lists(moves, min_size=n, max_size=n)))
    v = np.array(draw(st.lists(limits, min_size=n, max_size=n)))
    a = np.array(draw(st.lists(limits, min_size=n, max_size=n)))
    return q0, q0 + dq, v, a


def analytic_duration(kind: str, dq: float, v: float, a: float) -> float:
    """Independent scalar copy of the module docstring's formulas."""
    dq = abs(dq)
    if kind == 'linear':
        return dq / v
    if kind == 'cubic':
        return max(1.5 * dq / v, math.sqrt(6 * dq / a))
    if kind == 'quintic':
        return max(1.875 * dq / v, math.sqrt(10 / math.sqrt(3) * dq / a))
    return dq / v + v / a if dq >= v * v / a else 2 * math.sqrt(dq / a)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(PROFILES), joint_moves(), st.floats(-5.0, 5.0))
def test_synchronized_joints_arrive_together_within_their_limits(kind, move, t0):
    q0, qf, v, a = move
    traj = synchronized_profiles(q0, qf, profile=kind, v_max=v, a_max=a, t0=t0)
    T = max(analytic_duration(kind, qf[j] - q0[j], v[j], a[j]) for j in range(len(q0)))
    assert traj.t0 == t0
    assert traj.duration == pytest.approx(T, rel=1e-12)
    scale = 1e-12 * (1 + np.abs(q0) + np.abs(qf))
    q_end, qd_end, _ = sample_trajectory(traj, traj.tf)
    q_start, qd_start, _ = sample_trajectory(traj, traj.t0)
    assert np.all(np.abs(q_end - qf) <= scale)
    assert np.all(np.abs(q_start - q0) <= scale)
    if kind != 'linear':
        np.testing.assert_allclose(qd_end, 0.0, atol=1e-9)
        np.testing.assert_allclose(qd_start, 0.0, atol=1e-9)
    vpk, apk = peaks(traj)
    assert np.all(vpk <= v * (1 + 1e-9))
    if kind != 'linear':
        assert np.all(apk <= a * (1 + 1e-9))
    # The slowest joint is at a limit: nobody waited longer than necessary.
    slowest = int(np.argmax([analytic_duration(kind, qf[j] - q0[j], v[j], a[j])
                             for j in range(len(q0))]))
    used = vpk[slowest] / v[slowest]
    if kind != 'linear':
        used = max(used, apk[slowest] / a[slowest])
    assert used >= 1 - 1e-5
    # The stacked quintics sample exactly like the per-joint profiles.
    t = np.linspace(traj.t0 - 0.5, traj.tf + 0.5, 97)
    got = sample_trajectory(traj, t)
    for j, p in enumerate(traj.profiles):
        want = p.sample(t)
        # Where the acceleration jumps (a blend's end), either side's value is right.
        smooth = np.min(np.abs(t[:, None] - p.breaks[None, :]), axis=1) > 1e-9 * traj.duration
        for k in range(3):
            keep = smooth if k == 2 else slice(None)
            np.testing.assert_allclose(got[k][keep, j], want[k][keep], rtol=1e-9,
                                       atol=1e-9 * (1 + abs(qf[j] - q0[j])) / traj.duration**k)


@given(st.sampled_from(['linear', 'cubic', 'quintic']), joint_moves())
def test_polynomial_synchronisation_is_a_straight_line_in_joint_space(kind, move):
    q0, qf, v, a = move
    traj = synchronized_profiles(q0, qf, profile=kind, v_max=v, a_max=a)
    q = sample_trajectory(traj, np.linspace(traj.t0, traj.tf, 51))[0]
    s = (q - q0) / (qf - q0)
    np.testing.assert_allclose(s, s[:, :1].repeat(len(q0), axis=1), atol=1e-9)


def test_a_joint_that_does_not_move_holds():
    traj = synchronized_profiles([0.0, 0.5], [1.0, 0.5], profile='lspb',
                                 v_max=1.0, a_max=1.0)
    q, qd, qdd = sample_trajectory(traj, np.linspace(traj.t0, traj.tf, 11))
    assert np.all(q[:, 1] == 0.5) and np.all(qd[:, 1] == 0.0) and np.all(qdd[:, 1] == 0.0)
    assert traj.duration == pytest.approx(2.0)  # triangle for joint 1: 2 sqrt(1/1)


def test_stretched_lspb_joints_keep_their_blend_acceleration():
    traj = synchronized_profiles([0.0, 0.0], [4.0, 1.0], profile='min_time',
                                 v_max=[1.0, 1.0], a_max=[1.0, 2.0])
    assert traj.duration == pytest.approx(5.0)  # joint 0: 4/1 + 1/1
    assert abs(traj.profiles[1].params['acceleration']) == pytest.approx(2.0)
    _, apk = peaks(traj)
    np.testing.assert_allclose(apk, [1.0, 2.0], rtol=1e-9)


@pytest.mark.parametrize('q0, qf, kw, match', [
    ([0.0, 0.0], [0.0, 0.0], {'v_max': 1.0, 'a_max': 1.0}, r'nothing to move'),
    ([0.0, 0.0], [1.0], {'v_max': 1.0, 'a_max': 1.0}, r'qf must have shape \(2\), got \(1,\)'),
    ([0.0], [1.0], {'v_max': [1.0, 2.0], 'a_max': 1.0}, r'v_max must be a scalar or have '
                                                        r'shape \(1,\)'),
    ([0.0], [1.0], {'v_max': 1.0, 'a_max': -1.0}, r'a_max must be > 0'),
    ([0.0], [1.0], {'v_max': 1.0}, r'quintic needs a_max'),
    ([0.0], [math.nan], {'v_max': 1.0, 'a_max': 1.0}, r'qf contains NaN or Inf'),
    ([0.0], [1.0], {'v_max': 1.0, 'a_max': 1.0, 'profile': 'spline'},
     r"unknown profile 'spline'; known profiles: linear, cubic"),
])
def test_synchronized_profiles_rejects_bad_requests(q0, qf, kw, match):
    with pytest.raises(ValueError, match=match):
        synchronized_profiles(q0, qf, **kw)


def test_linear_synchronisation_needs_no_acceleration_limit():
    traj = synchronized_profiles([0.0, 0.0], [1.0, -2.0], profile='linear', v_max=2.0)
    assert traj.duration == pytest.approx(1.0)


# --- profiles and knots ----------------------------------------------------------

def test_profiles_to_trajectory_rejects_mismatched_times():
    with pytest.raises(ValueError, match=r'profiles\[1\] runs over \[0, 2\], not \[0, 1\]'):
        profiles_to_trajectory([cubic_profile(0, 1, 0, 1), cubic_profile(0, 1, 0, 2)])
    with pytest.raises(ValueError, match=r'non-empty sequence of Profile'):
        profiles_to_trajectory([])


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.2, 5.0), st.floats(-2, 2),
       st.floats(-2, 2), st.floats(-5, 5), st.floats(-5, 5))
def test_knots_to_trajectory_reproduces_a_quintic(q0, qf, T, v0, vf, a0, af):
    p = quintic_profile(q0, qf, 0.0, T, v0=v0, vf=vf, a0=a0, af=af)
    traj = knots_to_trajectory([0.0, T], [[q0], [qf]], [[v0], [vf]], [[a0], [af]])
    t = np.linspace(0.0, T, 33)
    for got, want in zip(sample_trajectory(traj, t), p.sample(t)):
        np.testing.assert_allclose(got[:, 0], want, rtol=1e-9, atol=1e-9)


def test_knots_to_trajectory_checks_shapes():
    with pytest.raises(ValueError, match=r'velocities must have shape \(2, 1\)'):
        knots_to_trajectory([0.0, 1.0], [[0.0], [1.0]], [[0.0]], [[0.0], [0.0]])


# --- via-point spline ------------------------------------------------------------

@st.composite
def spline_data(draw):
    K = draw(st.integers(2, 7))
    n = draw(st.integers(1, 3))
    gaps = draw(st.lists(st.floats(0.1, 3.0), min_size=K - 1, max_size=K - 1))
    times = draw(st.floats(-2.0, 2.0)) + np.concatenate([[0.0], np.cumsum(gaps)])
    q = np.array(draw(st.lists(st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n),
                               min_size=K, max_size=K)))
    end = st.none() | st.lists(st.floats(-2.0, 2.0), min_size=n, max_size=n).map(np.array)
    return times, q, draw(end), draw(end)


def dense_spline(times, q, v0, vf, t):
    """Independent spline: all 4 (K-1) cubic coefficients from one dense linear system."""
    K = len(times)
    m = K - 1
    A = np.zeros((4 * m, 4 * m))
    b = np.zeros(4 * m)
    row = 0

    def basis(h, order):
        return [[1, h, h**2, h**3], [0, 1, 2 * h, 3 * h**2], [0, 0, 2, 6 * h]][order]

    for i in range(m):
        h = times[i + 1] - times[i]
        A[row, 4 * i:4 * i + 4] = basis(0.0, 0)
        b[row] = q[i]
        A[row + 1, 4 * i:4 * i + 4] = basis(h, 0)
        b[row + 1] = q[i + 1]
        row += 2
        if i < m - 1:  # velocity and acceleration continuous at knot i + 1
            for order in (1, 2):
                A[row, 4 * i:4 * i + 4] = basis(h, order)
                A[row, 4 * (i + 1):4 * (i + 1) + 4] = -np.array(basis(0.0, order))
                row += 1
    A[row, 0:4] = basis(0.0, 1 if v0 is not None else 2)
    b[row] = 0.0 if v0 is None else v0
    row += 1
    h = times[-1] - times[-2]
    A[row, 4 * (m - 1):] = basis(h, 1 if vf is not None else 2)
    b[row] = 0.0 if vf is None else vf
    c = np.linalg.solve(A, b).reshape(m, 4)
    i = np.clip(np.searchsorted(times, t, side='right') - 1, 0, m - 1)
    tau = t - times[i]
    return c[i, 0] + c[i, 1] * tau + c[i, 2] * tau**2 + c[i, 3] * tau**3


@settings(max_examples=100, deadline=None)
@given(spline_data())
def test_spline_passes_through_the_waypoints_with_continuous_rates(data):
    times, q, v0, vf = data
    traj = via_point_spline(times, q, v0=v0, vf=vf)
    qk, qdk, qddk = sample_trajectory(traj, times)
    np.testing.assert_allclose(qk, q, atol=1e-12 * (1 + np.abs(q).max()))
    np.testing.assert_allclose(traj.positions, q, atol=1e-12 * (1 + np.abs(q).max()))
    # Left and right limits at interior knots agree (a jump would be O(1)).
    eps = 1e-7 * np.min(np.diff(times))
    left = sample_trajectory(traj, times[1:-1] - eps)
    right = sample_trajectory(traj, times[1:-1] + eps)
    rate_scale = 1 + np.abs(qddk).max() + np.abs(qdk).max()
    for k in (1, 2):
        np.testing.assert_allclose(left[k], right[k], atol=1e-5 * rate_scale)
    # Ends: clamped velocities or natural (zero) accelerations.
    for idx, v_end in ((0, v0), (-1, vf)):
        if v_end is None:
            np.testing.assert_allclose(qddk[idx], 0.0, atol=1e-9 * rate_scale)
        else:
            np.testing.assert_allclose(qdk[idx], v_end, atol=1e-9 * rate_scale)
    # Same curve as the independent dense solve, joint by joint.
    t = np.linspace(times[0], times[-1], 101)
    got = sample_trajectory(traj, t)[0]
    for j in range(q.shape[1]):
        want = dense_spline(times, q[:, j], None if v0 is None else v0[j],
                            None if vf is None else vf[j], t)
        np.testing.assert_allclose(got[:, j], want, atol=1e-8 * (1 + np.abs(q).max()))


def test_two_waypoint_natural_spline_is_a_straight_line():
    traj = via_point_spline([0.0, 2.0], [[0.0, 1.0], [4.0, -1.0]])
    q, qd, qdd = sample_trajectory(traj, 0.5)
    np.testing.assert_allclose(q, [1.0, 0.5])
    np.testing.assert_allclose(qd, [2.0, -1.0])
    np.testing.assert_allclose(qdd, [0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize('times, waypoints, kw, match', [
    ([0.0, 1.0, 1.0], [[0], [1], [2]], {}, r'times must be strictly increasing: times\[2\] = 1 '
                                          r'<= times\[1\] = 1'),
    ([0.0, 2.0, 1.0], [[0], [1], [2]], {}, r'strictly increasing: times\[2\] = 1 <= '
                                          r'times\[1\] = 2'),
    ([0.0], [[0]], {}, r'times needs at least 2 knots, got 1'),
    ([0.0, 1.0], [[0], [1], [2]], {}, r'waypoints must have shape \(2, N\)'),
    ([0.0, 1.0], [[0], [math.nan]], {}, r'waypoints contains NaN or Inf'),
    ([0.0, math.inf], [[0], [1]], {}, r'times contains NaN or Inf'),
    ([0.0, 1.0], [[0, 0], [1, 1]], {'v0': [1.0, 2.0, 3.0]}, r'v0 must be a scalar or have '
                                                            r'shape \(2,\)'),
    ([0.0, 1.0], [[0], [1]], {'vf': math.nan}, r'vf contains NaN or Inf'),
])
def test_via_point_spline_rejects_bad_input(times, waypoints, kw, match):
    with pytest.raises(ValueError, match=match):
        via_point_spline(times, waypoints, **kw)


# --- sampling and points ---------------------------------------------------------

def test_sample_trajectory_shapes_and_hold_outside():
    traj = synchronized_profiles([0.0, 1.0, 2.0], [1.0, 0.0, 2.5], v_max=1.0, a_max=1.0)
    assert sample_trajectory(traj, 0.3)[0].shape == (3,)
    assert sample_trajectory(traj, [0.1, 0.2])[0].shape == (2, 3)
    assert sample_trajectory(traj, np.zeros((4, 5)))[1].shape == (4, 5, 3)
    q, qd, qdd = sample_trajectory(traj, [traj.t0 - 1.0, traj.tf + 1.0])
    np.testing.assert_allclose(q, [[0.0, 1.0, 2.0], [1.0, 0.0, 2.5]], atol=1e-12)
    assert np.all(qd == 0.0) and np.all(qdd == 0.0)
    with pytest.raises(ValueError, match=r't contains NaN or Inf'):
        sample_trajectory(traj, [0.0, math.nan])


@given(st.floats(1.0, 1000.0), st.sampled_from(['cubic', 'lspb']))
def test_to_points_samples_at_the_rate_and_ends_at_the_goal(rate, kind):
    traj = synchronized_profiles([0.0, 1.0], [1.0, -1.0], profile=kind, v_max=2.0, a_max=3.0)
    pts = to_points(traj, rate)
    tfs = pts.time_from_start
    assert tfs[0] == 0.0 and tfs[-1] == traj.duration
    steps = np.diff(tfs)
    np.testing.assert_allclose(steps[:-1], 1.0 / rate, rtol=1e-9)
    assert 0.0 < steps[-1] <= 1.0 / rate * (1 + 1e-9)
    assert len(tfs) == math.ceil(traj.duration * rate - 1e-9) + 1
    q, qd, qdd = sample_trajectory(traj, traj.t0 + tfs)
    np.testing.assert_array_equal(pts.positions, q)
    np.testing.assert_array_equal(pts.velocities, qd)
    np.testing.assert_array_equal(pts.accelerations, qdd)
    np.testing.assert_allclose(pts.positions[-1], [1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(pts.velocities[-1], 0.0, atol=1e-12)


@pytest.mark.parametrize('rate, match', [
    (0.0, r'rate_hz must be > 0, got 0'),
    (-5.0, r'rate_hz must be > 0'),
    (math.nan, r'rate_hz must be finite'),
])
def test_to_points_rejects_bad_rates(rate, match):
    traj = via_point_spline([0.0, 1.0], [[0.0], [1.0]])
    with pytest.raises(ValueError, match=match):
        to_points(traj, rate)


def test_linear_profile_knots_carry_its_constant_velocity():
    traj = profiles_to_trajectory([linear_profile(0.0, 2.0, 1.0, 2.0)])
    np.testing.assert_allclose(traj.velocities[:, 0], [2.0, 2.0])
    np.testing.assert_allclose(traj.accelerations[:, 0], [0.0, 0.0])
