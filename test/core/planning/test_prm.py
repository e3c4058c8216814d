"""core.prm: roadmap planning through a wall, graph search, shortcutting, path timing."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    arm_clearance,
    certified_margin,
    edge_is_free,
    interpolate_edge,
)
from robo_teleop.core.planning.prm import (
    path_length,
    path_to_trajectory,
    prm_plan,
    shortcut_path,
    shortest_path,
)
from robo_teleop.core.planning.profiles import PROFILES
from robo_teleop.core.planning.scene import scene_from_dict

ARM = ArmModel(PUMA, [0.08, 0.06, 0.05, 0.04, 0.04, 0.025])
# A wall in the plane y = 0 in front of the robot, 0.7 m wide (x from 0.3 to 1.0) and
# 0.8 m tall (z from -0.4 to 0.4): the tool starts on its -y side and ends on its +y side.
WALL = Obstacles.from_scene(scene_from_dict({'walls': [
    {'name': 'divider', 'point': [0.65, 0.0, 0.0], 'normal': [0.0, -1.0, 0.0],
     'size': [0.7, 0.8], 'thickness': 0.04}]}))
Q_START = np.radians([-45.0, -30.0, 30.0, 0.0, -45.0, 0.0])
Q_GOAL = np.radians([45.0, -30.0, 30.0, 0.0, -45.0, 0.0])
RESOLUTION = 0.02
# With this clearance at every checked configuration an edge is free everywhere on it.
MARGIN = certified_margin(ARM, RESOLUTION)


def _all_edges_free(path, resolution):
    return all(np.min(arm_clearance(ARM, WALL, interpolate_edge(a, b, resolution=resolution)))
               > 0.0 for a, b in zip(path[:-1], path[1:]))


@pytest.fixture(scope='module')
def wall_plan():
    return prm_plan(ARM, WALL, Q_START, Q_GOAL, seed=3, resolution=RESOLUTION, margin=MARGIN)


def test_the_wall_separates_start_and_goal():
    y_start, y_goal = PUMA.fk(Q_START)[1, 3], PUMA.fk(Q_GOAL)[1, 3]
    assert y_start < 0.0 < y_goal
    assert not edge_is_free(ARM, WALL, Q_START, Q_GOAL, resolution=RESOLUTION)


def test_prm_finds_a_collision_free_path_through_the_wall_scene(wall_plan):
    result = wall_plan
    assert result.success, result.reason
    path = result.path
    assert np.array_equal(path[0], Q_START) and np.array_equal(path[-1], Q_GOAL)
    assert np.all(path >= PUMA.lower) and np.all(path <= PUMA.upper)
    # checked independently, ten times finer than the planner's resolution: the certified
    # margin makes the planner's sampled checks hold between the samples too
    assert _all_edges_free(path, RESOLUTION / 10)
    assert _all_edges_free(result.raw_path, RESOLUTION / 10)
    # shortcutting only shortens
    assert path_length(path) <= path_length(result.raw_path) + 1e-12
    assert result.samples > 0 and result.edges_checked > 0


def test_every_roadmap_edge_was_checked_and_is_free(wall_plan):
    roadmap = wall_plan.roadmap
    assert len(roadmap.edges) > 50
    assert np.all(arm_clearance(ARM, WALL, roadmap.nodes) > 0.0)
    for a, b in roadmap.edges:
        assert edge_is_free(ARM, WALL, roadmap.nodes[a], roadmap.nodes[b],
                            resolution=RESOLUTION, margin=MARGIN)
    assert np.allclose(roadmap.costs, np.linalg.norm(
        roadmap.nodes[roadmap.edges[:, 0]] - roadmap.nodes[roadmap.edges[:, 1]], axis=1))


def test_the_same_seed_gives_the_same_path(wall_plan):
    again = prm_plan(ARM, WALL, Q_START, Q_GOAL, seed=3, resolution=RESOLUTION, margin=MARGIN)
    assert np.array_equal(again.path, wall_plan.path)
    assert np.array_equal(again.roadmap.edges, wall_plan.roadmap.edges)
    other = prm_plan(ARM, WALL, Q_START, Q_GOAL, seed=4, resolution=RESOLUTION, margin=MARGIN)
    assert other.success
    assert not np.array_equal(other.roadmap.nodes, wall_plan.roadmap.nodes)


def test_the_direct_edge_is_used_when_free():
    free = Obstacles.from_scene(scene_from_dict({}))
    result = prm_plan(ARM, free, Q_START, Q_GOAL)
    assert result.success and result.samples == 0
    assert np.array_equal(result.path, [Q_START, Q_GOAL])


def test_no_path_within_the_budget_is_a_clear_failure():
    result = prm_plan(ARM, WALL, Q_START, Q_GOAL, samples=5, max_samples=5, seed=0)
    assert not result.success and result.path is None
    assert result.reason.startswith('no path within the budget of 5 samples')
    assert result.samples == 5


def test_start_or_goal_in_collision_is_refused():
    inside = np.radians([0.0, -30.0, 30.0, 0.0, -45.0, 0.0])   # the elbow in the wall
    assert arm_clearance(ARM, WALL, inside) < 0
    result = prm_plan(ARM, WALL, Q_START, inside)
    assert not result.success and result.reason.startswith('the goal configuration is in '
                                                           'collision')


def test_a_margin_keeps_the_path_farther_away():
    result = prm_plan(ARM, WALL, Q_START, Q_GOAL, seed=3, margin=0.035)
    assert result.success, result.reason
    for a, b in zip(result.path[:-1], result.path[1:]):
        assert np.min(arm_clearance(ARM, WALL, interpolate_edge(a, b, resolution=0.02))) > 0.035


# --- graph search --------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.integers(2, 7), st.integers(0, 10 ** 6))
def test_a_star_finds_the_shortest_path_of_a_small_graph(N, seed):
    rng = np.random.default_rng(seed)
    nodes = rng.uniform(-1, 1, (N, 2))
    pairs = [p for p in itertools.combinations(range(N), 2) if rng.random() < 0.5]
    edges = np.array(pairs, dtype=int).reshape(-1, 2)
    costs = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1) * \
        rng.uniform(1.0, 2.0, len(edges))
    route = shortest_path(nodes, edges, costs, 0, N - 1)
    # brute force over every simple path
    cost = {tuple(sorted(p)): c for p, c in zip(edges.tolist(), costs)}
    best = np.inf
    for k in range(N - 1):
        for middle in itertools.permutations(range(1, N - 1), k):
            walk = (0, *middle, N - 1)
            steps = [tuple(sorted(s)) for s in zip(walk[:-1], walk[1:])]
            if all(s in cost for s in steps):
                best = min(best, sum(cost[s] for s in steps))
    if np.isinf(best):
        assert route is None
    else:
        assert route[0] == 0 and route[-1] == N - 1
        got = sum(cost[tuple(sorted(s))] for s in zip(route[:-1], route[1:]))
        assert got == pytest.approx(best)


def test_shortcut_keeps_the_ends_and_free_edges(wall_plan):
    long = np.vstack([interpolate_edge(a, b, resolution=0.05)[:-1]
                      for a, b in zip(wall_plan.raw_path[:-1], wall_plan.raw_path[1:])]
                     + [wall_plan.raw_path[-1:]])
    short = shortcut_path(ARM, WALL, long, resolution=RESOLUTION, margin=MARGIN, seed=1)
    assert len(short) < len(long) / 10
    assert np.array_equal(short[0], long[0]) and np.array_equal(short[-1], long[-1])
    assert _all_edges_free(short, RESOLUTION / 10)
    assert path_length(short) <= path_length(long)


# --- timing a path -------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(st.sampled_from(PROFILES), st.integers(2, 5), st.integers(0, 10 ** 6))
def test_path_timing_stays_on_the_straight_edges_within_the_limits(profile, M, seed):
    rng = np.random.default_rng(seed)
    path = rng.uniform(-1.0, 1.0, (M, 3))
    v_max, a_max = np.array([1.0, 2.0, 0.5]), np.array([3.0, 1.0, 2.0])
    traj = path_to_trajectory(path, profile=profile, v_max=v_max, a_max=a_max)
    t = np.linspace(traj.t0, traj.tf, 4001)
    q, qd, qdd = traj.sample(t)
    assert np.all(np.abs(qd) <= v_max * (1 + 1e-9))
    if profile != 'linear':
        assert np.all(np.abs(qdd) <= a_max * (1 + 1e-9))
    # each waypoint is reached at rest (except the linear profile's corners)
    hits = [np.argmin(np.linalg.norm(path[i] - traj.positions, axis=1)) for i in range(M)]
    assert all(np.allclose(traj.positions[h], path[i], atol=1e-12) for i, h in enumerate(hits))
    if profile != 'linear':
        assert all(np.allclose(traj.velocities[h], 0.0, atol=1e-12) for h in hits)
    # every sample lies on the segment between two consecutive waypoints
    for qk in q[::50]:
        dist = []
        for a, b in zip(path[:-1], path[1:]):
            s = np.clip(np.dot(qk - a, b - a) / np.dot(b - a, b - a), 0, 1)
            dist.append(np.linalg.norm(qk - (a + s * (b - a))))
        assert min(dist) < 1e-9


def test_path_timing_duration_and_lspb_speed():
    path = [[0.0, 0.0], [1.0, 0.5]]
    fastest = path_to_trajectory(path, profile='quintic', v_max=1.0, a_max=10.0)
    assert fastest.duration == pytest.approx(1.875)       # 15/8 * 1 rad / 1 rad/s
    slow = path_to_trajectory(path, profile='quintic', v_max=1.0, a_max=10.0, duration=3.0)
    assert slow.duration == pytest.approx(3.0)
    lspb = path_to_trajectory(path, profile='lspb', v_max=1.0, a_max=10.0, duration=2.0,
                              V=0.75)
    _, qd, _ = lspb.sample(np.linspace(0, 2, 2001))
    assert np.max(qd[:, 0]) == pytest.approx(0.75)
    with pytest.raises(ValueError, match='V = .* is too large for an LSPB'):
        path_to_trajectory(path, profile='lspb', v_max=5.0, a_max=10.0, duration=2.0, V=1.5)
    with pytest.raises(ValueError, match='too short: the joint limits need at least 1.875'):
        path_to_trajectory(path, profile='quintic', v_max=1.0, a_max=10.0, duration=1.0)


# --- bad input ---------------------------------------------------------------------------

def test_bad_input():
    with pytest.raises(ValueError, match='does not move: start equals goal \\(t0 = tf\\)'):
        path_to_trajectory([[1.0, 2.0], [1.0, 2.0]], v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match='v_max and a_max must be > 0'):
        path_to_trajectory([[0.0], [1.0]], v_max=0.0, a_max=1.0)
    with pytest.raises(ValueError, match="unknown profile 'septic'"):
        path_to_trajectory([[0.0], [1.0]], profile='septic', v_max=1.0, a_max=1.0)
    with pytest.raises(ValueError, match=r'q_goal is outside the joint limits at joint\(s\) '
                                         r'\[5\]'):
        prm_plan(ARM, WALL, Q_START, [0, 0, 0, 0, 2.0, 0])
    with pytest.raises(ValueError, match='samples must be an integer >= 1'):
        prm_plan(ARM, WALL, Q_START, Q_GOAL, samples=0)
    with pytest.raises(ValueError, match='neighbours must be an integer >= 1'):
        prm_plan(ARM, WALL, Q_START, Q_GOAL, neighbours=2.5)
    with pytest.raises(ValueError, match='resolution must be > 0'):
        prm_plan(ARM, WALL, Q_START, Q_GOAL, resolution=-1.0)
    with pytest.raises(ValueError, match=r'goal must be a node index in \[0, 2\)'):
        shortest_path([[0.0], [1.0]], [[0, 1]], [1.0], 0, 2)
    with pytest.raises(ValueError, match='path needs at least 2 waypoints'):
        shortcut_path(ARM, WALL, [Q_START])
