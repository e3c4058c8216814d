#!/usr/bin/env python3
"""Kinematics benchmark: our FK, Jacobian and IK side by side with the peers.

One process, the same random reachable PUMA 560 targets for everybody:

- ours: ``chain.fk``, ``geometric_jacobian``, ``ik_closest`` (warm seed =
  truth + uniform 0.1 rad noise, cold seed = zeros), ``ik_dls``,
  ``fk_batch``, ``ik_batch``;
- PyBullet (the generated URDF): FK via resetJointState + getLinkState,
  calculateJacobian, calculateInverseKinematics (jointDamping 1e-6,
  maxNumIterations 1000, residualThreshold 1e-12) on the tool link
  ``slave_ee``; PyBullet IK targets that link frame's position and orientation;
- Robotics Toolbox (if importable): ETS ``eval``, ``jacob0``, C++ ``ik_LM``
  with tol 1e-14 and the joint limits;
- pinocchio (if importable): forwardKinematics + frame placement,
  computeFrameJacobian, and its documented CLIK damped least squares loop.

Every IK answer is checked independently with our FK: success means
position error < 1e-6 m and rotation error < 1e-6 rad; a "silent failure" is
an answer its solver reported as a success that fails this check (PyBullet
reports nothing, so each of its wrong answers counts). Times are per call,
median and 90th percentile, in microseconds. Not a test: run it by hand::

    .venv/bin/python benchmarks/bench_kinematics.py [--targets 1000] [--json out.json | -]

The table goes to stdout; ``--json FILE`` writes the results as JSON (``-``: to stdout).
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robo_teleop.config.robot import load_chain  # noqa: E402
from robo_teleop.core.kinematics.ik import ik_batch, ik_closest  # noqa: E402
from robo_teleop.core.kinematics.ik_numeric import ik_dls  # noqa: E402
from robo_teleop.core.kinematics.jacobian import geometric_jacobian  # noqa: E402
from robo_teleop.core.kinematics.serial_chain import SerialChain  # noqa: E402
from robo_teleop.core.kinematics.urdf import chain_to_urdf  # noqa: E402

POS_TOL = 1e-6  # m
ROT_TOL = 1e-6  # rad
WARM_NOISE = 0.1  # rad
DLS_TARGETS = 200  # the numeric IK is slow: fewer targets
TOOL_LINK = 6  # PyBullet link index of slave_ee (the fixed joint after joint_6)

#: docs/design.md, "Targets" targets.
TARGET_IK_US = 10.0
TARGET_IK_SPEEDUP = 1.5
TARGET_FK_US = 6.0
TARGET_JACOBIAN_US = 10.0
TARGET_BATCH_FK = 2_000_000
TARGET_BATCH_IK = 1_000_000


def pose_errors(T_target: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Position (m) and rotation angle (rad) errors; the chord formula stays exact near 0."""
    chord = float(np.linalg.norm(T_target[:3, :3] - T[:3, :3])) / (2.0 * math.sqrt(2.0))
    return (float(np.linalg.norm(T_target[:3, 3] - T[:3, 3])),
            2.0 * math.asin(min(chord, 1.0)))


class Row:
    """One line of the results: per-call times and, for IK, the checked outcomes."""

    def __init__(self, library: str, what: str) -> None:
        self.library, self.what = library, what
        self.times_us: list[float] = []
        self.checked = self.correct = self.reported_ok = self.silent = 0
        self.note = ''

    def check(self, chain: SerialChain, T: np.ndarray, q, reported: bool | None) -> None:
        """Record one IK answer (None: the solver claims nothing)."""
        self.checked += 1
        good = False
        if q is not None and np.all(np.isfinite(q)):
            pos, rot = pose_errors(T, chain.fk(np.asarray(q, dtype=float)))
            good = pos < POS_TOL and rot < ROT_TOL
        self.correct += good
        claims = True if reported is None else bool(reported)
        self.reported_ok += claims
        self.silent += claims and not good

    def summary(self) -> dict:
        t = np.array(self.times_us)
        out = {'library': self.library, 'what': self.what,
               'median_us': float(np.median(t)) if t.size else None,
               'p90_us': float(np.percentile(t, 90)) if t.size else None, 'calls': int(t.size)}
        if self.checked:
            out.update(success_rate=self.correct / self.checked, silent_failures=self.silent,
                       reported_successes=self.reported_ok, checked=self.checked)
        if self.note:
            out['note'] = self.note
        return out


def timed(row: Row, call: Callable, *args):
    t0 = time.perf_counter_ns()
    out = call(*args)
    row.times_us.append((time.perf_counter_ns() - t0) * 1e-3)
    return out


def targets(chain: SerialChain, n: int, rng: np.random.Generator):
    """Random configurations within the limits, their poses and warm seeds."""
    Q = rng.uniform(chain.lower, chain.upper, (n, chain.n))
    Ts = chain.fk_batch(Q)
    warm = np.clip(Q + rng.uniform(-WARM_NOISE, WARM_NOISE, Q.shape), chain.lower, chain.upper)
    return Q, Ts, warm


# --- ours ------------------------------------------------------------------------------

def bench_ours(chain, Q, Ts, warm, rows: list[Row]) -> None:
    fk, jac = Row('robo_teleop', 'fk'), Row('robo_teleop', 'jacobian')
    fk_fast = Row('robo_teleop', 'fk_fast (unvalidated)')
    ik_w, ik_c = Row('robo_teleop', 'ik_closest warm'), Row('robo_teleop', 'ik_closest cold')
    dls_w, dls_c = Row('robo_teleop', 'ik_dls warm'), Row('robo_teleop', 'ik_dls cold')
    zeros = np.zeros(chain.n)
    for _ in range(3):  # warm-up: compile kernels, fill caches
        chain.fk(Q[0]), geometric_jacobian(chain, Q[0]), ik_closest(chain, Ts[0], warm[0])
    for q in Q:
        timed(fk, chain.fk, q)
        timed(fk_fast, chain.fk_fast, q)
        timed(jac, geometric_jacobian, chain, q)
    for row, seeds, solver, n in ((ik_w, warm, ik_closest, len(Ts)),
                                  (ik_c, [zeros] * len(Ts), ik_closest, len(Ts)),
                                  (dls_w, warm, ik_dls, DLS_TARGETS),
                                  (dls_c, [zeros] * len(Ts), ik_dls, DLS_TARGETS)):
        # Time first, check after: the checks would otherwise evict the caches.
        answers = [timed(row, solver, chain, T, seed) for T, seed in zip(Ts[:n], seeds[:n])]
        for T, r in zip(Ts, answers):
            row.check(chain, T, r.q, r.success)
    rows += [fk, fk_fast, jac, ik_w, ik_c, dls_w, dls_c]


def bench_batch(chain, n: int, rng) -> dict:
    Q, Ts, warm = targets(chain, n, rng)
    best_fk = best_ik = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        chain.fk_batch(Q)
        best_fk = min(best_fk, time.perf_counter() - t0)
        t0 = time.perf_counter()
        Qs, ok = ik_batch(chain, Ts, warm)
        best_ik = min(best_ik, time.perf_counter() - t0)
    F = chain.fk_batch(np.where(ok[:, None], Qs, 0.0))
    pos = np.linalg.norm(F[:, :3, 3] - Ts[:, :3, 3], axis=1)
    chord = np.linalg.norm(F[:, :3, :3] - Ts[:, :3, :3], axis=(1, 2)) / (2 * math.sqrt(2))
    good = ok & (pos < POS_TOL) & (2 * np.arcsin(np.minimum(chord, 1.0)) < ROT_TOL)
    return {'n': n, 'fk_batch_per_s': n / best_fk, 'ik_batch_per_s': n / best_ik,
            'ik_batch_success_rate': float(good.mean()),
            'ik_batch_silent_failures': int((ok & ~good).sum())}


# --- PyBullet --------------------------------------------------------------------------

def bench_pybullet(chain, Q, Ts, warm, rows: list[Row]) -> str:
    try:
        import pybullet as p
    except ImportError as exc:
        return f'skipped: {exc}'
    cid = p.connect(p.DIRECT)
    with tempfile.NamedTemporaryFile('w', suffix='.urdf', delete=False) as f:
        f.write(chain_to_urdf(chain))
    body = p.loadURDF(f.name, useFixedBase=True, physicsClientId=cid)
    Path(f.name).unlink()
    n = chain.n
    fk, jac = Row('pybullet', 'fk (reset + getLinkState)'), Row('pybullet', 'calculateJacobian')
    ik_w, ik_c = (Row('pybullet', 'calculateInverseKinematics warm'),
                  Row('pybullet', 'calculateInverseKinematics cold'))
    zeros6 = [0.0] * n

    def reset(q):
        for i in range(n):
            p.resetJointState(body, i, q[i], physicsClientId=cid)

    def fk_call(q):
        reset(q)
        return p.getLinkState(body, TOOL_LINK, computeForwardKinematics=1, physicsClientId=cid)

    for q in Q:
        ql = q.tolist()
        timed(fk, fk_call, ql)
        timed(jac, p.calculateJacobian, body, TOOL_LINK, [0.0, 0.0, 0.0], ql, zeros6, zeros6,
              cid)
    damping = [1e-6] * n

    def ik(pos, orn):
        return p.calculateInverseKinematics(
            body, TOOL_LINK, pos, orn, jointDamping=damping, maxNumIterations=1000,
            residualThreshold=1e-12, physicsClientId=cid)

    goals = [(T[:3, 3].tolist(), _quat_xyzw(T[:3, :3])) for T in Ts]
    for row, seeds in ((ik_w, warm), (ik_c, np.zeros_like(warm))):
        answers = []
        for (pos, orn), start in zip(goals, seeds):
            reset(start.tolist())  # PyBullet IK starts from the current joint state
            answers.append(timed(row, ik, pos, orn))
        for T, q in zip(Ts, answers):
            row.check(chain, T, q, None)
    rows += [fk, jac, ik_w, ik_c]
    p.disconnect(cid)
    return f'pybullet {_version("pybullet")}'


def _version(dist: str) -> str:
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:  # noqa: BLE001 - a version is only a label here
        return '(version unknown)'


def _quat_xyzw(R: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation, Shepperd's method."""
    tr = np.trace(R)
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = math.sqrt(1.0 + tr) / 2
        return [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                (R[1, 0] - R[0, 1]) / (4 * w), w]
    i, j, m = {1: (0, 1, 2), 2: (1, 2, 0), 3: (2, 0, 1)}[k]
    s = math.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m]) * 2
    v = [0.0, 0.0, 0.0]
    v[i] = s / 4
    v[j] = (R[j, i] + R[i, j]) / s
    v[m] = (R[m, i] + R[i, m]) / s
    return v + [(R[m, j] - R[j, m]) / s]


# --- Robotics Toolbox -------------------------------------------------------------------

def bench_rtb(chain, Q, Ts, warm, rows: list[Row], batch_n: int, rng) -> tuple[str, dict]:
    try:
        import roboticstoolbox as rtb
    except Exception as exc:  # noqa: BLE001 - any import failure means: skip
        return f'skipped: {type(exc).__name__}: {exc}', {}
    links = [rtb.RevoluteDH(a=float(chain.a[i]), d=float(chain.d[i]), alpha=float(chain.alpha[i]),
                            qlim=[float(chain.lower[i]), float(chain.upper[i])])
             for i in range(chain.n)]
    ets = rtb.DHRobot(links, name=chain.name).ets()
    fk, jac = Row('roboticstoolbox', 'ETS eval'), Row('roboticstoolbox', 'ETS jacob0')
    ik_w, ik_c = Row('roboticstoolbox', 'ETS ik_LM warm'), Row('roboticstoolbox', 'ETS ik_LM cold')
    if np.abs(ets.eval(Q[0]) - chain.fk(Q[0])).max() > 1e-9:
        return 'skipped: RTB model disagrees with our FK', {}
    for q in Q:
        timed(fk, ets.eval, q)
        timed(jac, ets.jacob0, q)
    for row, seeds in ((ik_w, warm), (ik_c, np.zeros_like(warm))):
        answers = [timed(row, ets.ik_LM, T, start, 30, 100, 1e-14)
                   for T, start in zip(Ts, seeds)]
        for T, sol in zip(Ts, answers):
            row.check(chain, T, sol.q, sol.success)
    rows += [fk, jac, ik_w, ik_c]
    Qb = rng.uniform(chain.lower, chain.upper, (batch_n, chain.n))
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        ets.eval(Qb)
        best = min(best, time.perf_counter() - t0)
    return f'roboticstoolbox-python {rtb.__version__}', {'rtb_fk_batch_per_s': batch_n / best}


# --- pinocchio --------------------------------------------------------------------------

def bench_pinocchio(chain, Q, Ts, warm, rows: list[Row]) -> str:
    try:
        import pinocchio as pin
    except Exception as exc:  # noqa: BLE001 - any import failure means: skip
        return f'skipped: {type(exc).__name__}: {exc}'
    model = pin.buildModelFromXML(chain_to_urdf(chain))
    data = model.createData()
    fid = model.getFrameId('slave_ee')
    fk = Row('pinocchio', 'forwardKinematics + frame')
    jac = Row('pinocchio', 'computeFrameJacobian')
    ik_w, ik_c = Row('pinocchio', 'CLIK DLS warm'), Row('pinocchio', 'CLIK DLS cold')

    def fk_call(q):
        pin.forwardKinematics(model, data, q)
        return pin.updateFramePlacement(model, data, fid)

    def jac_call(q):
        return pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)

    M = fk_call(Q[0])
    if np.abs(M.homogeneous - chain.fk(Q[0])).max() > 1e-9:
        return 'skipped: pinocchio model disagrees with our FK'
    for q in Q:
        timed(fk, fk_call, q)
        timed(jac, jac_call, q)

    def clik(oMdes, q, eps=1e-12, it_max=1000, dt=1.0, damp=1e-12):
        # pinocchio's documented inverse-kinematics example (CLIK with damping).
        q = q.copy()
        for _ in range(it_max):
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacement(model, data, fid)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < eps:
                return q, True
            J = pin.computeFrameJacobian(model, data, q, fid)
            J = -pin.Jlog6(iMd.inverse()) @ J
            v = -J.T @ np.linalg.solve(J @ J.T + damp * np.eye(6), err)
            q = pin.integrate(model, q, v * dt)
        return q, False

    goals = [pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()) for T in Ts]
    for row, seeds in ((ik_w, warm), (ik_c, np.zeros_like(warm))):
        answers = [timed(row, clik, oMdes, start) for oMdes, start in zip(goals, seeds)]
        for T, (q, ok) in zip(Ts, answers):
            row.check(chain, T, q, ok)
    rows += [fk, jac, ik_w, ik_c]
    return f'pin {pin.__version__}'


# --- report ---------------------------------------------------------------------------

def _fmt(x, spec='.2f'):
    return '-' if x is None else format(x, spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--targets', type=int, default=1000, help='single-call targets')
    parser.add_argument('--batch', type=int, default=200_000, help='rows in the batch runs')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--json', help="write the results as JSON to this file ('-': stdout)")
    args = parser.parse_args(argv)
    chain = load_chain('puma560')
    rng = np.random.default_rng(args.seed)
    Q, Ts, warm = targets(chain, args.targets, rng)
    rows: list[Row] = []
    bench_ours(chain, Q, Ts, warm, rows)
    peers = {'pybullet': bench_pybullet(chain, Q, Ts, warm, rows),
             'pinocchio': bench_pinocchio(chain, Q, Ts, warm, rows)}
    rtb_note, rtb_batch = bench_rtb(chain, Q, Ts, warm, rows, args.batch // 4, rng)
    peers['roboticstoolbox'] = rtb_note
    batch = bench_batch(chain, args.batch, rng)
    batch.update(rtb_batch)
    results = [r.summary() for r in rows]

    print(f'PUMA 560, {args.targets} random reachable targets within the joint limits '
          f'(warm seed = truth + U(-{WARM_NOISE}, {WARM_NOISE}) rad, cold = zeros); '
          f'success = our FK within {POS_TOL:g} m and {ROT_TOL:g} rad')
    print(f'{"library":16s} {"call":38s} {"median us":>10s} {"p90 us":>9s} {"success":>8s} '
          f'{"silent":>7s}')
    for r in results:
        rate = r.get('success_rate')
        print(f'{r["library"]:16s} {r["what"]:38s} {_fmt(r["median_us"]):>10s} '
              f'{_fmt(r["p90_us"]):>9s} {_fmt(None if rate is None else 100 * rate, ".1f"):>8s} '
              f'{_fmt(r.get("silent_failures"), "d"):>7s}')
    print(f'\nbatch ({batch["n"]} rows): fk_batch {batch["fk_batch_per_s"] / 1e6:.2f} M poses/s, '
          f'ik_batch {batch["ik_batch_per_s"] / 1e6:.2f} M solutions/s '
          f'(success {100 * batch["ik_batch_success_rate"]:.1f} %, silent '
          f'{batch["ik_batch_silent_failures"]})'
          + (f'; RTB ETS eval batch {batch["rtb_fk_batch_per_s"] / 1e6:.2f} M poses/s'
             if 'rtb_fk_batch_per_s' in batch else ''))
    for name, note in peers.items():
        print(f'{name}: {note}')

    def med(library, what):
        return next((r['median_us'] for r in results
                     if r['library'] == library and r['what'] == what), None)

    ours_ik = med('robo_teleop', 'ik_closest warm')
    peer_ik = [r['median_us'] for r in results
               if r['library'] != 'robo_teleop' and 'warm' in r['what']]
    fastest_peer = min(peer_ik) if peer_ik else None
    ik_rows = [r for r in results if r['library'] == 'robo_teleop' and 'ik_closest' in r['what']]
    checks = [
        (f'single IK (ik_closest warm) <= {TARGET_IK_US:g} us', ours_ik, ours_ik <= TARGET_IK_US),
        (f'single IK >= {TARGET_IK_SPEEDUP}x faster than the fastest peer (warm, '
         f'{_fmt(fastest_peer)} us)',
         None if fastest_peer is None else fastest_peer / ours_ik,
         fastest_peer is not None and fastest_peer >= TARGET_IK_SPEEDUP * ours_ik),
        ('IK: 100 % of reachable targets, zero silent failures',
         min(r['success_rate'] for r in ik_rows),
         all(r['success_rate'] == 1.0 and r['silent_failures'] == 0 for r in ik_rows)),
        (f'single FK (fk, validated) <= {TARGET_FK_US:g} us', med('robo_teleop', 'fk'),
         med('robo_teleop', 'fk') <= TARGET_FK_US),
        (f'batch FK >= {TARGET_BATCH_FK / 1e6:g} M poses/s', batch['fk_batch_per_s'],
         batch['fk_batch_per_s'] >= TARGET_BATCH_FK),
        (f'Jacobian <= {TARGET_JACOBIAN_US:g} us', med('robo_teleop', 'jacobian'),
         med('robo_teleop', 'jacobian') <= TARGET_JACOBIAN_US),
        (f'batch IK >= {TARGET_BATCH_IK / 1e6:g} M solutions/s', batch['ik_batch_per_s'],
         batch['ik_batch_per_s'] >= TARGET_BATCH_IK),
    ]
    print('\ntargets (docs/design.md, "Targets"):')
    for label, value, passed in checks:
        print(f'  {"PASS" if passed else "FAIL"}  {label}: {_fmt(value, ".4g")}')
    report = {
        'machine': {'python': sys.version.split()[0], 'numpy': np.__version__,
                    'platform': platform.platform()},
        'targets': args.targets, 'seed': args.seed, 'rows': results, 'batch': batch,
        'peers': peers,
        'checks': [{'target': label, 'value': value, 'pass': bool(passed)}
                   for label, value, passed in checks],
    }
    text = json.dumps(report, indent=2)
    if args.json == '-':
        print(text)
    elif args.json:
        Path(args.json).write_text(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
