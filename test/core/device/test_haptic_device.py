"""Tests for robo_teleop.core.device.haptic_device:
FK, Jacobian, IK, workspace, statics, dynamics.
"""
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.config.device import load_device_config
from robo_teleop.config.paths import load_yaml_dict
from robo_teleop.core.device.haptic_device import (
    JOINT_NAMES,
    DeviceDynamics,
    DeviceGeometry,
    TouchParameters,
    force_to_joint_torques,
    handle_jacobian,
    handle_pose,
    handle_position,
    handle_position_to_joints,
    positional_jacobian,
)

PARAMS = load_device_config()
G = PARAMS.geometry
LIMITS = PARAMS.joint_limits
H, L1, L2 = G.shoulder_height, G.upper_arm, G.forearm


def joints_within_limits():
    return st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in LIMITS]).map(np.array)


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_forward_kinematics_hand_computed():
    np.testing.assert_allclose(handle_position([0, 0, 0], G), [L1 + L2, 0, H])
    # arm straight up: the handle on the yaw axis
    np.testing.assert_allclose(handle_position([0.3, math.pi / 2, 0], G), [0, 0, H + L1 + L2],
                               atol=1e-15)
    # yawed 90 deg, upper arm level, forearm hanging down
    np.testing.assert_allclose(handle_position([math.pi / 2, 0, -math.pi / 2], G),
                               [0, L1, H - L2], atol=1e-15)
    # home: arms orthogonal at 45 deg, handle at (2 l cos 45, 0, h)
    np.testing.assert_allclose(PARAMS.home_position, [2 * 0.133 * math.sqrt(0.5), 0, 0.13],
                               atol=1e-6)  # home is written to 6 decimals in the file


def test_home_orientation_is_the_base_frame_and_gimbal_axes_are_z_y_x():
    q = G.home_joints.copy()
    np.testing.assert_allclose(handle_pose(q, G)[:3, :3], np.eye(3), atol=1e-12)
    q[3] = 0.4                       # gimbal yaw at home turns about z_base
    np.testing.assert_allclose(handle_pose(q, G)[:3, :3], rot_z(0.4), atol=1e-12)
    # base yaw turns the whole handle frame about z as well
    q = G.home_joints.copy()
    q[0] = 0.3
    np.testing.assert_allclose(handle_pose(q, G)[:3, :3], rot_z(0.3), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(joints_within_limits())
def test_pose_is_a_rigid_transform(q):
    T = handle_pose(q, G)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # the gimbal does not move the handle point
    np.testing.assert_allclose(T[:3, 3], handle_position(q[:3], G))


@settings(max_examples=100, deadline=None)
@given(joints_within_limits())
def test_jacobian_matches_finite_differences(q):
    eps = 1e-6
    J = handle_jacobian(q, G)
    R = handle_pose(q, G)[:3, :3]
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        Tp, Tm = handle_pose(q + dq, G), handle_pose(q - dq, G)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * eps)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * eps) @ R.T      # = skew(w)
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(J[:3, i], v, atol=1e-8)
        np.testing.assert_allclose(J[3:, i], w, atol=1e-7)
    np.testing.assert_allclose(positional_jacobian(q[:3], G), J[:3, :3])
    np.testing.assert_array_equal(J[:3, 3:], 0.0)


@settings(max_examples=200, deadline=None)
@given(joints_within_limits())
def test_inverse_kinematics_round_trip(q):
    p = handle_position(q[:3], G)
    np.testing.assert_allclose(handle_position_to_joints(p, G), q[:3], atol=1e-9)


def test_inverse_kinematics_errors():
    with pytest.raises(ValueError, match='out of reach'):
        handle_position_to_joints([0.5, 0.0, 0.13], G)
    with pytest.raises(ValueError, match='on the base yaw axis'):
        handle_position_to_joints([0.0, 0.0, 0.2], G)
    with pytest.raises(ValueError, match=r'p must have shape \(3\)'):
        handle_position_to_joints([0.1, 0.0], G)


def _box_reachable(half, n=9):
    centre = PARAMS.home_position
    for s in itertools.product(*[np.linspace(-1, 1, n)] * 3):
        try:
            q = handle_position_to_joints(centre + half * np.array(s), G)
        except ValueError:
            return False
        if np.any(q < LIMITS[:3, 0]) or np.any(q > LIMITS[:3, 1]):
            return False
    return True


def test_workspace_matches_160_by_120_by_70_mm():
    # Touch spec: 160 W (y) x 120 H (z) x 70 D (x) mm. The box around home is
    # reachable within the joint limits; one 25 % longer along any axis is not.
    half = np.array([0.035, 0.080, 0.060])
    assert _box_reachable(half)
    for axis in range(3):
        bigger = half.copy()
        bigger[axis] *= 1.25
        assert not _box_reachable(bigger), f'workspace much larger than spec along axis {axis}'


@settings(max_examples=100, deadline=None)
@given(joints_within_limits(), st.lists(st.floats(-5, 5), min_size=6, max_size=6),
       st.lists(st.floats(-2, 2), min_size=6, max_size=6))
def test_statics_is_the_dual_of_velocity(q, wrench, qd):
    # tau = J^T F  <=>  the power tau . qd equals F . v for any motion
    J = handle_jacobian(q, G)
    tau = force_to_joint_torques(J, wrench)
    assert tau @ qd == pytest.approx(np.asarray(wrench) @ (J @ qd), abs=1e-9)
    np.testing.assert_allclose(force_to_joint_torques(J[:3, :3], wrench[:3]),
                               J[:3, :3].T @ wrench[:3])


def test_force_to_joint_torques_hand_computed_and_errors():
    # at q = 0 (arm straight forward) a 1 N downward force loads shoulder and elbow
    J = positional_jacobian([0, 0, 0], G)
    np.testing.assert_allclose(force_to_joint_torques(J, [0, 0, -1.0]), [0, -(L1 + L2), -L2])
    with pytest.raises(ValueError, match=r'F must have shape \(3\)'):
        force_to_joint_torques(J, [1.0, 2.0])
    with pytest.raises(ValueError, match='J must have 3 or 6 rows'):
        force_to_joint_torques(np.zeros((2, 3)), [1.0, 2.0])
    with pytest.raises(ValueError, match='F contains NaN'):
        force_to_joint_torques(J, [1.0, float('nan'), 0.0])


def test_joint_names():
    assert JOINT_NAMES == tuple(f'master_joint_{i}' for i in range(1, 7))


# -- dynamics -------------------------------------------------------------------------

def _run(dyn, seconds, dt=1e-3, **loads):
    for _ in range(int(round(seconds / dt))):
        dyn.step(dt, **loads)


@pytest.mark.parametrize('direction', [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0),
                                       (0, 0, 1), (0, 0, -1), (1, 1, -1)])
def test_constant_hand_force_moves_the_handle_in_its_direction(direction):
    u = np.array(direction, float) / np.linalg.norm(direction)
    dyn = DeviceDynamics(PARAMS)
    p0 = dyn.handle_pose()[:3, 3]
    _run(dyn, 0.05, hand_force=0.5 * u)
    d = dyn.handle_pose()[:3, 3] - p0
    assert np.linalg.norm(d) > 1e-3
    assert d @ u / np.linalg.norm(d) > 0.7


def test_force_below_coulomb_friction_does_not_move_it():
    dyn = DeviceDynamics(PARAMS)
    _run(dyn, 0.2, hand_force=[0.0, 0.01, 0.0])   # 0.01 N x 0.188 m < 6e-3 N m
    np.testing.assert_array_equal(dyn.q, G.home_joints)


def test_motion_decays_without_load():
    dyn = DeviceDynamics(PARAMS)
    dyn.qd = np.array([0.5, -0.5, 0.5, 1.0, -1.0, 1.0])
    speeds = []
    for _ in range(400):
        dyn.step(1e-3)
        speeds.append(np.abs(dyn.qd).sum())
    assert all(b <= a + 1e-15 for a, b in zip(speeds, speeds[1:]))
    assert speeds[-1] == 0.0


def test_joint_stop_holds_against_a_hard_push():
    # Push the yaw joint into its stop with 3 N: it stays within tau / k of the limit, stably.
    dyn = DeviceDynamics(PARAMS)
    _run(dyn, 1.0, hand_force=[0.0, 3.0, 0.0])
    tau = 3.0 * PARAMS.home_position[0] * 1.2
    assert LIMITS[0, 1] < dyn.q[0] < LIMITS[0, 1] + tau / PARAMS.stop_stiffness
    assert abs(dyn.qd[0]) < 1e-3


def test_long_step_is_split_and_stays_stable():
    a, b = DeviceDynamics(PARAMS), DeviceDynamics(PARAMS)
    a.step(0.005, hand_force=[1.0, 0, 0])
    for _ in range(5):
        b.step(0.001, hand_force=[1.0, 0, 0])
    np.testing.assert_allclose(a.q, b.q, atol=1e-15)
    c = DeviceDynamics(PARAMS)
    c.step(0.5, hand_force=[0.0, 0.0, -3.0])       # a hiccup: split, not unstable
    assert np.all(np.isfinite(c.q))
    assert np.all(c.q > LIMITS[:, 0] - 0.1) and np.all(c.q < LIMITS[:, 1] + 0.1)


def test_motor_torque_moves_its_joint():
    dyn = DeviceDynamics(PARAMS)
    _run(dyn, 0.02, motor_torques=[0.1, 0.0, 0.0])
    assert dyn.q[0] > 0.01 and abs(dyn.q[1] - G.home[1]) < 1e-3


def test_dynamics_bad_input():
    dyn = DeviceDynamics(PARAMS)
    with pytest.raises(ValueError, match='dt must be > 0'):
        dyn.step(0.0)
    with pytest.raises(ValueError, match='hand_force contains NaN'):
        dyn.step(1e-3, hand_force=[float('nan'), 0, 0])
    with pytest.raises(ValueError, match=r'motor_torques must have shape \(3\)'):
        dyn.step(1e-3, motor_torques=[0.0, 0.0])
    with pytest.raises(ValueError, match=r'q must have shape \(6\)'):
        DeviceDynamics(PARAMS, q=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='q contains NaN'):
        handle_pose([0, 0, 0, 0, float('nan'), 0], G)


# -- parameters ------------------------------------------------------------------------

def _raw():
    return load_yaml_dict('devices/touch.yaml')[1]


def test_parameters_hand_computed():
    # N = r_drum / r_capstan; max joint torque = eta N k_t i_max
    np.testing.assert_allclose(PARAMS.ratio, [0.055 / 0.0045, 0.057 / 0.0045, 0.057 / 0.0045])
    np.testing.assert_allclose(PARAMS.max_joint_torque, 0.97 * PARAMS.ratio * 0.020 * 1.0)
    assert PARAMS.rate_hz == 1000.0 and PARAMS.peak_force == 3.3


@pytest.mark.parametrize('path, message', [
    (('motor', 'k_t'), 'missing field motor.k_t'),
    (('geometry', 'forearm'), 'missing field geometry.forearm'),
    (('dynamics',), 'missing field dynamics'),
])
def test_missing_fields_are_named(path, message):
    d = _raw()
    node = d
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    with pytest.raises(ValueError, match=message):
        TouchParameters.from_dict(d)


def test_bad_fields_are_named():
    d = _raw()
    d['motor']['resistance'] = -1.0
    with pytest.raises(ValueError, match=r'motor.resistance must be > 0'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['joint_limits'][2] = [0.5, -0.5]
    with pytest.raises(ValueError, match=r'joint_limits\[2\] must be \[lower, upper\]'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['geometry']['home'] = [0.0, 0.0, -1.57]
    with pytest.raises(ValueError, match='geometry.home joint 1 .* outside joint_limits'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['transmission']['motor_direction'] = [1, 2, 1]
    with pytest.raises(ValueError, match='motor_direction must be \\+1 or -1'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['encoder']['counter_bits'] = 16.5
    with pytest.raises(ValueError, match=r'encoder.counter_bits must be an integer'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['potentiometer']['angle_range'][1] = [-1.0, 1.0]
    with pytest.raises(ValueError, match=r'joint_limits\[4\] must lie inside potentiometer'):
        TouchParameters.from_dict(d)
    d = _raw()
    d['dynamics']['joint_inertia'] = [1e-4] * 5
    with pytest.raises(ValueError, match=r'dynamics.joint_inertia must have shape \(6\)'):
        TouchParameters.from_dict(d)
    with pytest.raises(ValueError, match='top level must be a mapping'):
        TouchParameters.from_dict([1, 2])


def test_geometry_rejects_bad_lengths():
    with pytest.raises(ValueError, match='upper_arm must be > 0'):
        DeviceGeometry(shoulder_height=0.1, upper_arm=0.0, forearm=0.1, home=(0, 0, 0))


def _reference_step(dyn, h, tau_m, wrench):
    """The textbook matrix form of one step: (M + h B + h^2 K) qd' = M qd + h (tau - K over)."""
    p = dyn.params
    J = handle_jacobian(dyn.q, p.geometry)
    tau = J.T @ wrench
    tau[:3] += tau_m
    M = np.diag(p.joint_inertia)
    Jv = J[:3, :3]
    M[:3, :3] += p.handle_mass * (Jv.T @ Jv)
    lo, hi = p.joint_limits[:, 0], p.joint_limits[:, 1]
    over = np.where(dyn.q > hi, dyn.q - hi, np.where(dyn.q < lo, dyn.q - lo, 0.0))
    in_stop = over != 0.0
    k = np.where(in_stop, p.stop_stiffness, 0.0)
    b = p.viscous_friction + np.where(in_stop, p.stop_damping, 0.0)
    qd = np.linalg.solve(M + np.diag(h * b + h * h * k), M @ dyn.qd + h * (tau - k * over))
    slow = h * p.coulomb_friction / np.diag(M)
    qd = np.sign(qd) * np.maximum(np.abs(qd) - slow, 0.0)
    return dyn.q + h * qd, qd


def test_fast_pose_jacobian_and_step_match_the_validated_matrix_forms():
    rng = np.random.default_rng(11)
    lo, hi = LIMITS[:, 0], LIMITS[:, 1]
    in_stop = 0
    for _ in range(400):
        # some states beyond the limits, so the stops are exercised too
        dyn = DeviceDynamics(PARAMS, rng.uniform(lo - 0.05, hi + 0.05))
        dyn.qd = rng.normal(0.0, 2.0, 6) * (rng.uniform() > 0.1)   # some at rest (Coulomb)
        T, J = dyn.pose_and_jacobian()
        np.testing.assert_allclose(T, handle_pose(dyn.q, G), rtol=0, atol=1e-12)
        np.testing.assert_allclose(J, handle_jacobian(dyn.q, G), rtol=0, atol=1e-12)
        np.testing.assert_allclose(dyn.handle_twist(), handle_jacobian(dyn.q, G) @ dyn.qd,
                                   rtol=0, atol=1e-12)
        h = float(rng.uniform(1e-5, 2e-3))
        tau_m, wrench = rng.normal(0.0, 0.3, 3), rng.normal(0.0, 3.0, 6)
        q_want, qd_want = _reference_step(dyn, h, tau_m, wrench)
        in_stop += int(np.any((dyn.q < lo) | (dyn.q > hi)))
        dyn.step_unchecked(h, tau_m, wrench)
        np.testing.assert_allclose(dyn.q, q_want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dyn.qd, qd_want, rtol=1e-12, atol=1e-12)
    assert in_stop > 50


def test_cached_kinematics_follow_the_state_and_are_read_only():
    dyn = DeviceDynamics(PARAMS)
    T0 = dyn.handle_pose()
    dyn.q[0] = 0.2            # changed in place: the cache must see it
    np.testing.assert_allclose(dyn.handle_pose(), handle_pose(dyn.q, G), atol=1e-15)
    assert not np.allclose(dyn.handle_pose(), T0)
    with pytest.raises(ValueError, match='read-only'):
        dyn.pose_and_jacobian()[1][0, 0] = 1.0
    dyn.q[1] = math.nan
    with pytest.raises(ValueError, match='q contains NaN'):
        dyn.handle_pose()
