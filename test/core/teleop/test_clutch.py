"""Position scaling and clutching: no jump on re-engagement, offsets accumulate."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robo_teleop.core.math.rotations import rot_x, rot_y, rot_z
from robo_teleop.core.teleop.clutch import ClutchedScaling

vec = st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3).map(np.array)


@given(st.floats(0.1, 10), vec, vec, st.lists(vec, min_size=1, max_size=6))
def test_reengaging_never_moves_the_slave_target(mu, x0, s0, moves):
    m = ClutchedScaling(mu)
    m.engage(x0, s0)
    np.testing.assert_allclose(m.slave_target(x0), s0, atol=1e-12)
    x = x0
    for dx in moves:
        m.press_clutch(x)
        held = m.slave_target(x)
        x = x + dx                       # the hand repositions while clutched
        np.testing.assert_allclose(m.slave_target(x), held, atol=1e-12)
        m.release_clutch(x)
        np.testing.assert_allclose(m.slave_target(x), held, atol=1e-12)
        # and from here on the slave moves mu times the master motion
        np.testing.assert_allclose(m.slave_target(x + 0.01) - held, mu * 0.01, atol=1e-12)


def test_offset_accumulates_the_clutched_motion():
    m = ClutchedScaling(2.0)
    m.engage(np.zeros(3), np.zeros(3))
    m.press_clutch(np.zeros(3))
    m.release_clutch(np.array([0.05, 0.0, 0.0]))
    m.press_clutch(np.array([0.05, 0.0, 0.0]))
    m.release_clutch(np.array([0.10, 0.0, 0.0]))
    np.testing.assert_allclose(m.offset, [0.2, 0.0, 0.0])


def test_master_target_inverts_the_mapping():
    m = ClutchedScaling(3.0)
    m.engage(np.array([0.01, 0.02, 0.03]), np.array([0.5, 0.1, 0.4]))
    x = np.array([0.02, -0.01, 0.0])
    np.testing.assert_allclose(m.master_target(m.slave_target(x)), x)


def test_changing_mu_keeps_the_target():
    m = ClutchedScaling(2.0)
    m.engage(np.zeros(3), np.array([0.4, 0, 0.3]))
    x = np.array([0.01, 0.0, 0.0])
    before = m.slave_target(x)
    m.set_mu(4.0, x)
    np.testing.assert_allclose(m.slave_target(x), before)


def test_rotation_is_aligned_at_engage_and_not_scaled():
    m = ClutchedScaling(5.0)
    R_m, R_s = rot_z(0.3), rot_x(1.0)
    m.engage(np.zeros(3), np.zeros(3), master_rotation=R_m, slave_rotation=R_s)
    np.testing.assert_allclose(m.slave_orientation(R_m), R_s, atol=1e-12)
    # the handle turns 0.4 rad about master_base y: the tool turns 0.4 rad about slave_base y
    turned = m.slave_orientation(rot_y(0.4) @ R_m)
    np.testing.assert_allclose(turned, rot_y(0.4) @ R_s, atol=1e-12)


@pytest.mark.parametrize('mu, match', [(0.0, 'mu must be > 0'), (float('nan'), 'mu must be')])
def test_bad_scale_is_refused(mu, match):
    with pytest.raises(ValueError, match=match):
        ClutchedScaling(mu)


def test_nan_master_is_refused_at_engage():
    with pytest.raises(ValueError, match='master contains NaN'):
        ClutchedScaling(1.0).engage([np.nan, 0, 0], [0, 0, 0])
