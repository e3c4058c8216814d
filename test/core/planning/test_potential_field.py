"""core.potential_field: forces, tau = -grad U, reaching around obstacles, local minima."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.planning.collision import ArmModel, Obstacles, arm_clearance, interpolate_edge
from robo_teleop.core.planning.potential_field import (
    ATTRACTIVE,
    attractive_control_points,
    attractive_force,
    point_jacobian,
    potential_field_plan,
    potential_field_torques,
    repulsive_force,
)
from robo_teleop.core.planning.scene import scene_from_dict

ARM = ArmModel(PUMA, [0.08, 0.06, 0.05, 0.04, 0.04, 0.025])
FREE = Obstacles.from_scene(scene_from_dict({}))
Q_START = np.radians([-30.0, -40.0, 40.0, 0.0, -60.0, 0.0])
Q_GOAL = np.radians([30.0, -40.0, 40.0, 0.0, -60.0, 0.0])


def _sphere_in_the_way(radius=0.05):
    """A sphere where the tool is halfway along the direct joint-space path."""
    tip = PUMA.fk(0.5 * (Q_START + Q_GOAL))[:3, 3]
    return Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': radius, 'position': tip.tolist()}]}))


def _path_is_free(arm, obstacles, path, resolution=0.005):
    """Independent check: every edge at a finer resolution than the planner used."""
    for a, b in zip(path[:-1], path[1:]):
        if np.min(arm_clearance(arm, obstacles, interpolate_edge(a, b, resolution=resolution))) \
                <= 0.0:
            return False
    return True


# --- forces ----------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(st.tuples(*[st.floats(-1.0, 1.0)] * 3), st.sampled_from(ATTRACTIVE),
       st.floats(0.05, 0.5), st.floats(0.1, 3.0))
def test_attractive_forces_are_minus_the_gradient_of_their_wells(e, kind, d, zeta):
    e = np.array(e)
    if np.linalg.norm(e) < 1e-3 or abs(np.linalg.norm(e) - d) < 1e-4:
        return

    def U(x):
        r = np.linalg.norm(x)
        if kind == 'parabolic':
            return 0.5 * zeta * r * r
        if kind == 'conic':
            return zeta * r
        return 0.5 * zeta * r * r if r <= d else d * zeta * r - 0.5 * zeta * d * d

    h = 1e-7
    grad = np.array([(U(e + h * u) - U(e - h * u)) / (2 * h) for u in np.eye(3)])
    F = attractive_force([e], [[0.0, 0.0, 0.0]], zeta=zeta, kind=kind, d=d)[0]
    assert np.allclose(F, -grad, atol=1e-6)


def test_repulsive_force_follows_spong():
    rho0, eta = 0.2, 1e-3
    g = np.array([[0.0, 0.6, 0.8]])
    # zero at and beyond the border of the region of influence
    assert np.allclose(repulsive_force([rho0], g, eta=eta, rho0=rho0), 0.0)
    assert np.allclose(repulsive_force([0.3], g, eta=eta, rho0=rho0), 0.0)
    # eta (1/rho - 1/rho0) / rho^2 along grad rho
    F = repulsive_force([0.1], g, eta=eta, rho0=rho0)[0]
    assert np.allclose(F, eta * (10.0 - 5.0) * 100.0 * g[0])
    # it is minus the gradient of U = 1/2 eta (1/rho - 1/rho0)^2 along rho
    U = lambda r: 0.5 * eta * (1 / r - 1 / rho0) ** 2   # noqa: E731
    h = 1e-8
    assert np.linalg.norm(F) == pytest.approx(-(U(0.1 + h) - U(0.1 - h)) / (2 * h), rel=1e-6)
    # growing without bound towards the surface, finite at it
    assert np.linalg.norm(repulsive_force([1e-3], g, eta=eta, rho0=rho0)) > 1e5
    assert np.all(np.isfinite(repulsive_force([0.0], g, eta=eta, rho0=rho0)))


@settings(max_examples=40, deadline=None)
@given(st.tuples(*[st.floats(-2.5, 2.5)] * 6), st.integers(1, 6), st.tuples(
    *[st.floats(-0.5, 0.5)] * 3))
def test_point_jacobian_matches_finite_differences(q, link, offset):
    q = np.array(q)
    F = PUMA.fk_all(q, include_tool=True)
    local = np.array(offset)

    def point(qq):
        Fk = PUMA.fk_all(qq, include_tool=True)[link]
        return Fk[:3, 3] + Fk[:3, :3] @ local

    h = 1e-7
    fd = np.column_stack([(point(q + h * u) - point(q - h * u)) / (2 * h) for u in np.eye(6)])
    assert np.allclose(point_jacobian(PUMA, F, point(q), link), fd, atol=1e-6)


def _potential(arm, obstacles, q, q_goal, *, zeta, kind, d, eta, rho0):
    """U(q) written out from the definitions, for the gradient check."""
    from robo_teleop.core.planning.collision import link_clearances
    frames_idx, offsets = attractive_control_points(arm.chain)

    def points(qq):
        F = arm.chain.fk_all(qq, include_tool=True)[frames_idx]
        return F[:, :3, 3] + np.einsum('pij,pj->pi', F[:, :3, :3], offsets)

    r = np.linalg.norm(points(q) - points(q_goal), axis=1)
    if kind == 'parabolic':
        u_att = 0.5 * zeta * r ** 2
    elif kind == 'conic':
        u_att = zeta * r
    else:
        u_att = np.where(r <= d, 0.5 * zeta * r ** 2, d * zeta * r - 0.5 * zeta * d * d)
    rho, _, _ = link_clearances(arm, obstacles, q)
    u_rep = np.where(rho <= rho0, 0.5 * eta * (1 / rho - 1 / rho0) ** 2, 0.0)
    return float(u_att.sum() + u_rep.sum())


@pytest.mark.parametrize('kind', ATTRACTIVE)
def test_torques_are_minus_the_gradient_of_the_total_potential(kind):
    # a sphere and a box near the arm, inside the region of influence of several links
    obs = Obstacles.from_scene(scene_from_dict({
        'spheres': [{'radius': 0.05, 'position': [0.45, -0.05, 0.25]}],
        'boxes': [{'size': [0.1, 0.2, 0.1], 'position': [0.2, -0.35, 0.3],
                   'rpy': [0.1, 0.2, 0.3]}]}))
    q = np.radians([-10.0, -40.0, 40.0, 10.0, -60.0, 20.0])
    params = dict(zeta=1.0, d=0.1, eta=1e-4, rho0=0.15)
    from robo_teleop.core.planning.collision import link_clearances
    rho, _, _ = link_clearances(ARM, obs, q)
    assert np.sum(rho <= 0.15) >= 3 and np.all(rho > 0)   # the repulsion matters here
    tau = potential_field_torques(ARM, obs, q, Q_GOAL, attractive=kind, **params)
    h = 1e-6
    grad = np.array([(_potential(ARM, obs, q + h * u, Q_GOAL, kind=kind, **params)
                      - _potential(ARM, obs, q - h * u, Q_GOAL, kind=kind, **params)) / (2 * h)
                     for u in np.eye(6)])
    assert np.allclose(tau, -grad, rtol=1e-4, atol=1e-7)


# --- planning ----------------------------------------------------------------------------

def test_reaches_a_goal_around_an_obstacle():
    obs = _sphere_in_the_way()
    direct = interpolate_edge(Q_START, Q_GOAL, resolution=0.01)
    assert np.min(arm_clearance(ARM, obs, direct)) < 0.0       # the direct motion collides
    result = potential_field_plan(ARM, obs, Q_START, Q_GOAL)
    assert result.success, result.reason
    assert np.allclose(result.path[0], Q_START) and np.allclose(result.path[-1], Q_GOAL)
    assert _path_is_free(ARM, obs, result.path)
    steps = np.linalg.norm(np.diff(result.path, axis=0), axis=1)
    assert np.all(steps[:-1] <= 0.01 + 1e-12)               # normalised gradient steps
    assert np.all(PUMA.lower <= result.path.min(axis=0))
    assert np.all(result.path.max(axis=0) <= PUMA.upper)


def test_random_walks_escape_a_local_minimum():
    # a weak repulsion lets the arm sink into the obstacle's shadow; walks get it out
    # (no capture of the goal by a straight edge here, so only the walks can help)
    obs = _sphere_in_the_way()
    result = potential_field_plan(ARM, obs, Q_START, Q_GOAL, eta=1e-5, capture_radius=0.0)
    assert result.success, result.reason
    assert result.local_minima >= 1 and result.random_walks >= 1
    assert _path_is_free(ARM, obs, result.path)
    # the same seed walks the same way
    again = potential_field_plan(ARM, obs, Q_START, Q_GOAL, eta=1e-5, capture_radius=0.0)
    assert np.array_equal(again.path, result.path)


def test_an_obstacle_near_the_goal_moves_the_minimum_and_the_capture_finishes():
    # a small sphere 0.12 m above the tool at the goal: inside rho0, its repulsion moves the
    # minimum of U off q_goal, so the descent stalls short of the goal
    tip = PUMA.fk(Q_GOAL)[:3, 3]
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.03, 'position': (tip + [0.0, 0.0, 0.12]).tolist()}]}))
    assert 0.0 < arm_clearance(ARM, obs, Q_GOAL) < 0.15
    stuck = potential_field_plan(ARM, obs, Q_START, Q_GOAL, capture_radius=0.0)
    assert not stuck.success and 'local minimum' in stuck.reason
    assert np.linalg.norm(stuck.path[-1] - Q_GOAL) < 0.5
    done = potential_field_plan(ARM, obs, Q_START, Q_GOAL)
    assert done.success and done.random_walks == 0 and done.local_minima == 1
    assert np.linalg.norm(done.path[-2] - Q_GOAL) <= 0.25
    assert _path_is_free(ARM, obs, done.path)


PLANAR = SerialChain.from_dict({'name': 'planar_2r', 'joints': [
    {'name': 'j1', 'type': 'revolute', 'dh': {'a': 0.5, 'd': 0.0, 'alpha': 0.0},
     'limits': {'lower': -1.5, 'upper': 1.5}},
    {'name': 'j2', 'type': 'revolute', 'dh': {'a': 0.5, 'd': 0.0, 'alpha': 0.0},
     'limits': {'lower': -0.05, 'upper': 0.05}}]})


def test_reports_failure_in_a_local_minimum_it_cannot_leave():
    # A planar arm that can barely bend (|q2| <= 0.05) must sweep through a sphere on
    # its path to the goal: every free configuration with q1 past the sphere is cut off,
    # so attraction and repulsion balance in front of it and no walk gets past.
    arm = ArmModel(PLANAR, [0.03, 0.03])
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.1, 'position': [0.7, 0.0, 0.0]}]}))
    assert np.min(arm_clearance(arm, obs, [[0.0, q2] for q2 in (-0.05, 0.0, 0.05)])) < 0
    result = potential_field_plan(arm, obs, [-1.0, 0.0], [1.0, 0.0], max_random_walks=5)
    assert not result.success
    assert 'local minimum' in result.reason and 'after 5 random walks' in result.reason
    assert result.random_walks == 5 and result.local_minima == 6
    assert result.path[-1][0] < 0.0                     # still on the start's side
    assert _path_is_free(arm, obs, result.path)


def test_iteration_budget_is_reported():
    result = potential_field_plan(ARM, FREE, Q_START, Q_GOAL, max_iterations=5)
    assert not result.success and 'max_iterations = 5' in result.reason
    assert result.iterations == 5


def test_start_in_collision_is_refused():
    tip = PUMA.fk(Q_START)[:3, 3]
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.05, 'position': tip.tolist()}]}))
    result = potential_field_plan(ARM, obs, Q_START, Q_GOAL)
    assert not result.success and result.reason.startswith('the start configuration is in '
                                                           'collision')


# --- bad input ----------------------------------------------------------------------------

def test_bad_input():
    with pytest.raises(ValueError, match=r'q_goal is outside the joint limits at joint\(s\) '
                                         r'\[2\]'):
        potential_field_plan(ARM, FREE, Q_START, [0, 3.0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match='alpha must be > 0'):
        potential_field_plan(ARM, FREE, Q_START, Q_GOAL, alpha=0.0)
    with pytest.raises(ValueError, match='attractive must be one of'):
        potential_field_plan(ARM, FREE, Q_START, Q_GOAL, attractive='magnetic')
    with pytest.raises(ValueError, match='capture_radius must be >= 0'):
        potential_field_plan(ARM, FREE, Q_START, Q_GOAL, capture_radius=-1.0)
    with pytest.raises(ValueError, match='max_random_walks must be an integer >= 0'):
        potential_field_plan(ARM, FREE, Q_START, Q_GOAL, max_random_walks=-1)
    with pytest.raises(ValueError, match='q_start contains NaN'):
        potential_field_plan(ARM, FREE, [np.nan] * 6, Q_GOAL)
    with pytest.raises(ValueError, match='kind must be one of'):
        attractive_force([[0, 0, 0]], [[1, 0, 0]], kind='square')
    with pytest.raises(ValueError, match=r'grad_rho must have shape \(2, 3\)'):
        repulsive_force([0.1, 0.2], [[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match='rho0 must be > 0'):
        repulsive_force([0.1], [[1.0, 0.0, 0.0]], rho0=0.0)
    with pytest.raises(ValueError, match=r'link must be an integer in \[1, 6\]'):
        point_jacobian(PUMA, PUMA.fk_all(Q_START, include_tool=True), np.zeros(3), 7)
