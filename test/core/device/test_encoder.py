"""Tests for robo_teleop.core.device.encoder: channels, 4x decoding, wrap, angle, velocity."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.device.encoder import (
    EncoderVelocityEstimator,
    QuadratureCounter,
    QuadratureDecoder,
    angle_to_counts,
    calibrate_zero_counts,
    counts_per_rev,
    counts_to_angle,
    quadrature_channels,
    unwrap_counts,
)

N = 500                      # cycles per revolution
COUNT = 2 * math.pi / (4 * N)  # rad per count


def test_channels_are_90_degrees_apart_and_a_leads_b():
    # Sample one electrical cycle finely: each channel is high half the cycle,
    # B's edges come a quarter cycle after A's.
    n = 1
    angles = np.linspace(0.0, 2 * math.pi, 4000, endpoint=False) + 1e-6
    a, b = quadrature_channels(angles, n)
    assert a.mean() == pytest.approx(0.5, abs=1e-3)
    assert b.mean() == pytest.approx(0.5, abs=1e-3)
    rise_a = angles[np.flatnonzero(np.diff(a.astype(int)) == 1)[0] + 1]
    rise_b = angles[np.flatnonzero(np.diff(b.astype(int)) == 1)[0] + 1]
    assert rise_b - rise_a == pytest.approx(math.pi / 2, abs=2e-3)


def _sweep(angles):
    """Decode channels sampled along ``angles`` (each step under one count)."""
    decoder = QuadratureDecoder(*quadrature_channels(angles[0], N))
    for angle in angles[1:]:
        decoder.update(*quadrature_channels(angle, N))
    return decoder


def test_decoding_forward_and_backward_sweep():
    up = np.linspace(0.0, 0.3, 20000)
    d = _sweep(up)
    assert d.errors == 0
    # independent of the implementation: 0.3 rad at 2000 counts/rev
    assert abs(d.count - 0.3 / COUNT) <= 1
    d = _sweep(up[::-1])
    assert abs(d.count + 0.3 / COUNT) <= 1


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-0.9, 0.9), min_size=1, max_size=30),
       st.floats(-3.0, 3.0))
def test_decoding_with_reversals_tracks_angle_within_one_count(steps, start):
    # A random walk with direction reversals, sampled finer than one count.
    path = [start]
    for s in steps:
        path.append(path[-1] + s * 40 * COUNT)
    angles = np.concatenate([np.linspace(p, q, 400) for p, q in zip(path, path[1:])])
    d = _sweep(angles)
    assert d.errors == 0
    assert abs(d.count - (angles[-1] - angles[0]) / COUNT) <= 1


def test_illegal_double_transitions_are_counted_not_moved():
    d = QuadratureDecoder()
    assert d.update(True, True) == 0       # 00 -> 11: both channels changed
    assert d.errors == 1 and d.count == 0
    d.update(False, True)                 # 11 -> 01: one step forward
    assert d.count == 1
    d.update(True, False)                 # 01 -> 10: illegal again
    assert d.errors == 2 and d.count == 1
    # Sampling too slowly (2 counts per sample) shows up as errors.
    slow = _sweep(np.arange(0.0, 100 * COUNT, 2 * COUNT) + COUNT / 2)
    assert slow.errors == 49 and slow.count == 0


def test_unchanged_state_counts_nothing():
    d = QuadratureDecoder(True, False, count=7)
    assert d.update(True, False) == 0
    assert d.count == 7 and d.errors == 0


def test_counter_register_wraps_and_unwrap_recovers_continuous_count():
    c = QuadratureCounter(cycles_per_rev=N, counter_bits=16, initial_raw=65530)
    c.track(20.5 * COUNT)
    assert c.raw == (65530 + 20) % 65536 == 14
    assert unwrap_counts(65530, c.raw, 16) == 20
    c.track(-10.5 * COUNT)
    assert c.raw == 65530 - 11


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-100.0, 100.0), min_size=2, max_size=40),
       st.integers(0, 255))
def test_driver_unwraps_many_wraps_of_a_small_counter(moves, initial_raw):
    # An 8-bit counter wraps every 256 counts; moves of up to 100 counts per
    # reading stay under the half range, so unwrapping is exact.
    c = QuadratureCounter(cycles_per_rev=N, counter_bits=8, initial_raw=initial_raw)
    angle, continuous, prev = 0.0, 0, c.raw
    for m in moves:
        angle += m * COUNT
        c.track(angle)
        continuous += unwrap_counts(prev, c.raw, 8)
        prev = c.raw
    assert continuous == c.count - initial_raw
    # within one count, to float rounding (-194 counts from -0.6063 rad: 2.6e-17 over)
    assert abs(counts_to_angle(continuous, cycles_per_rev=N) - angle) <= COUNT * (1 + 1e-9)


def test_counts_to_angle_errata_formula():
    # theta = (2 pi / 4n) (Q - Q_zero); 4n = 2000 counts per revolution
    assert counts_per_rev(N) == 2000
    assert counts_to_angle(2000, cycles_per_rev=N) == pytest.approx(2 * math.pi)
    assert counts_to_angle(1250, cycles_per_rev=N, zero_counts=1000) == pytest.approx(
        2 * math.pi * 250 / 2000)
    np.testing.assert_allclose(
        counts_to_angle([0, 10], cycles_per_rev=[1, 10], zero_counts=[2, 0]),
        [2 * math.pi * -2 / 4, 2 * math.pi * 10 / 40])


@settings(max_examples=100, deadline=None)
@given(st.floats(-50.0, 50.0), st.integers(-10**6, 10**6))
def test_angle_counts_round_trip_within_one_count(angle, zero):
    q = angle_to_counts(angle, cycles_per_rev=N, zero_counts=zero)
    back = counts_to_angle(q, cycles_per_rev=N, zero_counts=zero)
    assert -1e-9 <= angle - back < COUNT + 1e-9


@settings(max_examples=100, deadline=None)
@given(st.integers(-10**6, 10**6), st.floats(-3.2, 3.2))
def test_calibration_makes_the_pose_read_its_angle(counts, pose_angle):
    q0 = calibrate_zero_counts(counts, pose_angle, cycles_per_rev=N)
    assert counts_to_angle(counts, cycles_per_rev=N, zero_counts=q0) == pytest.approx(
        pose_angle, abs=1e-9)


def test_calibration_of_a_counter_started_at_an_unknown_pose():
    # The encoder is relative: power on anywhere, calibrate at a known pose.
    true_start, pose = 0.7, -0.2
    c = QuadratureCounter(cycles_per_rev=N, angle=true_start, initial_raw=123)
    c.track(pose)
    q0 = calibrate_zero_counts(c.count, pose, cycles_per_rev=N)
    c.track(pose + 0.5)
    assert abs(counts_to_angle(c.count, cycles_per_rev=N, zero_counts=q0) - (pose + 0.5)) <= COUNT


def test_velocity_uses_measured_dt_and_filters_quantisation():
    # A shaft at 3 rad/s read with jittered periods: the estimate converges
    # to the true speed; the raw per-sample difference is much noisier.
    rng = np.random.default_rng(1)
    omega = 3.0
    est = EncoderVelocityEstimator(cycles_per_rev=N, cutoff_hz=20.0)
    t, raw, filt = 0.0, [], []
    q_prev = None
    for _ in range(2000):
        t += rng.uniform(0.5e-3, 1.5e-3)
        q = angle_to_counts(omega * t, cycles_per_rev=N)
        v = float(est.update([q], t)[0])
        if q_prev is not None:
            raw.append((q - q_prev[0]) * COUNT / (t - q_prev[1]))
            filt.append(v)
        q_prev = (q, t)
    filt, raw = np.array(filt[500:]), np.array(raw[500:])
    assert filt.mean() == pytest.approx(omega, rel=0.01)
    assert filt.std() < 0.2 * raw.std()


def test_velocity_assuming_constant_dt_would_be_wrong():
    # Periods alternating 0.5 ms / 1.5 ms: with the measured dt each raw
    # difference is right; an assumed 1 ms would be off by 50 % each sample.
    est = EncoderVelocityEstimator(cycles_per_rev=1, cutoff_hz=1e6)
    est.update([0], 0.0)
    rad_per_count = 2 * math.pi / 4
    t, q = 0.0, 0
    for k in range(10):
        dt = 0.5e-3 if k % 2 else 1.5e-3
        t += dt
        q += 3 if k % 2 else 9        # 6000 counts/s throughout
        v = est.update([q], t)
    assert float(v[0]) == pytest.approx(6000 * rad_per_count, rel=1e-3)


def test_velocity_estimator_errors():
    est = EncoderVelocityEstimator(cycles_per_rev=N)
    np.testing.assert_array_equal(est.update([1, 2, 3], 1.0), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='t must increase'):
        est.update([1, 2, 3], 1.0)
    with pytest.raises(ValueError, match=r'counts must have shape \(3,\)'):
        est.update([1, 2], 2.0)
    est.reset()
    np.testing.assert_array_equal(est.update([5], 0.5), [0.0])


def test_unwrap_counts_errors():
    with pytest.raises(ValueError, match=r'raw must be in \[0, 65536\)'):
        unwrap_counts(0, 70000, 16)
    with pytest.raises(ValueError, match='prev_raw must be in'):
        unwrap_counts(-1, 0, 16)
    with pytest.raises(ValueError, match='same shape'):
        unwrap_counts([1, 2], [1, 2, 3], 16)
    with pytest.raises(ValueError, match='raw must be integer counts'):
        unwrap_counts(1, 2.5, 16)
    with pytest.raises(ValueError, match='bits must be an integer'):
        unwrap_counts(1, 2, 0)


def test_bad_arguments():
    with pytest.raises(ValueError, match='cycles_per_rev must be > 0'):
        counts_to_angle(1, cycles_per_rev=0)
    with pytest.raises(ValueError, match='counts contains NaN'):
        counts_to_angle(float('nan'), cycles_per_rev=N)
    with pytest.raises(ValueError, match='angle contains NaN'):
        quadrature_channels(float('inf'), N)
    with pytest.raises(ValueError, match='angle must be finite'):
        QuadratureCounter(cycles_per_rev=N).track(float('nan'))
    with pytest.raises(ValueError, match=r'initial_raw must be in \[0, 256\)'):
        QuadratureCounter(cycles_per_rev=N, counter_bits=8, initial_raw=256)
    with pytest.raises(ValueError, match='zero_counts must be integer'):
        angle_to_counts(0.0, cycles_per_rev=N, zero_counts=0.5)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-0.05, 0.05), min_size=1, max_size=20))
def test_counter_state_is_the_channel_state_of_its_shaft(moves):
    # The hardware counter's decoder ends each move in the state the
    # channels show at that angle, and counts what an angle sweep decodes.
    c = QuadratureCounter(cycles_per_rev=N)
    angle = 0.0
    for m in moves:
        angle += m
        c.track(angle)
        assert c.decoder.state == quadrature_channels(angle, N)
        assert c.count == angle_to_counts(angle, cycles_per_rev=N)
    assert c.decoder.errors == 0
