"""Tests for robo_teleop.core.device.virtual_hand: the hand spring-damper and scripted sessions."""
import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.device.virtual_hand import (
    BUTTON_NAMES,
    OperatorSession,
    VirtualHand,
    hand_force,
    minimum_jerk,
)

START = [0.19, 0.0, 0.13]


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_hand_force_hand_computed():
    # 5 mm short of the target and 0.02 m/s slower than it: 300 * 0.005 + 3 * 0.02 = 1.56 N
    F = hand_force([0.2, 0.1, 0.0], [0.195, 0.1, 0.0], [0.05, 0, 0], [0.03, 0, 0],
                   stiffness=300.0, damping=3.0)
    np.testing.assert_allclose(F, [1.56, 0.0, 0.0])


def test_rotational_spring_turns_towards_the_target():
    hand = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.02,
                       rotational_damping=1e-3)
    np.testing.assert_allclose(hand.torque(rot_z(0.1), np.eye(3), [0, 0, 0.5]),
                               [0, 0, 0.02 * 0.1 - 1e-3 * 0.5], atol=1e-15)
    np.testing.assert_allclose(VirtualHand(stiffness=1, damping=1).torque(rot_z(1), np.eye(3)),
                               0.0)


def test_minimum_jerk_profile():
    assert minimum_jerk(0.0) == (0.0, 0.0)
    assert minimum_jerk(1.0) == (1.0, 0.0)
    # symmetric about the middle, derivative matches finite differences
    for s in np.linspace(0.01, 0.99, 25):
        assert minimum_jerk(s)[0] + minimum_jerk(1 - s)[0] == pytest.approx(1.0)
        fd = (minimum_jerk(s + 1e-6)[0] - minimum_jerk(s - 1e-6)[0]) / 2e-6
        assert minimum_jerk(s)[1] == pytest.approx(fd, rel=1e-6)


def _session(*segments, **extra):
    return {'start': START, 'segments': list(segments), **extra}


def move(to, duration, profile='minimum_jerk'):
    return {'type': 'move', 'to': to, 'duration': duration, 'profile': profile}


def hold(duration):
    return {'type': 'hold', 'duration': duration}


point = st.tuples(st.floats(0.15, 0.22), st.floats(-0.08, 0.08), st.floats(0.07, 0.19))
segment = st.one_of(
    st.builds(move, point.map(list), st.floats(0.05, 3.0),
              st.sampled_from(['linear', 'minimum_jerk'])),
    st.builds(hold, st.floats(0.05, 2.0)))


@settings(max_examples=100, deadline=None)
@given(st.lists(segment, min_size=1, max_size=8))
def test_sampling_reproduces_waypoints_at_segment_ends(segments):
    s = OperatorSession.from_dict(_session(*segments))
    assert s.duration == pytest.approx(sum(seg['duration'] for seg in segments))
    position = np.array(START)
    t = 0.0
    for seg in segments:
        t += seg['duration']
        if seg['type'] == 'move':
            position = np.array(seg['to'])
        np.testing.assert_allclose(s.sample(t)[0], position, atol=1e-12)
    np.testing.assert_allclose(s.sample(s.duration + 5.0)[0], position)
    np.testing.assert_array_equal(s.sample(s.duration + 5.0)[1], 0.0)
    np.testing.assert_allclose(s.sample(-1.0)[0], START)


@settings(max_examples=50, deadline=None)
@given(st.lists(segment, min_size=1, max_size=5), st.floats(0.0, 1.0))
def test_velocity_is_the_derivative_of_position(segments, frac):
    s = OperatorSession.from_dict(_session(*segments))
    t = frac * s.duration
    h = 1e-6
    # skip instants at a segment boundary, where a linear move's velocity jumps
    ends = np.cumsum([seg['duration'] for seg in segments])
    if np.min(np.abs(ends - t)) < 1e-4 or t < 1e-4:
        return
    fd = (s.sample(t + h)[0] - s.sample(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(s.sample(t)[1], fd, atol=1e-5)


def test_profiles_speeds():
    # 0.1 m in 1 s: linear 0.1 m/s throughout; minimum jerk peaks at 1.875 x 0.1 m/s mid-way
    to = [START[0], 0.1, START[2]]
    lin = OperatorSession.from_dict(_session(move(to, 1.0, 'linear')))
    np.testing.assert_allclose(lin.sample(0.3)[1], [0, 0.1, 0], atol=1e-12)
    mj = OperatorSession.from_dict(_session(move(to, 1.0, 'minimum_jerk')))
    np.testing.assert_allclose(mj.sample(0.5)[1], [0, 0.1875, 0], atol=1e-12)
    np.testing.assert_allclose(mj.sample(0.0)[1], 0.0, atol=1e-12)
    assert mj.max_speed() == pytest.approx(0.1875, rel=1e-4)


def test_clutch_and_button_events():
    s = OperatorSession.from_dict(_session(
        hold(1.0), {'type': 'clutch', 'action': 'press'},
        move([0.2, 0.0, 0.13], 0.5), {'type': 'button', 'name': 'button_1', 'action': 'press'},
        {'type': 'clutch', 'action': 'release'}, hold(0.5),
        {'type': 'button', 'name': 'button_1', 'action': 'release'}))
    assert BUTTON_NAMES == ('clutch', 'button_1', 'button_2')
    assert s.sample(0.999)[2] == (False, False, False)
    assert s.sample(1.0)[2] == (True, False, False)       # events at t have happened
    assert s.sample(1.2)[2] == (True, False, False)
    assert s.sample(1.5)[2] == (False, True, False)
    assert s.sample(2.0)[2] == (False, False, False)
    assert s.duration == pytest.approx(2.0)


def test_start_from_keyword_and_hand_gains():
    d = {'segments': [hold(1.0)], 'hand': {'stiffness': 200.0, 'damping': 2.0}}
    s = OperatorSession.from_dict(d, start=[0.1, 0.2, 0.3])
    np.testing.assert_array_equal(s.start, [0.1, 0.2, 0.3])
    assert s.hand == VirtualHand(stiffness=200.0, damping=2.0)
    # the session's own start wins over the keyword
    assert OperatorSession.from_dict({**d, 'start': START}, start=[0, 0, 1]).start[0] == 0.19


BASE = _session(hold(1.0), move([0.2, 0.0, 0.13], 1.0), {'type': 'clutch', 'action': 'press'},
                {'type': 'button', 'name': 'button_2', 'action': 'press'})


def _broken(index, **changes):
    d = copy.deepcopy(BASE)
    for key, value in changes.items():
        if value is None:
            del d['segments'][index][key]
        else:
            d['segments'][index][key] = value
    return d


@pytest.mark.parametrize('d, message', [
    (_broken(0, duration=None), r'segments\[0\]\.duration is missing'),
    (_broken(0, duration=-1.0), r'segments\[0\]\.duration must be > 0, got -1.0'),
    (_broken(1, duration='slow'), r'segments\[1\]\.duration must be a finite number'),
    (_broken(1, duration=float('nan')), r'segments\[1\]\.duration must be a finite number'),
    (_broken(1, profile='cubic'), r'segments\[1\]\.profile must be one of linear, minimum_jerk'),
    (_broken(1, to=[0.2, 0.0]), r'segments\[1\]\.to must be \[x, y, z\]'),
    (_broken(1, to=[0.2, float('inf'), 0.1]), r'segments\[1\]\.to must be \[x, y, z\]'),
    (_broken(1, speed=0.1), r"segments\[1\] has unknown field 'speed' for a move"),
    (_broken(1, type='jump'), r"segments\[1\]\.type must be one of move, hold, clutch, button"),
    (_broken(2, action='toggle'), r'segments\[2\]\.action must be press or release'),
    (_broken(3, name='button_7'), r'segments\[3\]\.name must be one of button_1, button_2'),
    (_broken(3, name='clutch'), r'segments\[3\]\.name must be one of button_1, button_2'),
    (_broken(2, action=None), r'segments\[2\]\.action is missing'),
])
def test_parse_errors_name_the_field_and_entry(d, message):
    with pytest.raises(ValueError, match=message):
        OperatorSession.from_dict(d)


def test_parse_errors_whole_session():
    with pytest.raises(ValueError, match=r'segments\[2\]\.action clutch is already pressed'):
        OperatorSession.from_dict(_session(hold(1.0), {'type': 'clutch', 'action': 'press'},
                                           {'type': 'clutch', 'action': 'press'}))
    with pytest.raises(ValueError, match=r'segments\[0\]\.action clutch is already released'):
        OperatorSession.from_dict(_session({'type': 'clutch', 'action': 'release'}))
    with pytest.raises(ValueError, match='start is missing'):
        OperatorSession.from_dict({'segments': [hold(1.0)]})
    with pytest.raises(ValueError, match=r'start must be \[x, y, z\]'):
        OperatorSession.from_dict({'start': [0, 0], 'segments': [hold(1.0)]})
    with pytest.raises(ValueError, match='segments must be a non-empty list'):
        OperatorSession.from_dict({'start': START, 'segments': []})
    with pytest.raises(ValueError, match=r'segments\[0\] must be a mapping'):
        OperatorSession.from_dict({'start': START, 'segments': ['hold']})
    with pytest.raises(ValueError, match="top level has unknown field 'segmants'"):
        OperatorSession.from_dict({'start': START, 'segmants': [hold(1.0)]})
    with pytest.raises(ValueError, match='hand.damping is missing'):
        OperatorSession.from_dict(_session(hold(1.0), hand={'stiffness': 100.0}))
    with pytest.raises(ValueError, match='hand.stiffness must be >= 0'):
        OperatorSession.from_dict(_session(hold(1.0), hand={'stiffness': -1.0, 'damping': 1.0}))
    with pytest.raises(ValueError, match='session: top level must be a mapping'):
        OperatorSession.from_dict([hold(1.0)])


def test_bad_inputs_elsewhere():
    with pytest.raises(ValueError, match='stiffness must be >= 0'):
        VirtualHand(stiffness=-1.0, damping=1.0)
    with pytest.raises(ValueError, match='x contains NaN'):
        hand_force([0, 0, 0], [float('nan'), 0, 0], [0, 0, 0], [0, 0, 0],
                   stiffness=1.0, damping=1.0)
    s = OperatorSession.from_dict(_session(hold(1.0)))
    with pytest.raises(ValueError, match='t must be finite'):
        s.sample(float('nan'))


def test_wrench_fast_path_matches_the_validated_force_and_torque():
    from robo_teleop.core.math.rotations import rotvec_to_rot
    rng = np.random.default_rng(13)
    hand = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.2,
                       rotational_damping=0.01)
    large = 0
    for _ in range(400):
        R_target = rotvec_to_rot(rng.normal(0.0, 0.5, 3))
        T = np.eye(4)
        # errors up to a half turn: both of rotation_error's branches
        T[:3, :3] = rotvec_to_rot(rng.normal(0.0, 1.2, 3)) @ R_target
        T[:3, 3] = rng.uniform(-0.2, 0.2, 3)
        twist, x, v = rng.normal(size=6), rng.uniform(-0.2, 0.2, 3), rng.normal(size=3)
        wrench = hand.wrench(x, v, R_target, T, twist)
        assert wrench.shape == (6,)
        force, torque = wrench[:3], wrench[3:]
        np.testing.assert_allclose(force, hand.force(x, T[:3, 3], v, twist[:3]),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(torque, hand.torque(R_target, T[:3, :3], twist[3:]),
                                   rtol=0, atol=1e-12)
        large += int(np.trace(R_target @ T[:3, :3].T) < 1.0)      # angle over pi/2
    assert large > 20


def test_wrench_at_the_target_and_at_rest_is_zero():
    hand = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.2,
                       rotational_damping=0.01)
    T = np.eye(4)
    T[:3, :3] = rot_z(0.3)
    T[:3, 3] = START
    wrench = hand.wrench(np.array(START), np.zeros(3), rot_z(0.3), T, np.zeros(6))
    np.testing.assert_allclose(wrench, 0.0, atol=1e-15)
