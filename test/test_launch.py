"""scripts/launch_teleop.py: starts the graph, stops it cleanly, names a dead node."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'scripts' / 'launch_teleop.py'
FAST_NODES = 'kinematics,trajectory_generator'


def launch(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(LAUNCH), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def run(*args: str, timeout: float = 60) -> tuple[int, str]:
    proc = launch(*args)
    out, _ = proc.communicate(timeout=timeout)
    return proc.returncode, out


def test_runs_for_duration_and_exits_zero(tmp_path):
    code, out = run('--nodes', FAST_NODES, '--duration', '3', '--out', str(tmp_path / 'o'))
    assert code == 0, out
    assert 'launch: all nodes stopped cleanly' in out
    assert (tmp_path / 'o' / 'report').is_dir()
    assert 'Traceback' not in out


def test_sigint_stops_every_node_cleanly():
    proc = launch('--nodes', FAST_NODES)
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert 'all nodes stopped cleanly' in out and 'Traceback' not in out


def test_output_is_prefixed_with_the_node_name(tmp_path):
    bad = tmp_path / 'kin.yaml'
    bad.write_text('kinematics:\n  ros__parameters:\n    marker_rate_hz: 1000.0\n')
    code, out = run('--nodes', FAST_NODES, '--params', f'kinematics={bad}', '--duration', '20')
    assert code == 1, out
    assert any(line.startswith('[kinematics') and 'marker_rate_hz' in line
               for line in out.splitlines()), out
    assert 'launch: kinematics died unexpectedly with exit code 1' in out


def test_unknown_node_fails_at_once_and_starts_nothing():
    code, out = run('--nodes', 'kinematics,teleporter')
    assert code == 2
    assert 'unknown node(s) teleporter' in out and 'started' not in out


def test_missing_params_file_is_named(tmp_path):
    missing = tmp_path / 'nope.yaml'
    code, out = run('--nodes', 'kinematics', '--params', f'kinematics={missing}')
    assert code == 2
    assert f'params file for kinematics not found: {missing}' in out and 'started' not in out


def test_unwritable_out_folder_is_named(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    code, out = run('--nodes', 'kinematics', '--out', str(blocker / 'sub'))
    assert code == 2
    assert f'--out folder {blocker / "sub"} is not writable' in out and 'started' not in out
