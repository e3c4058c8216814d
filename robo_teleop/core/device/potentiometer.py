"""Rotary potentiometer read by an ADC: absolute angle, finite range, electrical noise.

The wiper divides the track: ``V_out = (R_1 / R_all) V_in``, and for a linear
track ``R_1 / R_all`` is the fraction of the electrical travel
``[angle_min, angle_max]`` the wiper has turned through. Past the ends of the
track the reading stays at 0 or ``V_in`` (finite range). An ADC of ``bits``
bits over ``[0, V_ref]`` rounds to the nearest code,
``code = round(V / LSB)`` with ``LSB = V_ref / 2**bits``, clipped to
``[0, 2**bits - 1]``: the quantisation error is within half an LSB.
Noise (the notes: "susceptible to electrical noise") is Gaussian on the
voltage, drawn from a numpy Generator the caller owns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, as_positive_scalar

__all__ = [
    'Potentiometer',
    'adc_to_angle',
    'adc_to_voltage',
    'angle_to_adc',
    'voltage_to_adc',
    'wiper_voltage',
    'wiper_voltage_to_angle',
]


def _check_range(angle_range) -> tuple[float, float]:
    lo, hi = as_finite_array(angle_range, 'angle_range', (2,))
    if not hi > lo:
        raise ValueError(f'angle_range must be [min, max] with max > min, got {angle_range}')
    return float(lo), float(hi)


def _check_bits(bits) -> int:
    if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)) or not 1 <= bits <= 32:
        raise ValueError(f'bits must be an integer in [1, 32], got {bits!r}')
    return int(bits)


def wiper_voltage(angle, *, angle_range, v_in: float):
    """Wiper voltage ``V_out = (R_1 / R_all) V_in`` (V) at ``angle`` (rad), clipped at the ends.

    >>> wiper_voltage(0.0, angle_range=(-2.5, 2.5), v_in=5.0)
    2.5
    >>> wiper_voltage([-3.0, 1.5], angle_range=(-2.5, 2.5), v_in=5.0)
    array([0., 4.])
    """
    angle = as_finite_array(angle, 'angle')
    lo, hi = _check_range(angle_range)
    v_in = as_positive_scalar(v_in, 'v_in')
    v = np.clip((angle - lo) / (hi - lo), 0.0, 1.0) * v_in
    return float(v) if v.ndim == 0 else v


def wiper_voltage_to_angle(voltage, *, angle_range, v_in: float):
    """Shaft angle (rad) of a wiper ``voltage`` (V): the inverse of :func:`wiper_voltage`.

    Voltages outside ``[0, V_in]`` map to the ends of the range.

    >>> wiper_voltage_to_angle(4.0, angle_range=(-2.5, 2.5), v_in=5.0)
    1.5
    """
    v = as_finite_array(voltage, 'voltage')
    lo, hi = _check_range(angle_range)
    v_in = as_positive_scalar(v_in, 'v_in')
    angle = lo + np.clip(v / v_in, 0.0, 1.0) * (hi - lo)
    return float(angle) if angle.ndim == 0 else angle


def voltage_to_adc(voltage, *, bits: int, v_ref: float):
    """ADC code (int) of ``voltage`` (V): nearest ``V 2**bits / V_ref``, in ``[0, 2**bits - 1]``.

    >>> voltage_to_adc(2.5, bits=10, v_ref=5.0)
    512
    >>> voltage_to_adc([-0.1, 0.0073, 6.0], bits=10, v_ref=5.0)
    array([   0,    1, 1023])
    """
    v = as_finite_array(voltage, 'voltage')
    bits = _check_bits(bits)
    v_ref = as_positive_scalar(v_ref, 'v_ref')
    code = np.clip(np.rint(v * (2 ** bits / v_ref)), 0, 2 ** bits - 1).astype(np.int64)
    return int(code) if code.ndim == 0 else code


def adc_to_voltage(code, *, bits: int, v_ref: float):
    """Voltage (V) a code stands for: ``code * V_ref / 2**bits``.

    >>> adc_to_voltage(512, bits=10, v_ref=5.0)
    2.5
    """
    c = as_finite_array(code, 'code')
    bits = _check_bits(bits)
    v_ref = as_positive_scalar(v_ref, 'v_ref')
    if np.any(c < 0) or np.any(c > 2 ** bits - 1) or np.any(c != np.round(c)):
        raise ValueError(f'code must be integers in [0, {2 ** bits - 1}], got {code!r}')
    v = c * (v_ref / 2 ** bits)
    return float(v) if v.ndim == 0 else v


def angle_to_adc(angle, *, angle_range, v_in: float, v_ref: float, bits: int,
                 noise_std: float = 0.0, rng: np.random.Generator | None = None):
    """ADC reading (int) of a potentiometer at ``angle`` (rad), with optional voltage noise.

    ``noise_std`` (V) is the standard deviation of Gaussian noise on the wiper
    voltage, drawn from ``rng`` (required when ``noise_std > 0``).

    >>> angle_to_adc(0.0, angle_range=(-2.5, 2.5), v_in=5.0, v_ref=5.0, bits=12)
    2048
    """
    v = np.asarray(wiper_voltage(angle, angle_range=angle_range, v_in=v_in))
    noise_std = as_finite_scalar(noise_std, 'noise_std')
    if noise_std < 0.0:
        raise ValueError(f'noise_std must be >= 0 V, got {noise_std}')
    if noise_std > 0.0:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f'rng must be a numpy Generator when noise_std > 0, got {rng!r}')
        v = v + rng.normal(0.0, noise_std, size=v.shape)
    return voltage_to_adc(v, bits=bits, v_ref=v_ref)


def adc_to_angle(code, *, angle_range, v_in: float, v_ref: float, bits: int):
    """Shaft angle (rad) of an ADC reading: the inverse of :func:`angle_to_adc` (to half an LSB).

    >>> round(adc_to_angle(3277, angle_range=(-2.5, 2.5), v_in=5.0, v_ref=5.0, bits=12), 4)
    1.5002
    """
    v = adc_to_voltage(code, bits=bits, v_ref=v_ref)
    return wiper_voltage_to_angle(v, angle_range=angle_range, v_in=v_in)


@dataclass(frozen=True)
class Potentiometer:
    """One potentiometer and its ADC channel; angles in rad, voltages in V.

    >>> pot = Potentiometer(angle_min=-2.5, angle_max=2.5, v_in=5.0, v_ref=5.0, bits=12)
    >>> pot.read(1.0), round(pot.to_angle(pot.read(1.0)), 4)
    (2867, 0.9998)
    """

    angle_min: float
    angle_max: float
    v_in: float
    v_ref: float
    bits: int
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        _check_range((self.angle_min, self.angle_max))
        as_positive_scalar(self.v_in, 'v_in')
        as_positive_scalar(self.v_ref, 'v_ref')
        _check_bits(self.bits)
        if not as_finite_scalar(self.noise_std, 'noise_std') >= 0.0:
            raise ValueError(f'noise_std must be >= 0 V, got {self.noise_std}')

    @property
    def angle_range(self) -> tuple[float, float]:
        """Electrical travel ``(angle_min, angle_max)`` (rad)."""
        return (self.angle_min, self.angle_max)

    @property
    def angle_resolution(self) -> float:
        """Angle (rad) per ADC code: ``(angle_max - angle_min) V_ref / (V_in 2**bits)``."""
        return (self.angle_max - self.angle_min) * self.v_ref / (self.v_in * 2 ** self.bits)

    def read(self, angle, rng: np.random.Generator | None = None):
        """ADC code(s) at ``angle`` (rad), noisy when ``noise_std > 0`` (needs ``rng``)."""
        return angle_to_adc(angle, angle_range=self.angle_range, v_in=self.v_in,
                            v_ref=self.v_ref, bits=self.bits, noise_std=self.noise_std, rng=rng)

    def to_angle(self, code):
        """Angle (rad) of ADC code(s)."""
        return adc_to_angle(code, angle_range=self.angle_range, v_in=self.v_in,
                            v_ref=self.v_ref, bits=self.bits)

    def read_unchecked(self, angle: float, noise: float = 0.0) -> int:
        """:meth:`read` for the hot path, no validation: ``angle`` (rad) a finite float,
        ``noise`` (V) the voltage noise sample to add (the caller draws it)."""
        travel = (angle - self.angle_min) / (self.angle_max - self.angle_min)
        v = min(max(travel, 0.0), 1.0) * self.v_in + noise
        top = (1 << self.bits) - 1
        return min(max(round(v * (1 << self.bits) / self.v_ref), 0), top)

    def to_angle_unchecked(self, code: int) -> float:
        """:meth:`to_angle` for the hot path, no validation: ``code`` an int in range."""
        travel = code * self.v_ref / ((1 << self.bits) * self.v_in)
        return self.angle_min + min(max(travel, 0.0), 1.0) * (self.angle_max - self.angle_min)
