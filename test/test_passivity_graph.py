"""Time-domain passivity over the link, the whole graph (issue 26): wall contact under delay.

The scripted operator reaches the default scene's wall with one clutch reposition (as the
default session does), then pushes into it eleven times (the first held 2 s; ten contacts
are judged, as a link outage beyond the 0.2 s watchdog can swallow one push), with the link
between the sites at 100 ms round trip, +-20 ms jitter each way, 5 % loss in 50 ms bursts
(``benchmarks/contact_runs.py``; the nodes' watchdogs outlast the link's outages there).
From the bag (the master site's own records, which the link never drops), the issue's
bounds:

- with passivity on, the master port's observed energy (master_device's E_obs, sent with
  every pose) never below -1e-6 J, the master's force within the device's 3.3 N, its
  peak-to-peak under 0.1 N one second after the first impact (the tool's contact force
  over 2 N), and, after the ten contacts in free space, the slave within 5 mm of where
  the mapping puts the hand; and the drive refused none of the controller's commands (they
  carry the master's stamp, the link's delay old: the drive is given that delay too);
- with passivity off the same observer goes below zero: the delayed channel makes energy
  (the check can fail).

``benchmarks/bench_passivity_graph.py`` sweeps 0-500 ms.
"""
from __future__ import annotations

import sys
from pathlib import Path

from robo_teleop.config.device import load_device_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'benchmarks'))
from contact_runs import (  # noqa: E402
    CONTACTS,
    DRIFT_MAX_M,
    ENERGY_FLOOR_J,
    SETTLED_PTP_N,
    run_contacts,
)

ROUND_TRIP_MS = 100.0


def test_with_passivity_wall_contact_stays_passive_under_delay_and_loss(tmp_path):
    got = run_contacts(tmp_path, round_trip_ms=ROUND_TRIP_MS, passivity=True)
    print(f'passivity on, {ROUND_TRIP_MS:g} ms round trip: {got}')
    assert got['contacts_n'] >= CONTACTS, got
    assert got['energy_min_j'] >= ENERGY_FLOOR_J, got
    assert got['force_max_n'] <= load_device_config().peak_force + 1e-6, got
    assert got['settled_ptp_n'] < SETTLED_PTP_N, got
    assert got['drift_m'] < DRIFT_MAX_M, got
    assert got['commands_refused_n'] == 0, got


def test_without_passivity_the_delayed_channel_makes_energy(tmp_path):
    # (three contacts show it: the observer falls below zero at the first)
    got = run_contacts(tmp_path, round_trip_ms=ROUND_TRIP_MS, passivity=False, contacts=3)
    print(f'passivity off, {ROUND_TRIP_MS:g} ms round trip: {got}')
    assert got['energy_min_j'] < -1e-3, got      # the observer sees the channel active
