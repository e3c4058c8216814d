"""Wall contact over the link in the whole graph, passivity on against off, per delay.

    .venv/bin/python benchmarks/bench_passivity_graph.py [--round-trips 0,50,100,250,500]
        [--loss 0.05] [--jitter-ms 20] [--burst-ms 50] [--json FILE]

Each row is one launch run of the contact session (benchmarks/contact_runs.py: a clutch
reposition to the default scene's wall, then eleven pushes for ten contacts), the link at
that round trip (jitter each way, loss in bursts; no link at 0 ms without loss), from the
bag: the master
port's least observed energy (J; below zero the channel made energy), the master's largest
force, its peak-to-peak and mean one second after the first impact, the drift after the
contacts, the contacts the tool made (its contact force over 2 N), how often the
master's force rose through 0.5 N (chatter shows there; 10 if it settles above 0.5 N) and
the joint commands the drive refused as too old (0: it followed every one).
The pure model of the same question is bench_passivity_sweep.py.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from contact_runs import run_contacts  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--round-trips', default='0,50,100,250,500', metavar='MS,...')
    p.add_argument('--loss', type=float, default=0.05)
    p.add_argument('--jitter-ms', type=float, default=20.0)
    p.add_argument('--burst-ms', type=float, default=50.0)
    p.add_argument('--json', type=Path, default=None, metavar='FILE')
    args = p.parse_args(argv)
    rows = []
    print(f'{"RTT ms":>7} {"TDPA":>4} {"E_obs min J":>12} {"F max N":>8} {"settled p-p N":>13} '
          f'{"settled F N":>11} {"drift mm":>8} {"contacts":>8} {"F>0.5 N":>7} '
          f'{"refused":>7}', flush=True)
    for rtt in (float(x) for x in args.round_trips.split(',')):
        for on in (True, False):
            with tempfile.TemporaryDirectory() as tmp:
                got = run_contacts(Path(tmp), round_trip_ms=rtt, passivity=on,
                                   jitter_ms=args.jitter_ms, loss=args.loss if rtt else 0.0,
                                   burst_ms=args.burst_ms)
            rows.append({'round_trip_ms': rtt, 'passivity': on, **got})
            print(f'{rtt:7.0f} {"on" if on else "off":>4} {got["energy_min_j"]:12.2e} '
                  f'{got["force_max_n"]:8.2f} {got["settled_ptp_n"]:13.2f} '
                  f'{got["settled_force_n"]:11.2f} {got["drift_m"] * 1e3:8.1f} '
                  f'{got["contacts_n"]:8d} {got["master_crossings_n"]:7d} '
                  f'{got["commands_refused_n"]:7d}', flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
