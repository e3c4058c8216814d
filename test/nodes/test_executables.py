"""Every executable of DESIGN.md section 2 is a real node that starts and stops cleanly."""
from __future__ import annotations

import os
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import Collector, wait_until

from robo_teleop.ros.qos import RELIABLE_QOS
from robo_teleop.ros.realtime import scheduling_of

EXECUTABLES = ('master_device', 'slave_sim', 'kinematics', 'trajectory_generator',
               'bilateral_controller', 'recorder')


def _wait_for_status_from(collector: Collector, node_name: str, timeout: float) -> None:
    def seen():
        return any(s.name == f'/{node_name}' for m in collector.messages for s in m.status)
    assert wait_until(seen, timeout), f'no /teleop/status from /{node_name} in {timeout} s'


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


def test_sigterm_also_stops_cleanly(ros_context, spin, node_process):
    probe = Node('probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process('kinematics')
    _wait_for_status_from(status, 'kinematics', timeout=20.0)
    proc.stop_cleanly(signal.SIGTERM)


def test_out_of_range_parameter_refuses_to_start(node_process):
    proc = node_process('bilateral_controller', '--ros-args', '-p', 'rate_hz:=1e6')
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start' in proc.output and 'rate_hz' in proc.output
    assert 'Traceback' not in proc.output


def test_unknown_choice_refuses_to_start(node_process):
    proc = node_process('bilateral_controller', '--ros-args', '-p', 'mode:=warp')
    assert proc.proc.wait(timeout=20) == 1
    assert "mode must be one of ['position', 'rate', 'trajectory', 'hold']" in proc.output


def test_realtime_priority_schedules_the_process_and_is_fixed_while_it_runs(
        ros_context, spin, node_process):
    probe = Node('probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process('kinematics', '--ros-args', '-p', 'realtime_priority:=40')
    _wait_for_status_from(status, 'kinematics', timeout=20.0)
    values = next({kv.key: kv.value for kv in s.values} for m in status.messages
                  for s in m.status if s.name == '/kinematics')
    threads = [int(t) for t in os.listdir(f'/proc/{proc.proc.pid}/task')]
    policies = {scheduling_of(tid) for tid in threads}
    if values['scheduling'] == 'SCHED_FIFO 40':
        assert policies == {'SCHED_FIFO 40'}, 'every thread, the middleware threads too'
    else:   # a machine that refuses SCHED_FIFO: the node says so and runs on
        assert values['scheduling'] == 'normal' and policies == {'normal'}
        assert 'refused' in proc.output
    client = probe.create_client(SetParameters, '/kinematics/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter('realtime_priority', value=0).to_parameter_msg()]))
    assert wait_until(future.done, 10.0)
    assert not future.result().results[0].successful     # read-only once running
    proc.stop_cleanly(signal.SIGINT)


def test_an_out_of_range_realtime_priority_refuses_to_start(node_process):
    proc = node_process('kinematics', '--ros-args', '-p', 'realtime_priority:=99')
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start' in proc.output and 'realtime_priority' in proc.output
