#!/usr/bin/env python3
"""The time-domain passivity swept over delay and loss: passivity on against off.

    .venv/bin/python benchmarks/bench_passivity_sweep.py [--seed 0] [--law full|bare]
                                                         [--json FILE | -]

Runs robo_teleop.core.teleop.delayed_teleop (a handle held by a spring-damper hand, the
link model each way with +-20 ms jitter, capped at the one-way delay, and 50 ms loss
bursts, a stiff 3000 N/m wall felt as 300 N/m) for each round trip and loss, with the
controllers on and observing only. ``--law full`` (the default) runs the test bed's
laws (fading force, harvest reserves, drift absorption: docs/passivity.md); ``bare``
the exact cut alone (no reserve, no harvest, no absorption), for comparison. Per row,
one contact held 3 s:

- stable: the master force's peak-to-peak over the hold's last second under 0.1 N;
- settle: from impact (the tool first touching the wall) to the end of the last 100 ms
  window whose master force spans more than 0.1 N ("-": it never settles in the hold);
  p-p 1 s: the master force's peak-to-peak from one second after impact to the hold's
  end (the issue's bound: under 0.1 N);
- peak: the largest master force; min E_obs m / s: each observer's minimum (J);
- dissipated: the controllers' energy, master and slave (J, each in its own units);
- drift: after ten contacts (1.5 s each, 1 s apart), where the mapping puts the tool
  minus where it is, in free space at the end;
- transparency: the free-space parasitic force (rms master force on the way in, before
  impact, at the hand's 5 cm/s: first the first contact's, when the reserves start
  empty, then the worst of the later nine of the ten-contact run) and the transmitted
  stiffness (the settled master force over the handle's penetration, last 0.5 s of
  the hold) against the environment's as the master should feel it (force gain x
  scale x wall stiffness).

The table goes to stdout; ``--json FILE`` writes the rows as JSON (``-``: to stdout).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robo_teleop.core.teleop.delayed_teleop import (  # noqa: E402
    DelayedTeleopSettings,
    hand_targets,
    simulate_delayed_teleop,
)

ROUND_TRIPS = (0.0, 0.05, 0.1, 0.25, 0.5)
LOSSES = (0.0, 0.05)
JITTER_S = 0.02
BURST_S = 0.05
HOLD_S = 3.0
LEAD_S = 0.1
HOLD_END_S = LEAD_S + 0.6 + HOLD_S
SETTLED_N = 0.1          # peak-to-peak under this: settled
WINDOW_S = 0.1           # the settle judge's window
SETTLE_AFTER_S = 1.0     # the bound is judged from this long after impact
STIFFNESS_WINDOW_S = 0.5
#: The bare exact law: the controllers without reserves, harvest or drift absorption.
BARE = {'reserve_j': 0.0, 'remote_reserve_j': 0.0, 'absorb_drift': False}


def settle_time(run) -> float | None:
    """s from impact to the end of the last window spanning more than SETTLED_N."""
    dt = run.settings.dt
    start, end = round(run.impact_time_s / dt), round(HOLD_END_S / dt)
    width = round(WINDOW_S / dt)
    force = run.master_force[start:end]
    windows = np.lib.stride_tricks.sliding_window_view(force, width)
    spans = windows.max(axis=1) - windows.min(axis=1)
    unsettled = np.flatnonzero(spans > SETTLED_N)
    if unsettled.size and unsettled[-1] + width >= force.size - 1:
        return None
    return 0.0 if not unsettled.size else (unsettled[-1] + width) * dt


def later_parasitic(run) -> float:
    """The worst rms master force (N) on the free-space way in of contacts 2 and on."""
    target = run.hand_target
    approach = (np.diff(target, prepend=target[0]) > 0) & (target < run.settings.wall_position)
    starts = np.flatnonzero(np.diff(approach.astype(int)) == 1)[1:] + 1
    worst = 0.0
    for start in starts:
        end = start + np.argmin(approach[start:])
        # free space only: until the tool first touches the wall on this approach
        touch = np.flatnonzero(run.contact_force[start:end] > 0.0)
        end = start + touch[0] if touch.size else end
        if end > start:
            worst = max(worst, float(np.sqrt(np.mean(run.master_force[start:end] ** 2))))
    return worst


def row(round_trip_s: float, loss: float, passivity: bool, seed: int,
        law: dict | None = None) -> dict:
    settings = DelayedTeleopSettings(round_trip_s=round_trip_s, jitter_s=JITTER_S, loss=loss,
                                     burst_s=BURST_S, passivity=passivity, seed=seed,
                                     **(law or {}))
    run = simulate_delayed_teleop(hand_targets(contacts=1, hold_s=HOLD_S, release_s=0.5,
                                               lead_s=LEAD_S), settings)
    ten = simulate_delayed_teleop(hand_targets(contacts=10, hold_s=1.5, release_s=1.0,
                                               lead_s=LEAD_S), settings)
    s = run.settings
    free = run.window(LEAD_S, run.impact_time_s)
    held = run.window(HOLD_END_S - STIFFNESS_WINDOW_S, HOLD_END_S)
    penetration = run.master_position[held] - s.wall_position / s.scale
    force = -run.master_force[held]
    stiffness = (float(np.mean(force) / np.mean(penetration))
                 if np.mean(penetration) > 1e-6 else float('nan'))
    return {
        'round_trip_ms': round_trip_s * 1e3, 'loss': loss, 'passivity': passivity,
        'stable': run.peak_to_peak(run.master_force, HOLD_END_S - 1.0, HOLD_END_S)
        < SETTLED_N,
        'settle_s': settle_time(run),
        'settled_peak_to_peak_n': run.peak_to_peak(
            run.master_force, run.impact_time_s + SETTLE_AFTER_S, HOLD_END_S),
        'peak_force_n': float(np.abs(run.master_force).max()),
        'min_energy_observed_j': float(min(run.energy_observed_master.min(),
                                           run.energy_observed_slave.min())),
        'min_energy_observed_master_j': float(run.energy_observed_master.min()),
        'min_energy_observed_slave_j': float(run.energy_observed_slave.min()),
        'dissipated_master_j': float(run.energy_dissipated_master[-1]),
        'dissipated_slave_j': float(run.energy_dissipated_slave[-1]),
        'drift_after_ten_mm': float(abs(ten.drift[-1]) * 1e3),
        'parasitic_force_rms_n': float(np.sqrt(np.mean(run.master_force[free] ** 2))),
        'later_parasitic_force_rms_n': later_parasitic(ten),
        'transmitted_stiffness_n_per_m': stiffness,
        'environment_stiffness_n_per_m': s.force_gain * s.scale * s.wall_stiffness,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--law', choices=('full', 'bare'), default='full',
                        help='full: the test bed\'s laws; bare: the exact cut alone')
    parser.add_argument('--json', metavar='FILE', help="write the rows as JSON ('-': stdout)")
    args = parser.parse_args()
    law = BARE if args.law == 'bare' else None
    t0 = time.perf_counter()
    rows = [row(rt, loss, on, args.seed, law) for loss in LOSSES for rt in ROUND_TRIPS
            for on in (True, False)]
    print('| RTT ms | loss | TDPA | stable | settle s | p-p 1 s N | peak N | min E_obs m / s J | '
          'dissipated m/s J | drift mm | parasitic N (later) | stiffness N/m (env) |')
    print('|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|')
    for r in rows:
        settle = '-' if r['settle_s'] is None else f"{r['settle_s']:.2f}"
        print(f"| {r['round_trip_ms']:.0f} | {r['loss']:.0%} | {'on' if r['passivity'] else 'off'}"
              f" | {'yes' if r['stable'] else 'no'} | {settle} | "
              f"{r['settled_peak_to_peak_n']:.3f} | {r['peak_force_n']:.2f} | "
              f"{r['min_energy_observed_master_j']:.1e} / "
              f"{r['min_energy_observed_slave_j']:.1e} | "
              f"{r['dissipated_master_j']:.4f} / {r['dissipated_slave_j']:.4f} | "
              f"{r['drift_after_ten_mm']:.2f} | {r['parasitic_force_rms_n']:.3f} "
              f"({r['later_parasitic_force_rms_n']:.3f}) | "
              f"{r['transmitted_stiffness_n_per_m']:.0f} "
              f"({r['environment_stiffness_n_per_m']:.0f}) |")
    print(f'\n{len(rows)} rows, seed {args.seed}, law {args.law}, '
          f'{time.perf_counter() - t0:.1f} s')
    if args.json:
        text = json.dumps({'seed': args.seed, 'law': args.law, 'rows': rows}, indent=2)
        if args.json == '-':
            print(text)
        else:
            Path(args.json).write_text(text + '\n')


if __name__ == '__main__':
    main()
