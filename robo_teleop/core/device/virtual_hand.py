"""The operator: a hand modelled as a spring-damper on the handle, and a scripted session.

The hand pulls the handle towards where the operator means it to be:

    F = K (x_target - x) + D (v_target - v)

(optionally with a rotational spring ``n = K_r e_R - D_r w``, ``e_R`` the
rotation vector of ``R_target R^T``). So force feedback really pushes back:
a wall on the slave side stops the handle and the spring stretches.

A session is a list of segments, run one after the other from ``start``:

    {type: move, to: [x, y, z], duration: s, profile: linear | minimum_jerk}
    {type: hold, duration: s}
    {type: clutch, action: press | release}
    {type: button, name: button_1 | button_2, action: press | release}

Positions are in metres in ``master_base``; clutch and button events take no
time. ``sample(t)`` gives the target position, its velocity and the button
states (in :data:`BUTTON_NAMES` order) at time ``t`` s from the start.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.rotations import rotation_error
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'BUTTON_NAMES',
    'PROFILES',
    'OperatorSession',
    'VirtualHand',
    'hand_force',
    'minimum_jerk',
]

#: Button order in ``sample()`` (and on /master/buttons): the clutch, then the stylus buttons.
BUTTON_NAMES = ('clutch', 'button_1', 'button_2')
PROFILES = ('linear', 'minimum_jerk')
_SEGMENT_FIELDS = {
    'move': {'type', 'to', 'duration', 'profile'},
    'hold': {'type', 'duration'},
    'clutch': {'type', 'action'},
    'button': {'type', 'name', 'action'},
}
_ACTIONS = {'press': True, 'release': False}


def minimum_jerk(s: float) -> tuple[float, float]:
    """Minimum-jerk blend ``10 s^3 - 15 s^4 + 6 s^5`` and its derivative in ``s``, s in [0, 1].

    Zero velocity and acceleration at both ends (Flash and Hogan's model of
    a reaching hand).

    >>> minimum_jerk(0.5)
    (0.5, 1.875)
    """
    s = min(max(as_finite_scalar(s, 's'), 0.0), 1.0)
    return (s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s),
            30.0 * s * s * (1.0 - s) ** 2)


def hand_force(x_target, x, v_target, v, *, stiffness: float, damping: float) -> np.ndarray:
    """Spring-damper hand force (3,) (N): ``K (x_target - x) + D (v_target - v)``.

    >>> hand_force([0.1, 0, 0], [0.09, 0, 0], [0, 0, 0], [0.1, 0, 0],
    ...            stiffness=300.0, damping=3.0).round(6) + 0.0
    array([2.7, 0. , 0. ])
    """
    e = as_finite_array(x_target, 'x_target', (3,)) - as_finite_array(x, 'x', (3,))
    de = as_finite_array(v_target, 'v_target', (3,)) - as_finite_array(v, 'v', (3,))
    return as_finite_scalar(stiffness, 'stiffness') * e + as_finite_scalar(damping, 'damping') * de


def _session_error(where: str, message: str) -> ValueError:
    return ValueError(f'session: {where} {message}')


def _positive_scalar(value, where: str) -> float:
    try:
        x = as_finite_scalar(value, where)
    except ValueError:
        raise _session_error(where, f'must be a finite number, got {value!r}') from None
    if x <= 0.0:
        raise _session_error(where, f'must be > 0, got {x}')
    return x


def _point(value, where: str) -> np.ndarray:
    try:
        return as_finite_array(value, where, (3,))
    except ValueError:
        raise _session_error(where, f'must be [x, y, z] in metres, got {value!r}') from None


@dataclass(frozen=True)
class VirtualHand:
    """Gains of the operator's hand: ``stiffness`` (N/m), ``damping`` (N s/m),
    ``rotational_stiffness`` (N m/rad), ``rotational_damping`` (N m s/rad).

    >>> hand = VirtualHand(stiffness=300.0, damping=3.0)
    >>> hand.force([0.2, 0, 0], [0.19, 0, 0]).round(6) + 0.0
    array([3., 0., 0.])
    """

    stiffness: float
    damping: float
    rotational_stiffness: float = 0.0
    rotational_damping: float = 0.0

    def __post_init__(self) -> None:
        for name in ('stiffness', 'damping', 'rotational_stiffness', 'rotational_damping'):
            value = as_finite_scalar(getattr(self, name), name)
            if value < 0.0:
                raise ValueError(f'{name} must be >= 0, got {value}')

    @classmethod
    def from_dict(cls, d: dict) -> VirtualHand:
        """From ``{stiffness, damping[, rotational_stiffness, rotational_damping]}``."""
        if not isinstance(d, dict):
            raise _session_error('hand', f'must be a mapping, got {type(d).__name__}')
        known = {'stiffness', 'damping', 'rotational_stiffness', 'rotational_damping'}
        unknown = sorted(set(d) - known)
        if unknown:
            raise _session_error('hand', f'has unknown field {unknown[0]!r}')
        values = {}
        for name in sorted(known):
            if name not in d:
                if name in ('stiffness', 'damping'):
                    raise _session_error(f'hand.{name}', 'is missing')
                continue
            try:
                values[name] = as_finite_scalar(d[name], f'hand.{name}')
            except ValueError:
                raise _session_error(f'hand.{name}',
                                     f'must be a finite number, got {d[name]!r}') from None
            if values[name] < 0.0:
                raise _session_error(f'hand.{name}', f'must be >= 0, got {values[name]}')
        return cls(**values)

    def force(self, x_target, x, v_target=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Force (3,) (N) on the handle at ``x`` (m), ``v`` (m/s) towards the target."""
        return hand_force(x_target, x, v_target, v, stiffness=self.stiffness,
                          damping=self.damping)

    def torque(self, R_target, R, w=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Torque (3,) (N m) turning the handle from ``R`` towards ``R_target`` (base frame)."""
        w = as_finite_array(w, 'w', (3,))
        return (self.rotational_stiffness * rotation_error(R_target, R)
                - self.rotational_damping * w)

    def wrench(self, x_target: np.ndarray, v_target: np.ndarray, R_target: np.ndarray,
               T: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """Wrench ``[force; torque]`` (6,) (N, N m) on a handle at pose ``T`` (4, 4) moving at
        ``twist`` ``[v; w]`` (6,), towards the target position ``x_target`` (3,) (m), velocity
        ``v_target`` (3,) (m/s) and orientation ``R_target`` (3, 3): :meth:`force` and
        :meth:`torque` in one call, for the device's 1 kHz world.

        Written out on floats without the per-call checks (the callers pass the model's
        own finite float arrays and a rotation; numpy calls on 3-vectors cost the loop
        more): the rotation error is ``rotation_error``'s branch for angles below pi/2,
        and any larger one is handed to it.

        >>> hand = VirtualHand(stiffness=300.0, damping=3.0, rotational_stiffness=0.2)
        >>> T = np.eye(4)
        >>> T[:3, 3] = 0.19, 0.0, 0.0
        >>> hand.wrench(np.array([0.2, 0.0, 0.0]), np.zeros(3), np.eye(3),
        ...             T, np.zeros(6)).round(6) + 0.0
        array([3., 0., 0., 0., 0., 0.])
        """
        (a, b, c, px), (d, e, f, py), (g, h, i, pz), _ = T.tolist()
        v0, v1, v2, w0, w1, w2 = twist.tolist()
        x0, x1, x2 = x_target.tolist()
        u0, u1, u2 = v_target.tolist()
        k, damping = self.stiffness, self.damping
        f0, f1, f2 = (k * (x0 - px) + damping * (u0 - v0), k * (x1 - py) + damping * (u1 - v1),
                      k * (x2 - pz) + damping * (u2 - v2))
        # E = R_target R^T; its rotation vector is vee(E - E^T) / 2 * theta / sin(theta).
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_target.tolist()
        e01, e02 = r00 * d + r01 * e + r02 * f, r00 * g + r01 * h + r02 * i
        e10, e12 = r10 * a + r11 * b + r12 * c, r10 * g + r11 * h + r12 * i
        e20, e21 = r20 * a + r21 * b + r22 * c, r20 * d + r21 * e + r22 * f
        cos_t = 0.5 * (r00 * a + r01 * b + r02 * c + r10 * d + r11 * e + r12 * f
                       + r20 * g + r21 * h + r22 * i - 1.0)
        if cos_t < 0.0:
            error = rotation_error(R_target, T[:3, :3]).tolist()
        else:
            s0, s1, s2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
            theta = math.atan2(math.sqrt(s0 * s0 + s1 * s1 + s2 * s2), cos_t)
            sin_t = math.sin(theta)
            scale = theta / sin_t if sin_t > 0.0 else 1.0
            error = [s0 * scale, s1 * scale, s2 * scale]
        k, damping = self.rotational_stiffness, self.rotational_damping
        return np.array([f0, f1, f2, k * error[0] - damping * w0, k * error[1] - damping * w1,
                         k * error[2] - damping * w2])


class OperatorSession:
    """A scripted operator session; build it with :meth:`from_dict`.

    >>> s = OperatorSession.from_dict({'start': [0.2, 0.0, 0.1], 'segments': [
    ...     {'type': 'move', 'to': [0.2, 0.1, 0.1], 'duration': 2.0, 'profile': 'linear'},
    ...     {'type': 'clutch', 'action': 'press'},
    ...     {'type': 'hold', 'duration': 1.0}]})
    >>> s.duration
    3.0
    >>> p, v, buttons = s.sample(1.0)
    >>> p.round(6) + 0.0, v.round(6) + 0.0, buttons
    (array([0.2 , 0.05, 0.1 ]), array([0.  , 0.05, 0.  ]), (False, False, False))
    >>> s.sample(2.5)[2]
    (True, False, False)
    """

    def __init__(self, start, motions, events, hand: VirtualHand | None = None) -> None:
        self.start = np.asarray(start, dtype=float)
        # motions: (t0, t1, p0, p1, profile), contiguous from t = 0; events: (t, button, state)
        self._motions = motions
        self._t0 = [m[0] for m in motions]
        self._events = events
        self.hand = hand
        self.duration = motions[-1][1] if motions else 0.0

    @classmethod
    def from_dict(cls, d: dict, *, start=None) -> OperatorSession:
        """Parse a session ``{start: [x, y, z], segments: [...], hand: {...}}``.

        ``start`` (m) may instead come from the keyword (the device's home);
        the dict's wins. ``hand`` (gains, see :class:`VirtualHand`) is
        optional. Every problem raises ``ValueError`` naming the field and
        the segment index, e.g. ``segments[3].duration``.
        """
        if not isinstance(d, dict):
            raise _session_error('top level', f'must be a mapping, got {type(d).__name__}')
        unknown = sorted(set(d) - {'start', 'segments', 'hand', 'description'})
        if unknown:
            raise _session_error('top level', f'has unknown field {unknown[0]!r}')
        if 'start' in d:
            position = _point(d['start'], 'start')
        elif start is not None:
            position = _point(start, 'start')
        else:
            raise _session_error('start', 'is missing (give it in the session or as start=)')
        hand = VirtualHand.from_dict(d['hand']) if 'hand' in d else None
        segments = d.get('segments')
        if not isinstance(segments, list) or not segments:
            raise _session_error('segments', f'must be a non-empty list, got {segments!r}')
        start_position = position
        t = 0.0
        motions, events = [], []
        pressed = dict.fromkeys(BUTTON_NAMES, False)
        for k, seg in enumerate(segments):
            where = f'segments[{k}]'
            if not isinstance(seg, dict):
                raise _session_error(where, f'must be a mapping, got {seg!r}')
            kind = seg.get('type')
            if kind not in _SEGMENT_FIELDS:
                raise _session_error(f'{where}.type', f'must be one of '
                                     f'{", ".join(_SEGMENT_FIELDS)}, got {kind!r}')
            fields = _SEGMENT_FIELDS[kind]
            extra = sorted(set(seg) - fields)
            if extra:
                raise _session_error(where, f'has unknown field {extra[0]!r} for a {kind}')
            missing = sorted(fields - set(seg))
            if missing:
                raise _session_error(f'{where}.{missing[0]}', f'is missing (a {kind} needs '
                                     f'{", ".join(sorted(fields - {"type"}))})')
            if kind in ('move', 'hold'):
                duration = _positive_scalar(seg['duration'], f'{where}.duration')
                target = position
                profile = 'linear'
                if kind == 'move':
                    target = _point(seg['to'], f'{where}.to')
                    profile = seg['profile']
                    if profile not in PROFILES:
                        raise _session_error(f'{where}.profile', f'must be one of '
                                             f'{", ".join(PROFILES)}, got {profile!r}')
                motions.append((t, t + duration, position, target, profile))
                position, t = target, t + duration
                continue
            name = 'clutch' if kind == 'clutch' else seg['name']
            if kind == 'button' and name not in BUTTON_NAMES[1:]:
                raise _session_error(f'{where}.name', f'must be one of '
                                     f'{", ".join(BUTTON_NAMES[1:])}, got {name!r}')
            action = seg['action']
            if action not in _ACTIONS:
                raise _session_error(f'{where}.action',
                                     f'must be press or release, got {action!r}')
            if pressed[name] == _ACTIONS[action]:
                raise _session_error(f'{where}.action', f'{name} is already '
                                     f'{"pressed" if pressed[name] else "released"}')
            pressed[name] = _ACTIONS[action]
            events.append((t, BUTTON_NAMES.index(name), _ACTIONS[action]))
        return cls(start_position, motions, events, hand)

    @property
    def waypoints(self) -> list[tuple[float, np.ndarray]]:
        """``(t_end, position)`` at the end of each move or hold, in order."""
        return [(m[1], m[3].copy()) for m in self._motions]

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, tuple[bool, ...]]:
        """Target position (3,) (m), velocity (3,) (m/s) and buttons at ``t`` s.

        Before 0 the start, after :attr:`duration` the last point at rest.
        Events at exactly ``t`` have happened.
        """
        t = as_finite_scalar(t, 't')
        buttons = [False] * len(BUTTON_NAMES)
        for t_event, index, state in self._events:
            if t_event > t:
                break
            buttons[index] = state
        if not self._motions or t <= 0.0:
            return self.start.copy(), np.zeros(3), tuple(buttons)
        k = bisect.bisect_right(self._t0, t) - 1
        t0, t1, p0, p1, profile = self._motions[k]
        if t >= t1:
            return p1.copy(), np.zeros(3), tuple(buttons)
        T = t1 - t0
        if profile == 'linear':
            s, ds = (t - t0) / T, 1.0
        else:
            s, ds = minimum_jerk((t - t0) / T)
        return p0 + s * (p1 - p0), (ds / T) * (p1 - p0), tuple(buttons)

    def max_speed(self, *, samples_per_second: float = 1000.0) -> float:
        """Largest target speed (m/s) over the session (sampled)."""
        n = max(2, math.ceil(self.duration * samples_per_second))
        return max(float(np.linalg.norm(self.sample(t)[1]))
                   for t in np.linspace(0.0, self.duration, n))
