"""What the master_device driver talks to: a hardware backend, simulated or real.

The driver sees only what the hardware gives: raw encoder counter registers,
potentiometer ADC codes, and amplifier command voltages going out. A
:class:`DeviceBackend` is that interface; :class:`SimulatedTouchBackend`
implements it over the device model (dynamics, capstans, motors, amplifiers,
encoders, pots) plus the operator's hand force, so a driver for a real
device can replace it without touching the node.

:class:`TouchDriver` is the driver's side of the conversions, shared by the
node and the tests: registers and codes -> joint angles and velocities
(unwrapping, calibration, low-pass at the measured dt), pose and twist, and
force feedback ``F -> tau = J^T F -> motor current -> amplifier volts``,
saturated so that the force at the handle never exceeds ``peak_force``.
"""
from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from robo_teleop.core.device.encoder import (
    QuadratureCounter,
    calibrate_zero_counts,
)
from robo_teleop.core.device.haptic_device import (
    DeviceDynamics,
    TouchParameters,
    _pose_and_jacobian,
    positional_jacobian,
)
from robo_teleop.core.math.filters import LowPassFilter
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, as_finite_vector

__all__ = ['DeviceBackend', 'SimulatedTouchBackend', 'TouchDriver']


@runtime_checkable
class DeviceBackend(Protocol):
    """The hardware a master_device driver needs: three encoders, three pots, three amps."""

    def read_encoder_counts(self) -> np.ndarray:
        """Raw counter registers (3,) (int64, in ``[0, 2**counter_bits)``), one per motor."""

    def read_pot_adc(self) -> np.ndarray:
        """ADC codes (3,) (int64) of the gimbal potentiometers."""

    def write_amplifier_commands(self, volts) -> None:
        """Set the amplifiers' command voltages (3,) (V); held until the next write."""

    def step(self, t: float) -> None:
        """Bring the hardware to time ``t`` (s): a simulation integrates up to it."""


class SimulatedTouchBackend:
    """The modelled Touch as a :class:`DeviceBackend`, plus the hand pushing on the handle.

    Starts at rest at ``q0`` (default: home, as if taken out of the inkwell)
    with the counter registers at ``initial_raw`` (default 0: counters
    reset at power-on). The first :meth:`step` only sets the clock; each
    later one integrates the measured interval in steps of at most
    ``1 / rate_hz``: amplifier -> motor current (exact RL step) -> torque
    through the capstan -> device dynamics; then the encoder counters track
    the motor shafts. Pots are sampled (with noise from ``rng``) when read.

    >>> from robo_teleop.config.device import load_device_config
    >>> params = load_device_config()
    >>> dev = SimulatedTouchBackend(params, rng=np.random.default_rng(0))
    >>> dev.apply_hand_force([0.0, 1.0, 0.0])
    >>> for k in range(101):
    ...     dev.step(k * 1e-3)
    >>> bool(dev.handle_pose()[1, 3] > 0.0)      # pushed along +y, it moved along +y
    True
    """

    def __init__(self, params: TouchParameters, *, q0=None, initial_raw=None,
                 rng: np.random.Generator | None = None) -> None:
        self.params = params
        self.dynamics = DeviceDynamics(params, q0)
        self.rng = rng if rng is not None else np.random.default_rng()
        raw = np.zeros(3, dtype=np.int64) if initial_raw is None else np.asarray(initial_raw)
        if raw.shape != (3,):
            raise ValueError(f'initial_raw must have shape (3,), got {raw.shape}')
        motor_angles = self._motor_angles()
        self.counters = [QuadratureCounter(cycles_per_rev=params.cycles_per_rev,
                                           counter_bits=params.counter_bits,
                                           angle=float(motor_angles[i]),
                                           initial_raw=int(raw[i]))
                         for i in range(3)]
        self._gain = params.motor_direction * params.ratio     # motor angle per joint angle
        self._torque_per_amp = self._gain * params.transmission_efficiency * params.motor.k_t
        self._gain_list = self._gain.tolist()
        self._torque_per_amp_list = self._torque_per_amp.tolist()
        self._volts_list = [0.0, 0.0, 0.0]
        self._pot_noise = np.array([pot.noise_std for pot in params.potentiometers])
        self.currents = np.zeros(3)
        self._volts = np.zeros(3)
        self._hand_wrench = np.zeros(6)        # [force; torque] of the hand at the handle
        self._t: float | None = None

    # -- the DeviceBackend interface ------------------------------------------------------
    def read_encoder_counts(self) -> np.ndarray:
        return np.array([c.raw for c in self.counters], dtype=np.int64)

    def read_pot_adc(self) -> np.ndarray:
        q = self.dynamics.q
        noise = self.rng.standard_normal(3) * self._pot_noise
        return np.array([pot.read_unchecked(float(q[3 + i]), float(noise[i]))
                         for i, pot in enumerate(self.params.potentiometers)], dtype=np.int64)

    def write_amplifier_commands(self, volts) -> None:
        self._volts = as_finite_vector(volts, 'volts', 3).copy()
        self._volts_list = self._volts.tolist()

    def step(self, t: float) -> None:
        t = as_finite_scalar(t, 't')
        if self._t is None:
            self._t = t
            return
        dt = t - self._t
        if dt < 0.0:
            raise ValueError(f't must not go backwards: got {t} after {self._t}')
        if dt == 0.0:
            return
        p = self.params
        n = max(1, math.ceil(dt * p.rate_hz - 1e-9))
        h = dt / n
        wrench = self._hand_wrench
        drive = p.amplifier.drive_one_unchecked
        motor, dynamics = p.motor, self.dynamics
        gain, torque_per_amp, volts = self._gain_list, self._torque_per_amp_list, self._volts_list
        currents = self.currents.tolist()
        for _ in range(n):
            qd = dynamics.qd.tolist()
            currents = [drive(motor, currents[j], volts[j], gain[j] * qd[j], h)
                        for j in range(3)]
            dynamics.step_unchecked(h, [torque_per_amp[j] * currents[j] for j in range(3)],
                                    wrench)
        self.currents = np.array(currents)
        for counter, angle in zip(self.counters, self._motor_angles()):
            counter.track(float(angle))
        self._t = t

    # -- the physical world around the device ---------------------------------------------
    def apply_hand_force(self, force, torque=None) -> None:
        """Set the force (3,) (N) and torque (3,) (N m) the hand applies at the handle,
        in ``master_base``; held until the next call."""
        self._hand_wrench = np.concatenate([
            as_finite_vector(force, 'force', 3),
            np.zeros(3) if torque is None else as_finite_vector(torque, 'torque', 3)])

    def apply_hand_wrench(self, wrench) -> None:
        """Set the hand's wrench ``[force; torque]`` (6,) (N, N m) at the handle in
        ``master_base`` (:meth:`apply_hand_force` in one vector); held until the next call."""
        self._hand_wrench = as_finite_vector(wrench, 'wrench', 6).copy()

    @property
    def joint_positions(self) -> np.ndarray:
        """True joint angles (6,) (rad): the model's state, not a measurement."""
        return self.dynamics.q.copy()

    @property
    def joint_velocities(self) -> np.ndarray:
        """True joint rates (6,) (rad/s)."""
        return self.dynamics.qd.copy()

    def handle_pose(self) -> np.ndarray:
        """True pose (4, 4) of the handle in ``master_base`` (for the hand model and tests)."""
        return self.dynamics.handle_pose()

    def handle_twist(self) -> np.ndarray:
        """True twist ``[v; w]`` (6,) of the handle."""
        return self.dynamics.handle_twist()

    def _motor_angles(self) -> np.ndarray:
        return self.params.motor_direction * self.params.ratio * self.dynamics.q[:3]


class TouchDriver:
    """Hardware readings -> joint state, pose, twist; handle force -> amplifier volts.

    Call :meth:`calibrate` once with the registers read at a known pose
    (default home: the Touch's inkwell), then :meth:`update` every cycle with
    the registers, the ADC codes and the time they were read.

    >>> from robo_teleop.config.device import load_device_config
    >>> params = load_device_config()
    >>> drv = TouchDriver(params)
    >>> drv.calibrate([65000, 12, 300])
    >>> q, qd = drv.update([65000, 12, 300], [2048, 2048, 2048], t=0.0)
    >>> np.degrees(q).round(1) + 0.0
    array([  0.,  45., -90.,   0.,   0.,   0.])
    """

    def __init__(self, params: TouchParameters) -> None:
        self.params = params
        self._gain = params.motor_direction * params.ratio   # motor angle per joint angle
        self._zero: np.ndarray | None = None
        self._last: tuple[np.ndarray, float] | None = None
        self._velocity = LowPassFilter(params.velocity_cutoff_hz)
        self._rad_per_count = 2.0 * math.pi / (4.0 * params.cycles_per_rev)
        self._gain_list = self._gain.tolist()
        self._torque_per_amp_list = (self._gain * params.transmission_efficiency
                                     * params.motor.k_t).tolist()
        # joint torque (N m) per amplifier volt: r_sense turns volts into amps
        self._torque_per_volt = (self._gain * params.transmission_efficiency * params.motor.k_t
                                 / params.amplifier.r_sense)
        self._kinematics_key: bytes | None = None
        self._kinematics: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def calibrated(self) -> bool:
        """Whether :meth:`calibrate` has been called (the encoders are relative)."""
        return self._zero is not None

    def calibrate(self, raw_counts, q_pose=None) -> None:
        """Take the registers ``raw_counts`` (3,) as read at the actuated pose ``q_pose``
        (3,) (rad; default home). Restarts the continuous counts and velocity filter."""
        raw = self._check_raw(raw_counts)
        q_pose = (np.array(self.params.geometry.home) if q_pose is None
                  else as_finite_array(q_pose, 'q_pose', (3,)))
        self._raw_list = raw.tolist()
        counts = raw.astype(float)
        self._counts_list = counts.tolist()
        self._zero = np.asarray(calibrate_zero_counts(
            counts, self._gain * q_pose, cycles_per_rev=self.params.cycles_per_rev))
        self._zero_list = np.broadcast_to(self._zero, (3,)).astype(float).tolist()
        self._last = None
        self._velocity.reset()

    def update(self, raw_counts, pot_adc, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (6,) (rad) and low-passed rates (6,) (rad/s) from one reading at ``t`` (s).

        Encoders give joints 1-3 (unwrapped counts -> motor angle -> capstan),
        pots give the gimbal joints 4-6. Velocities are differences over the
        measured interval, low-passed at ``velocity_cutoff_hz``; zero on the
        first update after calibration.
        """
        if self._zero is None:
            raise ValueError('TouchDriver.update before calibrate: the encoders are relative')
        raw = self._check_raw(raw_counts).tolist()
        adc = self._check_adc(pot_adc).tolist()
        t = as_finite_scalar(t, 't')
        if self._last is not None and t <= self._last[1]:
            raise ValueError(f't must increase: got {t} after {self._last[1]}')
        # unwrap_counts, inlined for the 1 kHz loop: the shortest way round the register
        modulus = 1 << self.params.counter_bits
        half = modulus >> 1
        prev, counts = self._raw_list, self._counts_list
        counts = [counts[j] + ((raw[j] - prev[j] + half) % modulus - half) for j in range(3)]
        self._raw_list, self._counts_list = raw, counts
        zero, gain, rad_per_count = self._zero_list, self._gain_list, self._rad_per_count
        q = np.array([*((counts[j] - zero[j]) * rad_per_count / gain[j] for j in range(3)),
                      *(pot.to_angle_unchecked(adc[i])
                        for i, pot in enumerate(self.params.potentiometers))])
        if self._last is None:
            qd = np.zeros(6)
            self._velocity.reset(qd)
        else:
            q_prev, t_prev = self._last
            qd = self._velocity.update_unchecked((q - q_prev) / (t - t_prev), t - t_prev)
        self._last = (q, t)
        return q, qd

    def _pose_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        # One evaluation per measured q: pose, twist and force feedback share it (read only).
        q = as_finite_vector(q, 'q', 6)
        key = q.tobytes()
        if key != self._kinematics_key:
            T, J = _pose_and_jacobian(q, self.params.geometry)
            T.setflags(write=False)
            J.setflags(write=False)
            self._kinematics, self._kinematics_key = (T, J), key
        return self._kinematics

    def handle_pose(self, q) -> np.ndarray:
        """Pose (4, 4) of ``master_handle`` in ``master_base`` for joints ``q`` (6,)."""
        return self._pose_and_jacobian(q)[0].copy()

    def handle_twist(self, q, qd) -> np.ndarray:
        """Twist ``[v; w]`` (6,) (m/s, rad/s) of the handle: ``J(q) qd``."""
        return self._pose_and_jacobian(q)[1] @ as_finite_vector(qd, 'qd', 6)

    def force_to_currents(self, q, force) -> np.ndarray:
        """Motor currents (3,) (A) that make ``force`` (3,) (N) at the handle, saturated.

        ``|F|`` is clipped to ``peak_force``; then ``tau = J_v^T F``, the
        capstan (``tau_m = tau / (eta N)``, with the motor direction) and
        ``i = tau_m / k_t``. If a current would exceed the amplifier limit all
        three are scaled down together: the force keeps its direction and
        only loses magnitude, so it never exceeds the peak. (With the default
        table the motors make at least 1.0 N in any direction anywhere in the
        workspace, 1.26-4.3 N at home depending on the direction.)
        """
        p = self.params
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._pose_and_jacobian(q)[1][:3, :3].tolist()
        f0, f1, f2 = as_finite_vector(force, 'force', 3).tolist()
        # Written out on three floats: numpy calls on 3-vectors cost the loop more.
        norm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if norm > p.peak_force:
            scale = p.peak_force / norm
            f0, f1, f2 = f0 * scale, f1 * scale, f2 * scale
        per_amp = self._torque_per_amp_list          # eta N k_t, with the motor direction
        i = [(a0 * f0 + b0 * f1 + c0 * f2) / per_amp[0],
             (a1 * f0 + b1 * f1 + c1 * f2) / per_amp[1],
             (a2 * f0 + b2 * f1 + c2 * f2) / per_amp[2]]
        worst = max(abs(i[0]), abs(i[1]), abs(i[2])) / p.amplifier.current_limit
        if worst > 1.0:
            i = [x / worst for x in i]
        return np.array(i)

    def force_to_amplifier_commands(self, q, force) -> np.ndarray:
        """Amplifier command voltages (3,) (V) for ``force`` (3,) (N) at joints ``q`` (6,)."""
        return self.force_to_currents(q, force) * self.params.amplifier.r_sense

    def force_to_commands(self, q, force) -> tuple[np.ndarray, np.ndarray]:
        """Amplifier command voltages (3,) (V) for ``force`` (3,) (N) at joints ``q`` (6,),
        and the joint torques (3,) (N m) they command (the joint states' effort)."""
        volts = self.force_to_currents(q, force) * self.params.amplifier.r_sense
        return volts, volts * self._torque_per_volt

    def commands_to_force(self, q, volts) -> np.ndarray:
        """Handle force (3,) (N) that amplifier commands ``volts`` (3,) (V) make statically
        at ``q`` (6,): :meth:`currents_to_force` of their currents ``volts / r_sense``."""
        p = self.params
        J = positional_jacobian(as_finite_vector(q, 'q', 6)[:3], p.geometry)
        tau = (as_finite_array(volts, 'volts', (3,)) / p.amplifier.r_sense * p.motor.k_t
               * self._gain * p.transmission_efficiency)
        return np.linalg.solve(J.T, tau)

    def currents_to_force(self, q, currents) -> np.ndarray:
        """Handle force (3,) (N) that motor ``currents`` (3,) (A) make statically at ``q`` (6,):
        ``F = J_v^-T tau`` (the inverse of :meth:`force_to_currents` below saturation)."""
        p = self.params
        J = positional_jacobian(as_finite_vector(q, 'q', 6)[:3], p.geometry)
        tau = (as_finite_array(currents, 'currents', (3,)) * p.motor.k_t * self._gain
               * p.transmission_efficiency)
        return np.linalg.solve(J.T, tau)

    def _check_raw(self, raw_counts) -> np.ndarray:
        raw = np.asarray(raw_counts)
        if raw.shape != (3,):
            raise ValueError(f'raw_counts must have shape (3,), got {raw.shape}')
        if raw.dtype.kind not in 'iu':
            raise ValueError(f'raw_counts must be integer registers, got {raw_counts!r}')
        top = 1 << self.params.counter_bits
        values = raw.tolist()
        if not all(0 <= v < top for v in values):
            raise ValueError(f'raw_counts must be in [0, {top}), got {values}')
        return raw.astype(np.int64)

    def _check_adc(self, pot_adc) -> np.ndarray:
        adc = np.asarray(pot_adc)
        if adc.shape != (3,):
            raise ValueError(f'pot_adc must have shape (3,), got {adc.shape}')
        if adc.dtype.kind not in 'iu':
            raise ValueError(f'pot_adc must be integer ADC codes, got {pot_adc!r}')
        for i, (code, pot) in enumerate(zip(adc.tolist(), self.params.potentiometers)):
            if not 0 <= code < (1 << pot.bits):
                raise ValueError(f'pot_adc[{i}] must be in [0, {1 << pot.bits}), got {code}')
        return adc
