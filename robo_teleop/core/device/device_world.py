"""The master device's physical world: the simulated Touch and the operator's hand on it.

The hand is part of the world, not of the driver: a spring-damper
(:class:`~robo_teleop.core.device.virtual_hand.VirtualHand`) between where the
operator means the handle to be and the *true* handle pose and twist. So the
world is stepped as one: at each step the operator source gives the hand's
target, the hand sets its wrench on the handle, and the simulated device
integrates to the step's end. The driver stays outside: it writes amplifier
commands to :attr:`DeviceWorld.backend` (held there, as hardware holds them)
and reads the encoder registers and pot codes it gives.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from robo_teleop.core.device.device_backend import SimulatedTouchBackend
from robo_teleop.core.device.haptic_device import TouchParameters
from robo_teleop.core.device.virtual_hand import BUTTON_NAMES, VirtualHand
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = ['DeviceWorld', 'OperatorSource']

#: The operator: session time (s) -> target position (3,) (m), velocity (3,) (m/s) and the
#: buttons in ``BUTTON_NAMES`` order (e.g. a ``robo_teleop.operators`` source's ``sample``).
OperatorSource = Callable[[float], tuple[np.ndarray, np.ndarray, tuple[bool, ...]]]


class DeviceWorld:
    """The simulated Touch with the operator's hand pulling its handle, stepped together.

    ``params`` is the device table; ``source`` the operator (see
    :data:`OperatorSource`), whose clock starts at :meth:`start_session` (until
    then it is sampled at 0: the hand holds at the session's start);
    ``hand`` the hand's gains; ``start`` (3,) (m) the target before the first
    step. The hand keeps the handle's starting orientation as its target.
    World time :attr:`t` (s) starts at 0 with the object.

    :meth:`advance` brings the world ``dt`` s on in equal steps of at most
    ``max_step`` s (a late cycle is several steps, the hand pulling at each):
    per step the source is sampled at the step's end, the hand's wrench
    (:meth:`VirtualHand.wrench` on the true handle) is applied, and the
    backend integrates (motors, capstans, dynamics, encoders) with the
    amplifiers holding the last command written to :attr:`backend`.

    >>> from robo_teleop.config.device import load_device_config
    >>> params = load_device_config()
    >>> home = params.home_position
    >>> def push_y(t):                  # the operator: a target 10 mm along +y, at rest
    ...     return home + np.array([0.0, 0.01, 0.0]), np.zeros(3), (False, False, False)
    >>> world = DeviceWorld(params, push_y, VirtualHand(stiffness=300.0, damping=3.0), home,
    ...                     max_step=0.002, rng=np.random.default_rng(0))
    >>> world.start_session()
    >>> for _ in range(100):
    ...     world.advance(0.001)
    >>> round(world.t, 6), bool(world.backend.handle_pose()[1, 3] > home[1])
    (0.1, True)
    >>> bool(world.hand_force[1] > 0.0), world.buttons
    (True, (False, False, False))
    """

    def __init__(self, params: TouchParameters, source: OperatorSource, hand: VirtualHand,
                 start, *, max_step: float, rng: np.random.Generator | None = None) -> None:
        max_step = as_finite_scalar(max_step, 'max_step')
        if max_step <= 0.0:
            raise ValueError(f'max_step must be > 0, got {max_step}')
        self.max_step = max_step
        # The world steps in steps of at most max_step; a backend at a slower table rate
        # would split each of them again.
        self.backend = SimulatedTouchBackend(
            dataclasses.replace(params, rate_hz=1.0 / max_step), rng=rng)
        self.hand = hand
        self.source = source
        self.t = 0.0                                   #: world time (s)
        self.session_start: float | None = None        #: world time the operator's clock began
        self.target = as_finite_array(start, 'start', (3,)).copy()   #: the hand's last target
        self.hand_force = np.zeros(3)                  #: the hand's last force (N) on the handle
        self.buttons: tuple[bool, ...] = (False,) * len(BUTTON_NAMES)
        self._hand_rotation = self.backend.handle_pose()[:3, :3].copy()
        self.backend.step(0.0)                         # the backend's clock starts with ours

    def start_session(self) -> None:
        """Start the operator's clock now (world time :attr:`t`)."""
        self.session_start = self.t

    def session_time(self) -> float:
        """The operator's clock (s): world time since :meth:`start_session`, 0 before it."""
        return 0.0 if self.session_start is None else self.t - self.session_start

    def advance(self, dt: float) -> None:
        """Bring the hand and the device ``dt`` s (> 0) on; sets :attr:`t`, :attr:`target`,
        :attr:`hand_force` and :attr:`buttons` to the last step's."""
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0, got {dt}')
        steps = max(1, math.ceil(dt / self.max_step - 1e-9))
        t_start, session_start = self.t, self.session_start
        backend, wrench, sample = self.backend, self.hand.wrench, self.source
        dynamics, rotation = backend.dynamics, self._hand_rotation
        for k in range(1, steps + 1):
            t = t_start + dt * k / steps
            target, velocity, buttons = sample(
                0.0 if session_start is None else t - session_start)
            # The hand feels the true handle (the model's state), not the driver's estimate.
            w = wrench(target, velocity, rotation, dynamics.handle_pose(),
                       dynamics.handle_twist())
            backend.apply_hand_wrench(w)
            backend.step(t)
            self.t = t
        self.target, self.hand_force, self.buttons = target, w[:3], buttons

    def tracking_error(self) -> float:
        """Distance (m) from the hand's last target to the true handle position."""
        return float(np.linalg.norm(self.target - self.backend.handle_pose()[:3, 3]))
