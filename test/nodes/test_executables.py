"""Every executable of docs/design.md, "Interfaces" is a real node that starts and stops cleanly."""
from __future__ import annotations

import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from ros_harness import Collector, has_status_from, wait_until

from robo_teleop.ros.qos import RELIABLE_QOS

EXECUTABLES = ('master_device', 'slave_sim', 'kinematics', 'trajectory_generator',
               'bilateral_controller', 'recorder', 'link')


def _wait_for_status_from(collector: Collector, node_name: str, timeout: float) -> None:
    assert wait_until(lambda: has_status_from(collector, node_name), timeout), \
        f'no /teleop/status from /{node_name} in {timeout} s'


@pytest.mark.parametrize('executable', EXECUTABLES)
def test_executable_starts_reports_status_and_stops_on_sigint(
        executable, ros_context, spin, node_process):
    probe = Node('probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process(executable)
    _wait_for_status_from(status, executable, timeout=20.0)
    # the graph's node list can trail the first messages by a discovery round
    assert wait_until(lambda: executable in probe.get_node_names(), 10.0)
    proc.stop_cleanly(signal.SIGINT)


def _running_kinematics(ros_context, spin, node_process):
    """The kinematics executable, once its status arrives, and that status's collector."""
    probe = Node('probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process('kinematics')
    _wait_for_status_from(status, 'kinematics', timeout=20.0)
    return proc, status


def test_sigterm_also_stops_cleanly(ros_context, spin, node_process):
    proc, _ = _running_kinematics(ros_context, spin, node_process)
    proc.stop_cleanly(signal.SIGTERM)


def test_sigusr1_prints_every_threads_stack_and_the_node_goes_on(ros_context, spin, node_process):
    proc, status = _running_kinematics(ros_context, spin, node_process)
    proc.proc.send_signal(signal.SIGUSR1)
    assert wait_until(lambda: 'Current thread' in proc.output, 5.0), proc.output
    assert 'robo_teleop/ros/runner.py' in proc.output
    status.clear()
    _wait_for_status_from(status, 'kinematics', timeout=5.0)   # still running
    proc.stop_cleanly(signal.SIGINT)


@pytest.mark.parametrize('name, value', [('rate_hz', '1e6'),
                                         ('following_error_limit', '0.0')])
def test_out_of_range_parameter_refuses_to_start(node_process, name, value):
    proc = node_process('bilateral_controller', '--ros-args', '-p', f'{name}:={value}')
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start' in proc.output and name in proc.output
    assert 'Traceback' not in proc.output


def test_unknown_choice_refuses_to_start(node_process):
    proc = node_process('bilateral_controller', '--ros-args', '-p', 'mode:=warp')
    assert proc.proc.wait(timeout=20) == 1
    assert "mode must be one of ['position', 'rate', 'trajectory', 'hold']" in proc.output


@pytest.mark.parametrize('node', ['bilateral_controller', 'kinematics', 'slave_sim'])
def test_a_params_file_key_no_node_declares_refuses_to_start(node_process, tmp_path, node):
    # rclpy would ignore it, and the misspelt setting would silently be the default.
    params = tmp_path / 'typo.yaml'
    params.write_text(f'{node}:\n  ros__parameters:\n    velocity_scael: 0.3\n')
    proc = node_process(node, '--ros-args', '--params-file', str(params))
    assert proc.proc.wait(timeout=30) == 1
    lines = [line for line in proc.output.splitlines() if 'cannot start' in line]
    assert len(lines) == 1 and 'unknown parameter(s) velocity_scael' in lines[0], proc.output
    assert 'Traceback' not in proc.output
