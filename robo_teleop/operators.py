"""Where the operator's hand wants the master handle to be: scripted, replayed or live.

Every operator source answers one question each device cycle:
``sample(t) -> (position (3,) m, velocity (3,) m/s, buttons)``, the hand's
target in ``master_base`` and the button states in
:data:`~robo_teleop.core.device.virtual_hand.BUTTON_NAMES` order (clutch, button_1,
button_2), at ``t`` seconds since the node started. The master_device node
feeds that target to the virtual hand (a spring-damper on the handle), so the
handle follows it only as far as force feedback lets it.

- :class:`ScriptedOperator`: a session file (``config/sessions/*.yaml``).
- :class:`ReplayOperator`: the ``/master/pose`` (and ``/master/buttons``)
  stream of a recorded bag, with its original timing.
- :class:`KeyboardOperator`: keys in a terminal (:data:`KEY_BINDINGS`).
- :class:`JoyOperator`: a gamepad's ``sensor_msgs/Joy`` (the node subscribes
  and calls :meth:`JoyOperator.on_joy`), rate control with a deadzone and an
  enable (dead-man) button, as ROS's joy and teleop_twist_joy do it.

This module needs no rclpy: the node does the ROS side.
"""
from __future__ import annotations

import bisect
import math
import os
import struct
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robo_teleop.core.device.virtual_hand import BUTTON_NAMES, OperatorSession, VirtualHand
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, as_positive_scalar

__all__ = [
    'DEFAULT_HAND',
    'KEY_BINDINGS',
    'WORKSPACE_HALF_EXTENT',
    'JoyOperator',
    'KeyboardOperator',
    'ReplayOperator',
    'ScriptedOperator',
    'apply_deadzone',
    'workspace_box',
]

Sample = tuple[np.ndarray, np.ndarray, tuple[bool, ...]]
NO_BUTTONS = (False,) * len(BUTTON_NAMES)

#: The hand when the operator source has no gains of its own (= the default session's).
DEFAULT_HAND = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.02,
                           rotational_damping=5.0e-4)

#: Half the Touch's workspace box (70 x 160 x 120 mm, docs/design.md, "The robots") around home, m.
WORKSPACE_HALF_EXTENT = (0.035, 0.080, 0.060)

#: Keyboard: key -> (axis, sign) for a step of the target, or the name of an action.
KEY_BINDINGS: dict[str, tuple[int, int] | str] = {
    'w': (0, +1), 's': (0, -1),      # x: forward / back
    'a': (1, +1), 'd': (1, -1),      # y: left / right
    'r': (2, +1), 'f': (2, -1),      # z: up / down
    ' ': 'clutch',                   # toggles: a terminal sees no key releases
    '1': 'button_1', '2': 'button_2',
    'h': 'home',                     # back to the start point
}

#: How long a gamepad may be silent before its rate command is taken back to zero, s.
#: (ROS joy_node repeats its last message at 20 Hz while a stick is held.)
JOY_TIMEOUT_S = 0.5


def workspace_box(centre, half_extent=WORKSPACE_HALF_EXTENT) -> tuple[np.ndarray, np.ndarray]:
    """(lower (3,), upper (3,)) corners of the box ``centre +- half_extent`` (m).

    >>> lo, hi = workspace_box([0.2, 0.0, 0.1])
    >>> (hi - lo).round(3).tolist()
    [0.07, 0.16, 0.12]
    """
    c = as_finite_array(centre, 'centre', (3,))
    h = as_finite_array(half_extent, 'half_extent', (3,))
    if np.any(h < 0.0):
        raise ValueError(f'half_extent must be >= 0, got {h.tolist()}')
    return c - h, c + h


def apply_deadzone(value: float, deadzone: float) -> float:
    """A stick value in [-1, 1] with ROS joy_node's smooth deadzone.

    Inside ``[-deadzone, deadzone]`` it is 0; outside, the remaining travel is
    rescaled so that full deflection is still +-1 (no jump at the edge).

    >>> apply_deadzone(0.03, 0.05), apply_deadzone(1.0, 0.05), apply_deadzone(-0.525, 0.05)
    (0.0, 1.0, -0.5)
    """
    if not 0.0 <= deadzone < 1.0:
        raise ValueError(f'deadzone must be in [0, 1), got {deadzone}')
    v = min(max(value, -1.0), 1.0)
    if abs(v) <= deadzone:
        return 0.0
    return math.copysign((abs(v) - deadzone) / (1.0 - deadzone), v)


class ScriptedOperator:
    """A scripted :class:`~robo_teleop.core.device.virtual_hand.OperatorSession`.

    After the session ends the hand holds at its last point, or with
    ``loop`` the session starts again (a session that ends where it starts,
    as the default one does, loops without a jump).

    >>> session = OperatorSession.from_dict({'start': [0.2, 0.0, 0.1], 'segments': [
    ...     {'type': 'move', 'to': [0.2, 0.1, 0.1], 'duration': 2.0, 'profile': 'linear'}]})
    >>> ScriptedOperator(session, loop=True).sample(3.0)[0].round(6) + 0.0
    array([0.2 , 0.05, 0.1 ])
    """

    name = 'scripted'

    def __init__(self, session: OperatorSession, *, loop: bool = False) -> None:
        self.session = session
        self.loop = bool(loop)
        self.duration = session.duration
        self.hand = session.hand if session.hand is not None else DEFAULT_HAND
        self.start = session.start.copy()

    def finished(self, t: float) -> bool:
        """Whether the session is over at ``t`` (never, when looping)."""
        return not self.loop and t >= self.duration

    def sample(self, t: float) -> Sample:
        if self.loop and self.duration > 0.0 and t > self.duration:
            t = math.fmod(t, self.duration)
        return self.session.sample(t)

    def close(self) -> None:
        pass


class ReplayOperator:
    """A recorded ``/master/pose`` stream played back as the hand's target.

    ``times`` (N,) s, increasing, and ``positions`` (N, 3) m are the samples;
    ``t`` = 0 is the first. Between samples the target is interpolated
    linearly; its velocity is a central difference over +-``velocity_window_s``
    (a 1 kHz recording carries encoder quantisation that a plain difference
    would amplify into the hand's damper). ``button_events`` are
    ``(time, buttons)`` pairs on the same clock. After the end the target
    holds at the last sample, or with ``loop`` the replay starts again.

    >>> op = ReplayOperator([0.0, 1.0], [[0.2, 0.0, 0.1], [0.2, 0.1, 0.1]])
    >>> p, v, buttons = op.sample(0.5)
    >>> p.round(6) + 0.0, v.round(6) + 0.0, buttons
    (array([0.2 , 0.05, 0.1 ]), array([0. , 0.1, 0. ]), (False, False, False))
    """

    name = 'replay'

    def __init__(self, times, positions, button_events: Sequence = (), *, loop: bool = False,
                 velocity_window_s: float = 0.01) -> None:
        ts = as_finite_array(times, 'times', (None,))
        ps = as_finite_array(positions, 'positions', (len(ts), 3))
        if len(ts) == 0:
            raise ValueError('replay needs at least one pose sample')
        if np.any(np.diff(ts) < 0.0):
            raise ValueError('times must not decrease')
        self._t = (ts - ts[0]).tolist()
        self._p = ps
        self.duration = self._t[-1]
        h = as_finite_scalar(velocity_window_s, 'velocity_window_s')
        if len(ts) > 1 and self.duration > 0.0:
            t = np.asarray(self._t)
            ahead = np.stack([np.interp(t + h, t, ps[:, i]) for i in range(3)], axis=1)
            behind = np.stack([np.interp(t - h, t, ps[:, i]) for i in range(3)], axis=1)
            span = np.minimum(t + h, t[-1]) - np.maximum(t - h, 0.0)
            self._v = (ahead - behind) / np.maximum(span, 1e-12)[:, None]
        else:
            self._v = np.zeros_like(ps)
        self._button_t = [float(e[0]) - float(ts[0]) for e in button_events]
        self._button_state = [tuple(bool(b) for b in e[1]) for e in button_events]
        self.loop = bool(loop)
        self.start = ps[0].copy()
        self.hand = DEFAULT_HAND

    @classmethod
    def from_bag(cls, path: str | Path, *, pose_topic: str = '/master/pose',
                 buttons_topic: str = '/master/buttons', loop: bool = False) -> ReplayOperator:
        """Read the poses (and buttons) of a recorded bag folder or ``.mcap`` file.

        Timing comes from the header stamps (the device's sampling times)
        when they never decrease, else from the recorder's receive times.
        Raises ValueError, one line naming the bag and the problem, when the bag
        cannot be read (missing, damaged, a folder that is not a bag), when its
        ``pose_topic`` holds another type than PoseStamped (or ``buttons_topic``
        another than Joy), or when it has no poses.
        """
        # mcap is imported only when a replay needs it
        import yaml
        from mcap.exceptions import McapError

        from robo_teleop.bag import bag_files, has_footer, read_bag

        poses, buttons = [], []
        try:
            for topic, msg, log_ns in read_bag(path, truncated_ok=True):
                if topic == pose_topic:
                    _expect_type(msg, POSE_TYPE, path, topic)
                    p = msg.pose.position
                    poses.append((_stamp(msg), log_ns * 1e-9, (p.x, p.y, p.z)))
                elif topic == buttons_topic:
                    _expect_type(msg, BUTTONS_TYPE, path, topic)
                    state = tuple(bool(b) for b in list(msg.buttons)[:len(BUTTON_NAMES)])
                    buttons.append((_stamp(msg), log_ns * 1e-9,
                                    state + NO_BUTTONS[len(state):]))
        except _WrongType as exc:
            raise ValueError(str(exc)) from None
        except (ValueError, McapError, OSError, KeyError, TypeError, EOFError,
                struct.error, yaml.YAMLError) as exc:
            # read_bag's own errors, the mcap reader's (a bad CRC, a cut record), a
            # metadata.yaml that is not YAML or not rosbag2's
            raise ValueError(_bag_error(path, exc)) from None
        if not poses:
            cut = [f.name for f in bag_files(path) if not has_footer(f)]
            why = f' (no MCAP footer in {", ".join(cut)}: cut short?)' if cut else ''
            raise ValueError(f'bag {path} has no {pose_topic} messages{why}')
        stamps = np.array([s for s, _, _ in poses])
        by_stamp = bool(np.all(stamps > 0.0) and np.all(np.diff(stamps) >= 0.0))
        which = 0 if by_stamp else 1
        positions = np.array([p for _, _, p in poses])
        times = np.array([row[which] for row in poses])
        events = sorted((row[which], row[2]) for row in buttons)
        return cls(times, positions, events, loop=loop)

    def finished(self, t: float) -> bool:
        return not self.loop and t >= self.duration

    def sample(self, t: float) -> Sample:
        if self.loop and self.duration > 0.0 and t > self.duration:
            t = math.fmod(t, self.duration)
        k = bisect.bisect_right(self._t, t) - 1
        j = bisect.bisect_right(self._button_t, t) - 1
        buttons = self._button_state[j] if j >= 0 else NO_BUTTONS
        if k < 0:
            return self._p[0].copy(), np.zeros(3), buttons
        if k >= len(self._t) - 1:
            return self._p[-1].copy(), np.zeros(3), buttons
        t0, t1 = self._t[k], self._t[k + 1]
        s = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        p = self._p[k] + s * (self._p[k + 1] - self._p[k])
        v = self._v[k] + s * (self._v[k + 1] - self._v[k])
        return p, v, buttons

    def close(self) -> None:
        pass


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


#: What a replayed bag's pose and buttons topics must hold (mcap_ros2's type names).
POSE_TYPE = 'geometry_msgs/PoseStamped'
BUTTONS_TYPE = 'sensor_msgs/Joy'


class _WrongType(Exception):
    """A replay topic with another message type (its message names both)."""


def _expect_type(msg, want: str, path, topic: str) -> None:
    have = str(getattr(msg, '_type', type(msg).__name__)).replace('/msg/', '/')
    if have != want:
        raise _WrongType(f'bag {path}: {topic} holds {have}, not {want} (is it the bag of '
                         'another graph? replay_topic names the pose topic)')


def _bag_error(path, exc: BaseException) -> str:
    """One line naming the bag and what is wrong with it."""
    text = ' '.join(str(exc).split())          # YAML errors come on several lines
    if isinstance(exc, KeyError):
        return f'bag {path} cannot be read: its metadata.yaml is not rosbag2\'s (no {text})'
    if isinstance(exc, FileNotFoundError):
        return f'bag {path} cannot be read: {exc.strerror}: {exc.filename}'
    if str(path) in text and type(exc) is ValueError:
        return text                                # read_bag's, naming the file already
    return f'bag {path} is damaged or not a bag: {type(exc).__name__}: {text}'


class _RateTarget:
    """A target point that moves at a commanded velocity, held inside a box."""

    def __init__(self, start, lower, upper) -> None:
        self.start = as_finite_array(start, 'start', (3,)).copy()
        self.lower = as_finite_array(lower, 'lower', (3,))
        self.upper = as_finite_array(upper, 'upper', (3,))
        if np.any(self.upper < self.lower):
            raise ValueError(f'the box has upper < lower: {self.lower} .. {self.upper}')
        self.position = np.clip(self.start, self.lower, self.upper)
        self._t: float | None = None

    def advance(self, t: float, velocity: np.ndarray) -> np.ndarray:
        """Move by ``velocity`` over the time since the last call; the velocity achieved."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        if dt == 0.0 or not velocity.any():
            return np.zeros(3)
        new = np.clip(self.position + velocity * dt, self.lower, self.upper)
        achieved = (new - self.position) / dt
        self.position = new
        return achieved


class KeyboardOperator:
    """Live keys from a terminal: each key steps the target by ``step`` m (:data:`KEY_BINDINGS`).

    The target slides towards the stepped goal at ``speed`` m/s (so the
    hand sees a velocity, not a jump) and stays inside ``lower`` .. ``upper``.
    Space toggles the clutch, 1 and 2 the stylus buttons, h goes home.

    ``fd`` (default: stdin) must be a terminal; it is switched to cbreak mode
    (keys arrive one by one without Enter, but Ctrl-C still sends SIGINT)
    and read without blocking. :meth:`close` restores it. Raises ValueError
    when ``fd`` is not a terminal (under a launcher, or with input piped in).
    """

    name = 'keyboard'

    def __init__(self, start, lower, upper, *, step: float = 0.002, speed: float = 0.05,
                 fd: int | None = None) -> None:
        self.step = as_positive_scalar(step, 'step')
        self.speed = as_positive_scalar(speed, 'speed')
        self._target = _RateTarget(start, lower, upper)
        self.start = self._target.position.copy()
        self.goal = self.start.copy()
        self.buttons = list(NO_BUTTONS)
        self.duration = None
        self.hand = DEFAULT_HAND
        self.keys_read = 0
        if fd is None:
            try:
                fd = sys.stdin.fileno()
            except (AttributeError, OSError, ValueError):   # no stdin, or a captured one
                fd = -1
        if fd < 0 or not os.isatty(fd):
            raise ValueError('operator keyboard needs a terminal on stdin (run the node in a '
                             'terminal, not under a launcher or with input piped in)')
        import termios
        import tty
        self._fd = fd
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        os.set_blocking(fd, False)

    @staticmethod
    def bindings_help() -> str:
        """The key bindings, one line, for the node's start-up log."""
        return ('keys: w/s +x/-x, a/d +y/-y, r/f +z/-z, space clutch (toggle), '
                '1/2 buttons (toggle), h home')

    def handle_key(self, key: str) -> None:
        """Apply one key press (unknown keys are ignored)."""
        action = KEY_BINDINGS.get(key.lower())
        if action is None:
            return
        self.keys_read += 1
        if isinstance(action, tuple):
            axis, sign = action
            self.goal[axis] += sign * self.step
            np.clip(self.goal, self._target.lower, self._target.upper, out=self.goal)
        elif action == 'home':
            self.goal = self.start.copy()
        else:
            i = BUTTON_NAMES.index(action)
            self.buttons[i] = not self.buttons[i]

    def poll(self) -> None:
        """Read every key waiting on the terminal."""
        try:
            data = os.read(self._fd, 64)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return   # the terminal went away: keep the last target
        for key in data.decode(errors='ignore'):
            self.handle_key(key)

    def sample(self, t: float) -> Sample:
        if self._fd is not None:
            self.poll()
        error = self.goal - self._target.position
        distance = float(np.linalg.norm(error))
        if distance < 1e-12:
            velocity = np.zeros(3)
        else:
            dt = 0.0 if self._target._t is None else max(t - self._target._t, 0.0)
            # slow down to land on the goal instead of overshooting it within a cycle
            speed = self.speed if dt == 0.0 else min(self.speed, distance / dt)
            velocity = error * (speed / distance)
        achieved = self._target.advance(t, velocity)
        return self._target.position.copy(), achieved, tuple(self.buttons)

    def close(self) -> None:
        """Give the terminal back as it was."""
        if self._fd is None:
            return
        import termios
        try:
            os.set_blocking(self._fd, True)
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        except (OSError, termios.error):
            pass
        self._fd = None


class JoyOperator:
    """A gamepad as a rate controller: stick deflection -> target velocity (m/s).

    ``axes`` are the ``Joy.axes`` indices driving x, y and z (the defaults
    suit an Xbox-style pad under ROS joy: left stick up/down -> x, left
    stick left/right -> y, right stick up/down -> z); ``buttons`` the
    ``Joy.buttons`` indices of the clutch, button_1 and button_2. Each axis
    goes through :func:`apply_deadzone` and is scaled to ``speed`` at full
    deflection; it moves the target only while ``enable_button`` is held
    (teleop_twist_joy's dead-man; -1: always enabled) and the pad has
    spoken within :data:`JOY_TIMEOUT_S`. The target stays in
    ``lower`` .. ``upper``.

    >>> joy = JoyOperator([0.2, 0.0, 0.1], [0.1, -0.1, 0.0], [0.3, 0.1, 0.2], enable_button=-1)
    >>> joy.on_joy([0.0, 1.0, 0.0, 0.0, 0.0], [0] * 6, t=0.0)
    >>> _ = joy.sample(0.0)
    >>> joy.sample(0.5)[0].round(6) + 0.0       # full deflection, 0.5 s at 0.05 m/s
    array([0.225, 0.   , 0.1  ])
    """

    name = 'joy'

    def __init__(self, start, lower, upper, *, axes: Sequence[int] = (1, 0, 4),
                 buttons: Sequence[int] = (5, 0, 1), enable_button: int = 4,
                 deadzone: float = 0.05, speed: float = 0.05) -> None:
        self._target = _RateTarget(start, lower, upper)
        self.start = self._target.position.copy()
        self.axes = _indices(axes, 'axes', 3)
        self.button_map = _indices(buttons, 'buttons', len(BUTTON_NAMES))
        if not isinstance(enable_button, int) or enable_button < -1:
            raise ValueError(f'enable_button must be a button index or -1, got {enable_button!r}')
        self.enable_button = enable_button
        apply_deadzone(0.0, deadzone)   # checks it
        self.deadzone = float(deadzone)
        self.speed = as_positive_scalar(speed, 'speed')
        self.duration = None
        self.hand = DEFAULT_HAND
        self._command = np.zeros(3)     # m/s, from the last Joy
        self._buttons = NO_BUTTONS
        self._enabled = False
        self._last_t: float | None = None
        self.messages = 0

    @property
    def enabled(self) -> bool:
        """Whether the dead-man button was held in the last message."""
        return self._enabled

    def on_joy(self, axes: Sequence[float], buttons: Sequence[int], t: float) -> None:
        """Take one Joy message received at ``t`` s; ValueError (nothing changed) when it
        lacks a mapped axis or button or has NaN/Inf axes."""
        axes = list(axes)
        buttons = list(buttons)
        need_axis = max(self.axes)
        if need_axis >= len(axes):
            raise ValueError(f'joy has {len(axes)} axes; axis {need_axis} is mapped')
        need_button = max(*self.button_map, self.enable_button)
        if need_button >= len(buttons):
            raise ValueError(f'joy has {len(buttons)} buttons; button {need_button} is mapped')
        values = [axes[i] for i in self.axes]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f'joy axes contain NaN or Inf: {values}')
        self._command = self.speed * np.array([apply_deadzone(v, self.deadzone)
                                               for v in values])
        self._buttons = tuple(bool(buttons[i]) for i in self.button_map)
        self._enabled = self.enable_button < 0 or bool(buttons[self.enable_button])
        self._last_t = t
        self.messages += 1

    def sample(self, t: float) -> Sample:
        fresh = self._last_t is not None and t - self._last_t <= JOY_TIMEOUT_S
        velocity = self._command if (fresh and self._enabled) else np.zeros(3)
        achieved = self._target.advance(t, velocity)
        return self._target.position.copy(), achieved, self._buttons

    def close(self) -> None:
        pass




def _indices(values, name: str, n: int) -> tuple[int, ...]:
    values = tuple(values)
    if len(values) != n or not all(isinstance(v, int) and v >= 0 for v in values):
        raise ValueError(f'{name} must be {n} indices >= 0, got {list(values)}')
    return values
