"""benchmarks/bench_live_view.py: the comparison of runs with and without the view."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'benchmarks'))

from bench_live_view import compare, main  # noqa: E402


def run(live: bool, rate: float, latency: float) -> dict:
    return {'live': live, 'controller_rate_hz': rate, 'controller_latency_p99_ms': latency,
            'controller_period_p99_ms': 2.0, 'graph_cpu_percent': 150.0}


def test_a_cost_within_the_spread_is_said_so_and_one_beyond_it_is_not():
    runs = [run(False, 980.0, 2.2), run(True, 978.0, 2.3), run(True, 981.0, 2.25),
            run(False, 983.0, 2.3)]
    rows = {r['figure']: r for r in compare(runs)}
    rate = rows['controller rate']
    assert rate['without'] == 981.5 and rate['with'] == 979.5
    assert rate['cost'] == pytest.approx(2.0) and rate['spread'] == pytest.approx(3.0)
    assert rate['within_spread']
    slow = [run(False, 980.0, 2.2), run(True, 950.0, 3.2), run(True, 952.0, 3.5),
            run(False, 982.0, 2.3)]
    rows = {r['figure']: r for r in compare(slow)}
    assert not rows['controller rate']['within_spread']
    # latency: lower is better, so the cost is with minus without
    assert rows['latency p99']['cost'] == pytest.approx(3.35 - 2.25)
    assert not rows['latency p99']['within_spread']


def test_one_pair_is_refused_it_has_no_spread(capsys):
    with pytest.raises(SystemExit):
        main(['--pairs', '1'])
    assert 'at least 2' in capsys.readouterr().err
