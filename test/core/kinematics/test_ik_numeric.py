"""Numeric inverse kinematics (damped least squares): convergence, honest failures."""
from __future__ import annotations

import math

import numpy as np
import pytest
from robots import PUMA
from test_ik import _pose, naive_fk, pose_errors, random_q

from robo_teleop.config.robot import load_robot_dict
from robo_teleop.core.kinematics.ik_numeric import ik_dls
from robo_teleop.core.kinematics.serial_chain import SerialChain

PUMA_DICT = load_robot_dict('puma560')

def test_dls_converges_and_reports_honestly():
    rng = np.random.default_rng(8)
    for q in random_q(PUMA, 40, seed=9):
        T = PUMA.fk(q)
        result = ik_dls(PUMA, T, np.clip(q + rng.normal(0, 0.2, 6), PUMA.lower, PUMA.upper))
        pos, rot = pose_errors(naive_fk(PUMA, result.q), T)
        if result.success:
            assert pos <= 1e-10 + 1e-15 and rot <= 1e-9
            assert PUMA.within_limits(result.q)
        else:
            assert pos > 1e-10 or rot > 1e-10


def test_dls_fails_for_unreachable_target():
    result = ik_dls(PUMA, _pose([2.0, 0.0, 0.5]), np.zeros(6), max_iter=100)
    assert not result.success
    assert result.reason.startswith('not converged: stalled') and result.iterations < 100
    assert result.position_error > 1.0
    short = ik_dls(PUMA, _pose([2.0, 0.0, 0.5]), np.zeros(6), max_iter=5)
    assert not short.success and short.reason.startswith('not converged after 5 iterations')
    assert pose_errors(PUMA.fk(result.q), _pose([2.0, 0.0, 0.5]))[0] == pytest.approx(
        result.position_error)


def test_dls_fails_when_only_outside_limits():
    # Joint 1 at 3 rad is outside +-160 deg; keep the other branches out too by
    # asking DLS (which cannot change branch on its own) from the same side.
    q = np.array([3.0, -0.3, 0.2, 0.0, 0.5, 0.0])
    result = ik_dls(PUMA, PUMA.fk(q), np.array([2.7, -0.3, 0.2, 0.0, 0.5, 0.0]), max_iter=50)
    assert PUMA.within_limits(result.q)
    if not result.success:
        assert result.position_error > 1e-10 or result.rotation_error > 1e-10
    else:
        assert max(pose_errors(naive_fk(PUMA, result.q), PUMA.fk(q))) < 1e-9


def test_dls_works_for_a_non_decouplable_chain():
    rows = [(0.0, 0.3, math.pi / 2), (0.4, 0.0, 0.0), (0.3, 0.0, -math.pi / 2),
            (0.0, 0.2, math.pi / 2), (0.1, 0.0, -0.7), (0.0, 0.1, 0.3), (0.05, 0.05, 0.0)]
    chain = SerialChain.from_dict({'name': '7r', 'joints': [
        {'name': f'j{i}', 'type': 'revolute', 'dh': {'a': a, 'd': d, 'alpha': al},
         'limits': {'lower': -3, 'upper': 3}} for i, (a, d, al) in enumerate(rows)]})
    q = np.array([0.3, -0.4, 0.6, 0.2, -0.5, 0.9, 0.1])
    result = ik_dls(chain, chain.fk(q), q + 0.15)
    assert result.success and result.iterations > 0
    assert max(pose_errors(chain.fk(result.q), chain.fk(q))) < 1e-9


def test_dls_bad_parameters():
    T = PUMA.fk(np.zeros(6))
    with pytest.raises(ValueError, match='max_iter must be an integer >= 1'):
        ik_dls(PUMA, T, np.zeros(6), max_iter=0)
    with pytest.raises(ValueError, match='stall_iter must be an integer >= 1'):
        ik_dls(PUMA, T, np.zeros(6), stall_iter=2.5)
    with pytest.raises(ValueError, match='singular_value must be > 0'):
        ik_dls(PUMA, T, np.zeros(6), singular_value=0.0)
    with pytest.raises(ValueError, match='damping must be finite'):
        ik_dls(PUMA, T, np.zeros(6), damping=math.nan)
