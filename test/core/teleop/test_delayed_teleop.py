"""The issue's contact tests on the pure delayed teleoperator: a stiff wall through a lossy,
jittered link at round trips 0 to 500 ms, with the time-domain passivity on and off, and
the checks shown able to fail (passivity off, the bare exact law, no drift recovery)."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from robo_teleop.core.teleop.delayed_teleop import (
    DelayedTeleopSettings,
    hand_targets,
    simulate_delayed_teleop,
)

ROUND_TRIPS = (0.0, 0.05, 0.1, 0.25, 0.5)
UNSTABLE_ROUND_TRIPS = (0.1, 0.25, 0.5)
SEEDS = (0, 1, 2)
# The channel: +-20 ms jitter (capped at the one-way delay), 5 % loss, 50 ms bursts.
CHANNEL = {'jitter_s': 0.02, 'loss': 0.05, 'burst_s': 0.05}
ENERGY_FLOOR_J = -1e-6
PEAK_FORCE_N = 3.3
SETTLED_PEAK_TO_PEAK_N = 0.1
SETTLE_AFTER_S = 1.0
DRIFT_LIMIT_M = 0.005
HOLD_S = 3.0
LEAD_S = 0.1
# The hold ends after the lead, the 0.6 s move in and the hold.
HOLD_END_S = LEAD_S + 0.6 + HOLD_S
OSCILLATING_N = 1.0     # peak-to-peak over the hold's last second: sustained oscillation


# The bare exact law of the first version: no reserve, no harvest, no absorption.
BARE = (('reserve_j', 0.0), ('remote_reserve_j', 0.0), ('absorb_drift', False))
# The transmitted stiffness (N/m, against 300) each round trip keeps at least, seeds 0-2:
# a guard on the transparency the laws bought (docs/passivity.md, "The sweep").
STIFFNESS_FLOOR = {0.0: 250.0, 0.05: 200.0, 0.1: 130.0, 0.25: 60.0, 0.5: 50.0}
STIFFNESS_WINDOW_S = 0.5


@functools.cache
def contact(round_trip_s: float, passivity: bool, seed: int = 0, law: tuple = ()):
    return simulate_delayed_teleop(
        hand_targets(contacts=1, hold_s=HOLD_S, release_s=0.5, lead_s=LEAD_S),
        DelayedTeleopSettings(round_trip_s=round_trip_s, passivity=passivity, seed=seed,
                              **CHANNEL, **dict(law)))


@functools.cache
def ten_contacts(round_trip_s: float, law: tuple = ()):
    return simulate_delayed_teleop(
        hand_targets(contacts=10, hold_s=1.5, release_s=1.0, lead_s=LEAD_S),
        DelayedTeleopSettings(round_trip_s=round_trip_s, **CHANNEL, **dict(law)))


@pytest.mark.parametrize('round_trip_s', ROUND_TRIPS)
@pytest.mark.parametrize('seed', SEEDS)
def test_with_passivity_the_observed_energy_never_goes_negative(round_trip_s, seed):
    run = contact(round_trip_s, True, seed)
    assert run.impact_time_s is not None
    assert run.energy_observed_master.min() >= ENERGY_FLOOR_J
    assert run.energy_observed_slave.min() >= ENERGY_FLOOR_J


@pytest.mark.parametrize('round_trip_s', ROUND_TRIPS)
@pytest.mark.parametrize('seed', SEEDS)
def test_with_passivity_the_master_force_stays_within_the_device_peak(round_trip_s, seed):
    assert np.abs(contact(round_trip_s, True, seed).master_force).max() <= PEAK_FORCE_N


@pytest.mark.parametrize('round_trip_s', ROUND_TRIPS)
def test_with_passivity_the_master_force_settles_a_second_after_impact(round_trip_s):
    worst = 0.0
    for seed in SEEDS:
        run = contact(round_trip_s, True, seed)
        worst = max(worst, run.peak_to_peak(run.master_force,
                                            run.impact_time_s + SETTLE_AFTER_S, HOLD_END_S))
    assert worst < SETTLED_PEAK_TO_PEAK_N


def test_the_bare_exact_cut_chatters_so_the_settle_check_can_fail():
    # The exact cut alone switches the force off at every reversal of a stuck handle.
    run = contact(0.0, True, 0, BARE)
    assert run.peak_to_peak(run.master_force, run.impact_time_s + SETTLE_AFTER_S,
                            HOLD_END_S) > 10 * SETTLED_PEAK_TO_PEAK_N
    assert run.energy_observed_master.min() >= ENERGY_FLOOR_J


@pytest.mark.parametrize('round_trip_s', ROUND_TRIPS)
def test_with_passivity_the_wall_is_still_felt(round_trip_s):
    for seed in SEEDS:
        run = contact(round_trip_s, True, seed)
        held = run.window(HOLD_END_S - STIFFNESS_WINDOW_S, HOLD_END_S)
        stiffness = np.mean(-run.master_force[held]) / np.mean(run.master_position[held])
        assert stiffness > STIFFNESS_FLOOR[round_trip_s]
        assert stiffness < 1.1 * run.settings.force_gain * run.settings.wall_stiffness


@pytest.mark.parametrize('round_trip_s', ROUND_TRIPS)
def test_with_passivity_the_drift_after_ten_contacts_is_small(round_trip_s):
    run = ten_contacts(round_trip_s)
    assert abs(run.drift[-1]) < DRIFT_LIMIT_M
    assert abs(run.master_position[-1] * run.settings.scale
               - run.slave_position[-1]) < DRIFT_LIMIT_M


@pytest.mark.parametrize('round_trip_s', (0.1, 0.5))
def test_without_drift_feedback_and_absorption_the_drift_check_fails(round_trip_s):
    run = ten_contacts(round_trip_s, (('drift_gain', 0.0), ('absorb_drift', False)))
    assert abs(run.drift[-1]) > DRIFT_LIMIT_M


@pytest.mark.parametrize('round_trip_s', UNSTABLE_ROUND_TRIPS)
def test_without_passivity_a_delayed_contact_goes_unstable(round_trip_s):
    run = contact(round_trip_s, False)
    oscillation = run.peak_to_peak(run.master_force, HOLD_END_S - 1.0, HOLD_END_S)
    assert oscillation > OSCILLATING_N                                # sustained
    assert run.energy_observed_master.min() < -1e-3 or run.energy_observed_slave.min() < -1e-3


def test_without_passivity_and_without_delay_the_contact_is_stable():
    # the instability check above judges the delay, not the contact itself
    run = contact(0.0, False)
    assert run.peak_to_peak(run.master_force, run.impact_time_s + SETTLE_AFTER_S,
                            HOLD_END_S) < SETTLED_PEAK_TO_PEAK_N


def test_a_run_is_repeatable_and_the_seed_matters():
    a, b = contact(0.25, True, 0), contact(0.25, True, 1)
    again = simulate_delayed_teleop(a.hand_target, a.settings)
    np.testing.assert_array_equal(again.master_force, a.master_force)
    assert not np.array_equal(a.master_force, b.master_force)


@pytest.mark.parametrize('kwargs, message', [
    ({'round_trip_s': -0.1}, 'round_trip_s must be >= 0'),
    ({'loss': 1.5}, 'loss must be within'),
    ({'seed': -1}, 'seed must be an int'),
    ({'passivity': 'yes'}, 'passivity must be a bool'),
    ({'absorb_drift': 1}, 'absorb_drift must be a bool'),
    ({'reserve_j': -1e-3}, 'reserve_j must be >= 0'),
    ({'wall_stiffness': 0.0}, 'wall_stiffness must be > 0'),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DelayedTeleopSettings(**kwargs)


def test_a_bad_target_is_refused():
    with pytest.raises(ValueError, match='hand_target'):
        simulate_delayed_teleop(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match='at least one step'):
        simulate_delayed_teleop(np.array([]))
