"""The link model: delay and jitter as set, loss and its bursts as set, repeatable by seed."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from robo_teleop.core.teleop.link_model import (
    JITTER_SLOPE,
    LinkModel,
    gilbert_elliott_transitions,
)

N = 10_000
PERIOD = 1e-3                       # a 1 kHz stream
TIMES = np.arange(N) * PERIOD


def admit_all(model: LinkModel, times) -> list[float | None]:
    return [model.admit(float(t)) for t in times]


def runs_of_losses(dues) -> list[int]:
    """Lengths of the runs of consecutive lost messages."""
    out, run = [], 0
    for due in dues:
        if due is None:
            run += 1
        elif run:
            out.append(run)
            run = 0
    return out + ([run] if run else [])


# -- delay and jitter --------------------------------------------------------------------
def test_no_jitter_is_a_constant_delay():
    model = LinkModel(delay_s=0.05)
    dues = np.array(admit_all(model, TIMES))
    np.testing.assert_allclose(dues - TIMES, 0.05, atol=1e-12)


@pytest.mark.parametrize('reorder', [False, True])
def test_jitter_spreads_the_delay_uniformly_about_the_set_delay(reorder):
    delay, jitter = 0.05, 0.005
    dues = np.array(admit_all(LinkModel(delay, jitter, seed=3, reorder=reorder), TIMES))
    applied = dues - TIMES
    assert abs(applied.mean() - delay) < 0.5e-3                     # mean delay
    assert applied.std() == pytest.approx(jitter / math.sqrt(3), rel=0.05)   # uniform's
    assert applied.min() >= delay - jitter - 1e-12 and applied.max() <= delay + jitter + 1e-12
    assert applied.min() < delay - 0.9 * jitter and applied.max() > delay + 0.9 * jitter


def test_without_reorder_no_message_overtakes_another_nor_waits_behind_one():
    dues = np.array(admit_all(LinkModel(0.05, 0.01, seed=1), TIMES))
    gaps = np.diff(dues)
    assert (gaps > 0).all()                                          # in order
    # the delay changes at JITTER_SLOPE at most: 1 ms apart in, 0.5-1.5 ms apart out
    assert gaps.min() >= (1 - JITTER_SLOPE) * PERIOD - 1e-12
    assert gaps.max() <= (1 + JITTER_SLOPE) * PERIOD + 1e-12


def test_with_reorder_a_1khz_stream_is_reordered():
    dues = np.array(admit_all(LinkModel(0.05, 0.005, seed=1, reorder=True), TIMES))
    overtaken = int((np.diff(dues) < 0).sum())
    assert overtaken > N / 4             # 5 ms of independent jitter on 1 ms spacing


def test_times_that_go_back_are_taken_as_the_latest():
    model = LinkModel(0.01, 0.002, seed=2)
    dues = [model.admit(t) for t in (1.0, 1.001, 1.0005, 1.002)]
    assert dues == sorted(dues)


# -- loss --------------------------------------------------------------------------------
@pytest.mark.parametrize('loss', [0.02, 0.1, 0.3])
def test_independent_loss_drops_the_set_fraction(loss):
    model = LinkModel(0.0, loss=loss, seed=11)
    dues = admit_all(model, TIMES)
    sigma = math.sqrt(loss * (1 - loss) / N)
    assert abs(model.dropped / N - loss) < 4 * sigma
    assert model.dropped == sum(d is None for d in dues) and model.admitted == N
    # independent: runs are geometric, 1 / (1 - loss) messages long on average
    runs = runs_of_losses(dues)
    assert model.bursts == len(runs)
    assert np.mean(runs) == pytest.approx(1 / (1 - loss), rel=0.05)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('loss, burst_s', [(0.1, 0.02), (0.05, 0.01), (0.2, 0.005)])
def test_bursts_have_the_set_mean_length_and_the_set_fraction_is_lost(seed, loss, burst_s):
    # 100 s at 1 kHz: 500-4000 bursts, so the figures settle to some 6 % (1 sigma, seen
    # over 40 seeds); 10 s would hold 50-400.
    n = 100_000
    model = LinkModel(0.0, loss=loss, burst_s=burst_s, seed=seed)
    dues = admit_all(model, np.arange(n) * PERIOD)
    assert model.dropped / n == pytest.approx(loss, rel=0.2)
    runs = runs_of_losses(dues)
    assert model.bursts == len(runs)
    _, r = gilbert_elliott_transitions(loss, burst_s, PERIOD)
    assert np.mean(runs) == pytest.approx(1 / r, rel=0.2)          # in messages
    assert np.mean(runs) * PERIOD == pytest.approx(burst_s, rel=0.25)   # in time


def test_the_transition_probabilities_give_the_loss_and_the_burst():
    p, r = gilbert_elliott_transitions(0.1, 0.02, 1e-3)
    assert p / (p + r) == pytest.approx(0.1)                        # stationary loss
    assert 1 / r == pytest.approx(20.56, abs=0.01)
    p, r = gilbert_elliott_transitions(0.1, 0.02, 1e-6)             # a fine step
    assert 1e-6 / r == pytest.approx(0.02, rel=1e-3)                # the burst in time
    assert gilbert_elliott_transitions(0.25, 0.0, 1e-3) == (0.25, 0.75)   # independent


def test_loss_zero_keeps_all_and_one_drops_all_in_one_burst():
    keep = LinkModel(0.0, loss=0.0, burst_s=0.02)
    assert all(d is not None for d in admit_all(keep, TIMES)) and keep.bursts == 0
    drop = LinkModel(0.0, loss=1.0, burst_s=0.02)
    assert all(d is None for d in admit_all(drop, TIMES))
    assert (drop.dropped, drop.bursts) == (N, 1)


def test_a_long_idle_gap_costs_no_time_and_keeps_the_statistics():
    model = LinkModel(0.0, 0.0, loss=0.1, burst_s=0.001, seed=5)
    admit_all(model, TIMES)
    start = time.perf_counter()
    later = admit_all(model, 1e6 + TIMES)          # 11.6 days later
    assert time.perf_counter() - start < 1.0
    assert sum(d is None for d in later) / N == pytest.approx(0.1, rel=0.2)


# -- the seed ----------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_drops_and_delays():
    def run(seed, jitter=0.005):
        return admit_all(LinkModel(0.05, jitter, loss=0.1, burst_s=0.02, seed=seed), TIMES)
    first = run(42)
    assert run(42) == first
    other = run(43)
    assert [d is None for d in other] != [d is None for d in first]
    # the loss has a stream of its own: another jitter loses the same messages
    assert [d is None for d in run(42, jitter=0.02)] == [d is None for d in first]


def test_the_drops_belong_to_the_time_axis_not_to_the_message_timing():
    # A run repeated on a real machine sees its messages a little earlier or later: the
    # lost periods are the same, so nearly the same messages are lost.
    rng = np.random.default_rng(0)
    shaken = TIMES + rng.uniform(-1e-4, 1e-4, N)
    shaken[0] = TIMES[0]                          # the link's time starts with the first
    a = [d is None for d in admit_all(LinkModel(0.0, loss=0.1, burst_s=0.02, seed=9), TIMES)]
    b = [d is None for d in admit_all(LinkModel(0.0, loss=0.1, burst_s=0.02, seed=9),
                                      np.sort(shaken))]
    agree = np.mean(np.array(a) == np.array(b))
    assert agree > 0.99


# -- refusals ----------------------------------------------------------------------------
@pytest.mark.parametrize('kwargs, message', [
    ({'delay_s': -0.01}, 'delay_s must be finite and >= 0'),
    ({'delay_s': math.nan}, 'delay_s must be finite'),
    ({'delay_s': math.inf}, 'delay_s must be finite'),
    ({'delay_s': 'soon'}, 'delay_s must be a number'),
    ({'delay_s': 0.01, 'jitter_s': -0.001}, 'jitter_s must be finite and >= 0'),
    ({'delay_s': 0.01, 'jitter_s': 0.02}, 'must not exceed delay_s'),
    ({'delay_s': 0.0, 'loss': -0.1}, 'loss must be finite and >= 0'),
    ({'delay_s': 0.0, 'loss': 1.5}, r'loss must be within \[0, 1\]'),
    ({'delay_s': 0.0, 'loss': math.nan}, 'loss must be finite'),
    ({'delay_s': 0.0, 'loss': True}, 'loss must be a number'),
    ({'delay_s': 0.0, 'burst_s': -1.0}, 'burst_s must be finite and >= 0'),
    ({'delay_s': 0.0, 'seed': -1}, 'seed must be an int >= 0'),
    ({'delay_s': 0.0, 'seed': 1.5}, 'seed must be an int >= 0'),
    ({'delay_s': 0.0, 'seed': True}, 'seed must be an int >= 0'),
    ({'delay_s': 0.0, 'reorder': 'yes'}, 'reorder must be a bool'),
])
def test_bad_parameters_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LinkModel(**kwargs)


def test_a_non_finite_first_time_is_refused():
    with pytest.raises(ValueError, match='t must be finite'):
        LinkModel(0.01).admit(math.nan)


def test_bad_transition_arguments_are_refused():
    with pytest.raises(ValueError, match='loss must be within'):
        gilbert_elliott_transitions(2.0, 0.01, 0.001)
    with pytest.raises(ValueError, match='step_s must be finite'):
        gilbert_elliott_transitions(0.1, 0.01, -1.0)
