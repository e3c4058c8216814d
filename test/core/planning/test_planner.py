"""core.planner: each planner to a goal, and the collision policy's refusals (no ROS)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from robots import PUMA

from robo_teleop.config.paths import config_path
from robo_teleop.config.scene import load_scene
from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    arm_clearance,
    certified_margin,
    edge_is_free,
    edges_free,
    interpolate_edge,
)
from robo_teleop.core.planning.planner import (
    PLANNERS,
    PlanSettings,
    joint_limits_reason,
    plan_joint_path,
    plan_line,
)
from robo_teleop.core.planning.scene import scene_from_dict

RADII = [0.06, 0.05, 0.05, 0.045, 0.045, 0.025]      # trajectory_generator's link_radii
A_MAX = np.array([3.0, 3.0, 3.0, 6.0, 6.0, 6.0])     # and its a_max
SETTINGS = PlanSettings(a_max=A_MAX, link_radii=RADII)
ARM = ArmModel(PUMA, RADII)
WALL = Obstacles.from_scene(load_scene(config_path('scenes/default.yaml')))   # x = 0.55 m
NONE = Obstacles.from_bodies([])
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
Q_NOW = np.radians([10.0, -50.0, 45.0, 5.0, -70.0, 10.0])
# Either side of the default wall: the straight joint motion between them goes through it.
WALL_START = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
WALL_GOAL = np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
# The forearm stretched forward through the wall.
IN_WALL = HOME + np.radians([0.0, 0.0, -30.0, 0.0, 0.0, 0.0])
SLACK = 1e-6


def _plan(q_start, obstacles=WALL, **kw):
    goal = {k: kw.pop(k) for k in ('q_goal', 'T_goal') if k in kw}
    return plan_joint_path(PUMA, obstacles, q_start, settings=dataclasses.replace(SETTINGS, **kw),
                           **goal)


def _check(result, q_start, q_goal, *, profile='quintic'):
    """Starts at rest at q_start, ends at q_goal, within every limit, sampled at 100 Hz."""
    assert result.ok, result.reason
    p = result.points
    assert p.time_from_start[0] == 0.0 and np.allclose(np.diff(p.time_from_start)[:-1], 0.01)
    assert np.allclose(p.positions[0], q_start, atol=1e-12)
    assert np.allclose(p.positions[-1], q_goal, atol=1e-9)
    if profile != 'linear':
        assert np.allclose(p.velocities[[0, -1]], 0.0)
        assert np.all(np.abs(p.accelerations) <= A_MAX * (1 + SLACK))
    assert np.all(p.positions >= PUMA.lower) and np.all(p.positions <= PUMA.upper)
    assert np.all(np.abs(p.velocities) <= 0.5 * PUMA.velocity_limit * (1 + SLACK))
    assert np.allclose(result.path[0], q_start) and np.allclose(result.path[-1], q_goal)
    assert result.duration == pytest.approx(p.time_from_start[-1])


def _dense_clearance(path) -> float:
    dense = np.vstack([interpolate_edge(a, b, resolution=0.005) for a, b in zip(path[:-1],
                                                                                path[1:])])
    return float(np.min(arm_clearance(ARM, WALL, dense)))


# --- one per planner ------------------------------------------------------------------------

def test_direct_is_one_straight_segment_as_fast_as_the_limits_allow():
    goal = Q_NOW + np.radians([20.0, -10.0, 10.0, 30.0, 10.0, -40.0])
    result = _plan(Q_NOW, q_goal=goal)
    _check(result, Q_NOW, goal)
    assert result.planner == 'direct' and result.path.shape == (2, 6)
    p = result.points
    assert np.max(np.maximum(np.abs(p.velocities) / (0.5 * PUMA.velocity_limit),
                             np.abs(p.accelerations) / A_MAX)) > 0.95
    # what the collision check said: the wall was checked, with the certified margin
    assert result.collisions_checked
    assert result.margin == pytest.approx(0.01 + certified_margin(ARM, 0.02))
    assert result.margin < result.clearance == pytest.approx(
        float(np.min(arm_clearance(ARM, WALL, result.path))))


def test_cartesian_to_a_pose_is_a_straight_tool_line():
    T0 = PUMA.fk(HOME)
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.08, 0.1, 0.05]
    result = _plan(HOME, planner='cartesian', T_goal=T_goal)
    assert result.ok, result.reason
    F = PUMA.fk_batch(result.points.positions)
    assert np.allclose(F[-1], T_goal, atol=1e-9)
    d = T_goal[:3, 3] - T0[:3, 3]
    s = np.clip((F[:, :3, 3] - T0[:3, 3]) @ d / (d @ d), 0, 1)
    assert np.max(np.linalg.norm(F[:, :3, 3] - (T0[:3, 3] + s[:, None] * d), axis=1)) < 1e-6
    assert np.linalg.norm(np.diff(F[:, :3, 3], axis=0), axis=1).max() * 100.0 <= 0.1 * 1.01
    assert np.array_equal(result.path, result.trajectory.positions)     # the IK-solved knots


def test_cartesian_to_joints_ends_on_those_joints_or_is_refused():
    goal = HOME + np.radians([5.0, 5.0, -5.0, 0.0, 5.0, 0.0])
    _check(_plan(HOME, planner='cartesian', q_goal=goal), HOME, goal)
    # q4 + pi, q5 negated, q6 + pi: the same pose on the other wrist branch
    other = goal + [0.0, 0.0, 0.0, np.pi, 0.0, np.pi]
    other[4] = -goal[4]
    result = _plan(HOME, planner='cartesian', q_goal=other)
    assert not result.ok and 'use planner direct for this goal' in result.reason


def test_potential_field_reaches_a_goal_and_is_shortened_before_timing():
    goal = HOME + np.radians([15.0, 5.0, -5.0, 10.0, 10.0, 5.0])
    result = _plan(HOME, planner='potential_field', q_goal=goal)
    _check(result, HOME, goal)
    assert len(result.path) < 20 and _dense_clearance(result.path) > 0.01


def test_prm_goes_around_the_wall_the_direct_edge_crosses():
    assert not edge_is_free(ARM, WALL, WALL_START, WALL_GOAL, resolution=0.02)
    result = _plan(WALL_START, planner='prm', q_goal=WALL_GOAL)
    _check(result, WALL_START, WALL_GOAL)
    assert len(result.path) > 2 and _dense_clearance(result.path) > 0.01
    # a joint-space path is timed rest to rest at each waypoint, on the checked edges
    t = result.trajectory
    assert np.allclose(t.velocities, 0.0)
    again = _plan(WALL_START, planner='prm', q_goal=WALL_GOAL)
    assert np.array_equal(again.path, result.path)                     # seeded


def test_a_pose_goal_for_a_joint_planner_is_solved_by_ik_near_the_start():
    goal = HOME + np.radians([15.0, 5.0, -5.0, 10.0, 10.0, 5.0])
    _check(_plan(HOME, planner='direct', T_goal=PUMA.fk(goal)), HOME, goal)
    T_far = np.eye(4)
    T_far[:3, 3] = [1.5, 0.0, 0.3]
    result = _plan(HOME, T_goal=T_far)
    assert not result.ok and result.reason.startswith('goal pose: ')
    assert 'unreachable' in result.reason


@pytest.mark.parametrize('profile', ['linear', 'cubic', 'lspb', 'min_time'])
def test_every_profile_times_a_joint_path(profile):
    goal = Q_NOW + np.radians([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    _check(_plan(Q_NOW, q_goal=goal, profile=profile), Q_NOW, goal, profile=profile)


def test_plan_line_gives_poses_every_step_from_the_current_tool_pose():
    T0 = PUMA.fk(Q_NOW)
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.0, 0.1, 0.0]
    line = plan_line(PUMA, WALL, T_goal, q_seed=Q_NOW, settings=SETTINGS)
    assert line.ok and line.poses.shape == (21, 4, 4) and line.trajectory is None
    assert np.allclose(line.poses[0], T0) and np.allclose(np.diff(line.poses[:, 1, 3]), 0.005)
    assert np.allclose(line.path[0], Q_NOW)


# --- refusals --------------------------------------------------------------------------------

def test_the_start_or_goal_in_collision_is_refused():
    result = _plan(IN_WALL, q_goal=HOME)
    assert not result.ok and result.path is None and result.points is None
    assert result.reason.startswith('the start configuration is in collision with the scene')
    result = _plan(HOME, q_goal=IN_WALL)
    assert result.reason.startswith('the goal configuration is in collision with the scene')
    # without check_collisions the wall is not there
    assert _plan(HOME, q_goal=IN_WALL, check_collisions=False).ok


def test_a_blocked_direct_path_and_a_planner_out_of_budget_are_refused():
    result = _plan(WALL_START, q_goal=WALL_GOAL)
    assert result.reason.startswith('the direct joint-space path collides with the scene')
    assert 'use planner prm or potential_field' in result.reason
    result = _plan(WALL_START, planner='prm', prm_max_samples=0, q_goal=WALL_GOAL)
    assert result.reason.startswith('prm: ') and 'no path within the budget of 0 samples' in \
        result.reason
    result = _plan(WALL_START, planner='potential_field', pf_max_iterations=5,
                   q_goal=WALL_GOAL)
    assert not result.ok and result.reason.startswith('potential_field: ')
    assert _plan(WALL_START, q_goal=WALL_GOAL, check_collisions=False).ok
    assert not _plan(WALL_START, q_goal=WALL_GOAL, check_collisions=False).collisions_checked


def test_a_cartesian_line_through_an_obstacle_is_refused():
    T0 = PUMA.fk(HOME)
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.0, 0.3, 0.0]
    # a small sphere on the tool's way, 0.15 m from either end
    ball = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.03, 'position': (T0[:3, 3] + [0.0, 0.15, 0.0]).tolist()}]}))
    result = _plan(HOME, ball, planner='cartesian', T_goal=T_goal)
    assert result.reason.startswith('cartesian: the line collides with the scene '
                                    '(clearance margin 0.0402 m) after ')
    line = plan_line(PUMA, ball, T_goal, q_seed=HOME, settings=SETTINGS)
    assert line.reason.startswith('cartesian: the line collides with the scene')
    assert plan_line(PUMA, ball, T_goal, q_seed=HOME,
                     settings=dataclasses.replace(SETTINGS, check_collisions=False)).ok
    # a line into the wall: its end is in collision
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.2, 0.0, 0.0]                 # the tool from x = 0.40 m to 0.60 m
    assert _plan(HOME, planner='cartesian', T_goal=T_goal).reason.startswith(
        'the goal configuration is in collision with the scene')


def test_bad_goals_and_timings_are_refused_with_the_reason():
    result = _plan(Q_NOW, q_goal=[0.0, 2.5, 0.0, 0.0, 0.0, 0.0])
    assert result.reason.startswith('goal is outside the joint limits: joint_2 = 2.5')
    result = _plan([0.0, 2.5, 0.0, 0.0, 0.0, 0.0], q_goal=HOME)
    assert result.reason.startswith('the current joint state is outside the joint limits')
    assert _plan(Q_NOW, q_goal=Q_NOW).reason == ('the goal equals the current joint state: '
                                                 'nothing to move (t0 = tf)')
    goal = HOME + [0.5, 0.2, 0.0, 0.0, 0.0, 0.0]
    # over 2 s the joint that moves most (0.5 rad) needs 0.25 < V <= 0.5 rad/s
    assert 'is too small for an LSPB' in _plan(HOME, q_goal=goal, profile='lspb',
                                               duration_s=2.0, lspb_speed=0.2).reason
    ok = _plan(HOME, q_goal=goal, profile='lspb', duration_s=2.0, lspb_speed=0.4)
    assert ok.duration == pytest.approx(2.0)
    assert np.max(ok.points.velocities[:, 0]) == pytest.approx(0.4, rel=1e-6)
    assert 'too short' in _plan(HOME, q_goal=goal, duration_s=0.1).reason
    assert _plan(HOME, q_goal=goal, lspb_speed=0.4).reason == (
        'lspb_speed applies to profile lspb with duration_s > 0')


# --- settings and helpers --------------------------------------------------------------------

def test_settings_read_by_parameter_name_and_check_their_choices():
    values = {f.name: getattr(SETTINGS, f.name) for f in dataclasses.fields(PlanSettings)}
    values['planner'] = 'prm'
    settings = PlanSettings.from_parameters(values.__getitem__)
    assert settings.planner == 'prm' and np.array_equal(settings.a_max, A_MAX)
    v, a = settings.joint_limits(PUMA)
    assert np.allclose(v, 0.5 * PUMA.velocity_limit) and np.allclose(a, A_MAX)
    assert set(PLANNERS) == {'direct', 'cartesian', 'potential_field', 'prm'}
    with pytest.raises(ValueError, match='unknown planner'):
        dataclasses.replace(SETTINGS, planner='rrt')
    with pytest.raises(TypeError):
        plan_joint_path(PUMA, NONE, HOME, settings=SETTINGS)


def test_joint_limits_reason_names_every_joint_outside():
    assert joint_limits_reason(PUMA, HOME, 'goal') is None
    reason = joint_limits_reason(PUMA, [0.0, 2.5, 0.0, 0.0, 0.0, np.nan], 'goal')
    assert 'joint_2 = 2.5' in reason and 'joint_6 = nan' in reason


def test_edges_free_checks_a_batch_like_edge_is_free():
    A = np.vstack([WALL_START, HOME, HOME])
    B = np.vstack([WALL_GOAL, Q_NOW, IN_WALL])
    margin = certified_margin(ARM, 0.02)
    got = edges_free(ARM, WALL, A, B, resolution=0.02, margin=margin)
    assert got.tolist() == [edge_is_free(ARM, WALL, a, b, resolution=0.02, margin=margin)
                            for a, b in zip(A, B)] == [False, True, False]
    assert edges_free(ARM, NONE, A, B, resolution=0.02).all()
    with pytest.raises(ValueError):
        edges_free(ARM, WALL, A, B[:2], resolution=0.02)
