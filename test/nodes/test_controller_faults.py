"""bilateral_controller's faults over real DDS (docs/design.md, "Bad input and faults").

slave_sim and bilateral_controller run as their own processes; this test is the
operator (test_bilateral_controller.Operator: /master/pose at 1 kHz). A slave
that jumps (a ``/slave_sim/reset``, a slave_sim killed and started again) is
re-aligned to, not slammed back to the old command: the arm's measured joint
speeds stay within the velocity limits and its efforts under half the effort
limits. A trajectory while position mode is engaged is refused and counted, and
crossed or unsafe parameter sets are refused with the node alive.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.node import Node
from ros_harness import wait_until
from std_srvs.srv import Trigger
from test_bilateral_controller import (
    CONTROLLER,
    NAMES,
    NORMAL_SCHEDULER,
    SLAVE,
    Operator,
    _set_mode,
)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from robo_teleop.config.robot import load_chain, load_home_q
from robo_teleop.ros.conversions import joint_state_to_arrays

CHAIN = load_chain('puma560')
HOME = load_home_q('puma560')
# Away from home on every joint (0.5 rad on the base): what a reset jumps back from.
AWAY = HOME + np.array([0.5, 0.15, -0.15, 0.4, 0.3, 0.4])
EFFORT_SHARE = 0.5          # of the effort limits, the most a re-aligned arm may take


@pytest.fixture
def rig(ros_context, spin, node_process):
    """slave_sim + bilateral_controller (normal scheduler), the Operator, and a way to
    start slave_sim again."""
    node = Node('operator', context=ros_context)
    op = Operator(node)
    spin(node)

    def start_slave():
        return node_process(*SLAVE, *NORMAL_SCHEDULER, '-p', 'scene:=scenes/empty.yaml')
    op.start_slave = start_slave
    op.slave_process = start_slave()
    op.controller_process = node_process(*CONTROLLER, *NORMAL_SCHEDULER,
                                         '-p', 'master_timeout_s:=0.2',
                                         '-p', 'scene:=scenes/default.yaml')
    assert wait_until(lambda: len(op.joints) >= 50 and len(op.commands) >= 200, 30.0), \
        (len(op.joints), len(op.commands), op.slave_process.output[-2000:],
         op.controller_process.output[-2000:])
    time.sleep(0.5)
    return op


def _call(node: Node, service: str, timeout: float = 10.0) -> Trigger.Response:
    client = node.create_client(Trigger, service)
    try:
        assert client.wait_for_service(timeout_sec=timeout), service
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done, timeout), f'{service}: no answer'
        return future.result()
    finally:
        node.destroy_client(client)


def _set(node: Node, *, atomic: bool = False, **values) -> list:
    """Set the controller's parameters (one by one, or all together with ``atomic``);
    the results (one for an atomic set)."""
    kind = SetParametersAtomically if atomic else SetParameters
    service = 'set_parameters_atomically' if atomic else 'set_parameters'
    client = node.create_client(kind, f'/bilateral_controller/{service}')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        params = []
        for name, value in values.items():
            v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
            params.append(ParameterMsg(name=name, value=v))
        future = client.call_async(kind.Request(parameters=params))
        assert wait_until(future.done, 10.0)
        result = future.result()
        return [result.result] if atomic else list(result.results)
    finally:
        node.destroy_client(client)


def _go_away_then_follow_the_hand(op: Operator) -> None:
    """A trajectory takes the arm to AWAY; then position mode engages there."""
    _set_mode(op.node, 'trajectory')
    traj = JointTrajectory(joint_names=NAMES)
    traj.points = [JointTrajectoryPoint(positions=AWAY.tolist())]
    traj.points[0].time_from_start.sec = 3
    _publish(op, traj)
    assert wait_until(lambda: _measured_q(op) is not None
                      and np.abs(_measured_q(op) - AWAY).max() < 0.01, 15.0), \
        (_measured_q(op), op.controller_status())
    _set_mode(op.node, 'position')
    assert wait_until(lambda: (s := op.controller_status()).get('engaged') == 'True'
                      and s.get('hold_reason') == 'none', 10.0), op.controller_status()


def _publish(op: Operator, traj: JointTrajectory) -> None:
    assert wait_until(lambda: op.traj_pub.get_subscription_count() > 0, 10.0)
    op.traj_pub.publish(traj)


def _measured_q(op: Operator):
    if not op.joints.messages:
        return None
    return np.array(joint_state_to_arrays(op.joints.messages[-1], NAMES)[0])


def _states_since(op: Operator, since: float):
    """(q, qd, effort) (K, 6) of the joint states received since ``since``."""
    rows = [joint_state_to_arrays(m, NAMES, require=('position', 'velocity', 'effort'))
            for t, m in zip(list(op.joints.times), list(op.joints.messages)) if t >= since]
    return tuple(np.array([r[i] for r in rows]) for i in range(3))


def _assert_no_slam(op: Operator, since: float, what: str) -> None:
    q, qd, effort = _states_since(op, since)
    assert len(q) > 100, f'{what}: {len(q)} joint states'
    speed = np.abs(qd).max(axis=0) / CHAIN.velocity_limit
    share = np.abs(effort).max(axis=0) / CHAIN.effort_limit
    assert np.all(speed <= 1.0), f'{what}: joint speeds {np.round(speed, 2)} of the limits'
    assert np.all(share < EFFORT_SHARE), \
        f'{what}: efforts {np.round(share, 2)} of the limits; {op.controller_status()}'


def _the_hand_moves_the_tool_again(op: Operator) -> None:
    # Re-engaged where the arm is: 1 cm of hand moves the tool 2 cm (mu = 2), from there.
    assert wait_until(lambda: (s := op.controller_status()).get('engaged') == 'True'
                      and s.get('hold_reason') == 'none', 10.0), op.controller_status()
    before = CHAIN.fk(_measured_q(op))[:3, 3]
    op.follow(lambda t: (np.array([0.0, 0.01 * min(t / 0.5, 1.0), 0.0]), np.eye(3)))
    assert wait_until(lambda: np.linalg.norm(CHAIN.fk(_measured_q(op))[:3, 3] - before
                                             - [0.0, 0.02, 0.0]) < 2e-3, 10.0), \
        (CHAIN.fk(_measured_q(op))[:3, 3] - before, op.controller_status())


def _hold_reasons(op: Operator) -> set[str]:
    return {kv.value for m in list(op.status.messages) for s in m.status
            if s.name == '/bilateral_controller' for kv in s.values if kv.key == 'hold_reason'}


def test_a_reset_of_slave_sim_mid_session_is_re_aligned_to_without_a_slam(rig):
    op = rig
    _go_away_then_follow_the_hand(op)
    assert op.controller_status()['realignments'] == '0'
    reset_at = time.monotonic()
    assert _call(op.node, '/slave_sim/reset').success        # home: 0.5 rad away
    assert wait_until(lambda: int(op.controller_status().get('realignments', 0)) >= 1, 5.0), \
        op.controller_status()
    status = op.controller_status()
    assert 'slave jumped' in status['last_realign'] and 're-aligning' in status['last_realign']
    assert any('slave jumped' in r for r in _hold_reasons(op)), _hold_reasons(op)
    # The arm stays home: the command was taken from it, not sent back to AWAY.
    time.sleep(1.0)
    np.testing.assert_allclose(_measured_q(op), HOME, atol=0.02)
    _assert_no_slam(op, reset_at, 'after /slave_sim/reset')
    _the_hand_moves_the_tool_again(op)
    assert op.controller_status()['mode'] == 'position'


def test_a_slave_sim_restart_mid_session_is_re_aligned_to_without_a_slam(rig):
    op = rig
    _go_away_then_follow_the_hand(op)
    op.slave_process.stop_cleanly()
    # The joint states stop: the controller holds and sends no command.
    assert wait_until(lambda: op.controller_status().get('slave_lost') == 'True', 5.0), \
        op.controller_status()
    assert 'slave joint states stale' in op.controller_status()['hold_reason']
    op.commands.clear()
    time.sleep(0.3)
    assert len(op.commands) == 0, f'{len(op.commands)} commands sent to a lost slave'
    restarted_at = time.monotonic()
    op.slave_process = op.start_slave()                       # it starts at home
    assert wait_until(lambda: int(op.controller_status().get('realignments', 0)) >= 1, 30.0), \
        op.controller_status()
    assert 're-aligning' in op.controller_status()['last_realign']
    time.sleep(1.0)
    np.testing.assert_allclose(_measured_q(op), HOME, atol=0.02)
    _assert_no_slam(op, restarted_at, 'after a restart')
    _the_hand_moves_the_tool_again(op)


def test_a_trajectory_while_position_mode_is_engaged_is_refused_and_counted(rig):
    op = rig
    assert wait_until(lambda: op.controller_status().get('engaged') == 'True', 10.0)
    traj = JointTrajectory(joint_names=NAMES)
    traj.points = [JointTrajectoryPoint(positions=AWAY.tolist())]
    traj.points[0].time_from_start.sec = 2
    _publish(op, traj)
    assert wait_until(lambda: int(op.controller_status().get(
        'rejected.trajectory/joint_trajectory', 0)) >= 1, 5.0), op.controller_status()
    status = op.controller_status()
    assert 'engaged in position mode' in status['last_rejection']
    assert status['mode'] == 'position' and status['hold_reason'] == 'none'
    # A trajectory with a point outside the joint limits (not the end) is refused too.
    _set_mode(op.node, 'trajectory')
    bad = JointTrajectory(joint_names=NAMES)
    outside = HOME.copy()
    outside[2] = CHAIN.upper[2] + 0.2
    bad.points = [JointTrajectoryPoint(positions=p.tolist()) for p in (AWAY, outside, HOME)]
    for k, pt in enumerate(bad.points):
        pt.time_from_start.sec = k + 1
    _publish(op, bad)
    assert wait_until(lambda: int(op.controller_status().get(
        'rejected.trajectory/joint_trajectory', 0)) >= 2, 5.0), op.controller_status()
    assert 'point 1' in op.controller_status()['last_rejection']
    # So is one whose points are all inside the limits but one meets the controller's scene
    # (the default one, its wall at x = 0.55 m; slave_sim's here is empty, so only the
    # controller's check stands between the arm and the wall).
    through_wall = HOME + np.array([0.0, 0.0, -0.8, 0.0, 0.0, 0.0])
    assert CHAIN.within_limits(through_wall)
    bad.points = [JointTrajectoryPoint(positions=p.tolist()) for p in (AWAY, through_wall)]
    for k, pt in enumerate(bad.points):
        pt.time_from_start.sec = k + 1
    _publish(op, bad)
    assert wait_until(lambda: int(op.controller_status().get(
        'rejected.trajectory/joint_trajectory', 0)) >= 3, 5.0), op.controller_status()
    assert 'point 1 of 2 meets the scene' in op.controller_status()['last_rejection']
    time.sleep(0.5)
    np.testing.assert_allclose(_measured_q(op), HOME, atol=0.02)     # nothing ran


def test_estop_asks_the_drive_and_a_trajectory_does_not_resume_after_reset(rig):
    op = rig
    _set_mode(op.node, 'trajectory')
    traj = JointTrajectory(joint_names=NAMES)
    traj.points = [JointTrajectoryPoint(positions=AWAY.tolist())]
    traj.points[0].time_from_start.sec = 4
    _publish(op, traj)
    assert wait_until(lambda: np.abs(_measured_q(op) - HOME).max() > 0.05, 10.0)
    estop = _call(op.node, '/bilateral_controller/estop')
    assert estop.success and '/slave_sim/estop' in estop.message, estop.message
    time.sleep(0.5)
    stopped = _measured_q(op)
    reset = _call(op.node, '/bilateral_controller/reset')
    assert reset.success
    if 'called' in estop.message:       # a slave_sim with a drive e-stop
        assert '/slave_sim/release' in reset.message, reset.message
        assert wait_until(lambda: op.controller_status().get('drive_estop') == 'latched', 5.0)
        # Released, the drive follows the controller again: which does not resume.
        assert _call(op.node, '/slave_sim/release').success
    else:
        assert 'not available' in estop.message
    time.sleep(1.5)
    # The trajectory was dropped: the arm stays where the stop left it.
    np.testing.assert_allclose(_measured_q(op), stopped, atol=0.02)
    assert op.controller_status()['hold_reason'] == 'no trajectory'


def test_crossed_and_unsafe_parameter_sets_are_refused_and_the_node_lives_on(rig):
    op = rig
    for values, reason in [
            ({'condition_slow': 40.0}, 'condition_slow 40.0 must be below condition_stop 30.0'),
            ({'condition_stop': 10.0}, 'must be below condition_stop 10.0'),
            # out of the declared range (rclpy's descriptor says so first)
            ({'following_error_limit': 0.5}, 'following_error_limit out of range'),
            ({'master_timeout_s': 1.0}, 'master_timeout_s out of range'),
            ({'kp_force': 2000.0}, 'kp_force out of range'),
            ({'kd_force': 50.0}, 'kd_force out of range')]:
        results = _set(op.node, **values)
        assert not results[0].successful and reason in results[0].reason, \
            (values, results[0].reason)
    # Both of a pair in one set are judged together: slow 40 alone is refused (stop is 30),
    # with stop 60 in the same set it is taken.
    results = _set(op.node, atomic=True, condition_slow=40.0, condition_stop=60.0)
    assert results[0].successful, results[0].reason
    results = _set(op.node, atomic=True, condition_slow=70.0, condition_stop=65.0)
    assert not results[0].successful and 'must be below' in results[0].reason
    time.sleep(0.5)
    assert op.controller_process.alive(), op.controller_process.output
    status = op.controller_status()
    assert int(status['rejected.parameter']) >= 3          # the crossed pairs
    assert wait_until(lambda: op.controller_status().get('hold_reason') == 'none', 3.0)
    assert wait_until(lambda: len(op.commands) > 0, 2.0)
    n = len(op.commands)
    assert wait_until(lambda: len(op.commands) > n + 100, 5.0)      # cycling still

