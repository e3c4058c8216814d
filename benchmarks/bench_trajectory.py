#!/usr/bin/env python3
"""Trajectory benchmark: sampling cost per profile, durations against ruckig, planning.

A script, not a test. Prints four tables:

1. sampling: time per sample of each profile, scalar calls and vectorised
   over 1000 times, plus the 6-joint JointSpaceTrajectory;
2. durations: for random rest-to-rest moves under the same v_max, a_max (and
   a jerk limit), the mean duration of each profile and its ratio to ruckig's
   time-optimal jerk-limited trajectory. ruckig with an infinite jerk limit
   must equal our min_time profile; the script checks that too;
3. collision checks (PUMA 560 capsules against a scene): configurations per
   second, single configurations, and the cost of drawing and checking PRM
   samples;
4. planning (PUMA 560): a timed Cartesian line, the potential field around a
   sphere and around the default wall, the node's whole plan (plan_joint_path
   with prm and its default settings) around the default wall, and PRM through
   a wall with N samples in one batch (median over seeds).

ruckig is optional (``pip install -r benchmarks/requirements-trajectory-bench.txt``
into .venv); without it the comparison is skipped and the script says so.

    .venv/bin/python benchmarks/bench_trajectory.py [--moves 1000] [--json FILE]
        [--prm-samples 100,200,500,1000] [--seeds 3]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robo_teleop.config.paths import config_path  # noqa: E402
from robo_teleop.config.robot import load_chain  # noqa: E402
from robo_teleop.config.scene import load_scene  # noqa: E402
from robo_teleop.core.planning.cartesian_path import cartesian_trajectory  # noqa: E402
from robo_teleop.core.planning.collision import (  # noqa: E402
    ArmModel,
    Obstacles,
    arm_clearance,
    certified_margin,
    in_collision,
)
from robo_teleop.core.planning.multi_axis import (  # noqa: E402
    min_duration,
    sample_trajectory,
    synchronized_profiles,
)
from robo_teleop.core.planning.planner import PlanSettings, plan_joint_path  # noqa: E402
from robo_teleop.core.planning.potential_field import potential_field_plan  # noqa: E402
from robo_teleop.core.planning.prm import prm_plan  # noqa: E402
from robo_teleop.core.planning.profiles import PROFILES, make_profile  # noqa: E402
from robo_teleop.core.planning.scene import scene_from_dict  # noqa: E402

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


# --- collision checks and planning (PUMA 560) -------------------------------------------

PUMA_RADII = [0.06, 0.05, 0.05, 0.045, 0.045, 0.025]    # the node's default link_radii
RESOLUTION = 0.02                                       # rad, the node's check_resolution
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
# The test scene of test/core/planning/test_prm.py: a wall in the plane y = 0 in front of the robot.
DIVIDER = {'walls': [{'name': 'divider', 'point': [0.65, 0.0, 0.0], 'normal': [0.0, -1.0, 0.0],
                      'size': [0.7, 0.8], 'thickness': 0.04}]}
PRM_START = np.radians([-45.0, -30.0, 30.0, 0.0, -45.0, 0.0])
PRM_GOAL = np.radians([45.0, -30.0, 30.0, 0.0, -45.0, 0.0])
PF_START = np.radians([-30.0, -40.0, 40.0, 0.0, -60.0, 0.0])
PF_GOAL = np.radians([30.0, -40.0, 40.0, 0.0, -60.0, 0.0])
WALL_START = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
WALL_GOAL = np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def bench_collision() -> list[dict]:
    chain = load_chain('puma560')
    arm = ArmModel(chain, PUMA_RADII)
    rng = np.random.default_rng(0)
    Q = rng.uniform(chain.lower, chain.upper, (20000, 6))
    rows = []
    for name in ('default', 'objects'):
        obs = Obstacles.from_scene(load_scene(config_path(f'scenes/{name}.yaml')))
        clearance = best_time(lambda obs=obs: arm_clearance(arm, obs, Q), 1, 3)
        test = best_time(lambda obs=obs: in_collision(arm, obs, Q), 1, 3)
        single = best_time(lambda obs=obs: in_collision(arm, obs, HOME), 2000)
        exact = best_time(lambda obs=obs: arm_clearance(arm, obs, HOME), 2000)
        rows.append({'scene': name, 'obstacles': obs.count,
                     'clearance_per_s': len(Q) / clearance, 'collision_test_per_s': len(Q) / test,
                     'single_collision_us': single * 1e6, 'single_clearance_us': exact * 1e6})
    wall = Obstacles.from_scene(scene_from_dict(DIVIDER))
    margin = certified_margin(arm, RESOLUTION)
    for N in (200, 1000):
        def draw_and_check(N=N):
            S = np.random.default_rng(1).uniform(chain.lower, chain.upper, (N, 6))
            return S[~in_collision(arm, wall, S, margin=margin)]
        rows.append({'scene': f'PRM sampling, {N} samples (divider wall)', 'obstacles': 1,
                     'sampling_ms': best_time(draw_and_check, 5) * 1e3,
                     'free_fraction': len(draw_and_check()) / N})
    return rows


def bench_planning(prm_samples: list[int], seeds: int) -> list[dict]:
    chain = load_chain('puma560')
    arm = ArmModel(chain, PUMA_RADII)
    margin = 0.01 + certified_margin(arm, RESOLUTION)     # the node's default
    rows = []
    T0 = chain.fk(HOME)
    Tf = T0.copy()
    Tf[:3, 3] += [0.1, 0.2, 0.1]
    out, dt = timed(lambda: cartesian_trajectory(
        chain, T0, Tf, HOME, v_max=0.1, a_max=0.5, w_max=0.5, dw_max=2.0,
        joint_v_max=0.5 * chain.velocity_limit, joint_a_max=3.0, rate_hz=100.0))
    rows.append({'planner': 'cartesian line 0.245 m, 100 Hz', 'ok': out.success,
                 'plan_s': dt, 'detail': f'{len(out.trajectory.times)} IK-solved knots, '
                 f'{out.trajectory.duration:.2f} s long'})
    tip = chain.fk(0.5 * (PF_START + PF_GOAL))[:3, 3]
    sphere = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.05, 'position': tip.tolist()}]}))
    default = Obstacles.from_scene(load_scene(config_path('scenes/default.yaml')))
    for label, obs, qa, qb in (('potential field, sphere in the way', sphere, PF_START, PF_GOAL),
                               ('potential field, around the default wall', default, WALL_START,
                                WALL_GOAL)):
        res, dt = timed(lambda obs=obs, qa=qa, qb=qb: potential_field_plan(
            arm, obs, qa, qb, margin=margin))
        rows.append({'planner': label, 'ok': res.success, 'plan_s': dt,
                     'detail': f'{res.iterations} steps, {res.random_walks} random walks, '
                               f'{dt / max(res.iterations, 1) * 1e6:.0f} us/step'})
    settings = PlanSettings(planner='prm', a_max=[3.0, 3.0, 3.0, 6.0, 6.0, 6.0],
                            link_radii=PUMA_RADII)                # the node's defaults
    plan, dt = timed(lambda: plan_joint_path(chain, default, WALL_START, q_goal=WALL_GOAL,
                                             settings=settings))
    rows.append({'planner': 'plan_joint_path, prm, default wall', 'ok': plan.ok, 'plan_s': dt,
                 'detail': f'{len(plan.path)} waypoints, {plan.duration:.2f} s long, '
                           f'{len(plan.points.time_from_start)} points'
                 if plan.ok else plan.reason})
    wall = Obstacles.from_scene(scene_from_dict(DIVIDER))
    for N in prm_samples:
        runs = [timed(lambda seed=seed, N=N: prm_plan(arm, wall, PRM_START, PRM_GOAL, samples=N,
                                                 max_samples=N, margin=margin, seed=seed))
                for seed in range(seeds)]
        times = sorted(dt for _, dt in runs)
        ok = sum(r.success for r, _ in runs)
        edges = int(np.median([r.edges_checked for r, _ in runs]))
        configs = int(np.median([r.configurations_checked for r, _ in runs]))
        rows.append({'planner': f'PRM, {N} samples (divider wall)', 'ok': f'{ok}/{seeds}',
                     'plan_s': times[len(times) // 2],
                     'detail': f'{edges} edges, {configs} configurations checked'})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--moves', type=int, default=1000, help='random rest-to-rest moves')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', type=Path, help='write the results to this file')
    parser.add_argument('--prm-samples', default='100,200,500,1000',
                        help='comma-separated PRM sample counts')
    parser.add_argument('--seeds', type=int, default=3, help='PRM runs (seeds) per count')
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
    collision = bench_collision()
    print()
    print(f'collision checks: PUMA 560 capsules (radii {PUMA_RADII} m) against the scene')
    for r in collision:
        if 'clearance_per_s' in r:
            print(f'  scene {r["scene"]!r} ({r["obstacles"]} obstacles): '
                  f'{r["clearance_per_s"]:,.0f} clearances/s, {r["collision_test_per_s"]:,.0f} '
                  f'collision tests/s (batch of 20,000); one configuration: '
                  f'{r["single_collision_us"]:.0f} us test, {r["single_clearance_us"]:.0f} us '
                  'clearance')
        else:
            print(f'  {r["scene"]}: {r["sampling_ms"]:.1f} ms to draw and check, '
                  f'{r["free_fraction"]:.0%} free')

    planning = bench_planning([int(x) for x in args.prm_samples.split(',') if x], args.seeds)
    print()
    print(f'planning (PUMA 560, check resolution {RESOLUTION} rad, certified margin + 0.01 m; '
          f'PRM: median of {args.seeds} seeds)')
    print(f'{"planner":40s} {"ok":>5s} {"time s":>8s}  detail')
    for r in planning:
        print(f'{r["planner"]:40s} {str(r["ok"]):>5s} {r["plan_s"]:8.3f}  {r["detail"]}')
    if args.json:
        args.json.write_text(json.dumps({'sampling': sampling, 'durations': durations,
                                         'collision': collision, 'planning': planning},
                                        indent=2, default=str) + '\n')
        print(f'\nwrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
