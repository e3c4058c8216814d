"""DC brush motor and the current amplifier that drives it.

Motor (armature circuit and torque):

    V = L di/dt + R i + k_v w,        tau = k_t i

With ``V`` and ``w`` held over a step ``dt`` this is a linear first-order
ODE in ``i`` with time constant ``L / R`` (a fraction of a millisecond for a
small motor: stiff at a 1 kHz loop, where explicit Euler would blow up). Its
exact solution is used instead:

    i(t + dt) = i_ss + (i(t) - i_ss) exp(-R dt / L),   i_ss = (V - k_v w) / R

Current amplifier (current drive): torque is proportional to current, not
voltage, so the driver commands a current. The notes' amplifier sets
``i = V_command / R_sense``, and the amplifier saturates at its current
limit. Its inner current loop is modelled by its net effect: the output
voltage ``R i_cmd + k_v w + K (i_cmd - i)`` (feed-forward plus a
proportional loop of gain ``K`` V/A), clipped at the supply voltage, so the
current follows the command with time constant ``L / (R + K)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.validation import (
    as_finite_array,
    as_non_negative_scalar,
    as_positive_scalar,
)

__all__ = [
    'CurrentAmplifier',
    'DCMotor',
    'back_emf',
    'command_voltage_to_current',
    'current_to_command_voltage',
    'current_to_torque',
    'motor_current_step',
    'torque_to_current',
]






def _out(x: np.ndarray):
    return float(x) if x.ndim == 0 else x


def back_emf(omega, *, k_v: float):
    """Back-emf (V) ``k_v w`` at motor speed ``omega`` (rad/s); ``k_v`` in V s/rad.

    >>> back_emf(100.0, k_v=0.02)
    2.0
    """
    return _out(as_finite_array(omega, 'omega') * as_positive_scalar(k_v, 'k_v'))


def current_to_torque(current, *, k_t: float):
    """Motor torque (N m) ``tau = k_t i``; ``k_t`` in N m/A.

    >>> current_to_torque(0.5, k_t=0.02)
    0.01
    """
    return _out(as_finite_array(current, 'current') * as_positive_scalar(k_t, 'k_t'))


def torque_to_current(torque, *, k_t: float):
    """Armature current (A) for a motor torque: ``i = tau / k_t``.

    >>> torque_to_current(0.01, k_t=0.02)
    0.5
    """
    return _out(as_finite_array(torque, 'torque') / as_positive_scalar(k_t, 'k_t'))


def current_to_command_voltage(current, *, r_sense: float):
    """Amplifier command voltage (V) for a current (A): ``V_cmd = i R_sense``.

    >>> current_to_command_voltage(0.5, r_sense=2.0)
    1.0
    """
    return _out(as_finite_array(current, 'current') * as_positive_scalar(r_sense, 'r_sense'))


def command_voltage_to_current(v_command, *, r_sense: float, current_limit: float):
    """Current (A) an amplifier sets for ``v_command`` (V): ``V_cmd / R_sense``, saturated.

    >>> command_voltage_to_current([1.0, 5.0, -5.0], r_sense=2.0, current_limit=1.0)
    array([ 0.5,  1. , -1. ])
    """
    v = as_finite_array(v_command, 'v_command')
    limit = as_positive_scalar(current_limit, 'current_limit')
    return _out(np.clip(v / as_positive_scalar(r_sense, 'r_sense'), -limit, limit))


def motor_current_step(current, voltage, omega, dt: float, *, resistance: float,
                       inductance: float, k_v: float):
    """Armature current (A) after ``dt`` s of terminal ``voltage`` (V) at speed ``omega`` (rad/s).

    Exact solution of ``V = L di/dt + R i + k_v w`` with ``V`` and ``w``
    constant over the step: stable for any ``dt``, whatever ``L / R``.
    ``inductance = 0`` gives the steady state at once. Element-wise.

    >>> motor_current_step(0.0, 4.0, 0.0, 1.0, resistance=4.0, inductance=1e-3, k_v=0.02)
    1.0
    >>> round(motor_current_step(0.0, 4.0, 0.0, 2.5e-4, resistance=4.0, inductance=1e-3,
    ...                          k_v=0.02), 6)   # one time constant: 1 - 1/e
    0.632121
    """
    i = as_finite_array(current, 'current')
    v = as_finite_array(voltage, 'voltage')
    w = as_finite_array(omega, 'omega')
    dt = as_positive_scalar(dt, 'dt')
    r = as_positive_scalar(resistance, 'resistance')
    inductance = as_non_negative_scalar(inductance, 'inductance')
    i_ss = (v - as_positive_scalar(k_v, 'k_v') * w) / r
    decay = math.exp(-r * dt / inductance) if inductance > 0.0 else 0.0
    return _out(i_ss + (i - i_ss) * decay)


@dataclass(frozen=True)
class DCMotor:
    """DC brush motor: ``resistance`` (ohm), ``inductance`` (H), ``k_t`` (N m/A), ``k_v`` (V s/rad).

    >>> m = DCMotor(resistance=4.0, inductance=5e-4, k_t=0.02, k_v=0.02)
    >>> m.steady_current(voltage=2.0, omega=0.0), m.torque(0.5)
    (0.5, 0.01)
    """

    resistance: float
    inductance: float
    k_t: float
    k_v: float

    def __post_init__(self) -> None:
        as_positive_scalar(self.resistance, 'resistance')
        as_non_negative_scalar(self.inductance, 'inductance')
        as_positive_scalar(self.k_t, 'k_t')
        as_positive_scalar(self.k_v, 'k_v')

    @property
    def time_constant(self) -> float:
        """Electrical time constant ``L / R`` (s)."""
        return self.inductance / self.resistance

    def steady_current(self, *, voltage, omega):
        """Steady-state current (A) ``(V - k_v w) / R``."""
        v = as_finite_array(voltage, 'voltage')
        return _out((v - self.k_v * as_finite_array(omega, 'omega')) / self.resistance)

    def torque(self, current):
        """Motor torque (N m) ``k_t i``."""
        return current_to_torque(current, k_t=self.k_t)

    def current_step(self, current, voltage, omega, dt: float):
        """Current (A) after ``dt`` s of ``voltage`` at ``omega``: :func:`motor_current_step`."""
        return motor_current_step(current, voltage, omega, dt, resistance=self.resistance,
                                  inductance=self.inductance, k_v=self.k_v)


@dataclass(frozen=True)
class CurrentAmplifier:
    """Current-drive amplifier: ``i_cmd = V_cmd / R_sense``, saturated at ``current_limit``.

    ``r_sense`` (ohm: the command is ``R_sense`` volts per ampere),
    ``current_limit`` (A), ``supply_voltage`` (V), ``loop_gain`` (V/A) of
    the inner current loop.

    >>> amp = CurrentAmplifier(r_sense=1.0, current_limit=1.0, supply_voltage=12.0,
    ...                        loop_gain=200.0)
    >>> m = DCMotor(resistance=4.0, inductance=5e-4, k_t=0.02, k_v=0.02)
    >>> amp.command_current(2.5), round(amp.drive(m, 0.0, 0.5, 0.0, 1e-3), 6)
    (1.0, 0.5)
    """

    r_sense: float
    current_limit: float
    supply_voltage: float
    loop_gain: float

    def __post_init__(self) -> None:
        as_positive_scalar(self.r_sense, 'r_sense')
        as_positive_scalar(self.current_limit, 'current_limit')
        as_positive_scalar(self.supply_voltage, 'supply_voltage')
        as_non_negative_scalar(self.loop_gain, 'loop_gain')

    def command_current(self, v_command):
        """Commanded current (A) for ``v_command`` (V), saturated at the limit."""
        return command_voltage_to_current(v_command, r_sense=self.r_sense,
                                          current_limit=self.current_limit)

    def drive(self, motor: DCMotor, current, v_command, omega, dt: float):
        """Motor current (A) after ``dt`` s of this amplifier driving ``motor`` at ``omega``.

        ``current`` is the armature current at the start of the step. While
        the output voltage is inside the supply, the loop is linear and its
        exact solution is used (time constant ``L / (R + K)``); when it would
        exceed the supply, the motor sees the supply voltage for the step,
        and the current stops at the command once it reaches it (the loop
        leaves saturation there). Element-wise over motors.
        """
        i = as_finite_array(current, 'current')
        w = as_finite_array(omega, 'omega')
        v = as_finite_array(v_command, 'v_command')
        dt = as_positive_scalar(dt, 'dt')
        shape = np.broadcast_shapes(i.shape, w.shape, v.shape)
        i, w, v = (np.broadcast_to(x, shape).astype(float) for x in (i, w, v))
        return _out(self.drive_unchecked(motor, i, v, w, dt))

    def drive_unchecked(self, motor: DCMotor, current: np.ndarray, v_command: np.ndarray,
                        omega: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`drive` for the hot path: no validation; float arrays of one shape, ``dt > 0``."""
        i = current
        limit = self.current_limit
        i_cmd = np.clip(v_command / self.r_sense, -limit, limit)
        w = omega
        r, k = motor.resistance, self.loop_gain
        feed_forward = r * i_cmd + motor.k_v * w
        v_start = feed_forward + k * (i_cmd - i)
        tau = motor.inductance / (r + k)
        decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
        i_linear = i_cmd + (i - i_cmd) * decay
        saturated = np.abs(v_start) > self.supply_voltage
        if np.any(saturated):
            v_sat = np.clip(v_start, -self.supply_voltage, self.supply_voltage)
            i_ss = (v_sat - motor.k_v * w) / r
            open_decay = math.exp(-r * dt / motor.inductance) if motor.inductance > 0.0 else 0.0
            i_open = i_ss + (i - i_ss) * open_decay
            # The loop takes over again when the current reaches the command.
            overshoot = (i_open - i_cmd) * (i - i_cmd) < 0.0
            i_open = np.where(overshoot, i_cmd, i_open)
            i_linear = np.where(saturated, i_open, i_linear)
        return i_linear

    def drive_one_unchecked(self, motor: DCMotor, current: float, v_command: float,
                            omega: float, dt: float) -> float:
        """:meth:`drive_unchecked` for one motor in plain floats (numpy calls on 3-vectors cost
        the 1 kHz loop more than the arithmetic): no validation, ``dt > 0``."""
        i = current
        limit = self.current_limit
        i_cmd = min(max(v_command / self.r_sense, -limit), limit)
        r, k = motor.resistance, self.loop_gain
        v_start = r * i_cmd + motor.k_v * omega + k * (i_cmd - i)
        tau = motor.inductance / (r + k)
        decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
        if abs(v_start) <= self.supply_voltage:
            return i_cmd + (i - i_cmd) * decay
        v_sat = min(max(v_start, -self.supply_voltage), self.supply_voltage)
        i_ss = (v_sat - motor.k_v * omega) / r
        open_decay = math.exp(-r * dt / motor.inductance) if motor.inductance > 0.0 else 0.0
        i_open = i_ss + (i - i_ss) * open_decay
        # The loop takes over again when the current reaches the command.
        return i_cmd if (i_open - i_cmd) * (i - i_cmd) < 0.0 else i_open

    def output_voltage(self, motor: DCMotor, current, v_command, omega):
        """Terminal voltage (V) the amplifier applies now, inside the supply."""
        i = as_finite_array(current, 'current')
        i_cmd = np.asarray(self.command_current(v_command), dtype=float)
        v = (motor.resistance * i_cmd + motor.k_v * as_finite_array(omega, 'omega')
             + self.loop_gain * (i_cmd - i))
        return _out(np.clip(v, -self.supply_voltage, self.supply_voltage))
