"""The slave's joint servo: PD with feed-forward, torque saturation, hold on a stale command.

Course notes, "Control": a PD controller drives the joints to the commanded
state, and feed-forward compensates the robot's dynamics in advance (here the
caller's gravity torques and the effort sent with the command)::

    tau = K_p (q_d - q) + K_d (qdot_d - qdot) + tau_ff + g(q)
    tau = clip(tau, -tau_max, tau_max)          (actuator limitation)

per joint, with diagonal gains. The law is evaluated on every physics step
with the newest command; a command older than ``timeout_s`` is stale, and the
servo then holds the position it measured when the stream stopped (zero
velocity, no feed-forward), as a real joint controller does when its master
goes quiet. Times are whatever the caller measures (no constant dt).

The published joint angles come from an encoder: quantised to its
resolution, optionally with Gaussian noise (course notes, "Real robot":
sensor error). See :class:`EncoderModel`.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'EncoderModel',
    'JointServo',
    'pd_feedforward_torque',
    'quantize',
    'saturate_torque',
]


def pd_feedforward_torque(q_des, qdot_des, tau_ff, q, qdot, *, kp, kd) -> np.ndarray:
    """``tau = kp (q_des - q) + kd (qdot_des - qdot) + tau_ff`` (n,) N m, per joint.

    All arguments (n,) (or scalars broadcast to n): rad, rad/s, N m,
    N m/rad, N m s/rad.

    >>> pd_feedforward_torque([1.0], [0.0], [0.5], [0.9], [0.2], kp=[100.0], kd=[10.0]).round(9)
    array([8.5])
    """
    q = as_finite_array(q, 'q', (None,))
    n = q.shape
    args = {'q_des': q_des, 'qdot_des': qdot_des, 'tau_ff': tau_ff, 'qdot': qdot,
            'kp': kp, 'kd': kd}
    a = {k: np.broadcast_to(as_finite_array(v, k), n) if np.ndim(v) == 0
         else as_finite_array(v, k, n) for k, v in args.items()}
    return a['kp'] * (a['q_des'] - q) + a['kd'] * (a['qdot_des'] - a['qdot']) + a['tau_ff']


def saturate_torque(tau, limit) -> np.ndarray:
    """``tau`` (n,) clipped to ``[-limit, limit]`` per joint (limit (n,) > 0, may be inf).

    >>> saturate_torque([5.0, -30.0, 1.0], [10.0, 20.0, float('inf')])
    array([  5., -20.,   1.])
    """
    tau = as_finite_array(tau, 'tau', (None,))
    limit = _limits(limit, 'limit')
    if limit.shape not in ((), tau.shape) or np.any(np.isnan(limit)) or np.any(limit <= 0):
        raise ValueError(f'limit must be > 0 with shape () or {tau.shape}, got {limit!r}')
    return np.clip(tau, -limit, limit)


def quantize(q, resolution: float) -> np.ndarray:
    """``q`` rounded to the nearest multiple of ``resolution`` rad (0: unchanged).

    >>> quantize([0.12, -0.26], 0.1).round(12)
    array([ 0.1, -0.3])
    """
    q = as_finite_array(q, 'q')
    resolution = as_finite_scalar(resolution, 'resolution')
    if resolution < 0:
        raise ValueError(f'resolution must be >= 0 rad, got {resolution}')
    return q.copy() if resolution == 0.0 else np.round(q / resolution) * resolution


def _limits(value, name: str = 'torque_limit') -> np.ndarray:
    # inf is a legal limit (no saturation), so as_finite_array does not apply.
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} is not numeric: {value!r}') from None


def _gain(value, name: str, n: int) -> np.ndarray:
    arr = as_finite_array(value, name, (n,))
    if np.any(arr < 0):
        raise ValueError(f'{name} must be >= 0 for every joint, got {arr}')
    return arr


class JointServo:
    """PD + feed-forward joint servo of ``n`` joints with torque limits and a command timeout.

    ``kp`` (n,) N m/rad, ``kd`` (n,) N m s/rad, ``torque_limit`` (n,) N m
    (> 0, inf allowed), ``timeout_s`` > 0. Until the first command the servo
    holds where it first measures the arm.

    >>> servo = JointServo(kp=[100.0], kd=[10.0], torque_limit=[5.0], timeout_s=0.1)
    >>> servo.command([1.0], t=0.0)
    >>> servo.torque([0.9], [0.0], t=0.05).round(9)    # 10 N m, saturated to 5
    array([5.])
    >>> servo.torque([0.9], [0.0], t=0.2), servo.holding   # stale: hold 0.9
    (array([0.]), True)
    """

    def __init__(self, *, kp, kd, torque_limit, timeout_s: float) -> None:
        limit = _limits(torque_limit)
        if limit.ndim != 1 or limit.size == 0 or np.any(np.isnan(limit)) or np.any(limit <= 0):
            raise ValueError(f'torque_limit must be a vector of values > 0, got {torque_limit!r}')
        self.n = limit.shape[0]
        self.torque_limit = limit
        self.set_gains(kp, kd)
        self.set_timeout(timeout_s)
        self.interpolation_s = 0.0
        self._q_des = np.zeros(self.n)
        self._qdot_des = np.zeros(self.n)
        self._tau_ff = np.zeros(self.n)
        self._t_command = -math.inf
        self._hold: np.ndarray | None = None   # position held while the command is stale
        self.holding = True

    def set_gains(self, kp, kd) -> None:
        """New gains ``kp``, ``kd`` (n,) >= 0, applied from the next :meth:`torque`."""
        self.kp = _gain(kp, 'kp', self.n)
        self.kd = _gain(kd, 'kd', self.n)

    def set_timeout(self, timeout_s: float) -> None:
        """A command older than ``timeout_s`` s (> 0) makes the servo hold."""
        timeout_s = as_finite_scalar(timeout_s, 'timeout_s')
        if timeout_s <= 0:
            raise ValueError(f'timeout_s must be > 0 s, got {timeout_s}')
        self.timeout_s = timeout_s

    def set_interpolation(self, horizon_s: float) -> None:
        """Between commands, move the set-point on along the command's velocity for up to
        ``horizon_s`` s (>= 0; 0 holds it until the next command).

        For commands that come slower than the servo runs (a 500 Hz exchange, a 1 kHz
        servo): the set-point moves between them as the sender meant, instead of in
        steps. It never runs further than the horizon past a command.
        """
        horizon_s = as_finite_scalar(horizon_s, 'horizon_s')
        if horizon_s < 0:
            raise ValueError(f'horizon_s must be >= 0 s, got {horizon_s}')
        self.interpolation_s = horizon_s

    def command(self, position, velocity=None, effort=None, *, t: float) -> None:
        """Take a new set-point at time ``t`` s: ``position`` (n,) rad, optional
        ``velocity`` (n,) rad/s and feed-forward ``effort`` (n,) N m (default 0).
        Raises ValueError (and keeps the previous command) on bad input."""
        q_des = as_finite_array(position, 'position', (self.n,))
        qdot_des = (np.zeros(self.n) if velocity is None
                    else as_finite_array(velocity, 'velocity', (self.n,)))
        tau_ff = (np.zeros(self.n) if effort is None
                  else as_finite_array(effort, 'effort', (self.n,)))
        self._q_des, self._qdot_des, self._tau_ff = q_des, qdot_des, tau_ff
        self._t_command = as_finite_scalar(t, 't')

    def hold(self, q) -> None:
        """Drop the current command and hold position ``q`` (n,) rad until the next one."""
        self._hold = as_finite_array(q, 'q', (self.n,)).copy()
        self._t_command = -math.inf
        self.holding = True

    def command_age(self, t: float) -> float:
        """Seconds since the last command at time ``t`` (inf before the first one)."""
        return t - self._t_command

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The command to track at time ``t`` s: (position (n,) rad, interpolated along
        its velocity per :meth:`set_interpolation`; velocity (n,) rad/s; effort (n,)
        N m), or None when it is stale (older than ``timeout_s``; :attr:`holding` says
        so too). For a caller that shapes the set-point itself (the drive,
        :mod:`robo_teleop.core.teleop.drive`) before :meth:`pd`.

        >>> servo = JointServo(kp=[1.0], kd=[0.0], torque_limit=[5.0], timeout_s=0.1)
        >>> servo.set_interpolation(0.01); servo.command([1.0], [2.0], t=0.0)
        >>> servo.target(0.005)[0], servo.target(0.2)
        (array([1.01]), None)
        """
        if t - self._t_command > self.timeout_s:
            self.holding = True
            return None
        self._hold = None
        self.holding = False
        q_des = self._q_des
        if self.interpolation_s > 0.0:
            q_des = q_des + self._qdot_des * min(t - self._t_command, self.interpolation_s)
        return q_des, self._qdot_des, self._tau_ff

    def pd(self, q_des: np.ndarray, qdot_des: np.ndarray, tau_ff: np.ndarray | None,
           q: np.ndarray, qdot: np.ndarray, gravity: np.ndarray | None = None
           ) -> np.ndarray:
        """The servo law on a set-point the caller gives: saturated torques (n,) N m
        ``kp (q_des - q) + kd (qdot_des - qdot) + tau_ff + gravity`` (every argument
        (n,) or None for ``tau_ff``/``gravity``). Hot path: not checked.

        >>> JointServo(kp=[100.0], kd=[1.0], torque_limit=[5.0], timeout_s=0.1).pd(
        ...     np.array([0.02]), np.zeros(1), None, np.zeros(1), np.zeros(1))
        array([2.])
        """
        tau = self.kp * (q_des - q) + self.kd * (qdot_des - qdot)
        if tau_ff is not None:
            tau = tau + tau_ff
        if gravity is not None:
            tau = tau + gravity
        return np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)

    def torque(self, q: np.ndarray, qdot: np.ndarray, t: float,
               gravity: np.ndarray | None = None) -> np.ndarray:
        """Saturated joint torques (n,) N m for the measured ``q``, ``qdot`` (n,) at time
        ``t`` s, plus the caller's ``gravity`` torques (n,) if given.

        Hot path: the arguments are not checked (finite float arrays of shape (n,)).
        """
        if t - self._t_command > self.timeout_s:
            if self._hold is None:
                self._hold = np.array(q, dtype=float)
            self.holding = True
            tau = self.kp * (self._hold - q) - self.kd * qdot
        else:
            self._hold = None
            self.holding = False
            q_des = self._q_des
            if self.interpolation_s > 0.0:
                q_des = q_des + self._qdot_des * min(t - self._t_command, self.interpolation_s)
            tau = (self.kp * (q_des - q) + self.kd * (self._qdot_des - qdot)
                   + self._tau_ff)
        if gravity is not None:
            tau = tau + gravity
        return np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)

    @property
    def set_point(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The (position, velocity, effort) the servo tracks now (the hold when holding)."""
        if self.holding and self._hold is not None:
            return self._hold.copy(), np.zeros(self.n), np.zeros(self.n)
        return self._q_des.copy(), self._qdot_des.copy(), self._tau_ff.copy()


class EncoderModel:
    """What the joint encoders report for the true angles: ``quantize(q + noise, resolution)``.

    ``resolution`` rad per count (0: ideal), ``noise_std`` rad (0: none) of
    Gaussian noise added before quantisation (electrical noise and jitter at
    the edges dither the count). ``seed`` makes the noise reproducible.

    >>> EncoderModel(resolution=0.01).read(np.array([0.123, -0.456])).round(12)
    array([ 0.12, -0.46])
    """

    def __init__(self, *, resolution: float = 0.0, noise_std: float = 0.0,
                 seed: int | None = None) -> None:
        self.configure(resolution=resolution, noise_std=noise_std)
        self._rng = np.random.default_rng(seed)

    def configure(self, *, resolution: float, noise_std: float) -> None:
        """Change the resolution (rad, >= 0) and noise standard deviation (rad, >= 0)."""
        resolution = as_finite_scalar(resolution, 'resolution')
        noise_std = as_finite_scalar(noise_std, 'noise_std')
        if resolution < 0:
            raise ValueError(f'resolution must be >= 0 rad, got {resolution}')
        if noise_std < 0:
            raise ValueError(f'noise_std must be >= 0 rad, got {noise_std}')
        self.resolution, self.noise_std = resolution, noise_std

    def read(self, q: np.ndarray) -> np.ndarray:
        """Encoder angles (n,) rad for the true angles ``q`` (n,). Hot path: not checked."""
        if self.noise_std > 0.0:
            q = q + self._rng.normal(0.0, self.noise_std, q.shape)
        if self.resolution > 0.0:
            return np.round(q / self.resolution) * self.resolution
        return np.array(q, dtype=float)
