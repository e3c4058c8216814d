"""The two sites on two network namespaces joined by a lossy veth pair (scripts/two_sites.py).

Needs root (CI has it) and nftables or netem; without them the tests that make namespaces
skip, saying why.
"""
from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TWO_SITES = ROOT / 'scripts' / 'two_sites.py'
RUN_TIMEOUT_S = 150.0


def two_sites_module():
    """scripts/two_sites.py as a module (it starts nothing on import)."""
    spec = importlib.util.spec_from_file_location('two_sites', TWO_SITES)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ts = two_sites_module()


@pytest.fixture(scope='module')
def netns():
    """Skip, saying why, where namespaces, a veth pair or a loss rule cannot be made."""
    reason = ts.netns_unavailable_reason()
    if reason is not None:
        pytest.skip(f'two sites on network namespaces: {reason}')


def namespaces(prefix: str) -> list[str]:
    done = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True, check=True)
    return [line.split()[0] for line in done.stdout.splitlines()
            if line.split() and line.split()[0].startswith(prefix)]


def remove_namespaces(prefix: str) -> list[str]:
    """Delete the namespaces named ``prefix...`` and what runs in them; their names."""
    left = namespaces(prefix)
    for ns in left:
        ts._stop_leftovers(ns)
        subprocess.run(['ip', 'netns', 'delete', ns], capture_output=True)
    return left


def test_the_skip_reason_names_what_is_missing(monkeypatch):
    monkeypatch.setattr(ts.os, 'geteuid', lambda: 1000)
    assert 'needs root' in ts.netns_unavailable_reason(probe=False)
    monkeypatch.setattr(ts.os, 'geteuid', lambda: 0)
    real_which = ts.shutil.which
    monkeypatch.setattr(ts.shutil, 'which',
                        lambda name: None if name in ('nft', 'tc') else real_which(name))
    reason = ts.netns_unavailable_reason(probe=False)
    assert 'neither nft (nftables) nor tc' in reason, reason
    monkeypatch.setattr(ts.shutil, 'which', lambda name: None)
    assert 'the ip command (iproute2) is not installed' == ts.netns_unavailable_reason(
        probe=False)
    monkeypatch.setattr(ts.sys, 'platform', 'darwin')
    assert 'Linux only' in ts.netns_unavailable_reason(probe=False)
    monkeypatch.undo()
    # this machine: None, or one sentence that the skip prints
    reason = ts.netns_unavailable_reason()
    assert reason is None or (isinstance(reason, str) and len(reason) > 10), reason


def test_bad_loss_and_tool_are_refused_before_anything_is_made():
    with pytest.raises(ValueError, match='loss must be 0 to under 1'):
        ts.Network(1.0)
    with pytest.raises(ValueError, match='loss must be 0 to under 1'):
        ts.Network(float('nan'))
    with pytest.raises(ValueError, match="loss tool must be auto, nft or netem, got 'iptables'"):
        ts.Network(0.05, 'iptables')
    rules = ts.nft_rules('veth-slave', 0.05)
    assert 'iifname "veth-slave" numgen random mod 1000000 < 50000' in rules
    assert 'counter name arrived' in rules
    code = subprocess.run([sys.executable, str(TWO_SITES), '--loss', '1.5'],
                          capture_output=True, text=True, timeout=60)
    assert code.returncode == 2 and '--loss must be 0 to under 1, got 1.5' in code.stderr


def test_without_nft_the_loss_falls_back_to_netem_or_says_why(monkeypatch):
    # root and the tools are enough: a loss tool that fails is what is tested
    if (reason := ts.netns_unavailable_reason(probe=False)) is not None:
        pytest.skip(f'two sites on network namespaces: {reason}')
    real_which = ts.shutil.which
    monkeypatch.setattr(ts.shutil, 'which',
                        lambda name: None if name == 'nft' else real_which(name))
    tag = f'fallback{os.getpid()}'
    try:
        with ts.Network(0.05, tag=tag) as network:
            assert network.tool == 'netem'
            assert namespaces(f'robo_teleop_{tag}_') == sorted(network.ns.values())
    except ts.Unavailable as exc:
        # a kernel without sch_netem (this machine's): each tool's own reason
        assert 'nft: nft is not installed' in str(exc) and '; netem: ' in str(exc), exc
    assert remove_namespaces(f'robo_teleop_{tag}_') == []


def test_the_default_session_teleoperates_across_a_veth_with_5_percent_loss(netns, tmp_path):
    out = tmp_path / 'run'
    # the default session to the end of its wall push (20 s of its 24)
    proc = subprocess.Popen([sys.executable, str(TWO_SITES), '--loss', '0.05', '--out', str(out),
                             '--no-status', '--duration', '21'], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        try:
            output, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)      # it stops the sites and deletes the namespaces
            try:
                output, _ = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                output, _ = proc.communicate()
            pytest.fail(f'two_sites.py took over {RUN_TIMEOUT_S:g} s:\n{output[-5000:]}')
    finally:
        left = remove_namespaces(f'robo_teleop_{proc.pid}_')
    assert left == [], f'namespaces left behind: {left}'
    assert proc.returncode == 0, output[-6000:]
    assert '[slave site] launch: all nodes stopped cleanly' in output, output[-4000:]
    result = json.loads((out / ts.RESULT_FILE).read_text())
    # the master's operator began once the controller and the recorder listened across
    assert result['master_said_operator_starts'], output[-4000:]

    # The loss rule's own counts: 5 % each way, of enough packets to say so (measured:
    # 4.96 % of 64,721 forward, 4.70 % of 27,080 back).
    assert 'loss_seen' in result, result.get('loss_seen_error')
    for direction, least in (('forward', 20_000), ('backward', 8_000)):
        seen = result['loss_seen'][direction]
        assert seen['packets'] > least and 0.035 < seen['loss'] < 0.065, (direction, seen)

    bag = out / 'bag'
    figures = ts.bag_figures(bag)
    recorder = figures['recorder']
    # The poses came across, and through the loss: the recorder's sequence gaps are the
    # packets dropped (measured 4.95 %, so 95 % of the published rate arrived); none would
    # be lost had they gone around the veth through shared memory. Against the master's
    # own loop rate, stalls of a loaded machine too (measured 88.8 to 94.2 %).
    got, lost = recorder['received./master/pose'], recorder.get('missed./master/pose', 0)
    assert 0.02 < lost / (got + lost) < 0.10, recorder
    # The master publishes its pose at the exchange rate, which a slow or busy machine's
    # plan makes 500 Hz: the rates are judged against it
    exchange = result['exchange_rate_hz'] / 1000.0
    assert figures['rates_hz']['/master/pose'] >= 0.80 * exchange * figures['master_rate_hz'], \
        (exchange, figures)
    # the delay across (receive minus the master's stamp, one clock; measured p50 0.17 ms)
    assert 0.0 < figures['pose_delay_ms']['p50'] < 2.0, figures['pose_delay_ms']
    # The slave site's own streams complete: no gaps, no stall over the controller's
    # 50 ms hold (measured 1000 Hz and 917 Hz, the longest gap 6 ms).
    for topic, rate in (('/slave/joint_states', 950.0), ('/slave/joint_command', 800.0)):
        assert recorder.get(f'missed.{topic}', 0) == 0, recorder
        assert figures['rates_hz'][topic] >= rate * exchange, (topic, figures['rates_hz'])
        assert figures['max_gap_ms'][topic] < 50.0, (topic, figures['max_gap_ms'])
    assert recorder['dropped'] == 0, recorder
    # closed cleanly, and other tools open it whole
    from rosbags.rosbag2 import Reader
    assert figures['footers'] and figures['metadata']
    with Reader(bag) as reader:
        assert reader.message_count == sum(figures['counts'].values())

    # The slave followed the whole session: the rectangle, 100 x 80 mm at the master,
    # twice that at the tool (mu = 2); then the push, stopped by the wall at x = 0.55 m.
    pose, tool = figures['pose_range_m'], figures['tool_range_m']
    assert pose[1] == pytest.approx(0.100, abs=0.01) and pose[2] == pytest.approx(0.080, abs=0.01)
    for axis in (1, 2):
        assert tool[axis] == pytest.approx(2.0 * pose[axis], rel=0.15), (pose, tool)
    assert 0.54 < figures['tool_x_max_m'] < 0.58, figures['tool_x_max_m']
    assert figures['contact_force_max_n'] > 10.0 and figures['contact_s'] > 1.0, figures
    # and never held on a stale master: 5 % loss leaves no 50 ms gap
    assert figures['controller_holds'] == ['none'] and figures['controller_statuses'] > 20
    # The force came back across: what the master rendered against the wall, on its own
    # site, is the controller's (measured 0.88 N of 0.89 N).
    wall = figures['wall_force_n']
    assert wall['master_rendered'] > 0.5, wall
    assert wall['master_rendered'] == pytest.approx(wall['controller'], rel=0.2), wall
