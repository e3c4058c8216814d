"""master_device over real DDS: rate, scripted path, force feedback, watchdog, bad input.

The expected numbers come from outside the node: the session's own sample()
for the path, Hooke's law of the hand (F / K) for the deflection, and the
Touch's Jacobian for the force the published joint torques make
(F = J_v^-T tau).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import termios
import threading
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_harness import ROOT, VENV_BIN, Collector, too_slow_for_1khz, wait_until
from sensor_msgs.msg import JointState, Joy

from robo_teleop.bag import BagWriter
from robo_teleop.config.device import load_device_config
from robo_teleop.config.session import load_session
from robo_teleop.core.device.haptic_device import JOINT_NAMES, positional_jacobian
from robo_teleop.nodes.master_device import MasterDevice
from robo_teleop.ros.base_node import StartupError
from robo_teleop.ros.conversions import (
    pose_to_arrays,
    stamp_to_sec,
)
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

# A bare 1 kHz rclpy node (EventsExecutor, spin_once loop, the same three publishes): the
# rate the machine allows right now. Prints its rate over argv[1] s after a warm-up.
REFERENCE_TIMER = """
import sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from geometry_msgs.msg import PoseStamped, TwistStamped
from sensor_msgs.msg import JointState
from robo_teleop.ros.qos import SENSOR_QOS
rclpy.init()
node = rclpy.create_node('reference_timer')
msgs = {'reference/a': PoseStamped(), 'reference/b': TwistStamped(),
        'reference/c': JointState(name=['j'] * 6, position=[0.0] * 6)}
pubs = [(node.create_publisher(type(m), topic, SENSOR_QOS), m) for topic, m in msgs.items()]
count = [0]
def tick():
    stamp = node.get_clock().now().to_msg()
    for pub, msg in pubs:
        msg.header.stamp = stamp
        pub.publish(msg)
    count[0] += 1
node.create_timer(0.001, tick)
ex = EventsExecutor()
ex.add_node(node)
def spin(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
spin(%r)
c0, t0 = count[0], time.monotonic()
spin(float(sys.argv[1]))
print(count[0] - c0 and (count[0] - c0) / (time.monotonic() - t0))
"""
REFERENCE_WARMUP_S = 1.5
RATE_HZ = 1000.0                    # the node's default rate_hz
RATE_WINDOW_S = 4.0
REFERENCE_TIMER = REFERENCE_TIMER % REFERENCE_WARMUP_S

PARAMS = load_device_config()
HOME = PARAMS.home_position
K_HAND = 300.0                      # N/m, the sessions below
HAND = {'stiffness': K_HAND, 'damping': 3.0, 'rotational_stiffness': 0.02,
        'rotational_damping': 5.0e-4}
PATH_SESSION = {
    'hand': HAND, 'start': HOME.tolist(),
    'segments': [
        {'type': 'hold', 'duration': 0.3},
        {'type': 'move', 'to': (HOME + [0.0, 0.03, 0.0]).tolist(), 'duration': 0.6,
         'profile': 'minimum_jerk'},
        {'type': 'clutch', 'action': 'press'},
        {'type': 'move', 'to': (HOME + [0.0, 0.03, 0.025]).tolist(), 'duration': 0.5,
         'profile': 'linear'},
        {'type': 'clutch', 'action': 'release'},
        {'type': 'hold', 'duration': 0.6}]}
HOLD_SESSION = {'hand': HAND, 'start': HOME.tolist(),
                'segments': [{'type': 'hold', 'duration': 600.0}]}


def write_session(tmp_path, session, name='session.yaml'):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(session))
    return str(path)


def device_status(collector):
    for msg in reversed(collector.messages):
        for s in msg.status:
            if s.name == '/master_device':
                return {kv.key: kv.value for kv in s.values}, s.level, s.message
    return {}, None, ''


def force_from_efforts(msg: JointState) -> np.ndarray:
    """The handle force (N) the published joint torques make: tau = J_v^T F."""
    q = np.array(msg.position)
    tau = np.array(msg.effort)[:3]
    return np.linalg.solve(positional_jacobian(q[:3], PARAMS.geometry).T, tau)


def position(msg: PoseStamped) -> np.ndarray:
    return pose_to_arrays(msg.pose)[0]


@pytest.fixture
def device(ros_context, spin):
    """Start an in-process master_device with parameter overrides; returns (node, io)."""
    def start(**params):
        node = MasterDevice(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        user = Node('user', context=ros_context)
        io = {
            'force': user.create_publisher(WrenchStamped, '/master/force_feedback', SENSOR_QOS),
            'joy': user.create_publisher(Joy, '/joy', RELIABLE_QOS),
            'pose': Collector(user, PoseStamped, '/master/pose', SENSOR_QOS),
            'twist': Collector(user, TwistStamped, '/master/twist', SENSOR_QOS),
            'joints': Collector(user, JointState, '/master/joint_states', SENSOR_QOS),
            'buttons': Collector(user, Joy, '/master/buttons', RELIABLE_QOS),
            'status': Collector(user, DiagnosticArray, '/teleop/status', RELIABLE_QOS),
            'rendered': Collector(user, WrenchStamped, '/master/rendered_wrench', SENSOR_QOS),
        }
        spin(node, user)
        assert wait_until(lambda: len(io['pose']) > 0 and len(io['buttons']) > 0, 10.0)
        return node, io
    return start


class ForceStream:
    """Publish one WrenchStamped every ``period`` s from a thread while the block runs."""

    def __init__(self, publisher, force, *, frame='master_base', period=0.005) -> None:
        self.publisher, self.period = publisher, period
        self.msg = WrenchStamped()
        self.msg.header.frame_id = frame
        self.msg.wrench.force.x, self.msg.wrench.force.y, self.msg.wrench.force.z = force
        self.msg.wrench.torque.z = 0.5        # ignored: the Touch renders force only
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.publisher.publish(self.msg)
            time.sleep(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def publish_force(io, force, *, frame='master_base', n=1):
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
    for _ in range(n):
        io['force'].publish(msg)
        time.sleep(0.002)


# -- rate, shutdown ---------------------------------------------------------------------

def test_default_node_publishes_at_its_rate_and_stops_on_sigint(ros_context, spin, node_process):
    probe = Node('probe', context=ros_context)
    poses = Collector(probe, PoseStamped, '/master/pose', SENSOR_QOS)
    joints = Collector(probe, JointState, '/master/joint_states', SENSOR_QOS)
    buttons = Collector(probe, Joy, '/master/buttons', RELIABLE_QOS)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process('master_device')     # no arguments: the default scripted session
    poses.wait_for(100, 20.0)
    time.sleep(1.0)                          # past start-up
    # The machine is shared: when other processes keep both cores busy, no 1 kHz rclpy
    # timer wakes every millisecond. So a bare 1 kHz timer publishing the same three
    # messages runs alongside, in its own process, over the same seconds. On a quiet machine
    # (the bare timer holds 1 kHz) the node must hold >= 95 %; on a loaded one it may lose
    # twice what the bare timer loses on top of that (its work per cycle is that much
    # longer exposed to being preempted).
    reference = subprocess.Popen([sys.executable, '-c', REFERENCE_TIMER, str(RATE_WINDOW_S)],
                                 stdout=subprocess.PIPE, text=True, cwd=ROOT)
    time.sleep(REFERENCE_WARMUP_S)
    v0, t0, n0 = device_status(status)[0], time.monotonic(), len(poses)
    time.sleep(RATE_WINDOW_S)
    v1, t1, n1 = device_status(status)[0], time.monotonic(), len(poses)
    reference_rate = float(reference.communicate(timeout=30)[0].split()[-1])
    node_rate = ((int(v1['cycles']) - int(v0['cycles']))
                 / (float(v1['device_time_s']) - float(v0['device_time_s'])))
    received_rate = (n1 - n0) / (t1 - t0)
    print(f'master_device: {node_rate:.1f} Hz (bare 1 kHz timer alongside: '
          f'{reference_rate:.1f} Hz), received {received_rate:.1f} Hz, '
          f'cpu {v1["cpu_percent"]} %, loop cost p50 {v1["loop_cost_us_p50"]} us, '
          f'p99 {v1["loop_cost_us_p99"]} us, period p99 {v1["period_p99_ms"]} ms, '
          f'stalls {int(v1["stalls"]) - int(v0["stalls"])}')
    reference_lost = max(0.0, 1000.0 - reference_rate)
    cost_us = float(v1['loop_cost_us_p50'])
    if not too_slow_for_1khz(cost_us):
        assert 1000.0 - node_rate <= 0.05 * 1000.0 + 2.0 * reference_lost
        # best effort, and the probe shares the machine: a loaded one drops some
        assert received_rate >= 0.7 * node_rate
    # Not the 500 Hz kind of bug: 60 % of what its own cycle cost and the machine let it
    # reach (1 kHz unless a cycle takes over 1 ms, as on a slow or loaded machine, or the
    # bare timer alongside starves, and the node with it).
    assert node_rate >= 0.6 * min(1000.0, 1e6 / cost_us, reference_rate)
    assert received_rate >= 0.4 * node_rate         # the stream flows
    # every stream carries what docs/design.md, "Interfaces" names
    pose = poses.messages[-1]
    assert pose.header.frame_id == 'master_base'
    assert np.linalg.norm(position(pose) - HOME) < 0.1
    js = joints.messages[-1]
    assert list(js.name) == list(JOINT_NAMES) and len(js.effort) == 6
    stamps = [stamp_to_sec(m.header.stamp) for m in poses.messages[-200:]]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert abs(stamps[-1] - time.time()) < 1.0                 # the node clock, now
    # buttons: at >= 10 Hz even without a change (buttons_rate_hz 20: every 50 ms; an OS
    # stall of the process may stretch one gap, so the count over the window is what counts)
    b_stamps = np.array([stamp_to_sec(m.header.stamp) for m in buttons.messages])
    window = b_stamps[b_stamps > b_stamps[-1] - 4.0]
    assert len(window) >= 10 * 4.0 and np.median(np.diff(window)) < 0.06
    # (the default session holds the clutch from 8.8 to 10.4 s: a slow start lands there)
    assert len(buttons.messages[-1].buttons) == 3
    assert set(buttons.messages[-1].buttons) <= {0, 1}
    proc.stop_cleanly(signal.SIGINT)


def test_shutdown_zeroes_the_amplifiers(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION), force_timeout_s=5.0)
    publish_force(io, (1.0, 0.0, 0.0), n=20)
    assert wait_until(lambda: np.any(node._volts != 0.0), 5.0)
    assert np.abs(node.backend.currents).max() > 0.05
    node.on_shutdown()
    # The current loops settle in ~80 us (L/R) of the model's steps, which the node's timer
    # takes: waited for, not a fixed wait, as a loaded machine holds the timer back.
    assert wait_until(lambda: np.allclose(node.backend.currents, 0.0, atol=1e-6), 2.0), \
        node.backend.currents


# -- the scripted operator ----------------------------------------------------------------

def test_scripted_session_is_reproduced_within_the_hand_tracking_error(device, tmp_path):
    path = write_session(tmp_path, PATH_SESSION)
    session = load_session(path)
    node, io = device(session=path)
    # session time of a message: its stamp minus the node's start on the same (system) clock
    assert wait_until(lambda: node.world.t > session.duration + 0.3, 15.0)
    wall_start = time.time() - (time.monotonic() - node._t0)
    errors, late = [], []
    for msg in list(io['pose'].messages):
        t = stamp_to_sec(msg.header.stamp) - wall_start
        target, _, _ = session.sample(t)
        errors.append(float(np.linalg.norm(position(msg) - target)))
        if t > session.duration + 0.2:
            late.append(position(msg))
    print(f'scripted path: {len(errors)} poses, worst error {1e3 * max(errors):.2f} mm')
    assert len(errors) > 500
    assert max(errors) < 2.0e-3                    # the hand's tracking error (about 0.1 m/s)
    np.testing.assert_allclose(late[-1], session.waypoints[-1][1], atol=5e-4)  # holds the end
    # the twist: the linear move (0.9 .. 1.4 s) goes up at 25 mm / 0.5 s; the driver's 20 Hz
    # velocity filter has settled after its first 0.15 s
    ups = [m.twist.linear for m in list(io['twist'].messages)
           if 1.1 < stamp_to_sec(m.header.stamp) - wall_start < 1.38]
    assert len(ups) > 50
    ups = np.array([[v.x, v.y, v.z] for v in ups])
    np.testing.assert_allclose(np.median(ups, axis=0), [0.0, 0.0, 0.05], atol=0.002)
    np.testing.assert_allclose(ups, np.tile([0.0, 0.0, 0.05], (len(ups), 1)), atol=0.01)
    # the clutch of the script, pressed once and released once, on change
    states = [m.buttons[0] for m in io['buttons'].messages]
    changes = [b for a, b in zip(states, states[1:]) if a != b]
    assert changes == [1, 0]
    values, level, _ = device_status(io['status'])
    assert values['operator'] == 'scripted' and values['session_finished'] == 'True'


def test_the_operator_waits_for_the_pose_subscribers(device, ros_context, tmp_path):
    path = write_session(tmp_path, PATH_SESSION)
    node, io = device(session=path, wait_for_subscribers=2)   # io's pose collector is one
    time.sleep(1.0)
    assert node.session_time() == 0.0 and node.world.t > 0.8      # the device runs, the hand waits
    held = np.array([position(m) for m in list(io['pose'].messages)])
    assert np.abs(held - HOME).max() < 2e-3 and np.ptp(held, axis=0).max() < 5e-4
    second = Node('second_reader', context=ros_context)
    Collector(second, PoseStamped, '/master/pose', SENSOR_QOS)
    assert wait_until(lambda: node.session_time() > 0.0, 5.0)
    assert wait_until(lambda: node.session_time() > 1.2, 5.0)
    moved = np.array([position(m) for m in list(io['pose'].messages)[-50:]])
    assert np.linalg.norm(moved[-1] - HOME) > 0.02             # and then plays the session


def test_the_operator_starts_anyway_after_the_wait_timeout(device, tmp_path):
    path = write_session(tmp_path, PATH_SESSION)
    t0 = time.monotonic()
    node, io = device(session=path, wait_for_subscribers=5, wait_timeout_s=0.5)
    assert wait_until(lambda: node.session_time() > 0.0, 5.0)
    # The wait is timed on the wall clock, so that is where it is judged: the world's
    # clock counts device cycles, and a VM that stalls the first ones (0.28 s on CI)
    # starts the session at a world time under the timeout.
    assert 0.45 <= time.monotonic() - t0 < 3.0
    assert node.world.session_start < 3.0


def test_malformed_session_names_the_field_and_entry(device, ros_context, tmp_path):
    bad = {**PATH_SESSION, 'segments': [*PATH_SESSION['segments'][:2],
                                        {'type': 'move', 'to': [0.2, 0.0], 'duration': 1.0,
                                         'profile': 'linear'}]}
    with pytest.raises(StartupError, match=r'session: segments\[2\]\.to must be \[x, y, z\]'):
        MasterDevice(context=ros_context, parameter_overrides=[
            Parameter('session', value=write_session(tmp_path, bad))])
    typo = {**HOLD_SESSION, 'segments': [{'type': 'hold', 'duraton': 1.0}]}
    with pytest.raises(StartupError, match=r"segments\[0\] has unknown field 'duraton'"):
        MasterDevice(context=ros_context, parameter_overrides=[
            Parameter('session', value=write_session(tmp_path, typo, 'typo.yaml'))])


def test_bad_start_up_input_exits_1_with_one_clear_line(node_process, tmp_path):
    bad = write_session(tmp_path, {**HOLD_SESSION, 'segments': [
        {'type': 'hold', 'duration': -1.0}]})
    cases = [
        (('-p', f'session:={bad}'), r'segments[0].duration must be > 0'),
        (('-p', 'operator:=keyboard'), 'needs a terminal on stdin'),
        (('-p', 'operator:=replay'), 'operator replay needs replay_bag'),
        (('-p', 'operator:=replay', '-p', f'replay_bag:={tmp_path / "none"}'), 'does not exist'),
        (('-p', 'device:=devices/nope.yaml'), 'cannot read'),
    ]
    procs = [(node_process('master_device', '--ros-args', *args), text) for args, text in cases]
    for proc, text in procs:
        assert proc.proc.wait(timeout=30) == 1, proc.output
        assert 'cannot start' in proc.output and text in proc.output, proc.output
        assert 'Traceback' not in proc.output


# -- force feedback -------------------------------------------------------------------------

def test_force_deflects_the_hand_by_f_over_k(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION))
    force = np.array([2.0, 0.0, 0.0])          # within what the motors make at home (2.6 N)
    with ForceStream(io['force'], force):
        time.sleep(1.0)
        io['pose'].clear()
        io['joints'].clear()
        time.sleep(0.3)
        poses, joints = io['pose'].wait_for(50, 5.0), io['joints'].wait_for(50, 5.0)
        values, _, _ = device_status(io['status'])
    deflection = np.mean([position(m) for m in poses[-50:]], axis=0) - HOME
    print(f'deflection {1e3 * deflection} mm for {force} N')
    # Hooke: the hand's spring balances the force; friction (~0.04 N) shifts it < 0.2 mm
    np.testing.assert_allclose(deflection, force / K_HAND, atol=3e-4)
    rendered = np.array([force_from_efforts(m) for m in joints[-50:]])
    np.testing.assert_allclose(rendered, np.tile(force, (50, 1)), atol=0.02)
    assert values['watchdog'] == 'ok'
    assert math.isclose(float(values['force_rendered_n']), 2.0, abs_tol=0.02)


def test_force_never_exceeds_the_peak(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION))
    # the direction the motors are strongest in at home, where the 3.3 N clip binds
    J = positional_jacobian(PARAMS.geometry.home, PARAMS.geometry)
    amps_per_newton = J.T / (PARAMS.motor_direction * PARAMS.ratio
                             * PARAMS.transmission_efficiency * PARAMS.motor.k_t)[:, None]
    rng = np.random.default_rng(1)
    dirs = rng.standard_normal((20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    capability = PARAMS.amplifier.current_limit / np.abs(dirs @ amps_per_newton.T).max(axis=1)
    strongest = dirs[np.argmax(capability)]
    assert capability.max() > PARAMS.peak_force + 0.5
    for direction, expected in ((strongest, PARAMS.peak_force), ((0.0, 1.0, 0.0), None)):
        direction = np.asarray(direction)
        with ForceStream(io['force'], 50.0 * direction):      # far above the peak, not absurd
            time.sleep(1.0)
            io['joints'].clear()
            io['pose'].clear()
            time.sleep(0.3)
            joints, poses = io['joints'].wait_for(50, 5.0), io['pose'].wait_for(50, 5.0)
        rendered = np.array([force_from_efforts(m) for m in joints])
        norms = np.linalg.norm(rendered, axis=1)
        assert norms.max() <= PARAMS.peak_force + 1e-6
        assert np.all(rendered @ direction >= 0.999 * norms)  # saturated, never turned
        if expected is not None:
            np.testing.assert_allclose(norms, expected, rtol=1e-6)
        deflection = position(poses[-1]) - HOME
        assert np.linalg.norm(deflection) <= PARAMS.peak_force / K_HAND + 5e-4
        assert deflection @ direction > 0.9 * np.linalg.norm(deflection)
        time.sleep(0.5)                                        # watchdog: back home
    assert node.rejections['master/force_feedback'] == 0


def test_watchdog_zeroes_the_force(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION), force_timeout_s=0.05)
    assert wait_until(lambda: device_status(io['status'])[1] is not None, 5.0)
    values, level, message = device_status(io['status'])
    assert values['watchdog'] == 'waiting' and level == DiagnosticStatus.OK
    with ForceStream(io['force'], (2.0, 0.0, 0.0)):
        assert wait_until(lambda: position(io['pose'].messages[-1])[0] - HOME[0] > 5e-3, 5.0)
        assert wait_until(lambda: device_status(io['status'])[0]['watchdog'] == 'ok', 2.0)
    stopped = time.monotonic()
    assert wait_until(lambda: device_status(io['status'])[0].get('watchdog') == 'timeout', 2.0)
    time.sleep(0.2)
    io['joints'].clear()
    joints = io['joints'].wait_for(20, 5.0)
    assert all(not any(m.effort) for m in joints)                 # zero force
    values, level, message = device_status(io['status'])
    assert level == DiagnosticStatus.WARN and 'force zeroed' in message
    assert float(values['force_rendered_n']) == 0.0
    # and the hand takes the handle back home
    assert wait_until(lambda: abs(position(io['pose'].messages[-1])[0] - HOME[0]) < 5e-4,
                      3.0), 'the handle did not return after the force was zeroed'
    assert time.monotonic() - stopped < 5.0


def test_bad_force_commands_are_rejected_and_zero_the_force(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION), force_timeout_s=10.0)
    bad = [((math.nan, 0.0, 0.0), 'master_base', 'NaN or Inf'),
           ((0.0, math.inf, 0.0), 'master_base', 'NaN or Inf'),
           ((500.0, 0.0, 0.0), 'master_base', 'above max_force_n'),
           ((1.0, 0.0, 0.0), 'slave_ee', "frame 'slave_ee' is not 'master_base'")]
    for k, (force, frame, reason) in enumerate(bad, start=1):
        publish_force(io, (2.0, 0.0, 0.0), n=20)
        assert wait_until(lambda: np.any(node._volts != 0.0), 5.0)
        publish_force(io, force, frame=frame, n=1)
        assert wait_until(lambda k=k: node.rejections['master/force_feedback'] >= k, 5.0), reason
        time.sleep(0.05)
        io['joints'].clear()
        joints = io['joints'].wait_for(10, 5.0)
        assert all(not any(m.effort) for m in joints), reason   # zeroed, before any timeout
        assert reason in node._last_reason and 'force zeroed' in node._last_reason
    assert device_status(io['status'])[0].get('watchdog') == 'ok'
    # torque alone is ignored, not rejected: a torque-only command renders no force
    msg = WrenchStamped()
    msg.header.frame_id = 'master_base'
    msg.wrench.torque.x = 0.3
    io['force'].publish(msg)
    time.sleep(0.1)
    assert node.rejections['master/force_feedback'] == len(bad)


def test_a_second_controller_on_the_domain_is_refused_and_the_force_zeroed(
        device, tmp_path, ros_context):
    # Another graph's controller on this domain: its force interleaves with ours, and
    # neither may drive the operator's hand until the other has gone quiet.
    node, io = device(session=write_session(tmp_path, HOLD_SESSION), force_timeout_s=10.0)
    other = Node('other_graphs_controller', context=ros_context)
    rival = other.create_publisher(WrenchStamped, '/master/force_feedback', SENSOR_QOS)
    with ForceStream(io['force'], (2.0, 0.0, 0.0), period=0.002):
        assert wait_until(lambda: np.any(node._volts != 0.0), 5.0)    # ours alone: felt
        with ForceStream(rival, (0.0, 3.0, 0.0), period=0.002):
            assert wait_until(lambda: node._force_sender.rival, 5.0)
            time.sleep(0.05)
            io['joints'].clear()
            assert all(not any(m.effort) for m in io['joints'].wait_for(50, 5.0))
            assert wait_until(lambda: device_status(io['status'])[0].get('force_rival')
                              == 'True', 5.0)
        # the other goes quiet: after the window ours is felt again
        assert wait_until(lambda: np.any(node._volts != 0.0), 5.0)
        assert not node._force_sender.rival and node._force_sender.refused > 50
    other.destroy_node()


def test_fixed_parameters_are_refused_at_run_time(device, tmp_path):
    node, _ = device(session=write_session(tmp_path, HOLD_SESSION))
    result: SetParametersResult = node.set_parameters([Parameter('operator', value='joy')])[0]
    assert not result.successful and 'fixed once the node runs' in result.reason
    assert node.set_parameters([Parameter('force_timeout_s', value=0.5)])[0].successful
    assert node._force_timeout == 0.5
    assert not node.set_parameters([Parameter('max_force_n', value=math.nan)])[0].successful


# -- replay and joy -------------------------------------------------------------------------

def test_replay_plays_a_recorded_pose_stream(device, tmp_path):
    folder = tmp_path / 'bag'
    ts = np.arange(0.0, 2.5, 0.001)     # still for 1.5 s (while the test connects), then a move
    ramp = np.clip((ts - 1.5) / 0.5, 0.0, 1.0)
    offsets = np.stack([0.0 * ramp, 0.02 * ramp, -0.01 * ramp], axis=1)
    with BagWriter(folder) as bag:
        ch = bag.add_topic('/master/pose', 'geometry_msgs/msg/PoseStamped')
        for t, d in zip(ts, offsets):
            msg = PoseStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + int(t), int((t % 1) * 1e9)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = HOME + d
            msg.pose.orientation.w = 1.0
            bag.write(ch, serialize_message(msg), int((50 + t) * 1e9))
    node, io = device(operator='replay', replay_bag=str(folder))
    assert wait_until(lambda: node.world.t > 2.8, 10.0)
    wall_start = time.time() - (time.monotonic() - node._t0)
    errors, moving = [], 0
    for msg in list(io['pose'].messages):
        t = stamp_to_sec(msg.header.stamp) - wall_start
        recorded = HOME + np.array([np.interp(t, ts, offsets[:, i]) for i in range(3)])
        errors.append(float(np.linalg.norm(position(msg) - recorded)))
        moving += 1.55 < t < 1.95
    print(f'replay: {len(errors)} poses, worst error {1e3 * max(errors):.2f} mm')
    assert moving > 100                           # the recorded move was seen (best effort)
    np.testing.assert_allclose(position(io['pose'].messages[-1]), HOME + offsets[-1], atol=5e-4)
    assert max(errors) < 2.0e-3                   # within the hand's tracking error
    assert device_status(io['status'])[0]['operator'] == 'replay'


def test_joy_drives_the_target_with_the_dead_man_held(device):
    node, io = device(operator='joy', joy_speed=0.05)

    def send(axes, buttons, duration):
        msg = Joy(axes=axes, buttons=buttons)
        end = time.monotonic() + duration
        while time.monotonic() < end:
            io['joy'].publish(msg)
            time.sleep(0.02)

    axes = [0.0] * 6
    axes[1] = 1.0                                    # left stick forward: +x
    send(axes, [0] * 8, 0.5)                         # without the enable button
    assert abs(position(io['pose'].messages[-1])[0] - HOME[0]) < 5e-4
    held = [0] * 8
    held[4] = 1                                      # LB, the dead-man
    held[5] = 1                                      # RB, the clutch
    send(axes, held, 0.4)
    send([0.0] * 6, held, 0.05)                      # the stick released, as joy_node sends it
    time.sleep(0.3)
    moved = position(io['pose'].messages[-1]) - HOME
    # 0.4 s at joy_speed 0.05 m/s: 20 mm, give or take the messages' delivery (0.15 s slack)
    assert 0.015 < moved[0] < 0.0275 and abs(moved[1]) < 1e-3 and abs(moved[2]) < 1e-3
    target = node.world.target                    # the last target the hand pulled to
    np.testing.assert_allclose(HOME + moved, target, atol=1e-3)   # the hand got there
    assert wait_until(lambda: io['buttons'].messages[-1].buttons[0] == 1, 2.0)
    send([0.0, 1.0], held, 0.1)                      # too few axes for the mapping
    assert node.rejections['joy'] >= 1
    assert 'axis 4 is mapped' in node._last_reason


def test_keyboard_in_a_terminal_moves_the_handle_and_gives_the_terminal_back(
        ros_context, spin, tmp_path):
    probe = Node('probe', context=ros_context)
    poses = Collector(probe, PoseStamped, '/master/pose', SENSOR_QOS)
    buttons = Collector(probe, Joy, '/master/buttons', RELIABLE_QOS)
    spin(probe)
    master, slave = os.openpty()
    before = termios.tcgetattr(slave)
    log = open(tmp_path / 'keyboard.log', 'w+')
    proc = subprocess.Popen([str(VENV_BIN / 'master_device'), '--ros-args', '-p',
                             'operator:=keyboard', '-p', 'keyboard_step:=0.005'],
                            stdin=slave, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        poses.wait_for(50, 20.0)
        assert wait_until(lambda: 'keys: w/s' in (tmp_path / 'keyboard.log').read_text(), 5.0)
        os.write(master, b'aaa ')                  # 15 mm to +y, and the clutch
        assert wait_until(lambda: position(poses.messages[-1])[1] - HOME[1] > 0.014, 5.0)
        assert wait_until(lambda: buttons.messages[-1].buttons[0] == 1, 2.0)
        moved = position(poses.messages[-1]) - HOME
        assert abs(moved[0]) < 1e-3 and abs(moved[2]) < 1e-3
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        out = (tmp_path / 'keyboard.log').read_text()
        log.close()
        restored = termios.tcgetattr(slave)
        os.close(master)
        os.close(slave)
    assert 'Traceback' not in out, out
    assert restored[3] == before[3]                 # canonical mode and echo are back


def test_aux_divisor_thins_twist_and_joint_states_but_not_the_pose(device, tmp_path):
    node, io = device(session=write_session(tmp_path, HOLD_SESSION), aux_divisor=10)
    time.sleep(1.0)
    pose = np.array([stamp_to_sec(m.header.stamp) for m in list(io['pose'].messages)])
    cycle = np.median(np.diff(pose))
    assert cycle < 0.0016                                        # the pose still every cycle
    for key in ('twist', 'joints'):
        stamps = np.array([stamp_to_sec(m.header.stamp) for m in list(io[key].messages)])
        spacing = np.median(np.diff(stamps))
        # every 10th of the node's cycles (1 ms, or longer when a slow VM stretches them)
        assert 8.0 < spacing / cycle < 12.0, (key, spacing, cycle)
    assert not node.set_parameters([Parameter('aux_divisor', value=0)])[0].successful
    assert node.set_parameters([Parameter('aux_divisor', value=1)])[0].successful
    assert node._aux_divisor == 1


def test_publish_divisor_sends_every_nth_pose_while_the_device_keeps_its_rate(
        ros_context, spin, node_process):
    probe = Node('probe', context=ros_context)
    poses = Collector(probe, PoseStamped, '/master/pose', SENSOR_QOS)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = node_process('master_device', '--ros-args', '-p', 'publish_divisor:=2')
    poses.wait_for(100, 20.0)
    assert wait_until(lambda: device_status(status)[0], 5.0)
    v0, n0 = device_status(status)[0], len(poses)
    time.sleep(3.0)
    v1, n1 = device_status(status)[0], len(poses)
    proc.stop_cleanly()
    cycles = int(v1['cycles']) - int(v0['cycles'])
    assert cycles > 0.8 * 3.0 * RATE_HZ                     # the device loop kept its rate
    assert n1 - n0 == pytest.approx(cycles / 2, rel=0.15)
    gaps = np.diff([stamp_to_sec(m.header.stamp) for m in list(poses.messages)[-200:]])
    assert np.median(gaps) == pytest.approx(2.0 / RATE_HZ, rel=0.05)


# -- virtual fixtures: rendered in the device loop ----------------------------------------

WALL_X = 0.200          # config/fixtures/virtual_wall.yaml: a plane at x = 0.2 m, normal -x
K_WALL = 400.0


def push_session(to_x: float, duration: float, hold: float = 1.5) -> dict:
    return {'hand': HAND, 'start': HOME.tolist(), 'segments': [
        {'type': 'hold', 'duration': 0.3},
        {'type': 'move', 'to': [to_x, float(HOME[1]), float(HOME[2])], 'duration': duration,
         'profile': 'linear'},
        {'type': 'hold', 'duration': hold}]}


def handle_and_rendered(io, since: float):
    """(t, handle position (3,), rendered force (3,)) pairs matched by stamp, since ``since``."""
    poses = {stamp_to_sec(m.header.stamp): position(m) for m in list(io['pose'].messages)}
    out = []
    for m in list(io['rendered'].messages):
        t = stamp_to_sec(m.header.stamp)
        if t >= since and t in poses:
            f = m.wrench.force
            out.append((t, poses[t], np.array([f.x, f.y, f.z])))
    return out


def test_the_virtual_wall_is_felt_along_its_normal_about_f_over_k_deep(device, tmp_path):
    # The hand (300 N/m) pulls 10 mm behind the wall's face: it rests where the wall's
    # 400 N/m balance it, about 4.3 mm in, 1.7 N (the motors make 2.6 N along x at home).
    node, io = device(session=write_session(tmp_path, push_session(WALL_X + 0.010, 1.0)),
                      fixtures='fixtures/virtual_wall.yaml', seed=1)
    t0 = time.time()
    assert wait_until(lambda: node.session_time() > 2.6, 15.0)
    rows = handle_and_rendered(io, t0)
    free = [f for _, x, f in rows if x[0] < WALL_X - 0.001]
    assert len(free) > 200 and max(np.linalg.norm(f) for f in free) < 0.05
    pushed = [(x, f) for t, x, f in rows if t > t0 + 2.0]
    assert len(pushed) > 200
    for x, f in pushed:
        depth, magnitude = x[0] - WALL_X, float(np.linalg.norm(f))
        assert 0.0 < depth <= magnitude / K_WALL + 1e-3, (depth, f)
        assert magnitude > 1.0
        angle = math.degrees(math.acos(min(1.0, -f[0] / magnitude)))
        assert angle < 5.0, f'the force is {angle:.1f} deg off the wall normal'
    status = device_status(io['status'])[0]
    assert status['fixture_touching'] == 'virtual_wall' and status['fixtures'] == '1'
    assert float(status['coupling_energy_j']) >= -1e-6


def test_a_fast_hard_push_stays_saturated_outward_and_never_pops_through(device, tmp_path):
    # 0.5 m/s into the wall, then the hand pulls 50 mm behind it: 15 N asked, 3.3 N at most.
    node, io = device(session=write_session(tmp_path, push_session(WALL_X + 0.050, 0.124)),
                      fixtures='fixtures/virtual_wall.yaml', seed=2)
    t0 = time.time()
    assert wait_until(lambda: node.session_time() > 1.8, 15.0)
    rows = [(x, f) for t, x, f in handle_and_rendered(io, t0) if x[0] > WALL_X]
    assert len(rows) > 500
    for x, f in rows:
        assert f[0] < 0.0, f'the force reversed at {x[0] - WALL_X:.4f} m in: {f}'
        assert np.linalg.norm(f) <= PARAMS.peak_force + 1e-6
    # A 15 N hand overpowers a 3.3 N device and pushes the handle deep: the proxy stays
    # on the surface (it never pops through), so the force stays saturated and outward.
    depth = max(x[0] for x, _ in rows) - WALL_X
    assert depth > PARAMS.peak_force / K_WALL, 'the hand never pushed past the peak force'
    held = [np.linalg.norm(f) for x, f in rows if x[0] - WALL_X > PARAMS.peak_force / K_WALL]
    assert held and min(held) > 2.0, min(held)
    assert node.renderer.proxy[0] <= WALL_X + 1e-9


@pytest.mark.parametrize('text, match', [
    ('fixtures: [{name: w, shape: plane, kind: forbidden, frame: master_base, '
     'pose: {position: [0.2, 0, 0.13], normal: [-1, 0, 0]}, stiffness: 900.0, damping: 2.0}]',
     r'stiffness must be in \(0, 400\] N/m'),
    ('fixtures: [{name: w, shape: torus, kind: forbidden, frame: master_base}]', 'shape'),
    ('fixtures: [{name: w, shape: plane, kind: forbidden, frame: world, '
     'pose: {position: [0.2, 0, 0.13], normal: [-1, 0, 0]}, stiffness: 400.0, damping: 2.0}]',
     'frame'),
])
def test_a_bad_fixture_file_stops_the_node_naming_the_field(device, ros_context, tmp_path,
                                                           text, match):
    path = tmp_path / 'fixtures.yaml'
    path.write_text(text)
    with pytest.raises(StartupError, match=match) as info:
        MasterDevice(context=ros_context, parameter_overrides=[
            Parameter('fixtures', value=str(path))])
    assert str(path) in str(info.value)
