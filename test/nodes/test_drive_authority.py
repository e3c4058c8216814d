"""slave_sim's own authority over the arm, black box: slave_sim in its own process, the
commanders and observers here, over real DDS (docs/design.md, "Bad input and faults").

One commander, fresh stamps, speed limits on the drive, a latched e-stop that only a
release clears (then only an aligned command moves the arm), and gains the physics
step would not keep stable refused.
"""
from __future__ import annotations

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from ros_harness import DEEP_SENSOR_QOS, Collector, status_of, wait_until
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robo_teleop.config.robot import load_chain
from robo_teleop.ros.conversions import make_joint_state, stamp_to_sec
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

CHAIN = load_chain('puma560')
NAMES = list(CHAIN.joint_names)
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
OWNER = 'commander'
MAX_TOOL_SPEED = 0.25          # m/s, slave_sim's default
STILL = 2e-3                   # rad: "nothing moves" (the servo's friction dead band is 4e-4)


class Commander:
    """A node that streams stamped commands to /slave/joint_command at 200 Hz from a
    thread of its own (stamped ``age_s`` in the past; negative: in the future)."""

    def __init__(self, context, name: str = OWNER) -> None:
        self.node = Node(name, context=context)
        self.pub = self.node.create_publisher(JointState, '/slave/joint_command', SENSOR_QOS)
        self.target = HOME.copy()
        self.age_s = 0.0
        self.sending = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.005):
            if self.sending:
                msg = make_joint_state(NAMES, self.target)
                stamp = self.node.get_clock().now().nanoseconds - round(self.age_s * 1e9)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
                self.pub.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


class Observer:
    """The slave's joint states, status and services, seen from outside."""

    def __init__(self, context) -> None:
        self.node = Node('observer', context=context)
        self.states = Collector(self.node, JointState, '/slave/joint_states', DEEP_SENSOR_QOS)
        self.status = Collector(self.node, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
        self.clients = {name: self.node.create_client(Trigger, f'/slave_sim/{name}')
                        for name in ('estop', 'release')}
        self.set_client = self.node.create_client(SetParameters, '/slave_sim/set_parameters')
        self.get_client = self.node.create_client(GetParameters, '/slave_sim/get_parameters')

    def q(self) -> np.ndarray:
        return np.array(self.states.wait_for(1, 10.0)[-1].position)

    def slave(self, after: float | None = None) -> dict[str, str]:
        """The newest /slave_sim status values (received after monotonic ``after``)."""
        def newest():
            for msg, t in zip(reversed(self.status.messages), reversed(self.status.times)):
                if after is not None and t < after:
                    return None
                for s in msg.status:
                    if s.name == '/slave_sim':
                        return {kv.key: kv.value for kv in s.values} | {'_message': s.message}
            return None
        assert wait_until(lambda: newest() is not None, 5.0), 'no /slave_sim status'
        return newest()

    def wait_status(self, predicate, timeout: float = 5.0) -> dict[str, str]:
        ok = wait_until(lambda: predicate(status_of(self.status, 'slave_sim')), timeout)
        values = status_of(self.status, 'slave_sim')
        assert ok, values
        return values

    def call(self, name: str) -> Trigger.Response:
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done, 5.0)
        return future.result()

    def moves(self, seconds: float) -> float:
        """The largest joint excursion over the next ``seconds``."""
        self.states.clear()
        time.sleep(seconds)
        q = np.array([m.position for m in list(self.states.messages)])
        assert len(q) > 10
        return float(np.abs(q - q[0]).max())

    def reaches(self, target, timeout: float, tol: float = 5e-3) -> bool:
        return wait_until(lambda: np.abs(self.q() - target).max() < tol, timeout)


def start(ros_context, spin, node_process, *args: str):
    """slave_sim in its own process (command_owner: the test's commander), the
    commander streaming home and an observer, with the arm settled at home."""
    commander, observer = Commander(ros_context), Observer(ros_context)
    spin(observer.node)
    proc = node_process('slave_sim', '--ros-args', '-p', f'command_owner:={OWNER}',
                        '-p', 'scene:=scenes/empty.yaml', *args)
    try:
        observer.states.wait_for(200, 30.0)
    except AssertionError:
        print(proc.output)
        raise
    values = observer.wait_status(lambda v: v.get('hold_reason') == 'none', 10.0)
    assert int(values['commands']) > 0
    assert observer.reaches(HOME, 5.0, 2e-3)
    return proc, commander, observer


def test_a_second_commander_holds_the_arm_until_it_leaves_and_a_command_aligns(
        ros_context, spin, node_process):
    proc, commander, observer = start(ros_context, spin, node_process)
    try:
        a = HOME + np.array([0.05, 0, 0, 0, 0, 0])
        commander.target = a
        assert observer.reaches(a, 5.0)
        intruder = Node('intruder', context=ros_context)
        pub = intruder.create_publisher(JointState, '/slave/joint_command', SENSOR_QOS)
        values = observer.wait_status(
            lambda v: 'second commander /intruder on slave/joint_command'
            in v.get('hold_reason', ''))
        assert values['holding'] == 'True'
        # Neither the owner's new target nor the intruder's moves the arm.
        commander.target = HOME + np.array([0.15, 0, 0, 0, 0, 0])
        msg = make_joint_state(NAMES, HOME + np.array([-0.2, 0, 0, 0, 0, 0]))
        for _ in range(100):
            msg.header.stamp = intruder.get_clock().now().to_msg()
            pub.publish(msg)
            time.sleep(0.005)
        assert observer.moves(0.5) < STILL
        np.testing.assert_allclose(observer.q(), a, atol=5e-3)
        intruder.destroy_node()
        # It left: the drive waits for a command within resume_window of the joints.
        values = observer.wait_status(lambda v: 'waiting for a command within resume_window'
                                      in v.get('hold_reason', ''))
        assert values['resume_pending'] == 'True'
        assert observer.moves(0.5) < STILL
        commander.target = observer.q()                  # the controller re-aligns
        observer.wait_status(lambda v: v.get('hold_reason') == 'none')
        b = HOME + np.array([0.1, 0, 0, 0, 0, 0])
        commander.target = b
        assert observer.reaches(b, 5.0)
    finally:
        commander.close()


def test_old_and_future_stamps_are_refused_counted_and_not_followed(
        ros_context, spin, node_process):
    proc, commander, observer = start(ros_context, spin, node_process)
    try:
        far = HOME + np.array([0.0, 0.1, 0, 0, 0, 0])
        before = int(observer.slave().get('rejected.joint_command', 0))
        for age, words in ((0.2, 'ms old, over command_max_age_s 50 ms'),
                           (-0.05, 'ms in the future')):
            commander.age_s, commander.target = age, far
            values = observer.wait_status(lambda v, w=words: w in v.get('last_rejection', ''))
            assert int(values['rejected.joint_command']) > before
            before = int(values['rejected.joint_command'])
            assert observer.moves(0.4) < STILL                # nothing it follows
            values = observer.slave(after=time.monotonic())
            assert int(values['rejected.joint_command']) >= before + 40   # 200 Hz, all refused
            assert values['holding'] == 'True'               # stale: none admitted
            np.testing.assert_allclose(observer.q(), HOME, atol=5e-3)
        commander.age_s = 0.0                                 # fresh again: it follows
        assert observer.reaches(far, 5.0)
    finally:
        commander.close()


def test_a_command_1_rad_away_is_approached_within_the_speed_limits(
        ros_context, spin, node_process):
    proc, commander, observer = start(ros_context, spin, node_process)
    try:
        target = HOME + np.array([1.0, 0.3, -0.3, 0.5, 0.3, 0.5])
        observer.states.clear()
        commander.target = target
        assert observer.reaches(target, 20.0), observer.q() - target
        msgs = list(observer.states.messages)
        t = np.array([stamp_to_sec(m.header.stamp) for m in msgs])
        q = np.array([m.position for m in msgs])
        qd = np.array([m.velocity for m in msgs])
        # Measured joint speeds within the velocity limits (the servo's lag adds a little).
        assert np.all(np.abs(qd).max(axis=0) <= 1.05 * CHAIN.velocity_limit), \
            np.abs(qd).max(axis=0) / CHAIN.velocity_limit
        # The tool's speed, from FK of the published joints over 20 ms windows.
        p = np.array([CHAIN.fk_fast(qi)[:3, 3] for qi in q])
        k = 20
        speed = np.linalg.norm(p[k:] - p[:-k], axis=1) / (t[k:] - t[:-k])
        assert speed.max() <= MAX_TOOL_SPEED * 1.05 + 0.005, speed.max()
        # Approached, not jumped to: the move took about what the tool speed allows.
        travel = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        assert t[-1] - t[0] >= 0.9 * travel / MAX_TOOL_SPEED
        assert speed.max() > 0.5 * MAX_TOOL_SPEED                # and it did move at speed
        status = observer.slave()
        assert int(status.get('rejected.joint_command', 0)) == 0
    finally:
        commander.close()


def test_estop_survives_commands_and_release_needs_an_aligned_command(
        ros_context, spin, node_process):
    proc, commander, observer = start(ros_context, spin, node_process)
    try:
        commander.target = HOME + np.array([0.6, 0, 0, 0, 0, 0])
        time.sleep(0.4)                                         # under way
        assert np.abs(observer.q() - HOME).max() > 0.05
        response = observer.call('estop')
        assert response.success and 'release' in response.message
        values = observer.wait_status(lambda v: v.get('estop') == 'True')
        assert values['_message'].startswith('e-stop')
        time.sleep(0.4)                                         # the controlled stop
        assert observer.moves(0.5) < STILL                       # held, commands or not
        stopped = observer.q()
        # The controller goes away and comes back: the e-stop is the drive's, it stays.
        commander.sending = False
        time.sleep(0.3)
        commander.sending = True
        assert observer.moves(0.4) < STILL
        assert observer.slave(after=time.monotonic())['estop'] == 'True'
        response = observer.call('release')
        assert response.success and 'resume_window' in response.message
        values = observer.wait_status(lambda v: v.get('estop') == 'False')
        assert 'waiting for a command within resume_window' in values['hold_reason']
        assert observer.moves(0.5) < STILL                       # the far command: no
        np.testing.assert_allclose(observer.q(), stopped, atol=STILL)
        commander.target = observer.q()                          # aligned: followed
        observer.wait_status(lambda v: v.get('hold_reason') == 'none')
        b = commander.target + np.array([0.0, 0.05, 0, 0, 0, 0])
        commander.target = b
        assert observer.reaches(b, 5.0)
        assert observer.call('release').message == 'no e-stop was latched'
    finally:
        commander.close()


def _array_param(name: str, values) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(values)))


def test_an_unsafe_gain_set_is_refused_and_the_node_lives_on(ros_context, spin, node_process):
    proc, commander, observer = start(ros_context, spin, node_process)
    try:
        assert observer.set_client.wait_for_service(timeout_sec=10.0)
        unsafe = [100.0, 100.0, 20.0, 0.4, 0.2, 1.0]              # kd of joint 6: 50x
        future = observer.set_client.call_async(
            SetParameters.Request(parameters=[_array_param('kd', unsafe)]))
        assert wait_until(future.done, 5.0)
        result = future.result().results[0]
        assert not result.successful
        assert 'unstable gains refused: kd of joint 6' in result.reason
        future = observer.get_client.call_async(GetParameters.Request(names=['kd']))
        assert wait_until(future.done, 5.0)
        kd = list(future.result().values[0].double_array_value)
        np.testing.assert_allclose(kd, [100.0, 100.0, 20.0, 0.4, 0.2, 0.02])
        # Alive, at rate, and the arm as still as before.
        assert proc.alive()
        assert observer.moves(0.5) < STILL
        values = observer.slave(after=time.monotonic())
        assert int(values['rejected.parameter']) == 1
        assert 'kd of joint 6' in values['last_rejection']
        # A stable set is taken.
        future = observer.set_client.call_async(SetParameters.Request(
            parameters=[_array_param('kd', [100.0, 100.0, 20.0, 0.4, 0.2, 0.03])]))
        assert wait_until(future.done, 5.0) and future.result().results[0].successful
        assert observer.moves(0.3) < STILL
    finally:
        commander.close()
