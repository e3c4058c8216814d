#!/usr/bin/env python3
"""What the live view costs the loop: the loop bench with ``--live`` against without, in
alternating runs of one sitting, and whether the difference is within the spread.

    .venv/bin/python benchmarks/bench_live_view.py [--pairs 3] [--seconds 15]
                                                   [--channels layout|all|/a,/b]
                                                   [--json FILE] [-- bench options]

Each pair runs ``benchmarks/bench_teleop_loop.py`` once without the view and once with
it (live_view and a viewer on ``--channels``: the shipped layout's panels by default),
the order alternating from pair to pair so a drift of the machine does not favour
either. Printed per run: the controller's own rate, its latency p99 (master stamp ->
command sent), its period p99, the graph's CPU and live_view's. Then, per figure, the
median of each side, the run-to-run spread (the largest max - min of the two sides)
and the difference of the medians: the view costs the loop nothing measurable when the
difference is within the spread. Options after ``--`` go to every run of the bench
(``-- --live-never-read``: a viewer that stops reading once subscribed, a stalled client).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / 'benchmarks' / 'bench_teleop_loop.py'
#: (label, the bench's loop key, unit, better when higher)
FIGURES = (('controller rate', 'controller_rate_hz', 'Hz', True),
           ('latency p99', 'controller_latency_p99_ms', 'ms', False),
           ('period p99', 'controller_period_p99_ms', 'ms', False))


def run_once(live: bool, seconds: float, channels: str, extra: list[str], out: Path) -> dict:
    cmd = [sys.executable, str(BENCH), '--seconds', f'{seconds:g}', '--json', str(out),
           *extra]
    if live:
        cmd += ['--live', '--live-channels', channels]
    done = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    if not out.exists():
        raise SystemExit(f'the loop bench failed (exit {done.returncode}):\n'
                         f'{done.stdout[-3000:]}')
    result = json.loads(out.read_text())
    return {'live': live, 'graph_cpu_percent': result['graph_cpu_percent'],
            'live_view_cpu_percent': (result.get('live_view') or {}).get('cpu_percent'),
            **{key: result['loop'][key] for _, key, _, _ in FIGURES}}


def compare(runs: list[dict]) -> list[dict]:
    """Per figure: the medians without and with the view, the spread, the difference."""
    rows = []
    for label, key, unit, higher in FIGURES:
        off = [r[key] for r in runs if not r['live']]
        on = [r[key] for r in runs if r['live']]
        spread = max(max(off) - min(off), max(on) - min(on))
        cost = statistics.median(off) - statistics.median(on)
        if not higher:
            cost = -cost
        rows.append({'figure': label, 'unit': unit, 'without': statistics.median(off),
                     'with': statistics.median(on), 'cost': cost, 'spread': spread,
                     'within_spread': cost <= spread})
    return rows


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index('--') + 1:] if '--' in argv else []
    own = argv[:argv.index('--')] if '--' in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--pairs', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=15.0)
    ap.add_argument('--channels', default='layout')
    ap.add_argument('--json', type=Path, default=None)
    args = ap.parse_args(own)
    if args.pairs < 2:
        ap.error('--pairs must be at least 2: one pair has no run-to-run spread')
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            for live in ((False, True) if i % 2 == 0 else (True, False)):
                r = run_once(live, args.seconds, args.channels, extra,
                             Path(tmp) / f'{i}-{int(live)}.json')
                runs.append(r)
                print(f"{'with   ' if live else 'without'} rate {r['controller_rate_hz']:7.1f} Hz,"
                      f" latency p99 {r['controller_latency_p99_ms']:5.2f} ms, period p99 "
                      f"{r['controller_period_p99_ms']:5.2f} ms, graph {r['graph_cpu_percent']:.0f}"
                      f" % of a core" + (f", live_view {r['live_view_cpu_percent']:.1f} %"
                                         if live else ''), flush=True)
    rows = compare(runs)
    print(f'\nlive_view ({args.channels}) against without, {args.pairs} pairs of '
          f'{args.seconds:g} s, alternating:')
    print(f'{"figure":18s} {"without":>9s} {"with":>9s} {"cost":>8s} {"spread":>8s}')
    for row in rows:
        print(f"{row['figure']:18s} {row['without']:9.2f} {row['with']:9.2f} "
              f"{row['cost']:8.2f} {row['spread']:8.2f} {row['unit']}  "
              f"{'within the spread' if row['within_spread'] else 'BEYOND the spread'}")
    if args.json:
        args.json.write_text(json.dumps({'runs': runs, 'comparison': rows}, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
