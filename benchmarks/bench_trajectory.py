#!/usr/bin/env python3
"""Trajectory benchmark: sampling cost per profile, and durations against ruckig.

A script, not a test. Prints two tables:

1. sampling: time per sample of each profile, scalar calls and vectorised
   over 1000 times, plus the 6-joint JointSpaceTrajectory;
2. durations: for random rest-to-rest moves under the same v_max, a_max (and
   a jerk limit), the mean duration of each profile and its ratio to ruckig's
   time-optimal jerk-limited trajectory. ruckig with an infinite jerk limit
   must equal our min_time profile; the script checks that too.

ruckig is optional (``pip install -r benchmarks/requirements-trajectory-bench.txt``
into .venv); without it the comparison is skipped and the script says so.

    .venv/bin/python benchmarks/bench_trajectory.py [--moves 1000] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robo_teleop.core.multi_axis import (  # noqa: E402
    min_duration,
    sample_trajectory,
    synchronized_profiles,
)
from robo_teleop.core.profiles import PROFILES, make_profile  # noqa: E402

try:
    import ruckig
except ImportError:  # optional peer
    ruckig = None

V_MAX = 2.0      # rad/s
A_MAX = 5.0      # rad/s^2
J_MAX = 50.0     # rad/s^3
# Rest-to-rest quintic 10 s^3 - 15 s^4 + 6 s^5: jerk 60 (1 - 6 s + 6 s^2) dq / T^3 peaks at
# the ends with 60 dq / T^3.
QUINTIC_PEAK_JERK = 60.0


def best_time(fn, number: int, repeat: int = 5) -> float:
    """Best of ``repeat`` runs of ``number`` calls, seconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def profile_for(kind: str, dq: float):
    T = min_duration(kind, dq, V_MAX, A_MAX)
    if kind == 'min_time':
        return make_profile(kind, 0.0, dq, 0.0, v_max=V_MAX, a_max=A_MAX)
    if kind == 'lspb':
        return make_profile(kind, 0.0, dq, 0.0, T, acceleration=A_MAX)
    return make_profile(kind, 0.0, dq, 0.0, T)


def bench_sampling() -> list[dict]:
    rows = []
    t_vec = np.linspace(-0.1, 1.6, 1000)
    for kind in PROFILES:
        p = profile_for(kind, 1.0)
        t_mid = 0.5 * p.tf
        scalar = best_time(lambda p=p, t=t_mid: p.sample(t), 20000)
        vector = best_time(lambda p=p: p.sample(t_vec), 500)
        build = best_time(lambda kind=kind: profile_for(kind, 1.0), 5000)
        rows.append({'what': kind, 'scalar_us': scalar * 1e6,
                     'vector_1000_us': vector * 1e6, 'vector_ns_per_sample': vector * 1e6,
                     'build_us': build * 1e6})
    rng = np.random.default_rng(1)
    traj = synchronized_profiles(np.zeros(6), rng.uniform(-2, 2, 6), profile='quintic',
                                 v_max=V_MAX, a_max=A_MAX)
    scalar = best_time(lambda: sample_trajectory(traj, 0.3), 20000)
    vector = best_time(lambda: sample_trajectory(traj, t_vec), 500)
    build = best_time(lambda: synchronized_profiles(np.zeros(6), traj.positions[-1],
                                                    profile='quintic', v_max=V_MAX,
                                                    a_max=A_MAX), 500)
    rows.append({'what': '6-joint quintic trajectory', 'scalar_us': scalar * 1e6,
                 'vector_1000_us': vector * 1e6, 'vector_ns_per_sample': vector * 1e6,
                 'build_us': build * 1e6})
    return rows


def ruckig_duration(dq: float, jerk: float) -> float:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [dq]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V_MAX], [A_MAX], [jerk]
    out = ruckig.Trajectory(1)
    result = otg.calculate(inp, out)
    if result != ruckig.Result.Working:
        raise RuntimeError(f'ruckig failed on dq={dq}: {result}')
    return out.duration


def bench_durations(moves: np.ndarray) -> dict:
    ours = {kind: np.array([min_duration(kind, dq, V_MAX, A_MAX) for dq in moves])
            for kind in PROFILES}
    # Only the quintic has a finite jerk (the others jump in acceleration), so only it
    # can be held to J_MAX: stretch until 60 dq / T^3 <= J_MAX.
    ours['quintic, jerk-limited'] = np.maximum(
        ours['quintic'], np.cbrt(QUINTIC_PEAK_JERK * np.abs(moves) / J_MAX))
    out = {'limits': {'v_max': V_MAX, 'a_max': A_MAX, 'j_max': J_MAX},
           'moves': {'count': len(moves), 'min_abs': float(np.min(np.abs(moves))),
                     'max_abs': float(np.max(np.abs(moves)))},
           'ruckig': None, 'profiles': {}}
    reference = None
    if ruckig is not None:
        otg_time = best_time(lambda: ruckig_duration(1.0, J_MAX), 2000)
        jerk_limited = np.array([ruckig_duration(dq, J_MAX) for dq in moves])
        unlimited = np.array([ruckig_duration(dq, math.inf) for dq in moves])
        mismatch = float(np.max(np.abs(unlimited - ours['min_time']) / ours['min_time']))
        out['ruckig'] = {'version': ruckig.__version__, 'mean_duration_s':
                         float(jerk_limited.mean()), 'plan_us': otg_time * 1e6,
                         'min_time_vs_ruckig_infinite_jerk_max_rel_diff': mismatch}
        reference = jerk_limited
    for name, T in ours.items():
        row = {'mean_duration_s': float(T.mean()),
               'jerk_bounded': name in ('quintic, jerk-limited',)}
        if reference is not None:
            ratio = T / reference
            row.update(ratio_mean=float(ratio.mean()), ratio_min=float(ratio.min()),
                       ratio_max=float(ratio.max()))
        out['profiles'][name] = row
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--moves', type=int, default=1000, help='random rest-to-rest moves')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', type=Path, help='write the results to this file')
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    moves = rng.uniform(0.05, 3.0, args.moves) * rng.choice([-1.0, 1.0], args.moves)

    sampling = bench_sampling()
    print(f'sampling ({platform.python_implementation()} {platform.python_version()}, '
          f'numpy {np.__version__})')
    print(f'{"profile":28s} {"scalar us":>10s} {"1000 t, us":>11s} {"ns/sample":>10s} '
          f'{"build us":>9s}')
    for r in sampling:
        print(f'{r["what"]:28s} {r["scalar_us"]:10.2f} {r["vector_1000_us"]:11.1f} '
              f'{r["vector_ns_per_sample"]:10.1f} {r["build_us"]:9.2f}')

    durations = bench_durations(moves)
    print()
    print(f'durations over {args.moves} random moves, |dq| in [0.05, 3] rad, '
          f'v_max {V_MAX} rad/s, a_max {A_MAX} rad/s^2, j_max {J_MAX} rad/s^3')
    rk = durations['ruckig']
    if rk is None:
        print('ruckig is not installed: the comparison with its jerk-limited time-optimal '
              'trajectory is skipped (pip install -r benchmarks/requirements-trajectory-'
              'bench.txt)')
        print(f'{"profile":24s} {"mean T s":>9s}')
        for name, row in durations['profiles'].items():
            print(f'{name:24s} {row["mean_duration_s"]:9.3f}')
    else:
        mismatch = rk['min_time_vs_ruckig_infinite_jerk_max_rel_diff']
        print(f'ruckig {rk["version"]}: mean T {rk["mean_duration_s"]:.3f} s (jerk-limited, '
              f'time-optimal), plan {rk["plan_us"]:.1f} us per 1-DoF move; with infinite '
              f'jerk it matches min_time to {mismatch:.1e} (max relative difference)')
        print(f'{"profile":24s} {"mean T s":>9s} {"T/ruckig mean":>14s} {"min":>6s} {"max":>6s} '
              f'{"jerk bounded":>13s}')
        for name, row in durations['profiles'].items():
            print(f'{name:24s} {row["mean_duration_s"]:9.3f} {row["ratio_mean"]:14.3f} '
                  f'{row["ratio_min"]:6.3f} {row["ratio_max"]:6.3f} '
                  f'{"yes" if row["jerk_bounded"] else "no":>13s}')
    if args.json:
        args.json.write_text(json.dumps({'sampling': sampling, 'durations': durations},
                                        indent=2) + '\n')
        print(f'\nwrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
