"""slave_sim over real DDS with real PyBullet: rate, servo dynamics, gravity, contact, faults."""
from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import DEEP_SENSOR_QOS, Collector, wait_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain
from robo_teleop.config.scene import load_scene
from robo_teleop.core.kinematics.ik import ik_closest
from robo_teleop.nodes.slave_sim import SlaveSim
from robo_teleop.ros.conversions import (
    make_joint_state,
    stamp_to_sec,
)
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from robo_teleop.sim.arm_sim import ArmSim

CHAIN = load_chain('puma560')
NAMES = list(CHAIN.joint_names)
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
RATE_HZ = 1000.0
#: PyBullet's link poses are single precision (docs/design.md, "The robots").
FLOAT32_POS, FLOAT32_ROT = 2e-6, 2e-6


class Probe:
    """The rest of the graph, as seen by the slave: commands out, state and status in."""

    def __init__(self, ros_context) -> None:
        self.node = Node('probe', context=ros_context)
        self.command_pub = self.node.create_publisher(JointState, '/slave/joint_command',
                                                      SENSOR_QOS)
        self.states = Collector(self.node, JointState, '/slave/joint_states', SENSOR_QOS)
        self.wrenches = Collector(self.node, WrenchStamped, '/slave/wrench', SENSOR_QOS)
        self.status = Collector(self.node, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
        self.reset_client = self.node.create_client(Trigger, '/slave_sim/reset')

    def command(self, position, velocity=None, effort=None, *, names=NAMES, repeat=3) -> None:
        for _ in range(repeat):   # best effort: send a few, each stamped now (fresh)
            self.command_pub.publish(self.stamped(
                make_joint_state(names, position, velocity, effort)))
            time.sleep(0.002)

    def stamped(self, msg: JointState, age_s: float = 0.0) -> JointState:
        stamp = self.node.get_clock().now().nanoseconds - round(age_s * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        return msg

    def command_aged(self, age_s: float, count: int) -> None:
        """``count`` home commands, each stamped ``age_s`` before it is sent."""
        for _ in range(count):
            self.publish(self.stamped(make_joint_state(NAMES, HOME), age_s), repeat=1)

    def publish(self, msg: JointState, repeat=3) -> None:
        for _ in range(repeat):
            self.command_pub.publish(msg)
            time.sleep(0.002)

    def q(self) -> np.ndarray:
        return np.array(self.states.wait_for(1, 10.0)[-1].position)

    def settle(self, seconds: float) -> np.ndarray:
        time.sleep(seconds)
        return self.q()

    def slave_status(self, after: float = 0.0) -> tuple[dict, str]:
        """The newest /teleop/status of /slave_sim stamped after monotonic time ``after``."""
        def newest():
            for msg, t in zip(reversed(self.status.messages), reversed(self.status.times)):
                if t < after:
                    return None
                for s in msg.status:
                    if s.name == '/slave_sim':
                        return {kv.key: kv.value for kv in s.values}, s.message
            return None
        assert wait_until(lambda: newest() is not None, 5.0), 'no /slave_sim status'
        return newest()


@pytest.fixture
def slave(ros_context, spin):
    """Start an in-process slave_sim with parameter overrides, and a probe node."""
    def start(**overrides):
        overrides = {'command_owner': 'probe', **overrides}   # the probe commands
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        node = SlaveSim(context=ros_context, parameter_overrides=params)
        probe = Probe(ros_context)
        spin(node, probe.node)
        assert wait_until(lambda: probe.command_pub.get_subscription_count() == 1, 10.0)
        probe.states.wait_for(10, 10.0)
        return node, probe
    return start


# -- rate ---------------------------------------------------------------------------

def test_joint_states_arrive_at_95_percent_of_the_rate_over_5_s(ros_context, spin,
                                                                node_process):
    probe = Probe(ros_context)
    # Best effort like the publisher, but a deep reader queue: a scheduling hiccup of
    # this test process must not count as a message the node did not send.
    states = Collector(probe.node, JointState, '/slave/joint_states', DEEP_SENSOR_QOS)
    spin(probe.node)
    proc = node_process('slave_sim')
    states.wait_for(200, 20.0)     # started and running
    states.clear()
    time.sleep(5.0)
    msgs = list(states.messages)
    n = len(msgs)
    values, _ = probe.slave_status()
    proc.stop_cleanly()
    assert n >= 0.95 * 5.0 * RATE_HZ, (
        f'{n} joint_states in 5 s at {RATE_HZ} Hz; node: {values["dropped_steps"]} dropped '
        f'steps, longest tick {values["max_tick_ms"]} ms; load average {os.getloadavg()}')
    stamps = np.array([stamp_to_sec(m.header.stamp) for m in msgs])
    assert np.all(np.diff(stamps) > 0)
    assert msgs[-1].name == NAMES
    assert len(msgs[-1].position) == len(msgs[-1].velocity) == len(msgs[-1].effort) == 6


def test_state_divisor_publishes_every_nth_physics_step(ros_context, spin, node_process):
    # The exchange of a loop slower than the physics: the physics and the servo stay at
    # rate_hz, the joint states go out every 2nd step, stamped 2 steps apart; the
    # viewers' thinned copy every 5th, each one of those steps' joint state.
    probe = Probe(ros_context)
    states = Collector(probe.node, JointState, '/slave/joint_states', DEEP_SENSOR_QOS)
    thinned = Collector(probe.node, JointState, '/slave/joint_states_throttle',
                        DEEP_SENSOR_QOS)
    spin(probe.node)
    proc = node_process('slave_sim', '--ros-args', '-p', 'state_divisor:=2',
                        '-p', 'throttle_divisor:=5')
    states.wait_for(100, 20.0)
    thinned.wait_for(10, 20.0)
    v0, _ = probe.slave_status(after=time.monotonic())
    states.clear()
    thinned.clear()
    time.sleep(3.0)
    msgs, few = list(states.messages), list(thinned.messages)
    v1, _ = probe.slave_status(after=time.monotonic())
    proc.stop_cleanly()
    steps = int(v1['physics_steps']) - int(v0['physics_steps'])
    assert steps > 0.9 * 3.0 * RATE_HZ                        # the physics kept its rate
    assert len(msgs) == pytest.approx(steps / 2, rel=0.1)
    gaps = np.diff([stamp_to_sec(m.header.stamp) for m in msgs])
    assert np.median(gaps) == pytest.approx(2.0 / RATE_HZ, rel=0.01)
    assert len(few) == pytest.approx(steps / 5, rel=0.1)
    gaps = np.diff([stamp_to_sec(m.header.stamp) for m in few])
    assert np.median(gaps) == pytest.approx(5.0 / RATE_HZ, rel=0.01)
    # every 10th step is in both, the same message
    by_stamp = {stamp_to_sec(m.header.stamp): list(m.position) for m in msgs}
    shared = [m for m in few if stamp_to_sec(m.header.stamp) in by_stamp]
    assert len(shared) > 0.4 * len(few)
    assert all(list(m.position) == by_stamp[stamp_to_sec(m.header.stamp)] for m in shared)


# -- the servo: a real arm, not a puppet ---------------------------------------------------

def test_step_command_settles_in_the_time_the_gains_and_inertia_predict(slave):
    # The servo's dynamics: the drive's tool speed out of the way; its set-point still
    # ramps to the step at the joint velocity limits.
    node, probe = slave(command_timeout_s=10.0, max_tool_speed=10.0)
    step = np.array([0.1, 0.1, -0.1, 0.0, 0.0, 0.0])
    target = HOME + step
    M = node.sim.mass_matrix(HOME)
    kp, kd = np.array(node.param('kp')), np.array(node.param('kd'))
    ramp = np.max(np.abs(step) / CHAIN.velocity_limit)
    # Second-order joint i: 2 % settling time 4 / (zeta omega_n) = 8 M_ii / kd_i.
    t_settle = max(8.0 * M[i, i] / kd[i] for i in range(3))
    probe.states.clear()
    t_cmd = node.get_clock().now().nanoseconds * 1e-9
    probe.command(target)
    time.sleep(max(3.0 * t_settle + ramp, 0.6))
    msgs = list(probe.states.messages)
    t = np.array([stamp_to_sec(m.header.stamp) for m in msgs]) - t_cmd
    q = np.array([m.position for m in msgs])
    err = np.abs(q[:, :3] - target[:3]) / np.abs(step[:3])
    # Not teleported: 20 ms after the command every joint is still far from the target.
    early = t < 0.02
    assert early.any() and np.all(err[early] > 0.5)
    # Settled (2 % of the step plus the friction dead band fc / kp) by twice the
    # predicted time after the set-point's ramp, and stays settled.
    fc = np.array(node.param('friction'))[:3]
    tol = 0.02 + fc / kp[:3] / np.abs(step[:3])
    late = t > 2.0 * t_settle + ramp
    assert late.any()
    assert np.all(err[late] <= tol), (err[late].max(axis=0), tol, t_settle)
    np.testing.assert_allclose(q[-1, 3:], HOME[3:], atol=2e-3)


def test_gravity_compensation_holds_still_and_without_it_the_arm_sags(slave):
    node, probe = slave(command_timeout_s=10.0)
    probe.command(HOME)
    q0 = probe.settle(0.5)
    probe.states.clear()
    time.sleep(2.0)
    q = np.array([m.position for m in probe.states.messages])
    drift = np.abs(q - q0).max()
    assert drift < 1e-3, f'drift {drift:.2e} rad over 2 s with gravity compensation'
    # Switch it off at run time: the shoulder and elbow hang on the PD spring,
    # by about g(q) / kp, in the direction gravity pulls.
    g = node.sim.gravity_torques(HOME)
    result = node.set_parameters([Parameter('gravity_compensation', value=False)])[0]
    assert result.successful
    sag = probe.settle(1.0) - q0
    kp = np.array(node.param('kp'))
    assert abs(sag[1]) > 5e-3
    np.testing.assert_allclose(sag[1:3], -g[1:3] / kp[1:3], rtol=0.3, atol=1e-3)


def test_command_timeout_holds_where_the_arm_is(slave):
    node, probe = slave(command_timeout_s=0.1)
    target = HOME + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    probe.command(target, repeat=1)
    time.sleep(0.08)
    level_msg_seen = probe.slave_status(after=time.monotonic() + 0.3)[1]
    q = probe.settle(1.0)
    # It moved towards the target, stopped when the stream went stale, and stays.
    assert HOME[0] + 0.01 < q[0] < target[0] - 0.01, q[0]
    time.sleep(0.5)
    np.testing.assert_allclose(probe.q(), q, atol=2e-4)
    values, message = probe.slave_status(after=time.monotonic())
    assert values['holding'] == 'True'
    assert 'holding position: no command for' in message
    assert 'holding' in level_msg_seen


def test_latency_from_the_command_stamp_to_arrival_and_to_the_joint_state(slave):
    node, probe = slave()
    probe.command_aged(0.020, 200)       # stamped 20 ms before they are sent: a known latency
    values, _ = probe.slave_status(after=time.monotonic() + 0.2)
    arrival = [float(values[f'command_latency_ms_p{q}']) for q in (50, 99)]
    state = [float(values[f'state_latency_ms_p{q}']) for q in (50, 99)]
    # arrival: 20 ms plus DDS; the joint state goes out at the next step after that
    assert 20.0 < arrival[0] < 25.0 and arrival[1] >= arrival[0], values
    assert arrival[0] - 0.1 <= state[0] < arrival[0] + 3.0 and state[1] >= state[0], values


def test_reset_statistics_restarts_the_latency_figures(slave):
    node, probe = slave()
    probe.command_aged(0.020, 100)        # 20 ms-old commands, then a restart, then fresh ones
    values, _ = probe.slave_status(after=time.monotonic() + 0.2)
    assert float(values['command_latency_ms_p50']) > 20.0, values
    client = probe.node.create_client(Trigger, '/slave_sim/reset_statistics')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert wait_until(future.done, 5.0) and future.result().success
    probe.command_aged(0.0, 100)
    values, _ = probe.slave_status(after=time.monotonic() + 0.2)
    # only the fresh commands count now: the 20 ms ones are gone from p99 too
    assert float(values['command_latency_ms_p99']) < 15.0, values


def test_an_unstamped_command_is_refused_and_has_no_latency_figure(slave):
    node, probe = slave()
    probe.publish(make_joint_state(NAMES, HOME), repeat=20)     # header stamp zero
    values, _ = probe.slave_status(after=time.monotonic() + 0.2)
    assert int(values['commands']) == 0 and int(values['rejected.joint_command']) >= 15
    assert 'zero stamp' in values['last_rejection']
    assert 'command_latency_ms_p50' not in values and 'state_latency_ms_p50' not in values


# -- the wrist F/T sensor ---------------------------------------------------------------------

def test_pushing_into_the_wall_gives_the_contact_force_on_the_wrench_topic(slave):
    node, probe = slave(command_timeout_s=10.0)
    wall = load_scene(config_path('scenes/default.yaml')).walls[0]
    T = CHAIN.fk(HOME)
    T[:3, 3] -= wall.normal * (wall.signed_distance(T[:3, 3]) + 0.02)   # 2 cm behind the face
    result = ik_closest(CHAIN, T, HOME)
    assert result.success, result.reason
    probe.command(result.q)
    time.sleep(2.0)
    probe.wrenches.clear()
    time.sleep(0.2)
    msgs = probe.wrenches.wait_for(50, 5.0)
    assert {m.header.frame_id for m in msgs} == {'slave_ee'}
    force = np.mean([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in msgs],
                    axis=0)
    q = probe.q()
    R = CHAIN.fk(q)[:3, :3]
    world_force = R @ force
    contacts = [c for c in node.sim.contacts() if c.body == 'front_wall']
    assert contacts and {c.link for c in contacts} <= node.sim.tool_links
    contact_force = sum((c.force for c in contacts), np.zeros(3))
    # Sign: the wall pushes the tool back along its outward normal.
    assert world_force @ wall.normal > 5.0
    # Size: PyBullet's contact solver agrees (the arm is at rest against the wall).
    np.testing.assert_allclose(world_force, contact_force,
                               atol=0.03 * np.linalg.norm(contact_force) + 0.05)
    values, _ = probe.slave_status(after=time.monotonic())
    assert float(values['contact_force_n']) == pytest.approx(np.linalg.norm(contact_force),
                                                             rel=0.05)


def test_free_space_wrench_is_zero(slave):
    _, probe = slave()
    msgs = probe.wrenches.wait_for(20, 5.0)
    f = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in msgs])
    np.testing.assert_allclose(f, 0.0, atol=1e-3)


def test_wrench_divisor_publishes_every_nth_step(slave):
    node, probe = slave(wrench_divisor=5)
    probe.wrenches.clear()
    msgs = probe.wrenches.wait_for(40, 5.0)
    stamps = np.array([stamp_to_sec(m.header.stamp) for m in msgs])
    assert np.median(np.diff(stamps)) == pytest.approx(0.005, abs=5e-4)   # 200 Hz of 1 kHz
    assert node.set_parameters([Parameter('wrench_divisor', value=1)])[0].successful
    assert node._wrench_divisor == 1


# -- what is published is the robot -----------------------------------------------------------

def test_fk_of_published_angles_equals_pybullet_link_pose(slave, ros_context):
    node, probe = slave(command_timeout_s=10.0)
    # A late subscriber still gets the URDF (transient local).
    late = Collector(probe.node, String, '/robot_description', LATCHED_QOS)
    urdf = late.wait_for(1, 10.0)[0].data
    assert urdf == node.urdf
    arm = ArmSim(urdf, NAMES)
    try:
        rng = np.random.default_rng(5)
        for _ in range(3):
            probe.command(HOME + rng.uniform(-0.3, 0.3, 6))
            time.sleep(0.3)
            q = probe.q()
            arm.reset(q)
            T_pb, T_dh = arm.link_pose('slave_ee'), CHAIN.fk(q)
            np.testing.assert_allclose(T_pb[:3, 3], T_dh[:3, 3], atol=FLOAT32_POS)
            np.testing.assert_allclose(T_pb[:3, :3], T_dh[:3, :3], atol=FLOAT32_ROT)
    finally:
        arm.close()


def test_encoder_quantises_the_published_positions(slave):
    _, probe = slave(encoder_resolution=1e-3)
    q = np.array([m.position for m in probe.states.wait_for(20, 5.0)])
    np.testing.assert_allclose(q / 1e-3, np.round(q / 1e-3), atol=1e-6)


def test_scene_markers_show_the_wall(slave):
    _, probe = slave()
    markers = Collector(probe.node, MarkerArray, '/visualization/markers', RELIABLE_QOS)
    msg = markers.wait_for(1, 5.0)[-1]
    wall = load_scene(config_path('scenes/default.yaml')).walls[0].to_box()
    scene = [m for m in msg.markers if m.ns == 'scene']
    assert len(scene) == 1 and scene[0].type == Marker.CUBE
    assert scene[0].header.frame_id == 'world'
    p = scene[0].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], wall.position)
    np.testing.assert_allclose([scene[0].scale.x, scene[0].scale.y, scene[0].scale.z],
                               wall.size)


# -- bad input and faults ------------------------------------------------------------------

def bad_commands() -> list[tuple[JointState, str]]:
    """Each refused command and the words its rejection reason must contain."""
    nan, inf = float('nan'), float('inf')
    q = HOME.tolist()
    return [
        (make_joint_state(NAMES, [nan, *q[1:]]), 'position contains NaN or Inf'),
        (make_joint_state(NAMES, q, [inf] * 6), 'velocity contains NaN or Inf'),
        (make_joint_state(NAMES, q, [0.0] * 6, [nan] * 6), 'effort contains NaN or Inf'),
        (make_joint_state(NAMES, q[:5]), 'position has 5 values for 6 names'),
        (make_joint_state([f'j{i}' for i in range(6)], q), "unknown joint names ['j0'"),
        (make_joint_state(NAMES[:5], q[:5]), "lack ['joint_6']"),
        (make_joint_state([*NAMES, 'joint_7'], [*q, 0.0]), "unknown joint names ['joint_7']"),
        (make_joint_state([*NAMES[:5], 'joint_1'], q), 'duplicate joint names'),
        (make_joint_state(NAMES), 'position is empty'),
        (make_joint_state(NAMES, [3.0, *q[1:]]), 'position outside the joint limits'),
    ]


def test_every_bad_command_is_rejected_with_its_reason_and_the_arm_holds(slave):
    node, probe = slave(command_timeout_s=10.0)
    good = HOME + np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    probe.command(good)
    probe.settle(0.8)
    before = probe.slave_status(after=time.monotonic())[0]
    assert int(before['rejected_total']) == 0
    bad = bad_commands()
    for msg, reason in bad:
        probe.publish(msg, repeat=2)
        # The reason is reported on /teleop/status (the log has the first of a burst).
        def reported(reason=reason):
            return reason in probe.slave_status()[0].get('last_rejection', '')
        assert wait_until(reported, 3.0), (reason, probe.slave_status()[0])
    values, _ = probe.slave_status(after=time.monotonic() + 0.05)
    assert int(values['rejected.joint_command']) >= len(bad)
    assert int(values['commands']) == int(before['commands'])
    # The arm kept the last valid command all along.
    q = probe.settle(0.3)
    np.testing.assert_allclose(q, good, atol=3e-3)
    np.testing.assert_allclose(node.servo.set_point[0], good, atol=1e-12)


def test_reset_service_returns_home(slave):
    node, probe = slave(command_timeout_s=10.0)
    probe.command(HOME + 0.2)
    away = probe.settle(0.6)
    assert np.abs(away - HOME).max() > 0.1
    assert probe.reset_client.wait_for_service(timeout_sec=5.0)
    future = probe.reset_client.call_async(Trigger.Request())
    assert wait_until(future.done, 5.0)
    assert future.result().success and 'home' in future.result().message
    q = probe.settle(0.3)
    np.testing.assert_allclose(q, HOME, atol=2e-3)
    time.sleep(0.5)
    np.testing.assert_allclose(probe.q(), HOME, atol=2e-3)   # and stays there


def test_bad_gain_arrays_are_refused_at_run_time(slave):
    node, _ = slave()
    for name, value in (('kp', [1.0] * 5), ('kd', [-1.0] * 6), ('home_q', [3.0] * 6),
                        ('friction', [0.1] * 7)):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason
    assert node.param('kp') == pytest.approx([2500.0, 2500.0, 600.0, 40.0, 25.0, 4.0])
    # Above what the 1 ms explicit step keeps stable for the 40 g m^2-class wrist: refused.
    result = node.set_parameters([Parameter('kp', value=[100.0] * 6)])[0]
    assert not result.successful and 'kp of joint 6' in result.reason
    stable = [100.0, 100.0, 100.0, 20.0, 20.0, 4.0]
    assert node.set_parameters([Parameter('kp', value=stable)])[0].successful
    np.testing.assert_allclose(node.servo.kp, stable)


def test_bad_scene_file_refuses_to_start_naming_the_field(node_process, tmp_path):
    bad = tmp_path / 'bad_scene.yaml'
    bad.write_text('walls:\n  - point: [0.5, 0, 0]\n    normal: [-1, 0, 0]\n    size: [1]\n')
    proc = node_process('slave_sim', '--ros-args', '-p', f'scene:={bad}')
    assert proc.proc.wait(timeout=30) == 1
    assert 'cannot start' in proc.output and 'walls[0].size' in proc.output
    assert 'Traceback' not in proc.output


def test_gain_array_of_the_wrong_length_refuses_to_start(node_process):
    proc = node_process('slave_sim', '--ros-args', '-p', 'kp:=[1.0, 2.0]')
    assert proc.proc.wait(timeout=30) == 1
    assert 'kp must have 6 values (one per joint), got 2' in proc.output
    assert 'Traceback' not in proc.output


def test_gui_without_a_display_refuses_to_start(node_process):
    proc = node_process('slave_sim', '--ros-args', '-p', 'gui:=true')
    assert proc.proc.wait(timeout=30) == 1
    assert 'gui requested but no display ($DISPLAY is not set)' in proc.output
    assert 'Traceback' not in proc.output


def test_sim_time_drives_the_clock_and_the_stamps(ros_context, spin, node_process):
    probe = Probe(ros_context)
    clock = Collector(probe.node, Clock, '/clock', SENSOR_QOS)
    spin(probe.node)
    proc = node_process('slave_sim', '--ros-args', '-p', 'use_sim_time:=true')
    clock.wait_for(500, 20.0)
    states = probe.states.wait_for(100, 5.0)
    # The node's own ROS timers (status at 10 Hz) run on the /clock it publishes.
    values, _ = probe.slave_status()
    assert float(values['sim_time_s']) > 0.0
    proc.stop_cleanly()
    t_clock = np.array([stamp_to_sec(m.clock) for m in clock.messages])
    assert np.all(np.diff(t_clock) > 0)
    assert t_clock[0] < 5.0            # simulated time starts near zero, not at the epoch
    stamps = [stamp_to_sec(m.header.stamp) for m in states]
    assert max(stamps) < 30.0
    # Every stamp is a simulated instant: a whole number of physics steps.
    steps = np.array(stamps) * RATE_HZ
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    assert math.isclose(min(stamps), t_clock.min(), abs_tol=5.0)
