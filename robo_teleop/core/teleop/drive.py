"""The drive's own authority over what the arm does, whatever a controller sends.

The slave's drive (slave_sim) follows a command only when it may, and only as
fast as the arm may move (docs/design.md, "Bad input and faults"):

- **Stamps** (:meth:`Drive.admit`): a command with a zero stamp, older than
  ``command_max_age_s`` or more than :data:`FUTURE_TOLERANCE_S` in the future
  is refused.
- **One commander** (:func:`commander_reason`): commands are followed only while
  ``command_owner`` is the one publisher of the command topic.
- **Motion limits** (:meth:`Drive.limit`): the servo's set-point moves towards
  the command at no more than the joint velocity limits x ``velocity_scale``
  and a tool (linear) speed of ``max_tool_speed``; a far command is approached,
  never jumped to. The command's effort feed-forward is kept, in size, within the
  gravity torque at the measured joints plus ``effort_margin`` x the effort limit
  (:meth:`Drive.bound_effort`).
- **A latched e-stop** (:meth:`Drive.estop`, :meth:`Drive.release`): a controlled
  stop (IEC 60204-1 stop category 2: the set-point decelerates to rest in at most
  ``stop_time_s`` and the servo, powered, holds it). Only a release clears it.
- **Resume** (:meth:`Drive.gate`): after an e-stop or a second commander, the drive
  follows again only a command within ``resume_window`` (every joint) of the
  measured joints, so a controller must re-align before anything moves.
- **Stable gains** (:func:`gain_bound_reason`): ``kp``, ``kd`` above what the
  explicit servo and a physics step of ``dt`` keep stable are refused.

Units: rad, rad/s, m, m/s, N m, s. ``n`` is the number of joints.

>>> import numpy as np
>>> drive = Drive(velocity_limit=[1.0], lower=[-3.0], upper=[3.0], effort_limit=[10.0],
...               tool_position=lambda q: np.array([0.1 * q[0], 0.0, 0.0]))
>>> drive.reset([0.0])
>>> q, v = drive.follow([1.0], [0.0], dt=0.01)       # from rest: ramping up, no jump
>>> q, v
(array([0.0005]), array([0.05]))
>>> for _ in range(30):
...     q, v = drive.follow([1.0], [0.0], dt=0.01)
>>> v                                                # at the 1 rad/s limit by 0.2 s
array([1.])
>>> drive.admit(stamp_s=0.0, now_s=1.0)
'zero stamp (an unstamped command)'
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar
from robo_teleop.core.params import param_field

__all__ = [
    'CATCH_UP_STEPS',
    'FUTURE_TOLERANCE_S',
    'Drive',
    'DriveSettings',
    'commander_reason',
    'gain_bound_reason',
    'step_towards',
]

#: A command stamped up to this far ahead of the drive's clock is accepted (clock
#: rounding between processes); further is a fault of the sender's clock.
FUTURE_TOLERANCE_S = 0.005
#: Stability bound of the explicit (semi-implicit Euler) servo + physics step for a
#: joint of inertia M: with b = kd dt / M and a = kp dt^2 / M the step is stable for
#: b < 2 and a + 2 b < 4. The drive accepts three quarters of that: b <= KD_BOUND and
#: a + 2 b <= KP_KD_BOUND. The PUMA 560's default wrist gains reach b = 0.5 at a 1 ms step
#: (b = 2.0 at 4 ms: physics at 250 Hz wants a quarter of the wrist's kd); in PyBullet its
#: last joint held at 3.5 times its default kd and diverged at 4.5 times (b = 1.75, 2.25).
KD_BOUND = 1.5
KP_KD_BOUND = 3.0
#: A command at most this many steps at the limits away is on the sender's path (late
#: commands being caught up): the servo gets the sender's velocity, not the set-point's.
CATCH_UP_STEPS = 10


@dataclass
class DriveSettings:
    """The drive's settings; the fields made by ``param_field`` are slave_sim parameters."""

    command_owner: str = param_field(
        'bilateral_controller', 'the only node whose slave/joint_command the drive follows '
        '(its node name, or fully qualified /ns/name); another publisher makes it hold')
    command_max_age_s: float = param_field(
        0.05, 'a command whose stamp is older than this (on the node clock) is refused', 's',
        range=(0.001, 1.0))
    max_tool_speed: float = param_field(
        0.25, 'the servo set-point moves the tool (slave_ee) at most this fast', 'm/s',
        range=(0.01, 10.0))
    velocity_scale: float = param_field(
        1.0, "the set-point's joint speeds are at most this times the robot's velocity "
        'limits', '', range=(0.01, 1.0))
    resume_window: float = param_field(
        0.02, 'after an e-stop release or a second commander, only a command this close '
        '(every joint) to the measured joints is followed', 'rad', range=(0.0005, 0.5))
    effort_margin: float = param_field(
        0.1, "the command's effort feed-forward is kept, in size, within the gravity "
        "torque at the measured joints plus this fraction of each joint's effort limit",
        '',
        range=(0.0, 1.0))
    #: Time the controlled stop takes from the full velocity limit to rest (s).
    stop_time_s: float = 0.2


def step_towards(set_point: np.ndarray, target: np.ndarray, max_step: np.ndarray
                 ) -> tuple[np.ndarray, float]:
    """The set-point (n,) moved straight towards ``target`` (n,) by at most ``max_step``
    (n,) >= 0 per joint, and the fraction ``k`` in [0, 1] of the way it went (1: there).

    One factor for every joint, so the set-point moves along the straight joint-space
    line to the target (a joint far behind does not make the path bend).

    >>> step_towards(np.array([0.0, 0.0]), np.array([1.0, 0.1]), np.array([0.2, 0.2]))
    (array([0.2 , 0.02]), 0.2)
    """
    delta = target - set_point
    big = np.abs(delta) > max_step
    if not big.any():
        return target.copy(), 1.0
    k = float(np.min(max_step[big] / np.abs(delta[big])))
    return set_point + k * delta, k


def commander_reason(publishers: Sequence[str], owner: str,
                     topic: str = 'slave/joint_command') -> str | None:
    """Why the drive may not follow ``topic`` with these publishers (fully qualified node
    names, one per publisher), or None when ``owner`` is the one publisher (or there is
    none). ``owner``: a node name (any namespace) or a fully qualified ``/ns/name``.

    >>> commander_reason(['/bilateral_controller'], 'bilateral_controller') is None
    True
    >>> commander_reason(['/bilateral_controller', '/foo'], 'bilateral_controller')
    'second commander /foo on slave/joint_command'
    """
    def is_owner(name: str) -> bool:
        return name == owner if owner.startswith('/') else name.rsplit('/', 1)[-1] == owner
    others = [p for p in publishers if not is_owner(p)]
    owners = len(publishers) - len(others)
    if others:
        if owners:
            return f'second commander {others[0]} on {topic}'
        return f'commander {others[0]} on {topic} is not command_owner {owner}'
    if owners > 1:
        return f'{owners} publishers named {owner} on {topic}'
    return None


def gain_bound_reason(kp, kd, inertia, dt: float) -> str | None:
    """Why gains ``kp`` (n,) N m/rad, ``kd`` (n,) N m s/rad are unsafe for joints of
    ``inertia`` (n,) kg m^2 under an explicit step of ``dt`` s, or None when they are not.

    Refused when, for a joint, ``kd dt / M > KD_BOUND`` or ``(kp dt^2 + 2 kd dt) / M >
    KP_KD_BOUND`` (three quarters of the semi-implicit Euler stability limit; see those
    constants).

    >>> gain_bound_reason([2500.0], [100.0], [1.5], 1e-3) is None
    True
    >>> gain_bound_reason([40.0], [4.0], [1.8e-3], 1e-3)
    'kd of joint 1 is 4 N m s/rad, above its stable bound 2.7 (kd dt/M <= 1.5, M 0.0018 kg m^2)'
    """
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    M = as_finite_array(inertia, 'inertia', kp.shape)
    if np.any(M <= 0):
        raise ValueError(f'inertia must be > 0 for every joint, got {M}')
    b_max = KD_BOUND * M / dt
    for i in range(kp.size):
        if kd[i] > b_max[i]:
            return (f'kd of joint {i + 1} is {kd[i]:g} N m s/rad, above its stable bound '
                    f'{b_max[i]:.3g} (kd dt/M <= {KD_BOUND:g}, M {M[i]:.3g} kg m^2)')
        kp_max = (KP_KD_BOUND * M[i] - 2.0 * kd[i] * dt) / dt ** 2
        if kp[i] > kp_max:
            return (f'kp of joint {i + 1} is {kp[i]:g} N m/rad, above its stable bound '
                    f'{kp_max:.4g} with kd {kd[i]:g} ((kp dt^2 + 2 kd dt)/M <= '
                    f'{KP_KD_BOUND:g}, M {M[i]:.3g} kg m^2)')
    return None


class Drive:
    """The drive's set-point, its motion limits, the command checks and the e-stop.

    ``velocity_limit``, ``lower``, ``upper``, ``effort_limit``: (n,) rad/s, rad, rad,
    N m (the robot's). ``tool_position(q)``: the tool point (3,) m for joints ``q``
    (n,), e.g. ``lambda q: chain.fk_fast(q)[:3, 3]``. ``settings``: a
    :class:`DriveSettings` (changed in place by :meth:`configure`).

    State: :attr:`set_point` (n,) rad and :attr:`velocity` (n,) rad/s, what the servo
    tracks; :attr:`estopped`; :attr:`resume_pending` (a command within
    ``resume_window`` of the joints is awaited).

    >>> import numpy as np
    >>> drive = Drive(velocity_limit=[2.0], lower=[-1.0], upper=[1.0],
    ...               effort_limit=[10.0], tool_position=lambda q: np.zeros(3))
    >>> drive.reset([0.0]); drive.follow([0.5], [0.0], dt=0.1)[0]    # 2 rad/s x 0.1 s
    array([0.2])
    >>> drive.estop(); drive.gate([0.5], [0.2])
    'e-stop (call /slave_sim/release)'
    >>> drive.release()                                  # it was latched
    True
    >>> drive.gate([0.5], [0.2])[:40]
    'waiting for a command within resume_wind'
    >>> drive.gate([0.21], [0.2]) is None               # aligned: follows again
    True
    """

    def __init__(self, *, velocity_limit, lower, upper, effort_limit,
                 tool_position: Callable[[np.ndarray], np.ndarray],
                 settings: DriveSettings | None = None) -> None:
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        n = self.velocity_limit.shape
        if self.velocity_limit.ndim != 1 or np.any(~(self.velocity_limit > 0)):
            raise ValueError(f'velocity_limit must be a vector of values > 0, got '
                             f'{velocity_limit!r}')
        self.n = n[0]
        self.lower = as_finite_array(lower, 'lower', n)
        self.upper = as_finite_array(upper, 'upper', n)
        self.effort_limit = np.asarray(effort_limit, dtype=float)
        if self.effort_limit.shape != n or np.any(~(self.effort_limit > 0)):
            raise ValueError(f'effort_limit must have {n[0]} values > 0, got {effort_limit!r}')
        self.tool_position = tool_position
        self.settings = settings if settings is not None else DriveSettings()
        self.configure()
        self.estopped = False
        self.resume_pending = False
        self.reset(np.clip(np.zeros(self.n), self.lower, self.upper))

    # -- settings ---------------------------------------------------------------------
    def configure(self, **changes) -> None:
        """Change settings by name (checked: a bad value raises ValueError, nothing
        changes)."""
        values = {**vars(self.settings), **changes}
        unknown = set(changes) - set(vars(self.settings))
        if unknown:
            raise ValueError(f'unknown drive settings {sorted(unknown)}')
        for name in ('command_max_age_s', 'max_tool_speed', 'velocity_scale',
                     'resume_window', 'stop_time_s'):
            if not as_finite_scalar(values[name], name) > 0:
                raise ValueError(f'{name} must be > 0, got {values[name]}')
        if not 0 <= as_finite_scalar(values['effort_margin'], 'effort_margin') <= 1:
            raise ValueError(f'effort_margin must be in [0, 1], got {values["effort_margin"]}')
        if not 0 < values['velocity_scale'] <= 1:
            raise ValueError(f'velocity_scale must be in (0, 1], got {values["velocity_scale"]}')
        for name, value in changes.items():
            setattr(self.settings, name, value)
        s = self.settings
        self.max_velocity = self.velocity_limit * s.velocity_scale

    # -- the command's checks ---------------------------------------------------------
    def admit(self, stamp_s: float, now_s: float) -> str | None:
        """Why a command stamped ``stamp_s`` (s, on the drive's clock) is refused at
        ``now_s``, or None: zero, older than ``command_max_age_s``, or more than
        :data:`FUTURE_TOLERANCE_S` ahead."""
        if stamp_s == 0.0:
            return 'zero stamp (an unstamped command)'
        age = now_s - stamp_s
        if age > self.settings.command_max_age_s:
            return (f'stamp {age * 1e3:.1f} ms old, over command_max_age_s '
                    f'{self.settings.command_max_age_s * 1e3:g} ms')
        if -age > FUTURE_TOLERANCE_S:
            return (f'stamp {-age * 1e3:.1f} ms in the future (over '
                    f'{FUTURE_TOLERANCE_S * 1e3:g} ms)')
        return None

    def gate(self, command, measured, commander: str | None = None) -> str | None:
        """Why the drive holds now instead of following ``command`` (n,) rad (None: no
        fresh command) with the joints at ``measured`` (n,) rad, or None when it may
        follow. ``commander``: why the command topic's publishers are not the owner
        alone (:func:`commander_reason`), which makes it hold and then await an
        aligned command. A command within ``resume_window`` clears the wait."""
        if self.estopped:
            return 'e-stop (call /slave_sim/release)'
        if commander:
            self.resume_pending = True
            return commander
        if self.resume_pending:
            if command is None:
                return 'waiting for a command within resume_window of the joints'
            gap = np.abs(np.asarray(command) - measured)
            worst = int(np.argmax(gap))
            if gap[worst] > self.settings.resume_window:
                return (f'waiting for a command within resume_window '
                        f'{self.settings.resume_window:g} rad of the joints (joint '
                        f'{worst + 1} is {gap[worst]:.3f} rad off)')
            self.resume_pending = False
        return None

    def estop(self) -> None:
        """Latch the e-stop: the set-point stops (:meth:`stop`) and holds until
        :meth:`release`."""
        self.estopped = True

    def release(self) -> bool:
        """Clear the e-stop; the drive then awaits a command within ``resume_window``.
        Whether it was latched."""
        was = self.estopped
        self.estopped = False
        self.resume_pending = self.resume_pending or was
        return was

    # -- the set-point ----------------------------------------------------------------
    def reset(self, q) -> None:
        """Put the set-point at ``q`` (n,) rad, at rest (a reset of the arm)."""
        self.set_point = np.clip(as_finite_array(q, 'q', (self.n,)), self.lower, self.upper)
        self.velocity = np.zeros(self.n)
        self._tool = np.asarray(self.tool_position(self.set_point), dtype=float)

    def limit(self, set_point: np.ndarray, command: np.ndarray, dt: float
              ) -> tuple[np.ndarray, float]:
        """The set-point (n,) one step of ``dt`` s from ``set_point`` towards ``command``
        (n,) rad within the joint speeds ``velocity_limit x velocity_scale`` and the
        tool speed ``max_tool_speed``, and the fraction of the way it went (1: there).
        Does not change the drive's state."""
        new, k = step_towards(set_point, np.clip(command, self.lower, self.upper),
                              self.max_velocity * dt)
        return self._tool_limited(set_point, new, k, dt)

    def _tool_limited(self, set_point, new, k, dt, tool0=None):
        if tool0 is None:
            tool0 = np.asarray(self.tool_position(set_point), dtype=float)
        max_move = self.settings.max_tool_speed * dt
        for _ in range(2):          # FK is nearly linear over one step: twice suffices
            tool = np.asarray(self.tool_position(new), dtype=float)
            moved = float(np.linalg.norm(tool - tool0))
            if moved <= max_move:
                return new, k
            f = 0.999 * max_move / moved
            new, k = set_point + f * (new - set_point), k * f
        return new, k

    def follow(self, command, command_velocity, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Move the set-point one step of ``dt`` s towards ``command`` (n,) rad; the new
        (set-point (n,) rad, velocity (n,) rad/s) for the servo. A command within one
        step at the limits is taken exactly; a farther one is approached within the
        limits. Within :data:`CATCH_UP_STEPS` steps of it (a sender's late commands) the
        velocity is ``command_velocity`` (n,) rad/s, the sender's, scaled into the joint
        limits and, while the set-point is limited, the tool speed; farther, it is the
        set-point's own, and a command so far that a ramp to full speed does not reach it
        is approached with the speed ramping up over ``stop_time_s``."""
        command = np.asarray(command, dtype=float)
        if dt <= 0.0:
            return self.set_point.copy(), self.velocity.copy()
        s0 = self.set_point
        new, k = step_towards(s0, np.clip(command, self.lower, self.upper),
                              self.max_velocity * dt)
        new, k = self._tool_limited(s0, new, k, dt, self._tool)
        if k * self.settings.stop_time_s < 0.5 * dt:
            # A far command (farther than a ramp to full speed covers): the speed along
            # the way ramps up from the set-point's own by dt / stop_time_s of the allowed
            # speed a step, as the stop ramps down, so the arm is not kicked from rest
            # into full speed. A near one (a sender's few late steps) is not ramped.
            full = new - s0
            size = float(np.linalg.norm(full))
            ramp = min(1.0, float(np.linalg.norm(self.velocity)) * dt / size
                       + dt / self.settings.stop_time_s) if size > 0 else 1.0
            new, k = s0 + ramp * full, k * ramp
            self.velocity = (new - s0) / dt
            self.set_point = new
            self._tool = np.asarray(self.tool_position(new), dtype=float)
            return new.copy(), self.velocity.copy()
        self.velocity = (new - s0) / dt
        self.set_point = new
        self._tool = np.asarray(self.tool_position(new), dtype=float)
        if k * CATCH_UP_STEPS < 1.0:      # approaching: the set-point's own motion
            return new.copy(), self.velocity.copy()
        # On the sender's path (taken, or a few late steps behind it): the servo's velocity
        # feed-forward is the sender's, within the limits. The set-point's own step speed
        # would not do: catching up a late command it jumps to the limit for one step, and
        # kd turns that into a torque spike at the effort limit.
        v = np.asarray(command_velocity, dtype=float)
        scale = float(np.max(np.abs(v) / self.max_velocity))
        if scale > 1.0:
            v = v / scale
        if k < 1.0 and v.any():
            moved = float(np.linalg.norm(np.asarray(self.tool_position(new + v * dt),
                                                    dtype=float) - self._tool))
            if moved > self.settings.max_tool_speed * dt:
                v = v * (self.settings.max_tool_speed * dt / moved)
        return new.copy(), v.copy()

    def stop(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One step of ``dt`` s of the controlled stop: the set-point's speed falls, all
        joints by one factor (so its path and the tool's keep their direction), by
        ``dt / stop_time_s`` of the velocity limit, to rest, where it stays. The new
        (set-point (n,) rad, velocity (n,) rad/s)."""
        v = self.velocity
        if dt > 0.0 and v.any():
            f = float(np.max(np.abs(v) / self.max_velocity))
            f_new = max(f - dt / self.settings.stop_time_s, 0.0)
            v = v * (f_new / f) if f > 0 else np.zeros(self.n)
            new = self.set_point + v * dt
            clipped = np.clip(new, self.lower, self.upper)
            v = np.where(clipped != new, 0.0, v)
            self.set_point, self.velocity = clipped, v
            self._tool = np.asarray(self.tool_position(clipped), dtype=float)
        return self.set_point.copy(), self.velocity.copy()

    @property
    def stopped(self) -> bool:
        """Whether the set-point is at rest."""
        return not self.velocity.any()

    # -- effort -----------------------------------------------------------------------
    def bound_effort(self, effort: np.ndarray, gravity: np.ndarray) -> np.ndarray:
        """The command's feed-forward ``effort`` (n,) N m clipped, per joint, to
        ``|gravity| + effort_margin x effort_limit`` in size, ``gravity`` (n,) N m being
        the gravity torque at the measured joints: a sender may feed gravity forward
        (and a little more), not drive the arm by its effort.

        >>> drive = Drive(velocity_limit=[1.0], lower=[-1.0], upper=[1.0],
        ...               effort_limit=[100.0], tool_position=lambda q: np.zeros(3))
        >>> drive.bound_effort(np.array([80.0]), np.array([20.0]))   # 20 + 0.1 x 100
        array([30.])
        """
        bound = np.abs(gravity) + self.settings.effort_margin * self.effort_limit
        return np.clip(effort, -bound, bound)
