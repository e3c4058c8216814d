"""Tests for robo_teleop.core.planning.profiles: boundary values, derivatives, limits, extrema."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from robo_teleop.core.planning.profiles import (
    PROFILES,
    Profile,
    cubic_profile,
    linear_profile,
    lspb_profile,
    make_profile,
    min_time_profile,
    overshoot,
    position_range,
    quintic_profile,
    time_scaling,
)

positions = st.floats(-3.0, 3.0)
start_times = st.floats(-5.0, 5.0)
durations = st.floats(0.2, 10.0)
rates = st.floats(-2.0, 2.0)
accels = st.floats(-5.0, 5.0)
limits = st.floats(0.1, 10.0)
moves = st.floats(0.01, 5.0).flatmap(lambda d: st.sampled_from([d, -d]))


def boundary_tol(k: int, T: float, *data_and_rates) -> float:
    """1e-12 relative to the size of the boundary data in units of the k-th derivative.

    ``data_and_rates`` are (value, derivative order) pairs: a velocity v counts
    as v T in position units, an acceleration a as a T^2.
    """
    scale = max([1.0] + [abs(v) * T**order for v, order in data_and_rates])
    return 1e-12 * max(1.0, scale / T**k)


@st.composite
def any_profile(draw, kinds=PROFILES) -> Profile:
    """A random feasible profile of one of ``kinds``."""
    kind = draw(st.sampled_from(kinds))
    q0, t0, T = draw(positions), draw(start_times), draw(durations)
    if kind == 'min_time':
        return min_time_profile(q0, q0 + draw(moves), t0,
                                v_max=draw(limits), a_max=draw(limits))
    if kind == 'lspb':
        qf = q0 + draw(moves)
        fraction = draw(st.floats(0.01, 1.0))  # where V sits in (lo, hi]
        lo = abs(qf - q0) / T
        return lspb_profile(q0, qf, t0, t0 + T, V=lo * (1 + fraction))
    qf = draw(positions)
    if kind == 'linear':
        return linear_profile(q0, qf, t0, t0 + T)
    if kind == 'cubic':
        return cubic_profile(q0, qf, t0, t0 + T, v0=draw(rates), vf=draw(rates))
    return quintic_profile(q0, qf, t0, t0 + T, v0=draw(rates), vf=draw(rates),
                           a0=draw(accels), af=draw(accels))


# --- boundary conditions ---------------------------------------------------------

@given(positions, positions, start_times, durations)
def test_linear_boundary_values(q0, qf, t0, T):
    p = linear_profile(q0, qf, t0, t0 + T)
    v = (qf - q0) / T
    for t, q in ((t0, q0), (t0 + T, qf)):
        qt, qdt, qddt = p.sample(t)
        assert abs(qt - q) <= boundary_tol(0, T, (q0, 0), (qf, 0))
        assert abs(qdt - v) <= boundary_tol(1, T, (q0, 0), (qf, 0))
        assert qddt == 0.0


@given(positions, positions, start_times, durations, rates, rates)
def test_cubic_boundary_values(q0, qf, t0, T, v0, vf):
    p = cubic_profile(q0, qf, t0, t0 + T, v0=v0, vf=vf)
    data = ((q0, 0), (qf, 0), (v0, 1), (vf, 1))
    for t, q, v in ((t0, q0, v0), (t0 + T, qf, vf)):
        qt, qdt, _ = p.sample(t)
        assert abs(qt - q) <= boundary_tol(0, T, *data)
        assert abs(qdt - v) <= boundary_tol(1, T, *data)


@given(positions, positions, start_times, durations, rates, rates, accels, accels)
def test_quintic_boundary_values(q0, qf, t0, T, v0, vf, a0, af):
    p = quintic_profile(q0, qf, t0, t0 + T, v0=v0, vf=vf, a0=a0, af=af)
    data = ((q0, 0), (qf, 0), (v0, 1), (vf, 1), (a0, 2), (af, 2))
    for t, want in ((t0, (q0, v0, a0)), (t0 + T, (qf, vf, af))):
        got = p.sample(t)
        for k in range(3):
            assert abs(got[k] - want[k]) <= boundary_tol(k, T, *data)


@given(any_profile(('lspb', 'min_time')))
def test_trapezoids_start_and_end_at_rest(p):
    T = p.duration
    data = ((p.q0, 0), (p.qf, 0))
    for t, q in ((p.t0, p.q0), (p.tf, p.qf)):
        qt, qdt, _ = p.sample(t)
        assert abs(qt - q) <= boundary_tol(0, T, *data)
        assert abs(qdt) <= boundary_tol(1, T, *data)
    # The blends start and end the motion: the acceleration at the ends points
    # towards qf at t0 and away from it at tf, with the blend's magnitude.
    a = p.params['acceleration']
    sign = math.copysign(1.0, p.qf - p.q0)
    assert p.sample(p.t0)[2] == pytest.approx(sign * a, rel=1e-12)
    assert p.sample(p.tf)[2] == pytest.approx(-sign * a, rel=1e-12)


@given(any_profile())
def test_outside_the_interval_holds_the_ends_at_rest(p):
    for t, q in ((p.t0 - 1.0, p.q0), (p.tf + 1.0, p.qf)):
        qt, qdt, qddt = p.sample(t)
        assert abs(qt - q) <= boundary_tol(0, p.duration, (p.q0, 0), (p.qf, 0), *(
            (v, 1) for v in p.params.values()))
        assert (qdt, qddt) == (0.0, 0.0)


def test_extrapolate_continues_with_the_boundary_velocity_and_acceleration():
    p = quintic_profile(0.0, 1.0, 0.0, 1.0, vf=2.0, af=3.0)
    q, qd, qdd = p.sample(1.5, outside='extrapolate')
    # Second-order Taylor step from (qf, vf, af) = (1, 2, 3) over dt = 0.5.
    assert q == pytest.approx(1.0 + 2.0 * 0.5 + 0.5 * 3.0 * 0.25, abs=1e-12)
    assert qd == pytest.approx(2.0 + 3.0 * 0.5, abs=1e-12)
    assert qdd == pytest.approx(3.0, abs=1e-12)


# --- derivative consistency ------------------------------------------------------

@settings(max_examples=200)
@given(any_profile(), st.floats(0.0, 1.0))
def test_velocity_and_acceleration_match_finite_differences(p, s):
    T = p.duration
    h = 1e-5 * T
    t = p.t0 + 2 * h + s * (T - 4 * h)
    # FD across a break of a piecewise profile compares different polynomials.
    assume(np.min(np.abs(p.breaks - t)) > 2 * h)
    q_m, qd_m, _ = p.sample(t - h)
    q_p, qd_p, _ = p.sample(t + h)
    _, qd, qdd = p.sample(t)
    v_scale = max(1.0, abs(p.qf - p.q0) / T, *(abs(v) for v in p.params.values()))
    assert abs((q_p - q_m) / (2 * h) - qd) <= 1e-6 * v_scale
    assert abs((qd_p - qd_m) / (2 * h) - qdd) <= 1e-6 * max(1.0, v_scale / T, abs(qdd))


@given(any_profile(), st.lists(st.floats(-12.0, 22.0), min_size=1, max_size=20))
def test_scalar_and_array_sampling_agree(p, ts):
    arrays = p.sample(np.array(ts))
    for outside in ('hold', 'extrapolate'):
        arrays = p.sample(np.array(ts), outside=outside)
        for i, t in enumerate(ts):
            scalars = p.sample(t, outside=outside)
            for k in range(3):
                assert scalars[k] == pytest.approx(arrays[k][i], rel=1e-12, abs=1e-12)


def test_sample_keeps_the_shape_of_t():
    p = cubic_profile(0.0, 1.0, 0.0, 1.0)
    q, qd, qdd = p.sample(np.zeros((2, 3)))
    assert q.shape == qd.shape == qdd.shape == (2, 3)
    assert isinstance(p.sample(0.5)[0], float)


def test_known_peak_values_of_the_rest_to_rest_polynomials():
    # Cubic 3 s^2 - 2 s^3: peak velocity 6 s (1 - s) = 1.5 at s = 1/2, acceleration 6 at s = 0.
    # Quintic 10 s^3 - 15 s^4 + 6 s^5: velocity 30 s^2 (1 - s)^2 = 30/16 at s = 1/2;
    # acceleration 60 s (1 - s)(1 - 2 s) peaks at s = (3 - sqrt 3)/6 with 10/sqrt(3).
    dq, T = 2.0, 4.0
    c = cubic_profile(0.0, dq, 0.0, T)
    assert c.sample(T / 2)[1] == pytest.approx(1.5 * dq / T, rel=1e-14)
    assert c.sample(0.0)[2] == pytest.approx(6 * dq / T**2, rel=1e-14)
    q5 = quintic_profile(0.0, dq, 0.0, T)
    assert q5.sample(T / 2)[1] == pytest.approx(1.875 * dq / T, rel=1e-14)
    s_peak = (3 - math.sqrt(3)) / 6
    assert q5.sample(s_peak * T)[2] == pytest.approx(10 / math.sqrt(3) * dq / T**2, rel=1e-12)


# --- LSPB ------------------------------------------------------------------------

@given(positions, moves, start_times, durations, st.floats(0.01, 0.99))
def test_lspb_cruises_at_V_with_blend_acceleration_V_over_tb(q0, dq, t0, T, fraction):
    lo = abs(dq) / T
    V = lo * (1 + fraction)
    p = lspb_profile(q0, q0 + dq, t0, t0 + T, V=V)
    # Spong: tb = (q0 - qf + V T) / V for qf > q0; the blend acceleration is V / tb.
    tb = (V * T - abs(dq)) / V
    assert p.params['blend_time'] == pytest.approx(tb, rel=1e-9)
    t = np.linspace(p.t0, p.tf, 2001)
    _, qd, qdd = p.sample(t)
    sign = math.copysign(1.0, dq)
    assert np.max(np.abs(qd)) <= V * (1 + 1e-12)
    np.testing.assert_allclose(p.breaks[1:-1] - t0, [tb, T - tb], rtol=1e-9, atol=1e-12 * T)
    cruise = (t > p.breaks[1]) & (t < p.breaks[-2])
    np.testing.assert_allclose(qd[cruise], sign * V, rtol=1e-12)
    blends = (t < p.breaks[1]) | (t > p.breaks[-2])
    np.testing.assert_allclose(np.abs(qdd[blends]), V / tb, rtol=1e-9)
    assert np.all(qdd[cruise] == 0.0)
    # Continuous position and velocity across the blend ends.
    for b in p.breaks[1:-1]:
        left, right = p.sample(b - 1e-9 * T), p.sample(b + 1e-9 * T)
        assert left[0] == pytest.approx(right[0], abs=1e-7 * (1 + abs(dq)))
        assert left[1] == pytest.approx(right[1], abs=1e-7 * (1 + V))


def test_lspb_at_the_upper_bound_is_bang_bang():
    dq, T = 2.0, 4.0
    p = lspb_profile(0.0, dq, 0.0, T, V=2 * dq / T)
    assert len(p.breaks) == 3  # accelerate, decelerate, no cruise
    assert p.params['blend_time'] == pytest.approx(T / 2)
    q, qd, qdd = p.sample(T / 2)
    assert q == pytest.approx(dq / 2) and qd == pytest.approx(2 * dq / T)
    # Bang-bang covering dq in T accelerates at 4 dq / T^2.
    assert abs(p.sample(0.1)[2]) == pytest.approx(4 * dq / T**2)
    assert abs(p.sample(3.9)[2]) == pytest.approx(4 * dq / T**2)


def test_lspb_handles_a_downward_move():
    p = lspb_profile(1.0, -1.0, 0.0, 2.0, V=1.5)
    q, qd, _ = p.sample(1.0)
    assert q == pytest.approx(0.0, abs=1e-12) and qd == pytest.approx(-1.5)


@pytest.mark.parametrize('V, match', [
    (1.0, r'too small.*\(1, 2\] for T = 2'),    # at the lower bound: no blend
    (0.5, r'too small.*\(1, 2\]'),
    (2.5, r'too large.*\(1, 2\].*bang-bang'),
    (0.0, r'V is a speed and must be > 0'),
    (-1.5, r'V is a speed and must be > 0'),
    (math.nan, r'V must be finite'),
])
def test_lspb_rejects_V_outside_the_feasible_interval(V, match):
    with pytest.raises(ValueError, match=match):
        lspb_profile(0.0, 2.0, 0.0, 2.0, V=V)
    with pytest.raises(ValueError, match=match):
        lspb_profile(2.0, 0.0, 0.0, 2.0, V=V)  # signs handled: same interval downwards


@given(positions, moves, start_times, durations, st.floats(1.0, 20.0))
@example(1.0, 0.01, 0.0, 6.125, 1.0)  # qf - q0 rounds above dq: still the bang-bang bound
def test_lspb_from_the_blend_acceleration(q0, dq, t0, T, factor):
    a = factor * 4 * abs(dq) / T**2  # factor 1 is the bang-bang bound
    p = lspb_profile(q0, q0 + dq, t0, t0 + T, acceleration=a)
    tb = p.params['blend_time']
    # The blends (each covering a tb^2 / 2) plus the cruise at a tb cover |dq|.
    assert a * tb**2 + a * tb * (T - 2 * tb) == pytest.approx(abs(dq), rel=1e-9)
    assert p.params['V'] == pytest.approx(a * tb, rel=1e-12)
    assert abs(p.sample(t0 + 0.5 * tb)[2]) == pytest.approx(a, rel=1e-12)
    assert p.sample(t0 + T)[0] == pytest.approx(q0 + dq, abs=1e-12 * (1 + abs(q0) + abs(dq)))
    # The same motion from Spong's V form.
    same = lspb_profile(q0, q0 + dq, t0, t0 + T, V=p.params['V'])
    assert same.params['blend_time'] == pytest.approx(tb, rel=1e-6, abs=1e-9 * T)


def test_lspb_acceleration_form_rejects_bad_requests():
    with pytest.raises(ValueError, match=r'acceleration = 1 is too small.*>= 4 \|qf - q0\| / '
                                         r'T\^2 = 2 for T = 2'):
        lspb_profile(0.0, 2.0, 0.0, 2.0, acceleration=1.0)
    with pytest.raises(ValueError, match=r'acceleration must be > 0'):
        lspb_profile(0.0, 2.0, 0.0, 2.0, acceleration=-1.0)
    with pytest.raises(ValueError, match=r'exactly one of V .* and acceleration'):
        lspb_profile(0.0, 2.0, 0.0, 2.0, V=1.5, acceleration=3.0)
    with pytest.raises(ValueError, match=r'exactly one of V'):
        lspb_profile(0.0, 2.0, 0.0, 2.0)


def test_lspb_rejects_a_zero_move():
    with pytest.raises(ValueError, match=r'lspb needs qf != q0.*\(0, 0\], is empty'):
        lspb_profile(1.0, 1.0, 0.0, 2.0, V=1.0)


# --- minimum time ----------------------------------------------------------------

def analytic_min_time(dq: float, v_max: float, a_max: float) -> float:
    """Bang-bang minimum: triangle if the peak sqrt(a dq) stays below v_max, else trapezoid."""
    if math.sqrt(a_max * dq) <= v_max:
        return 2 * math.sqrt(dq / a_max)
    return dq / v_max + v_max / a_max


@settings(max_examples=200)
@given(positions, moves, start_times, limits, limits)
def test_min_time_respects_limits_and_is_not_longer_than_necessary(q0, dq, t0, v_max, a_max):
    p = min_time_profile(q0, q0 + dq, t0, v_max=v_max, a_max=a_max)
    T = analytic_min_time(abs(dq), v_max, a_max)
    assert p.duration == pytest.approx(T, rel=1e-12)
    assert p.t0 == t0
    # No motion within the limits can beat either bound alone.
    assert p.duration >= max(abs(dq) / v_max, 2 * math.sqrt(abs(dq) / a_max)) * (1 - 1e-12)
    t = np.linspace(p.t0, p.tf, 4001)
    q, qd, qdd = p.sample(t)
    assert np.max(np.abs(qd)) <= v_max * (1 + 1e-12)
    assert np.max(np.abs(qdd)) <= a_max * (1 + 1e-12)
    # Time optimality (bang-bang): at every instant one limit is active.
    away = np.min(np.abs(t[:, None] - p.breaks[None, :]), axis=1) > 1e-9 * T
    active = (np.isclose(np.abs(qdd), a_max, rtol=1e-9)
              | np.isclose(np.abs(qd), v_max, rtol=1e-9))
    assert np.all(active[away])


def test_min_time_triangle_when_v_max_is_not_reached():
    p = min_time_profile(0.0, 0.5, v_max=10.0, a_max=2.0)
    assert len(p.breaks) == 3
    assert p.tf == pytest.approx(1.0)
    assert p.sample(0.5)[1] == pytest.approx(1.0)  # peak sqrt(a dq) = 1 < v_max


@pytest.mark.parametrize('kw, match', [
    ({'v_max': 0.0, 'a_max': 1.0}, r'v_max must be > 0, got 0'),
    ({'v_max': 1.0, 'a_max': -2.0}, r'a_max must be > 0, got -2'),
    ({'v_max': math.inf, 'a_max': 1.0}, r'v_max must be finite'),
])
def test_min_time_rejects_non_positive_or_infinite_limits(kw, match):
    with pytest.raises(ValueError, match=match):
        min_time_profile(0.0, 1.0, **kw)


def test_min_time_rejects_a_zero_move():
    with pytest.raises(ValueError, match=r'min_time needs qf != q0'):
        min_time_profile(1.0, 1.0, v_max=1.0, a_max=1.0)


# --- infeasible and bad requests -------------------------------------------------

@pytest.mark.parametrize('kind, kw', [
    ('linear', {}), ('cubic', {}), ('quintic', {}), ('lspb', {'V': 1.0}),
])
def test_t0_equal_tf_is_rejected_as_singular(kind, kw):
    with pytest.raises(ValueError, match=r'tf must differ from t0 \(both 1\).*singular'):
        make_profile(kind, 0.0, 1.0, 1.0, 1.0, **kw)


@pytest.mark.parametrize('kind, kw', [
    ('linear', {}), ('cubic', {}), ('quintic', {}), ('lspb', {'V': 1.0}),
])
def test_tf_before_t0_is_rejected(kind, kw):
    with pytest.raises(ValueError, match=r'tf = 1 is before t0 = 2: tf must be after t0'):
        make_profile(kind, 0.0, 1.0, 2.0, 1.0, **kw)


@pytest.mark.parametrize('args, kw, match', [
    ((math.nan, 1.0, 0.0, 1.0), {}, r'q0 must be finite, got nan'),
    ((0.0, math.inf, 0.0, 1.0), {}, r'qf must be finite, got inf'),
    ((0.0, 1.0, math.nan, 1.0), {}, r't0 must be finite'),
    ((0.0, 1.0, 0.0, math.nan), {}, r'tf must be finite'),
    ((0.0, 1.0, 0.0, 1.0), {'v0': math.nan}, r'v0 must be finite'),
    ((0.0, 1.0, 0.0, 1.0), {'af': math.inf}, r'af must be finite'),
    ((0.0, 'x', 0.0, 1.0), {}, r'qf is not a number'),
])
def test_non_finite_inputs_are_rejected(args, kw, match):
    with pytest.raises(ValueError, match=match):
        quintic_profile(*args, **kw)


def test_non_finite_sample_times_are_rejected():
    p = cubic_profile(0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r't must be finite, got nan'):
        p.sample(math.nan)
    with pytest.raises(ValueError, match=r't contains NaN or Inf'):
        p.sample([0.0, math.inf])
    with pytest.raises(ValueError, match=r"outside must be one of \('hold', 'extrapolate'\)"):
        p.sample(0.5, outside='wrap')


def test_make_profile_names_the_known_profiles():
    with pytest.raises(ValueError, match=r"unknown profile 'trapezoidal'; known profiles: "
                                         r'linear, cubic, quintic, lspb, min_time'):
        make_profile('trapezoidal', 0.0, 1.0, 0.0, 1.0)


def test_make_profile_tf_rules():
    with pytest.raises(ValueError, match=r'cubic needs tf'):
        make_profile('cubic', 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match=r'min_time computes its own tf.*pass tf=None'):
        make_profile('min_time', 0.0, 1.0, 0.0, 2.0, v_max=1.0, a_max=1.0)


@given(positions, positions, start_times, durations, rates, rates)
def test_make_profile_dispatches_to_the_named_profile(q0, qf, t0, T, v0, vf):
    a = make_profile('cubic', q0, qf, t0, t0 + T, v0=v0, vf=vf)
    b = cubic_profile(q0, qf, t0, t0 + T, v0=v0, vf=vf)
    assert a.kind == 'cubic'
    np.testing.assert_array_equal(a.coeffs, b.coeffs)
    m = make_profile('min_time', q0, q0 + 1.0, t0, v_max=1.0, a_max=2.0)
    assert m.kind == 'min_time' and m.duration == pytest.approx(1.5)


# --- overshoot -------------------------------------------------------------------

def test_cubic_with_large_end_velocities_overshoots():
    # q = 4 s - 5 s^2 + 2 s^3 (T = 1): qd = 2 (3 s - 2)(s - 1), maximum 28/27 at s = 2/3.
    p = cubic_profile(0.0, 1.0, 0.0, 1.0, v0=4.0)
    assert overshoot(p)
    lo, hi = position_range(p)
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(28 / 27, rel=1e-12)
    q = p.sample(np.linspace(0.0, 1.0, 1001))[0]
    assert q.max() > 1.03


@given(positions, positions, start_times, durations)
def test_rest_to_rest_polynomials_do_not_overshoot(q0, qf, t0, T):
    for kind in ('linear', 'cubic', 'quintic'):
        p = make_profile(kind, q0, qf, t0, t0 + T)
        assert not overshoot(p)
        lo, hi = position_range(p)
        assert lo == pytest.approx(min(q0, qf), abs=1e-12)
        assert hi == pytest.approx(max(q0, qf), abs=1e-12)


@settings(max_examples=200)
@given(any_profile())
def test_overshoot_and_range_agree_with_dense_sampling(p):
    lo, hi = position_range(p)
    t = np.linspace(p.t0, p.tf, 20001)
    q, _, qdd = p.sample(t)
    scale = max(1.0, abs(p.q0), abs(p.qf))
    # The analytic range contains every sample and is reached to within the
    # grid's error, h^2 max|qdd| / 8.
    grid = (t[1] - t[0]) ** 2 * np.max(np.abs(qdd)) / 8 + 1e-12 * scale
    assert q.min() >= lo - 1e-12 * scale and q.max() <= hi + 1e-12 * scale
    assert q.min() <= lo + grid and q.max() >= hi - grid
    tol = 1e-10 * scale
    below, above = min(p.q0, p.qf) - tol, max(p.q0, p.qf) + tol
    if overshoot(p):
        assert lo < below or hi > above
    else:
        assert q.min() >= below and q.max() <= above
    if q.min() < below - grid or q.max() > above + grid:
        assert overshoot(p)


def test_trapezoids_never_overshoot():
    assert not overshoot(lspb_profile(0.0, -2.0, 0.0, 3.0, V=1.0))
    assert not overshoot(min_time_profile(0.0, 2.0, v_max=1.0, a_max=1.0))


# --- time scaling ----------------------------------------------------------------

@pytest.mark.parametrize('kind, kw', [
    ('linear', {}), ('cubic', {}), ('quintic', {}), ('lspb', {'V': 0.7}),
])
def test_time_scaling_runs_from_zero_to_one(kind, kw):
    T = 2.0
    s = time_scaling(kind, T, **kw)
    assert s(0.0)[0] == 0.0 and s(T)[0] == pytest.approx(1.0, abs=1e-15)
    values = s(np.linspace(0.0, T, 501))[0]
    assert values.min() >= 0.0 and values.max() <= 1.0 + 1e-15
    assert np.all(np.diff(values) >= 0.0)


def test_time_scaling_for_min_time_uses_normalised_limits():
    s = time_scaling('min_time', v_max=1.0, a_max=4.0)
    # Distance 1 at a_max 4: triangle, T = 2 sqrt(1/4) = 1, peak speed 2 > v_max, so trapezoid:
    # T = 1/1 + 1/4.
    assert s.duration == pytest.approx(1.25)
    with pytest.raises(ValueError, match=r'min_time computes its own duration'):
        time_scaling('min_time', 1.0, v_max=1.0, a_max=4.0)


@given(any_profile(), st.floats(0.0, 1.0))
def test_time_scaling_of_a_profile_is_its_normalised_copy(p, u):
    assume(p.qf != p.q0)
    s = time_scaling(p)
    t = p.t0 + u * p.duration
    q, qd, qdd = p.sample(t)
    dq = p.qf - p.q0
    got = s(t)
    scale = max(1.0, abs(p.q0), abs(p.qf)) / abs(dq)
    assert got[0] == pytest.approx((q - p.q0) / dq, abs=1e-12 * scale)
    assert got[1] == pytest.approx(qd / dq, rel=1e-12, abs=1e-12 * scale)
    assert got[2] == pytest.approx(qdd / dq, rel=1e-12, abs=1e-12 * scale)


def test_time_scaling_rejects_bad_requests():
    with pytest.raises(ValueError, match=r"time_scaling\('cubic'\) needs the duration T"):
        time_scaling('cubic')
    with pytest.raises(ValueError, match=r'cannot normalise a profile with qf = q0'):
        time_scaling(cubic_profile(1.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match=r'a Profile brings its own times'):
        time_scaling(cubic_profile(0.0, 1.0, 0.0, 1.0), 2.0)
    with pytest.raises(ValueError, match=r'tf must differ from t0'):
        time_scaling('quintic', 0.0)
