"""Tests for robo_teleop.core.device.potentiometer: wiper divider, ADC, noise, inverse."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.device.potentiometer import (
    Potentiometer,
    adc_to_angle,
    adc_to_voltage,
    angle_to_adc,
    voltage_to_adc,
    wiper_voltage,
    wiper_voltage_to_angle,
)

RANGE = (-2.618, 2.618)     # 300 degrees of electrical travel
PARAMS = dict(angle_range=RANGE, v_in=5.0, v_ref=5.0, bits=12)


def test_wiper_divider_hand_computed():
    # Quarter of the travel: R1 / R_all = 0.25 -> 1.25 V of 5 V.
    quarter = RANGE[0] + 0.25 * (RANGE[1] - RANGE[0])
    assert wiper_voltage(quarter, angle_range=RANGE, v_in=5.0) == pytest.approx(1.25)
    # Another supply: 3.3 V, wiper at 90 % of a 0..270 degree track.
    assert wiper_voltage(math.radians(243), angle_range=(0.0, math.radians(270)),
                         v_in=3.3) == pytest.approx(2.97)


def test_finite_range_clips_at_the_ends():
    v = wiper_voltage([-4.0, RANGE[0], RANGE[1], 4.0], angle_range=RANGE, v_in=5.0)
    np.testing.assert_allclose(v, [0.0, 0.0, 5.0, 5.0])
    codes = angle_to_adc([-4.0, 4.0], **PARAMS)
    np.testing.assert_array_equal(codes, [0, 4095])
    assert adc_to_angle(0, **PARAMS) == pytest.approx(RANGE[0])


def test_adc_hand_computed():
    # 12 bits over 5 V: LSB = 5 / 4096 = 1.2207 mV; 1.0 V -> 819.2 -> 819
    assert voltage_to_adc(1.0, bits=12, v_ref=5.0) == 819
    assert adc_to_voltage(819, bits=12, v_ref=5.0) == pytest.approx(819 * 5.0 / 4096)
    # 8 bits over 3.3 V with V_in = 5 V would saturate above 3.3 V
    assert voltage_to_adc(4.0, bits=8, v_ref=3.3) == 255
    # angle 0 is mid travel: 2.5 V -> code 2048
    assert angle_to_adc(0.0, **PARAMS) == 2048


@settings(max_examples=200, deadline=None)
@given(st.floats(RANGE[0], RANGE[1]))
def test_round_trip_within_half_an_lsb(angle):
    code = angle_to_adc(angle, **PARAMS)
    lsb_angle = (RANGE[1] - RANGE[0]) / 4096
    # the top code is clipped at 4095, so allow one LSB there
    tol = lsb_angle if code == 4095 else 0.5 * lsb_angle
    assert abs(adc_to_angle(code, **PARAMS) - angle) <= tol + 1e-12


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 5.0))
def test_voltage_angle_inverse(v):
    angle = wiper_voltage_to_angle(v, angle_range=RANGE, v_in=5.0)
    assert wiper_voltage(angle, angle_range=RANGE, v_in=5.0) == pytest.approx(v, abs=1e-12)


def test_noise_statistics():
    rng = np.random.default_rng(0)
    lsb = 5.0 / 4096
    angle = np.full(20000, 0.3)
    codes = angle_to_adc(angle, noise_std=2e-3, rng=rng, **PARAMS)
    clean = angle_to_adc(0.3, **PARAMS)
    assert abs(codes.mean() - clean) < 0.6          # unbiased to the rounding
    assert codes.std() == pytest.approx(2e-3 / lsb, rel=0.1)
    # no noise: every reading the same
    assert np.all(angle_to_adc(angle, **PARAMS) == clean)


def test_dataclass_matches_functions():
    pot = Potentiometer(angle_min=RANGE[0], angle_max=RANGE[1], v_in=5.0, v_ref=5.0, bits=12,
                        noise_std=0.0)
    assert pot.read(0.7) == angle_to_adc(0.7, **PARAMS)
    assert pot.to_angle(1000) == pytest.approx(adc_to_angle(1000, **PARAMS))
    assert pot.angle_resolution == pytest.approx((RANGE[1] - RANGE[0]) / 4096)


def test_bad_input():
    with pytest.raises(ValueError, match='rng must be a numpy Generator'):
        angle_to_adc(0.0, noise_std=1e-3, **PARAMS)
    with pytest.raises(ValueError, match='noise_std must be >= 0'):
        angle_to_adc(0.0, noise_std=-1.0, **PARAMS)
    with pytest.raises(ValueError, match='angle_range must be'):
        wiper_voltage(0.0, angle_range=(1.0, -1.0), v_in=5.0)
    with pytest.raises(ValueError, match=r'angle_range must have shape \(2\)'):
        wiper_voltage(0.0, angle_range=(1.0,), v_in=5.0)
    with pytest.raises(ValueError, match='v_in must be > 0'):
        wiper_voltage(0.0, angle_range=RANGE, v_in=0.0)
    with pytest.raises(ValueError, match='bits must be an integer'):
        voltage_to_adc(1.0, bits=12.5, v_ref=5.0)
    with pytest.raises(ValueError, match=r'code must be integers in \[0, 4095\]'):
        adc_to_angle(4096, **PARAMS)
    with pytest.raises(ValueError, match='angle contains NaN'):
        angle_to_adc(float('nan'), **PARAMS)
    with pytest.raises(ValueError, match='v_ref must be > 0'):
        Potentiometer(angle_min=-1, angle_max=1, v_in=5.0, v_ref=-5.0, bits=12)
