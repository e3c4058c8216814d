"""Operator sources: scripted, replayed from a bag, keyboard through a pty, gamepad Joy.

No ROS graph: bags are written with robo_teleop.bag.BagWriter from messages
serialized by rclpy (the bytes the recorder stores), keys go through a real
pseudo-terminal.
"""
from __future__ import annotations

import math
import os
import re
import termios

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Joy

from robo_teleop.bag import BagWriter
from robo_teleop.core.device.virtual_hand import OperatorSession
from robo_teleop.operators import (
    DEFAULT_HAND,
    KEY_BINDINGS,
    JoyOperator,
    KeyboardOperator,
    ReplayOperator,
    ScriptedOperator,
    apply_deadzone,
    workspace_box,
)

HOME = np.array([0.1881, 0.0, 0.130])
LOWER, UPPER = workspace_box(HOME)
SESSION = OperatorSession.from_dict({'start': HOME.tolist(), 'segments': [
    {'type': 'move', 'to': [0.1881, 0.04, 0.13], 'duration': 1.0, 'profile': 'linear'},
    {'type': 'clutch', 'action': 'press'},
    {'type': 'hold', 'duration': 0.5},
    {'type': 'clutch', 'action': 'release'},
    {'type': 'move', 'to': HOME.tolist(), 'duration': 1.0, 'profile': 'minimum_jerk'}]})


# -- scripted -----------------------------------------------------------------------------

def test_scripted_holds_at_the_end_or_loops():
    held = ScriptedOperator(SESSION)
    p, v, b = held.sample(SESSION.duration + 5.0)
    np.testing.assert_allclose(p, HOME, atol=1e-12)
    assert not v.any() and b == (False, False, False) and held.finished(3.0)
    looped = ScriptedOperator(SESSION, loop=True)
    for t in (0.25, 0.5, 1.2):
        p_loop, v_loop, b_loop = looped.sample(t + 2 * SESSION.duration)
        p_ref, v_ref, b_ref = SESSION.sample(t)
        np.testing.assert_allclose(p_loop, p_ref, atol=1e-9)
        np.testing.assert_allclose(v_loop, v_ref, atol=1e-9)
        assert b_loop == b_ref
    assert not looped.finished(100.0)
    assert looped.sample(1.2)[2][0]          # the clutch is held in the hold


def test_scripted_takes_the_session_hand_or_the_default():
    assert ScriptedOperator(SESSION).hand == DEFAULT_HAND
    with_hand = OperatorSession.from_dict({'start': HOME.tolist(), 'hand': {
        'stiffness': 100.0, 'damping': 1.0}, 'segments': [{'type': 'hold', 'duration': 1.0}]})
    assert ScriptedOperator(with_hand).hand.stiffness == 100.0


# -- replay -------------------------------------------------------------------------------

def _pose_msg(t: float, p) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = 'master_base'
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1.0) * 1e9))
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
    msg.pose.orientation.w = 1.0
    return msg


def _write_bag(folder, samples, buttons=(), stamp_offset=100.0, log_offset=5.0):
    """samples: (t, position); buttons: (t, [clutch, b1, b2]); stamps and log times offset."""
    with BagWriter(folder) as bag:
        pose_ch = bag.add_topic('/master/pose', 'geometry_msgs/msg/PoseStamped')
        joy_ch = bag.add_topic('/master/buttons', 'sensor_msgs/msg/Joy')
        rows = [(t, 'pose', p) for t, p in samples] + [(t, 'joy', b) for t, b in buttons]
        for t, kind, value in sorted(rows, key=lambda r: r[0]):
            if kind == 'pose':
                msg, ch = _pose_msg(t + stamp_offset, value), pose_ch
            else:
                msg, ch = Joy(buttons=list(value)), joy_ch
                msg.header.stamp.sec = int(t + stamp_offset)
                msg.header.stamp.nanosec = int(round(((t + stamp_offset) % 1.0) * 1e9))
            bag.write(ch, serialize_message(msg), int((t + log_offset) * 1e9))
    return folder


def _path(t):
    return HOME + np.array([0.0, 0.03 * math.sin(t), 0.01 * t])


def test_replay_from_a_bag_keeps_the_original_timing(tmp_path):
    ts = np.arange(0.0, 2.0, 0.001)
    bag = _write_bag(tmp_path / 'bag', [(t, _path(t)) for t in ts],
                     buttons=[(0.0, [0, 0, 0]), (0.7, [1, 0, 0]), (1.3, [0, 1, 0])])
    op = ReplayOperator.from_bag(bag)
    assert math.isclose(op.duration, ts[-1], abs_tol=1e-6)
    for t in (0.0, 0.3337, 1.0, 1.9):
        p, v, _ = op.sample(t)
        np.testing.assert_allclose(p, _path(t), atol=1e-6)
        # the derivative of the recorded path (central difference, 10 ms window)
        np.testing.assert_allclose(v, [0.0, 0.03 * math.cos(t), 0.01], atol=2e-5)
    assert op.sample(0.5)[2] == (False, False, False)
    assert op.sample(0.75)[2] == (True, False, False)
    assert op.sample(1.5)[2] == (False, True, False)
    p_end, v_end, _ = op.sample(10.0)
    np.testing.assert_allclose(p_end, _path(ts[-1]), atol=1e-9)
    assert not v_end.any() and op.finished(10.0)
    looped = ReplayOperator.from_bag(bag, loop=True)
    np.testing.assert_allclose(looped.sample(op.duration + 0.5)[0], _path(0.5), atol=1e-6)


def test_replay_falls_back_to_receive_times_without_stamps(tmp_path):
    ts = np.arange(0.0, 1.0, 0.01)
    bag = _write_bag(tmp_path / 'bag', [(t, _path(t)) for t in ts], stamp_offset=-50.0)
    op = ReplayOperator.from_bag(bag)      # stamps before 0 -> receive times
    np.testing.assert_allclose(op.sample(0.505)[0], _path(0.505), atol=1e-5)


def test_replay_errors(tmp_path):
    with pytest.raises(ValueError, match='does not exist'):
        ReplayOperator.from_bag(tmp_path / 'nope')
    bag = _write_bag(tmp_path / 'empty', [], buttons=[(0.0, [1, 0, 0])])
    with pytest.raises(ValueError, match=r'has no /master/pose messages'):
        ReplayOperator.from_bag(bag)
    with pytest.raises(ValueError, match='must not decrease'):
        ReplayOperator([0.0, 1.0, 0.5], np.zeros((3, 3)))
    with pytest.raises(ValueError, match='at least one pose'):
        ReplayOperator([], np.zeros((0, 3)))
    with pytest.raises(ValueError, match=r'positions must have shape \(2, 3\)'):
        ReplayOperator([0.0, 1.0], np.zeros((2, 2)))
    with pytest.raises(ValueError, match='positions contains NaN'):
        ReplayOperator([0.0, 1.0], [[0, 0, 0], [0, math.nan, 0]])


def _damaged_bags(tmp_path):
    """(name, bag path, what the error must say) for each way a replay bag can be bad."""
    from sensor_msgs.msg import JointState
    good = _write_bag(tmp_path / 'good', [(t, _path(t)) for t in np.arange(0.0, 1.0, 0.001)])
    data = next(good.glob('*.mcap')).read_bytes()

    def folder(name, files):
        path = tmp_path / name
        path.mkdir()
        for file, content in files.items():
            (path / file).write_bytes(content if isinstance(content, bytes) else
                                      content.encode())
        return path

    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0xFF                       # inside the chunk: its CRC fails
    wrong = tmp_path / 'wrong_type'
    with BagWriter(wrong) as bag:
        channel = bag.add_topic('/master/pose', 'sensor_msgs/msg/JointState')
        bag.write(channel, serialize_message(JointState(name=['a'], position=[1.0])), 1000)
    return [
        ('bad crc', folder('crc', {'crc_0.mcap': bytes(flipped)}),
         r'is damaged or not a bag: CRCValidationError'),
        ('cut short', folder('cut', {'cut_0.mcap': data[:len(data) // 2]}),
         r'has no /master/pose messages \(no MCAP footer in cut_0.mcap: cut short\?\)'),
        ('not mcap', folder('noise', {'noise_0.mcap': os.urandom(4096)}),
         r'noise_0.mcap is not an MCAP file'),
        ('no bag', folder('notes', {'notes.txt': 'hello'}),
         r'has neither metadata.yaml nor .mcap files'),
        ('bad yaml', folder('yaml', {'metadata.yaml': '{{ not: yaml'}),
         r'is damaged or not a bag: ParserError'),
        ('other yaml', folder('other', {'metadata.yaml': 'a: 1\n'}),
         r"metadata.yaml is not rosbag2's \(no 'rosbag2_bagfile_information'\)"),
        ('missing file', folder('lost', {'metadata.yaml': (
            'rosbag2_bagfile_information:\n  relative_file_paths: [lost_0.mcap]\n')}),
         r'cannot be read: No such file or directory: .*lost_0.mcap'),
        ('another type', wrong,
         r'/master/pose holds sensor_msgs/JointState, not geometry_msgs/PoseStamped'),
    ]


def test_a_bad_replay_bag_is_one_line_naming_it_and_the_problem(tmp_path):
    for name, bag, said in _damaged_bags(tmp_path):
        with pytest.raises(ValueError, match=said) as info:
            ReplayOperator.from_bag(bag)
        message = str(info.value)
        assert str(bag) in message, (name, message)
        assert '\n' not in message, (name, message)


def test_master_device_stops_at_start_on_a_bad_replay_bag(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    exe = Path(sys.executable).parent / 'master_device'
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m',
                                           'robo_teleop.nodes.master_device']
    for name, bag, said in _damaged_bags(tmp_path)[:1] + _damaged_bags(tmp_path / 'x')[-1:]:
        done = subprocess.run([*cmd, '--ros-args', '-p', 'operator:=replay',
                               '-p', f'replay_bag:={bag}'], capture_output=True, text=True,
                              timeout=60, env={**os.environ, 'RCUTILS_COLORIZED_OUTPUT': '0'})
        output = done.stdout + done.stderr
        assert done.returncode == 1, (name, output)
        lines = [line for line in output.splitlines() if 'cannot start' in line]
        assert len(lines) == 1 and str(bag) in lines[0], (name, output)
        assert re.search(said, lines[0]), (name, lines[0])
        assert 'Traceback' not in output, output


# -- keyboard -----------------------------------------------------------------------------

@pytest.fixture
def pty():
    master, slave = os.openpty()
    yield master, slave
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def test_keyboard_steps_slide_and_toggle(pty):
    master, slave = pty
    before = termios.tcgetattr(slave)
    op = KeyboardOperator(HOME, LOWER, UPPER, step=0.002, speed=0.05, fd=slave)
    assert not termios.tcgetattr(slave)[3] & termios.ICANON    # keys arrive without Enter
    assert termios.tcgetattr(slave)[3] & termios.ISIG           # Ctrl-C still signals
    p, v, b = op.sample(0.0)
    np.testing.assert_allclose(p, HOME)
    os.write(master, b'ww a')              # +2 x steps, clutch toggle, +1 y step
    op.sample(0.001)
    np.testing.assert_allclose(op.goal, HOME + [0.004, 0.002, 0.0], atol=1e-12)
    # it slides at 0.05 m/s towards the goal: 1 ms -> 50 um along the goal direction
    p, v, b = op.sample(0.002)
    direction = np.array([2.0, 1.0, 0.0]) / math.sqrt(5.0)
    np.testing.assert_allclose(v, 0.05 * direction, atol=1e-9)
    assert b == (True, False, False)
    for k in range(3, 200):
        p, v, b = op.sample(k * 0.001)
    np.testing.assert_allclose(p, op.goal, atol=1e-12)           # arrived, no overshoot
    assert not v.any()
    os.write(master, b'1 h')
    for k in range(200, 400):
        p, _, b = op.sample(k * 0.001)
    np.testing.assert_allclose(p, HOME, atol=1e-12)
    assert b == (False, True, False) and op.keys_read == 7
    op.close()
    assert termios.tcgetattr(slave) == before                    # the terminal is given back


def test_keyboard_goal_stays_in_the_workspace(pty):
    _, slave = pty
    op = KeyboardOperator(HOME, LOWER, UPPER, step=0.01, fd=slave)
    for _ in range(20):
        op.handle_key('s')
        op.handle_key('R')                  # case does not matter
    np.testing.assert_allclose(op.goal, [LOWER[0], HOME[1], UPPER[2]])
    op.handle_key('x')                      # not bound: ignored
    assert op.keys_read == 40
    op.close()


def test_keyboard_bindings_cover_every_axis_both_ways():
    moves = {v for v in KEY_BINDINGS.values() if isinstance(v, tuple)}
    assert moves == {(a, s) for a in range(3) for s in (+1, -1)}
    assert {'clutch', 'button_1', 'button_2', 'home'} <= set(KEY_BINDINGS.values())


def test_keyboard_refuses_a_non_terminal():
    r, w = os.pipe()
    try:
        with pytest.raises(ValueError, match='needs a terminal on stdin'):
            KeyboardOperator(HOME, LOWER, UPPER, fd=r)
    finally:
        os.close(r)
        os.close(w)


# -- joy ----------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.0, 0.9))
def test_deadzone_is_zero_inside_continuous_and_full_scale(v, dz):
    out = apply_deadzone(v, dz)
    assert -1.0 <= out <= 1.0
    if abs(v) <= dz:
        assert out == 0.0
    else:
        assert math.copysign(1.0, out) == math.copysign(1.0, v)
        # linear in the remaining travel: (|v| - dz) / (1 - dz)
        assert math.isclose(abs(out), (abs(v) - dz) / (1.0 - dz), abs_tol=1e-12)
    assert apply_deadzone(math.copysign(1.0, v), dz) == math.copysign(1.0, v)


def _pad(axes=None, buttons=None):
    a, b = [0.0] * 8, [0] * 11
    for i, x in (axes or {}).items():
        a[i] = x
    for i in buttons or ():
        b[i] = 1
    return a, b


def test_joy_moves_only_while_enabled_and_fresh():
    joy = JoyOperator(HOME, LOWER, UPPER, axes=(1, 0, 4), buttons=(5, 0, 1), enable_button=4,
                      deadzone=0.05, speed=0.05)
    joy.sample(0.0)
    joy.on_joy(*_pad({1: 1.0, 0: -0.525}), t=0.0)           # no dead-man: nothing moves
    p, v, _ = joy.sample(0.1)
    np.testing.assert_allclose(p, HOME)
    assert not v.any()
    joy.on_joy(*_pad({1: 1.0, 0: -0.525, 4: 0.02}, buttons=[4, 5]), t=0.1)
    p0 = joy.sample(0.1)[0]
    p, v, b = joy.sample(0.3)
    np.testing.assert_allclose(v, [0.05, -0.025, 0.0], atol=1e-12)   # z inside the deadzone
    np.testing.assert_allclose(p - p0, 0.2 * v, atol=1e-12)
    assert b == (True, False, False) and joy.enabled
    # the pad goes silent: after JOY_TIMEOUT_S the target holds
    joy.sample(0.6)
    p_hold = joy.sample(0.7)[0]
    np.testing.assert_allclose(joy.sample(1.5)[0], p_hold)
    assert not joy.sample(1.6)[1].any()


def test_joy_target_stays_in_the_workspace_and_buttons_map():
    joy = JoyOperator(HOME, LOWER, UPPER, enable_button=-1, speed=0.5)
    joy.sample(0.0)
    joy.on_joy(*_pad({1: -1.0, 4: 1.0}, buttons=[0, 1]), t=0.0)
    for k in range(1, 50):
        joy.on_joy(*_pad({1: -1.0, 4: 1.0}, buttons=[0, 1]), t=k * 0.01)
        p, v, b = joy.sample(k * 0.01)
    np.testing.assert_allclose(p, [LOWER[0], HOME[1], UPPER[2]])
    assert not v.any()                      # pinned at the walls: no velocity into them
    assert b == (False, True, True)


def test_joy_bad_messages_change_nothing():
    joy = JoyOperator(HOME, LOWER, UPPER, enable_button=-1)
    joy.on_joy(*_pad({1: 0.5}), t=0.0)
    with pytest.raises(ValueError, match='joy has 2 axes; axis 4 is mapped'):
        joy.on_joy([0.0, 1.0], [0] * 8, t=0.1)
    with pytest.raises(ValueError, match='joy has 3 buttons; button 5 is mapped'):
        joy.on_joy([0.0] * 8, [0] * 3, t=0.1)
    with pytest.raises(ValueError, match='NaN or Inf'):
        joy.on_joy(*_pad({1: math.nan}), t=0.1)
    assert joy.messages == 1
    joy.sample(0.0)
    # the last good message still drives: 0.5 past a 0.05 deadzone -> 0.45 / 0.95 of full speed
    np.testing.assert_allclose(joy.sample(0.1)[1], [0.05 * 0.45 / 0.95, 0.0, 0.0], atol=1e-12)


def test_constructor_errors():
    with pytest.raises(ValueError, match='axes must be 3 indices'):
        JoyOperator(HOME, LOWER, UPPER, axes=(0, 1))
    with pytest.raises(ValueError, match='buttons must be 3 indices'):
        JoyOperator(HOME, LOWER, UPPER, buttons=(0, -1, 2))
    with pytest.raises(ValueError, match='enable_button must be a button index or -1'):
        JoyOperator(HOME, LOWER, UPPER, enable_button=-2)
    with pytest.raises(ValueError, match=r'deadzone must be in \[0, 1\)'):
        JoyOperator(HOME, LOWER, UPPER, deadzone=1.0)
    with pytest.raises(ValueError, match='speed must be > 0'):
        JoyOperator(HOME, LOWER, UPPER, speed=0.0)
    with pytest.raises(ValueError, match='upper < lower'):
        JoyOperator(HOME, UPPER, LOWER)
    with pytest.raises(ValueError, match='start contains NaN'):
        JoyOperator([0.0, math.nan, 0.0], LOWER, UPPER)
    with pytest.raises(ValueError, match='half_extent must be >= 0'):
        workspace_box(HOME, (0.1, -0.1, 0.1))
