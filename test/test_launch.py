"""scripts/launch_teleop.py: starts the graph, stops it cleanly, names a dead node."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_harness import too_slow_for_1khz

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'scripts' / 'launch_teleop.py'
FAST_NODES = 'kinematics,trajectory_generator'


def launch(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(LAUNCH), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def launch_module():
    """scripts/launch_teleop.py as a module (it starts nothing on import)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location('launch_teleop', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_live_line_shows_every_node_figure_it_names_and_a_hold():
    status_line = launch_module().status_line
    latest = {
        'bilateral_controller': {'loop_rate_hz': '905.77', 'period_p99_ms': '2.4566',
                                 'mode': 'position', 'clutch': 'False',
                                 'tracking_error_mm': '0.17', 'force_n': '0.013',
                                 'hold_reason': 'none'},
        'slave_sim': {'real_time_factor': '1.00114'},
        'master_device': {'rate_hz': '968.07'},
        'recorder': {'written': '236390'}}
    line = status_line(latest, 12.34)
    assert line == ('  12.3 s | ctrl 906 Hz p99 2.46 ms | position clutch=False | err 0.17 mm'
                    ' | F 0.01 N | slave x1.00 real time | master 968 Hz | rec 236390')
    latest['bilateral_controller'].update(limited='velocity,following',
                                          following_error_rad='0.0498')
    assert status_line(latest, 1.0).endswith('| WAITING for the slave: 0.050 rad behind')
    latest['bilateral_controller']['hold_reason'] = 'stale master input'
    assert status_line(latest, 1.0).endswith('| HOLD: stale master input')
    assert 'slave x- real time' in status_line({}, 0.0)          # not heard yet


def test_a_loop_well_short_of_its_rate_gets_a_hint_what_to_try():
    hint = launch_module().slow_machine_hint
    assert hint({'controller_rate_hz': 960.0, 'loop_rate_set_hz': 1000.0}) is None
    assert hint({'controller_rate_hz': 457.3, 'loop_rate_set_hz': 1000.0}) == (
        'the loop ran at 457 Hz of the 1000 Hz it was set to: this machine is short of CPU '
        'for it; --loop-rate-hz 350 runs it slower, and --aux-divisor 10 thins the streams '
        'the loop does not read')
    assert hint({'controller_rate_hz': 187.3, 'loop_rate_set_hz': 250.0}, aux_divisor=10) == (
        'the loop ran at 187 Hz of the 250 Hz it was set to: this machine is short of CPU '
        'for it; --loop-rate-hz 140 runs it slower')
    assert '--loop-rate-hz 50 runs' in hint({'controller_rate_hz': 60.0, 'loop_rate_set_hz': 250.0})
    assert hint({'controller_rate_hz': 30.0, 'loop_rate_set_hz': 50.0}) == \
        'the loop ran at 30 Hz of the 50 Hz it was set to'
    assert hint({'controller_rate_hz': 457.3}) is None       # a bag without the set rate


def failure_context(output: str, tail: int = 4000) -> str:
    """What a failed run said: every traceback and error line, then the tail."""
    lines = output.splitlines()
    picked = []
    for i, line in enumerate(lines):
        if 'Traceback' in line:
            picked += lines[i:i + 25]
        elif any(word in line for word in ('ERROR', 'FATAL', 'Error:', 'exited with code')):
            picked.append(line)
    return '\n'.join(picked) + '\n...\n' + output[-tail:]


def summary_status(output: str, node: str) -> dict[str, str]:
    """A node's key=value figures from the launch script's closing summary."""
    summary = output[output.index('launch: last status of each node:'):]
    line = next(line for line in summary.splitlines() if line.startswith(f'  {node}:'))
    return dict(kv.split('=', 1) for kv in line.split('; ', 1)[1].split(', ') if '=' in kv)


def run(*args: str, timeout: float = 60) -> tuple[int, str]:
    proc = launch(*args)
    out, _ = proc.communicate(timeout=timeout)
    return proc.returncode, out


def test_runs_for_duration_and_exits_zero(tmp_path):
    code, out = run('--nodes', FAST_NODES, '--duration', '3', '--out', str(tmp_path / 'o'))
    assert code == 0, out
    assert 'launch: all nodes stopped cleanly' in out
    # no recorder among the nodes, so no bag, and the report says so rather than leave
    # an empty folder
    assert f"no bag in {tmp_path / 'o' / 'bag'}: no report" in out
    assert (tmp_path / 'o').is_dir() and not (tmp_path / 'o' / 'report').exists()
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


@pytest.mark.parametrize('rate', ['0', '20', '1500', 'fast'])
def test_a_loop_rate_out_of_range_starts_nothing(rate):
    code, out = run('--nodes', 'kinematics', '--loop-rate-hz', rate)
    assert code == 2 and 'started' not in out
    assert ('--loop-rate-hz must be 50 to 1000' in out if rate != 'fast'
            else "invalid float value: 'fast'" in out)


def test_realtime_is_the_realtime_params_file_added_to_every_node_or_not():
    lt = launch_module()
    nodes = 'master_device,bilateral_controller,slave_sim,recorder'
    for flag, want in (('on', True), ('off', False)):
        for node, cmd in lt.plan(lt.parse_args(['--nodes', nodes, '--realtime', flag])):
            assert (str(lt.REALTIME_PARAMS) in cmd) is want, (node, cmd)
    # the params files themselves ask for none: real-time is opt-in
    for node in nodes.split(','):
        table = yaml.safe_load((ROOT / 'config' / 'nodes' / f'{node}.yaml').read_text())
        assert 'realtime_priority' not in (table[node]['ros__parameters'] or {})
    params = {n: v['ros__parameters']
              for n, v in yaml.safe_load(lt.REALTIME_PARAMS.read_text()).items()}
    # The loop asks for SCHED_FIFO in its order, the master first (ros/scheduling.py); the
    # recorder above it: beside a real-time loop under the normal scheduler (or below it)
    # it went seconds without CPU on a busy two cores and lost messages.
    assert params['recorder']['realtime_priority'] > \
        params['master_device']['realtime_priority'] > \
        params['bilateral_controller']['realtime_priority'] > \
        params['slave_sim']['realtime_priority'] > 0


def test_a_small_machine_leaves_the_user_a_core_and_fits_the_exchange_to_its_speed():
    lt = launch_module()
    loop = ['master_device', 'bilateral_controller', 'slave_sim']
    graph = [*loop, 'recorder']
    fast, slow = (lambda: lt.FK_US_1KHZ_FITS * 0.9), (lambda: lt.FK_US_1KHZ_FITS * 2)
    plan = lt.plan_for_machine('auto', graph, 2, fk_us=slow)
    assert plan[:3] == (False, lt.SMALL_MACHINE_AUX_DIVISOR, lt.SMALL_MACHINE_EXCHANGE_HZ)
    assert any('exchanges at 500 Hz' in note for note in plan.notes)
    assert lt.plan_for_machine('auto', graph, 2, fk_us=fast)[:3] == \
        (False, lt.SMALL_MACHINE_AUX_DIVISOR, None)
    # the user's own choices stand; the speed is not even asked for then
    asked = []
    assert lt.plan_for_machine('on', graph, 2, aux_divisor=1, exchange_rate_hz=1000.0,
                               fk_us=lambda: asked.append(1) or 9.9)[:3] == (True, 1, 1000.0)
    assert not asked
    # from 4 cores: real-time, the design's rates
    assert lt.plan_for_machine('auto', graph, 4, fk_us=slow)[:3] == (True, None, None)
    assert lt.plan_for_machine('off', loop, 64)[:3] == (False, None, None)
    assert lt.plan_for_machine('auto', ['recorder', 'kinematics'], 2)[2] is None
    # a loop rate of the user's own (--loop-rate-hz) is not thinned again by an exchange
    assert lt.plan_for_machine('auto', graph, 2, loop_rate_hz=250.0, fk_us=slow)[2] is None
    code, out = run('--nodes', 'kinematics', '--realtime', 'sometimes')
    assert code == 2 and "invalid choice: 'sometimes'" in out


def test_the_plan_on_two_cores_sets_the_exchange_parameters(monkeypatch):
    lt = launch_module()
    monkeypatch.setattr(lt.os, 'cpu_count', lambda: 2)
    monkeypatch.setattr(lt, 'machine_fk_us', lambda: lt.FK_US_1KHZ_FITS * 2)
    commands = dict(lt.plan(lt.parse_args([])))
    for node, name, value in (('master_device', 'publish_divisor', 2),
                              ('bilateral_controller', 'rate_hz', 500.0),
                              ('slave_sim', 'state_divisor', 2),
                              ('slave_sim', 'command_interpolation_s', 0.002),
                              ('master_device', 'aux_divisor', 10),
                              ('slave_sim', 'wrench_divisor', 10),
                              ('kinematics', 'ee_pose_divisor', 5)):
        assert f'{name}:={value}' in commands[node], (node, commands[node])
    for node, cmd in commands.items():
        assert str(lt.REALTIME_PARAMS) not in cmd, (node, cmd)
    code, out = run('--nodes', 'kinematics', '--exchange-rate-hz', '300')
    assert code == 2 and '--exchange-rate-hz must be one of 1000, 500, 250' in out


def test_aux_divisor_thins_the_streams_the_loop_does_not_read(tmp_path):
    from rosbags.rosbag2 import Reader

    code, out = run('--nodes', 'kinematics', '--aux-divisor', '0')
    assert code == 2 and '--aux-divisor must be 1 to 1000, got 0' in out
    # The exchange pinned at 1 kHz: left to the launch, a busy moment's FK timing picks
    # 500 Hz and kinematics' divisor with it
    code, out = run('--nodes', 'recorder,slave_sim,kinematics', '--aux-divisor', '10',
                    '--exchange-rate-hz', '1000', '--duration', '8',
                    '--out', str(tmp_path / 'o'), '--no-status', '--no-report')
    assert code == 0, out[-3000:]
    assert 'no report: --no-report' in out and not (tmp_path / 'o' / 'report').exists()
    with Reader(tmp_path / 'o' / 'bag') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    states = counts['/slave/joint_states']
    assert states > 2000
    # slave_sim publishes its wrench every 10th physics step. Its own step count is the
    # reference: a starved recorder (a CI VM took 3,559 of ~7,500 joint states) drops
    # the 1 kHz stream more than the thinned one, so the bag's ratio is not.
    steps = int(summary_status(out, 'slave_sim')['physics_steps'])
    assert 0.04 * steps < counts['/slave/wrench'] <= steps / 10 + 1, (steps, counts)
    # kinematics its pose with every 10th joint state it received: a starved kinematics
    # (a VM 5x slower) took 35-45 % of them, so its own count is the reference
    received = int(summary_status(out, 'kinematics')['joint_states_received'])
    assert received > 1000
    assert 0.05 * received < counts['/slave/ee_pose'] < 0.15 * received + 10, (received, counts)


# -- the whole graph ------------------------------------------------------------------
SHORT_SESSION = """
hand: {stiffness: 300.0, damping: 3.0, rotational_stiffness: 0.02, rotational_damping: 5.0e-4}
start: [0.1881, 0.0, 0.130]
segments:
  - {type: hold, duration: 1.0}
  - {type: move, to: [0.1881, 0.03, 0.150], duration: 0.8, profile: minimum_jerk}
  - {type: clutch, action: press}
  - {type: move, to: [0.1881, 0.0, 0.130], duration: 0.6, profile: minimum_jerk}
  - {type: clutch, action: release}
  - {type: move, to: [0.2000, -0.02, 0.120], duration: 0.8, profile: minimum_jerk}
  - {type: hold, duration: 1.0}
"""


def test_full_graph_records_a_bag_other_tools_open_and_writes_the_report(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader

    session = tmp_path / 'short.yaml'
    session.write_text(SHORT_SESSION)
    out = tmp_path / 'run'
    code, output = run('--session', str(session), '--out', str(out), '--no-status',
                       timeout=180)
    assert code == 0, failure_context(output)
    # the master came last and its operator began once the controller and recorder listened
    assert '2 subscribers on master/pose: the operator starts' in output, output[-4000:]
    bag = out / 'bag'
    with Reader(bag) as reader:                    # rosbags: metadata.yaml and the MCAP
        counts = {c.topic: c.msgcount for c in reader.connections}
        seen = {}
        for connection, _, _ in reader.messages():
            seen[connection.topic] = seen.get(connection.topic, 0) + 1
    assert seen == {t: n for t, n in counts.items() if n}   # topics with no message yet too
    for topic in ('/master/pose', '/master/twist', '/master/joint_states', '/master/buttons',
                  '/master/force_feedback', '/slave/joint_command', '/slave/joint_states',
                  '/slave/wrench', '/slave/ee_pose', '/teleop/status', '/robot_description',
                  '/visualization/markers'):
        assert counts.get(topic, 0) > 0, f'{topic} not recorded: {sorted(counts)}'
    decoded = 0
    for mcap_file in bag.glob('*.mcap'):          # mcap + mcap-ros2-support decode it all
        with open(mcap_file, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _ in reader.iter_decoded_messages():
                decoded += 1
    assert decoded == sum(counts.values())
    # What the recorder received it wrote (issue #8), and the gaps in each publisher's
    # sequence numbers (what was published and never came, lost by DDS on the way or
    # overwritten in a full queue) are at most 1 %. Messages published before the recorder
    # discovered a topic are not counted. Measured: 0.3-2.2 % lost, and 9-26 % on a VM 4x
    # slower, until the Fast DDS profile widened the shared-memory port the recorder's 8
    # topics share (then 0 on that VM). Unless the machine is too slow for 1 kHz: on a VM
    # 5x slower than usual (master cycle 1.0-1.2 ms) one run of four missed 3.5 % (1,442 of
    # 40,730), the others none; there 5 % is the bound.
    recorder = summary_status(output, 'recorder')
    # its last status came before its last chunk closed: what it received is written or
    # still buffered in the open chunk, none dropped
    assert int(recorder['dropped']) == 0
    assert int(recorder['written']) + int(recorder['buffered']) == int(recorder['received'])
    assert 'dds_lost' not in recorder      # no message-lost event (nodes/recorder.py: why)
    master_cost = float(summary_status(output, 'master_device')['loop_cost_us_p50'])
    missed_bound = 0.05 if too_slow_for_1khz(master_cost) else 0.01
    assert int(recorder['missed']) <= missed_bound * int(recorder['received']), recorder
    assert int(recorder['written']) <= sum(counts.values())   # its last status came before the end
    report = out / 'report'
    metrics = json.loads((report / 'metrics.json').read_text())
    for png in ('tool_path.png', 'tracking_error.png', 'force_feedback.png', 'loop_period.png',
                'latency.png'):
        assert (report / png).stat().st_size > 5000, png
    assert metrics['message_counts']['/slave/joint_command'] > 1000
    # master -> slave joint state, slave_sim's own figure, carried by its status in the bag
    assert 0.0 < metrics['slave_command_latency_p50_ms'] <= metrics['slave_state_latency_p99_ms']
    # the controller's own run-long cycle, likewise: every cycle of the session counted,
    # from a second into it (start-up's stalls, participants joining, are not the loop's)
    assert metrics['controller_period_max_ms'] >= metrics['controller_period_p99_ms'] > 0.0
    assert ('run-long figures restarted 1 s into the session: bilateral_controller, '
            'slave_sim') in output
    assert 'controller_periods_over_5ms_per_minute' in metrics['targets']
    # the channel's transparency and passivity, in every report (docs/passivity.md)
    assert (report / 'passivity.png').stat().st_size > 5000
    assert 0.0 < metrics['delay_master_to_slave_ms_p50'] < 20.0, metrics
    assert 0.0 < metrics['delay_slave_to_master_ms_p50'] < 20.0, metrics
    assert min(metrics['energy_observed_min_j_master'],
               metrics['energy_observed_min_j_slave']) >= -1e-6, metrics
    assert metrics['free_space_force_n_mean'] < 0.5 and metrics['position_drift_mm'] < 5.0
    assert f'report in {report.resolve()}' in output
    # the graph's share of the machine, and what it left
    assert re.search(r'the graph used \d+ % of the \d+ % CPU \(\d+ cores\) over \d+ s of '
                     r'the session, leaving \d+ % idle \(', output), output[-3000:]


def test_sigint_mid_run_leaves_a_complete_bag(tmp_path):
    from rosbags.rosbag2 import Reader

    from robo_teleop.bag import has_footer

    proc = launch('--nodes', 'recorder,slave_sim,kinematics', '--out', str(tmp_path / 'o'),
                  '--no-status', '--no-report')
    time.sleep(8.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-3000:]
    bag = tmp_path / 'o' / 'bag'
    assert all(has_footer(f) for f in bag.glob('*.mcap'))
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    # (on fewer than 4 cores ee_pose goes at 100 Hz: --aux-divisor 10 by default there)
    assert counts['/slave/joint_states'] > 1000 and counts['/slave/ee_pose'] > 300


def zombie_segments() -> list[str]:
    """Fast DDS segments in /dev/shm whose lock file no live process holds."""
    import fcntl
    zombies = []
    for lock in Path('/dev/shm').glob('fastrtps_????????????????_el'):
        with open(lock, 'ab') as fd:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue            # held: its participant is alive
            fcntl.flock(fd, fcntl.LOCK_UN)
            zombies.append(lock.name[:-3])
    return zombies


def test_a_node_that_does_not_stop_prints_its_stacks_before_it_is_killed(monkeypatch, capsys):
    lt = launch_module()
    monkeypatch.setattr(lt, 'STOP_TIMEOUT_S', 1.0)
    # Deaf to SIGINT, with the stack dump on SIGUSR1 that ros.runner registers.
    stuck = ('import faulthandler, signal, sys, time\n'
             'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
             'faulthandler.register(signal.SIGUSR1, all_threads=True)\n'
             'print("up", flush=True)\n'
             'def hang_in_close():\n'
             '    while True:\n'
             '        time.sleep(0.01)\n'
             'hang_in_close()\n')
    graph = lt.Graph()
    graph.start('recorder', [sys.executable, '-c', stuck], dict(os.environ))
    deadline = time.monotonic() + 10.0
    while 'up' not in capsys.readouterr().out and time.monotonic() < deadline:
        time.sleep(0.05)
    assert graph.stop() == {'recorder': -signal.SIGKILL}
    out = capsys.readouterr().out
    assert 'launch: recorder did not stop in 1.0 s' in out
    assert 'in hang_in_close' in out, out      # the stack, prefixed as its other output


# A gap this long in a stream the comparison reads means the VM held a process up (a
# stall); the slave needs SETTLE_S after one to be back on the path. Only the rest is
# judged: a stall parts the two runs whatever the replay does.
STALL_S = 0.02
SETTLE_S = 0.3
MIN_JUDGED_S = 1.5   # of the 3 s compared; less: nothing to judge on this machine


def test_replaying_a_run_reproduces_the_slave_path(tmp_path):
    from robo_teleop.bag import read_bag
    from robo_teleop.config.robot import load_chain

    chain = load_chain('puma560')
    session = tmp_path / 'short.yaml'
    session.write_text(SHORT_SESSION)

    def stamped(messages, topic, value):
        rows = sorted((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, value(m))
                      for name, m, _ in messages if name == topic)
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    def tool_path(bag):
        """The slave tool's motion (FK of /slave/joint_states) from the hand's first move,
        and the stalls (start, end) in the master's poses, the controller's commands
        (stamped with the poses') and the slave's joint states, on the same clock."""
        messages = list(read_bag(bag))      # decoded once, read for three topics
        t_m, x_m = stamped(messages, '/master/pose',
                           lambda m: (m.pose.position.x, m.pose.position.y, m.pose.position.z))
        gone = np.flatnonzero(np.linalg.norm(x_m - x_m[0], axis=1) > 2e-3)
        assert len(gone), 'the hand never moved'
        t_go = t_m[gone[0]]
        t_s, q = stamped(messages, '/slave/joint_states', lambda m: tuple(m.position))
        x_s = chain.fk_batch(q)[:, :3, 3]
        x0 = x_s[np.searchsorted(t_s, t_go - 0.1)]
        stalls = []
        for t in (t_m, stamped(messages, '/slave/joint_command', lambda m: 0)[0], t_s):
            t = t - t_go
            gap = np.flatnonzero(np.diff(t) > STALL_S)
            stalls += [(t[i], t[i + 1]) for i in gap]
        return t_s - t_go, x_s - x0, stalls

    # Two runs of the loop compared: the streams it does not read go every 10th cycle (the
    # small-machine options), the master, the controller and the physics run at 250 Hz (the
    # replay is judged here, 1 kHz by the bench: at 1 kHz a VM 2-3x slower than usual
    # saturates both cores and stalls the loop most of the time; on one 5x slower, physics
    # at 1 kHz alone takes most of a core: 1 pass, 1 skip there, against 3 passes, 2 skips
    # with physics at 250 Hz), and a stall of the master is ridden
    # through rather than held for (the stale-input rule has its own test); the recorder
    # keeps what the replay and this comparison read. What differs then is the replay.
    def params(node, **values):
        table = yaml.safe_load((ROOT / f'config/nodes/{node}.yaml').read_text())
        table[node]['ros__parameters'].update(values)
        (tmp_path / f'{node}.yaml').write_text(yaml.safe_dump(table))
        return f'{node}={tmp_path / f"{node}.yaml"}'

    args = ('--nodes', 'recorder,slave_sim,bilateral_controller,master_device', '--no-status',
            '--aux-divisor', '10', '--loop-rate-hz', '250',
            '--params', params('bilateral_controller', master_timeout_s=0.2),
            # physics at 250 Hz: a quarter of the wrist's damping keeps the 4 ms step stable
            '--params', params('slave_sim', rate_hz=250.0,
                               kd=[100.0, 100.0, 20.0, 0.1, 0.05, 0.005]),
            '--params', params('recorder', topics=['/master/pose', '/master/buttons',
                                                   '/slave/joint_states',
                                                   '/slave/joint_command', '/teleop/status']))
    code, out = run(*args, '--session', str(session), '--out', str(tmp_path / 'a'),
                    timeout=120)
    assert code == 0, out[-3000:]
    # below 1 kHz the report judges the tracking, and says why not the timing targets
    metrics = json.loads((tmp_path / 'a' / 'report' / 'metrics.json').read_text())
    assert metrics['loop_rate_set_hz'] == 250.0 and 'tracking_rms_mm' in metrics['targets']
    assert 'controller_rate_hz_min' not in metrics['targets']
    assert ('targets not judged, for an exchange of 500 Hz or more; this one was set to '
            '250 Hz: controller_latency_p50_ms, ') in out
    code, out = run(*args, '--replay-bag', str(tmp_path / 'a' / 'bag'), '--duration', '6',
                    '--out', str(tmp_path / 'b'), timeout=120)
    assert code == 0, out[-3000:]
    t_a, x_a, stalls_a = tool_path(tmp_path / 'a' / 'bag')
    t_b, x_b, stalls_b = tool_path(tmp_path / 'b' / 'bag')
    span = min(t_a[-1], t_b[-1], 3.0)
    grid = np.linspace(0.0, span, 300)
    judged = np.ones(grid.shape, bool)
    for start, end in stalls_a + stalls_b:
        judged &= (grid < start) | (grid > end + SETTLE_S)
    a = np.column_stack([np.interp(grid, t_a, x_a[:, i]) for i in range(3)])
    b = np.column_stack([np.interp(grid, t_b, x_b[:, i]) for i in range(3)])
    assert np.ptp(a, axis=0).max() > 0.03           # a real path: several centimetres
    if judged.mean() * span < MIN_JUDGED_S:
        longest = max(end - start for start, end in stalls_a + stalls_b)
        pytest.skip(f'the VM stalled the loop {len(stalls_a + stalls_b)} times (longest '
                    f'{longest * 1e3:.0f} ms): {judged.mean() * span:.2f} s of the motion '
                    'left to judge')
    err = np.linalg.norm(a - b, axis=1)[judged]
    assert np.sqrt(np.mean(err ** 2)) < 5e-3, f'replay differs by {err.max() * 1e3:.1f} mm max'


def test_the_status_monitor_runs_with_the_nodes_fast_dds_profile(monkeypatch):
    lt = launch_module()
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    monitor = lt.StatusMonitor()
    try:
        assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(
            ROOT / 'config' / 'fastdds_profile.xml')
    finally:
        monitor.close()


# -- --respawn ------------------------------------------------------------------------

def kill_child(proc: subprocess.Popen, victim: str) -> None:
    """SIGKILL the launch's child whose command line ends with ``victim``."""
    import psutil
    child = next(c for c in psutil.Process(proc.pid).children()
                 if any(part.endswith(victim) for part in c.cmdline()))
    child.kill()


def test_respawn_restarts_a_dead_node_and_a_recorder_into_a_new_bag(tmp_path):
    from rosbags.rosbag2 import Reader

    from robo_teleop.bag import has_footer

    out = tmp_path / 'o'
    proc = launch('--nodes', 'recorder,slave_sim,kinematics', '--respawn', '--out', str(out),
                  '--duration', '16', '--no-status', '--no-report')
    time.sleep(7.0)
    kill_child(proc, 'kinematics')
    time.sleep(2.0)
    kill_child(proc, 'recorder')
    output, _ = proc.communicate(timeout=90)
    # the run went on to its end, and says what it restarted
    assert proc.returncode == 0, output[-3000:]
    assert 'launch: kinematics died (code -9): restarting it (--respawn)' in output
    assert 'launch: recorder died (code -9): restarting it (--respawn)' in output
    assert f'launch: the recorder was killed: its bag {out / "bag"} recovered' in output
    assert 'launch: restarted under --respawn: kinematics 1 time, recorder 1 time' in output
    assert 'launch: all nodes stopped cleanly' in output
    # the first bag, recovered, up to the kill; the second from the restart on
    counts = []
    for bag in (out / 'bag', out / 'bag_1'):
        assert all(has_footer(f) for f in bag.glob('*.mcap')), bag
        with Reader(bag) as reader:
            counts.append({c.topic: c.msgcount for c in reader.connections})
    assert counts[0]['/slave/joint_states'] > 1000 and counts[1]['/slave/joint_states'] > 1000
    # the restarted kinematics published again, into the second bag
    assert counts[1].get('/slave/ee_pose', 0) > 100, counts[1]


def test_respawn_gives_up_on_a_node_that_keeps_dying(tmp_path):
    bad = tmp_path / 'kin.yaml'
    bad.write_text('kinematics:\n  ros__parameters:\n    marker_rate_hz: 1000.0\n')
    code, out = run('--nodes', FAST_NODES, '--params', f'kinematics={bad}', '--respawn',
                    '--duration', '60', '--no-status', timeout=120)
    assert code == 1, out[-3000:]
    assert out.count('launch: kinematics died (code 1): restarting it (--respawn)') == 3, out
    assert ('launch: kinematics died (code 1) after 3 restarts in 60 s: not restarting it '
            'again (--respawn); stopping the run') in out
    assert 'launch: kinematics died unexpectedly with exit code 1' in out


# -- the link between the sites --------------------------------------------------------

def test_link_flags_start_the_link_and_put_the_master_on_its_site():
    lt = launch_module()
    commands = dict(lt.plan(lt.parse_args(['--link-delay-ms', '50', '--link-seed', '7'])))
    assert list(commands)[:3] == ['recorder', 'link', 'slave_sim']
    link = commands['link']
    assert link[link.index('--params-file') + 1] == str(ROOT / 'config' / 'nodes' / 'link.yaml')
    # every figure a double (rclpy refuses an int for a double parameter), the seed an int
    for value in ('delay_ms:=50.0', 'jitter_ms:=0.0', 'loss:=0.0', 'burst_ms:=0.0', 'seed:=7'):
        assert value in link, link
    master = commands['master_device']
    for topic in ('master/pose', 'master/buttons', 'master/force_feedback'):
        assert ['-r', f'{topic}:=/master_site/{topic}'] == \
            master[master.index(f'{topic}:=/master_site/{topic}') - 1:][:2], master
    # the master's pose is read by the link and the recorder; the rest keep their names
    assert 'wait_for_subscribers:=2' in master
    assert 'wait_for_subscribers:=1' in dict(lt.plan(lt.parse_args(
        ['--nodes', 'bilateral_controller,master_device', '--link-loss', '0.1'])))['master_device']
    for node in ('bilateral_controller', 'slave_sim', 'recorder'):
        assert '-r' not in commands[node], commands[node]
    assert 'link' not in dict(lt.plan(lt.parse_args([])))
    # a constant delay keeps the local watchdogs; loss or jitter gives those on what the link
    # carries its outages, unless the node's own params file says otherwise
    assert 'force_timeout_s:=0.2' not in master
    lossy = dict(lt.plan(lt.parse_args(['--link-delay-ms', '50', '--link-loss', '0.05'])))
    assert 'force_timeout_s:=0.2' in lossy['master_device']
    assert 'master_timeout_s:=0.2' in lossy['bilateral_controller']
    mine = f"master_device={ROOT / 'config/nodes/master_device.yaml'}"
    own = dict(lt.plan(lt.parse_args(['--link-delay-ms', '50', '--link-jitter-ms', '20',
                                      '--params', mine])))
    assert 'force_timeout_s:=0.2' not in own['master_device']
    assert 'master_timeout_s:=0.2' in own['bilateral_controller']
    # the drive takes commands as old as the link makes them (their stamps are the master's)
    assert 'command_max_age_s:=0.05' not in commands['slave_sim']
    assert 'command_max_age_s:=0.1' in commands['slave_sim']              # 50 ms one way
    assert 'command_max_age_s:=0.12' in own['slave_sim']                   # +- 20 ms
    assert 'command_max_age_s' not in ' '.join(dict(lt.plan(lt.parse_args(
        ['--link-loss', '0.05'])))['slave_sim'])                          # no delay: local
    theirs = f"slave_sim={ROOT / 'config/nodes/slave_sim.yaml'}"
    assert 'command_max_age_s' not in ' '.join(dict(lt.plan(lt.parse_args(
        ['--link-delay-ms', '50', '--params', theirs])))['slave_sim'])
    for args, said in ((['--link-loss', '1.5'], '--link-loss must be 0 to 1, got 1.5'),
                       (['--link-delay-ms', '1000'], 'brings commands 1.05 s old: over the '
                        "drive's most command_max_age_s (1 s)"),
                       (['--link-delay-ms', '-1'], '--link-delay-ms must be 0 to 2000'),
                       (['--link-burst-ms', 'nan'], '--link-burst-ms must be 0 to 10000'),
                       (['--link-seed', '-3'], '--link-seed must be 0 to 2147483647'),
                       (['--link-delay-ms', '5', '--link-jitter-ms', '8'],
                        '--link-jitter-ms (8) must be at most the delay')):
        code, out = run('--nodes', 'kinematics', *args)
        assert code == 2 and said in out and 'started' not in out, (args, out)


def test_a_run_over_the_link_adds_its_delay_and_the_controller_keeps_running(tmp_path):
    from robo_teleop.bag import read_bag

    session = tmp_path / 'short.yaml'
    session.write_text(SHORT_SESSION)

    def pose_delays(bag) -> dict[str, np.ndarray]:
        """Per pose topic: receive time minus the master's stamp, ms; and under 'holds'
        the controller's hold reasons while the carried poses came."""
        delays: dict[str, list[float]] = {}
        holds, carried = [], []
        for topic, msg, log_ns in read_bag(bag):
            if topic.endswith('/master/pose'):
                stamp = msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec
                delays.setdefault(topic, []).append((log_ns - stamp) * 1e-6)
                if topic == '/master/pose':
                    carried.append(log_ns)
            elif topic == '/teleop/status':
                holds += [(log_ns, kv.value) for st in msg.status
                          if st.name.lstrip('/') == 'bilateral_controller'
                          for kv in st.values if kv.key == 'hold_reason']
        first, last = carried[0] + 0.5e9, carried[-1] - 0.1e9
        return {**{t: np.array(d) for t, d in delays.items()},
                'holds': [why for t, why in holds if first < t < last]}

    out = tmp_path / 'link'
    code, output = run('--session', str(session), '--out', str(out), '--no-status',
                       '--no-report', '--params', f'recorder={recorder_params(tmp_path)}',
                       '--link-delay-ms', '25', '--link-loss', '0.05', timeout=180)
    assert code == 0, failure_context(output)
    carried, ctrl = pose_delays(out / 'bag'), summary_status(output, 'bilateral_controller')
    # both sides of the link in the bag: the master site's poses (as they are, no link
    # between them and the recorder) and the carried ones
    assert set(carried) == {'/master/pose', '/master_site/master/pose', 'holds'}
    added = np.median(carried['/master/pose']) - np.median(carried['/master_site/master/pose'])
    assert 22.0 < added < 30.0, f'the link added {added:.1f} ms, not 25'
    assert np.median(carried['/master_site/master/pose']) < 3.0, 'the master site is late'
    # the link's own figures (the bag misses the carried poses of the first moments,
    # before the recorder has found the link's publisher)
    link = summary_status(output, 'link')
    assert float(link['forward.delay_ms_p50']) == pytest.approx(25.0, abs=1.0), link
    assert 0.03 < float(link['forward.loss_measured']) < 0.07, link
    # the controller ran through: 25 ms of delay is inside its 50 ms stale-master hold
    # (its last status, after the master stopped, holds: only the session's are judged)
    holds = carried['holds']
    assert len(holds) > 20 and set(holds) == {'none'}, holds
    assert float(ctrl['loop_rate_hz']) > 400, ctrl


def recorder_params(tmp_path) -> Path:
    """The recorder on the master's poses, both sides of the link, and the status only."""
    path = tmp_path / 'recorder.yaml'
    path.write_text(yaml.safe_dump({'recorder': {'ros__parameters': {'topics': [
        '/master/pose', '/master_site/master/pose', '/teleop/status']}}}))
    return path


# -- --live ----------------------------------------------------------------------------

def test_live_starts_live_view_and_it_reports_status(tmp_path):
    params = tmp_path / 'live_view.yaml'          # any free port: the suite runs beside users
    params.write_text('live_view:\n  ros__parameters:\n    port: 0\n')
    code, out = run('--nodes', FAST_NODES, '--live', '--params', f'live_view={params}',
                    '--duration', '4', '--no-status', timeout=90)
    assert code == 0, failure_context(out)
    assert 'launch: started live_view, kinematics, trajectory_generator' in out, out[-3000:]
    status = summary_status(out, 'live_view')
    assert status, out[-3000:]
    assert 'launch: all nodes stopped cleanly' in out


def test_live_refuses_without_the_node_or_its_params_file(tmp_path, monkeypatch, capsys):
    lt = launch_module()
    missing = tmp_path / 'nope.yaml'
    code, out = run('--nodes', 'kinematics', '--live', '--params', f'live_view={missing}')
    assert code == 2 and 'started' not in out
    assert f"--live: live_view's params file not found: {missing}" in out
    monkeypatch.setattr(lt, 'executable_exists', lambda node: node != 'live_view')
    assert lt.main(['--nodes', 'kinematics', '--live']) == 2
    assert '--live: the live_view node is not installed' in capsys.readouterr().err
    assert 'live_view' not in dict(lt.plan(lt.parse_args(['--nodes', 'kinematics'])))


def test_environment_virtual_runs_the_master_alone_and_reports_the_wall(tmp_path):
    # 8 s into the default session the hand moves 25 mm forward of home: 13 mm behind the
    # virtual wall 12 mm ahead of it (config/fixtures/virtual_wall.yaml), which the device
    # renders.
    out = tmp_path / 'o'
    code, text = run('--environment', 'virtual', '--duration', '10', '--out', str(out),
                     '--no-status', timeout=90)
    assert code == 0, text[-4000:]
    assert 'launch: started recorder, master_device (' in text, text[-3000:]
    assert 'launch: all nodes stopped cleanly' in text
    metrics = json.loads((out / 'report' / 'metrics.json').read_text())
    assert metrics['fixtures_file'] == 'fixtures/virtual_wall.yaml'
    # the hand pulls 13 mm behind the wall at 300 N/m; the wall holds it a few mm in
    assert 1.0 < metrics['fixture_penetration_max_mm'] < 10.0, metrics
    assert 1.0 < metrics['rendered_force_max_n'] <= 3.3 + 1e-6, metrics
    assert 'fixtures.png' in metrics['plots']
    assert '/slave/joint_states' not in metrics['message_counts']


def test_a_bad_fixture_file_or_a_virtual_run_with_a_link_starts_nothing(tmp_path):
    bad = tmp_path / 'f.yaml'
    bad.write_text('fixtures: [{name: w, shape: plane, kind: forbidden, frame: master_base, '
                   'pose: {position: [0.2, 0, 0.13], normal: [-1, 0, 0]}, '
                   'stiffness: 5000.0, damping: 2.0}]\n')
    code, out = run('--nodes', 'kinematics', '--fixtures', str(bad))
    assert code == 2 and 'started' not in out
    assert f'--fixtures: {bad}: fixtures[0].stiffness must be in (0, 400] N/m' in out, out
    code, out = run('--environment', 'virtual', '--link-delay-ms', '50')
    assert code == 2 and 'started' not in out
    assert '--environment virtual has no slave site' in out


def test_fixtures_go_to_every_node_that_uses_them():
    lt = launch_module()
    args = lt.parse_args(['--fixtures', 'fixtures/virtual_wall.yaml', '--live'])
    commands = dict(lt.plan(args))
    for node in ('master_device', 'bilateral_controller', 'live_view'):
        assert 'fixtures:=fixtures/virtual_wall.yaml' in commands[node], (node, commands[node])
    assert not any('fixtures:=' in a for a in commands['slave_sim'])
