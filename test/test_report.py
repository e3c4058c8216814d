"""The run report's figures, from series made by hand (no bag, no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from robo_teleop.report import compute_metrics, write_plots

NAMES = [f'joint_{i}' for i in range(1, 7)]
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])


def _series(*, js_from: float = 0.0, lag_s: float = 0.0005, offset: float = 0.0):
    """2 s of 1 kHz commands sweeping joint 1; the tool measured from ``js_from`` s on,
    at the commanded joints (plus ``offset`` rad on joint 1)."""
    t = np.arange(2000) * 1e-3
    q = np.tile(HOME, (len(t), 1))
    q[:, 0] = 0.3 * np.sin(2.0 * t)
    cmd = {'t': t + lag_s, 'stamp': t, 'q': q, 'names': NAMES}
    keep = t >= js_from
    q_js = q[keep].copy()
    q_js[:, 0] += offset
    js = {'t': t[keep] + lag_s + 1e-4, 'q': q_js, 'names': NAMES}
    return {'/slave/joint_command': cmd, '/slave/joint_states': js,
            '_counts': {'/slave/joint_command': len(t), '/slave/joint_states': int(keep.sum())}}


def test_rate_period_and_latency_come_from_the_command_stream():
    m = compute_metrics(_series(lag_s=0.0007))
    assert m['loop_rate_hz'] == pytest.approx(1000.0, rel=1e-6)
    assert m['loop_period_max_ms'] == pytest.approx(1.0, abs=1e-6)
    assert m['latency_p50_ms'] == pytest.approx(0.7, abs=1e-6)


def test_tracking_error_is_the_tool_offset():
    # 1 mrad on joint 1 moves the tool by 1 mrad times its distance from the axis
    m = compute_metrics(_series(offset=1e-3))
    assert 0.3 < m['tracking_rms_mm'] < 1.0 and m['tracking_samples'] == 2000


def test_commands_with_no_tool_sample_near_them_are_not_judged():
    # The recorder found /slave/joint_states a second after the commands began: the
    # first second of commands has no measurement to compare with (it was 20 mm here).
    m = compute_metrics(_series(js_from=1.0))
    assert m['tracking_rms_mm'] < 0.5            # only the 20 ms before the first sample
    assert 1000 <= m['tracking_samples'] <= 1021


def test_the_tracking_plot_is_drawn_from_the_judged_commands(tmp_path):
    series = _series(js_from=1.0)
    compute_metrics(series)
    assert len(series['_tracking']['t']) == len(series['_tracking']['err']) < 1100
    names = [p.name for p in write_plots(series, tmp_path)]
    assert 'tracking_error.png' in names
    assert (tmp_path / 'tracking_error.png').stat().st_size > 5000


def test_tracking_is_judged_in_free_space_not_against_a_wall():
    # The second half presses into a wall: the tool stays behind the command there.
    series = _series()
    series['/slave/joint_states']['q'][1000:, 0] += 0.05
    t = series['/slave/joint_command']['t']
    force = np.zeros((len(t), 3))
    force[1000:, 0] = -20.0
    series['/slave/wrench'] = {'t': t + 2e-4, 'f': force}
    m = compute_metrics(series)
    assert m['tracking_contact_samples'] == 1000 and m['tracking_samples'] == 1000
    assert m['tracking_rms_mm'] == pytest.approx(0.0, abs=1e-9)


def test_the_run_long_figures_are_the_nodes_own_from_their_last_status():
    series = _series()
    series['_status_history'] = {
        'slave_sim': [(0.5, {'command_latency_ms_p50': '9.9'}),       # an older status
                      (1.5, {'command_latency_ms_p50': '0.85', 'command_latency_ms_p99': '2.1',
                             'state_latency_ms_p50': '1.40', 'state_latency_ms_p99': '3.3',
                             'dropped_steps': '120'})],
        'bilateral_controller': [(1.5, {'run_rate_hz': '912.5', 'run_period_ms_max': '7.25',
                                        'run_periods_over_5ms': '60', 'run_cycles': '27375',
                                        'run_latency_ms_p99': '1.9',
                                        'following_cycles': '40'})]}
    m = compute_metrics(series)
    assert (m['slave_command_latency_p50_ms'], m['slave_state_latency_p99_ms']) == (0.85, 3.3)
    assert (m['controller_rate_hz'], m['controller_period_max_ms'],
            m['controller_periods_over_5ms'], m['controller_latency_p99_ms']) == \
        (912.5, 7.25, 60, 1.9)
    # why tracking suffered: the world behind real time, the command waiting for it
    assert (m['slave_dropped_steps'], m['controller_following_cycles']) == (120, 40)
    # the controller's own cycle is judged against the teleop targets, and here misses them:
    # 60 cycles over 5 ms in 27,375 at 912.5 Hz (30 s) is 120 a minute
    assert m['targets']['controller_periods_over_5ms_per_minute'] == {
        'value': pytest.approx(120.0), 'bound': 5.0, 'ok': False}
    assert 'controller_period_max_ms' not in m['targets']     # shown, counted per minute
    assert m['targets']['controller_rate_hz_min']['ok'] is False
    # latency is judged where the loop sends and the slave receives, not at the recorder
    assert m['targets']['slave_command_latency_p50_ms'] == {'value': 0.85, 'bound': 1.0,
                                                            'ok': True}
    assert m['targets']['controller_latency_p99_ms']['ok'] is True
    assert 'latency_p50_ms' in m and 'latency_p50_ms' not in m['targets']
    bare = compute_metrics(_series())
    assert 'slave_state_latency_p50_ms' not in bare and 'controller_rate_hz' not in bare


def test_a_loop_set_below_500_hz_is_judged_on_tracking_alone():
    series = _series(offset=1e-3)
    status = {'run_rate_hz': '248.1', 'run_period_ms_max': '7.25', 'run_latency_ms_p99': '3.1'}
    series['_status_history'] = {'bilateral_controller': [(1.5, dict(status,
                                                                     rate_set_hz='250.0'))]}
    m = compute_metrics(series)
    assert m['loop_rate_set_hz'] == 250.0
    assert list(m['targets']) == ['tracking_rms_mm'] and m['targets']['tracking_rms_mm']['ok']
    assert m['targets_not_judged']['controller_rate_hz_min'] == \
        'for an exchange of 500 Hz or more; this one was set to 250 Hz'
    assert {'controller_latency_p99_ms', 'loop_period_max_ms'} <= set(m['targets_not_judged'])
    # set to 1 kHz, the same figures are judged (and missed)
    series['_status_history'] = {'bilateral_controller': [(1.5, dict(status,
                                                                     rate_set_hz='1000.0'))]}
    m = compute_metrics(series)
    assert m['targets']['controller_rate_hz_min']['ok'] is False
    # the recorder's spacing is shown, the controller's own clock judged
    assert set(m['targets_not_judged']) == {'loop_period_max_ms', 'loop_rate_hz_min'}
    assert "controller's own clock" in m['targets_not_judged']['loop_period_max_ms']
    assert 'loop_period_max_ms' in m and 'loop_period_max_ms' not in m['targets']
    # without the controller's status, the recorder's spacing is all there is: judged
    del series['_status_history']
    assert 'loop_period_max_ms' in compute_metrics(series)['targets']


def test_the_loop_is_judged_from_a_second_after_its_streams_all_flow():
    # 3 s of commands with a 300 ms start-up gap at 0.4 s (the master joining, say);
    # the master's poses begin at 0.2 s, so the loop is judged from 1.2 s on.
    t = np.concatenate([np.arange(400), np.arange(700, 3000)]) * 1e-3
    q = np.tile(HOME, (len(t), 1))
    series = {'/slave/joint_command': {'t': t, 'stamp': t - 5e-4, 'q': q, 'names': NAMES},
              '/slave/joint_states': {'t': t + 1e-4, 'q': q, 'names': NAMES},
              '/master/pose': {'t': t[t >= 0.2], 'p': np.zeros((int((t >= 0.2).sum()), 3))},
              '_counts': {}}
    m = compute_metrics(series)
    assert m['judged_from_s'] == pytest.approx(1.2)
    assert m['loop_period_max_ms'] == pytest.approx(1.0, abs=1e-6)
    assert m['loop_rate_hz'] == pytest.approx(1000.0, rel=1e-6)
    # judged from the start, the gap is there
    assert compute_metrics(series, since=0.0)['loop_period_max_ms'] == pytest.approx(301.0)


def test_a_window_with_an_end_judges_the_commands_and_the_statuses_up_to_it():
    t = np.concatenate([np.arange(2500), np.arange(2800, 3000)]) * 1e-3   # a gap at 2.5 s
    q = np.tile(HOME, (len(t), 1))
    series = {'/slave/joint_command': {'t': t, 'stamp': t - 5e-4, 'q': q, 'names': NAMES},
              '/slave/joint_states': {'t': t + 1e-4, 'q': q, 'names': NAMES},
              '_counts': {},
              '_status_history': {'bilateral_controller': [(1.0, {'run_period_ms_max': '1.2'}),
                                                           (2.9, {'run_period_ms_max': '301'})]}}
    m = compute_metrics(series, since=0.5, until=2.4)
    assert m['loop_period_max_ms'] == pytest.approx(1.0, abs=1e-6)
    assert m['controller_period_max_ms'] == 1.2          # the status before the end
    assert compute_metrics(series, since=0.5)['controller_period_max_ms'] == 301.0


def test_an_exchange_of_500_hz_is_judged_against_95_percent_of_its_rate():
    series = _series()
    status = {'run_rate_hz': '480.0', 'run_cycles': '28800', 'run_periods_over_5ms': '2',
              'run_latency_ms_p50': '0.5', 'run_latency_ms_p99': '1.2', 'rate_set_hz': '500.0'}
    series['_status_history'] = {'bilateral_controller': [(1.5, status)]}
    m = compute_metrics(series)
    assert m['targets']['controller_rate_hz_min'] == {'value': 480.0, 'bound': 475.0, 'ok': True}
    assert m['targets']['controller_periods_over_5ms_per_minute']['value'] == pytest.approx(2.0)
    series['_status_history']['bilateral_controller'][0][1]['run_rate_hz'] = '470.0'
    assert compute_metrics(series)['targets']['controller_rate_hz_min']['ok'] is False
