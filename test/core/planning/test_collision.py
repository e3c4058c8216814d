"""core.collision: exact capsule distances against brute force, batch frames, edges."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA

from robo_teleop.core.math.rotations import rpy_to_rot
from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    arm_clearance,
    batch_frames,
    certified_margin,
    edge_is_free,
    in_collision,
    interpolate_edge,
    link_clearances,
    path_collision_reason,
    segment_box_distance,
    segment_sphere_distance,
)
from robo_teleop.core.planning.scene import scene_from_dict

RADII = [0.08, 0.06, 0.05, 0.04, 0.04, 0.025]
ARM = ArmModel(PUMA, RADII)

coord = st.floats(-2.0, 2.0, allow_nan=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
half = st.tuples(*[st.floats(0.05, 0.6)] * 3).map(np.array)


def _box_sdf_brute(p, centre, R, h):
    local = (p - centre) @ R
    q = np.abs(local) - h
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def _golden_min(f, lo=0.0, hi=1.0, iterations=200):
    """Minimum of a convex function on [lo, hi] by golden-section search (independent)."""
    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    for _ in range(iterations):
        if f(c) < f(d):
            b = d
        else:
            a = c
        c, d = b - g * (b - a), a + g * (b - a)
    t = 0.5 * (a + b)
    return min(f(t), f(lo), f(hi))


@settings(max_examples=300, deadline=None)
@given(vec3, vec3, vec3, st.tuples(angle, angle, angle), half)
def test_segment_box_distance_is_the_exact_minimum_outside(p0, p1, centre, rpy, h):
    R = rpy_to_rot(*rpy)
    d, t = segment_box_distance(p0, p1, centre, R, h)

    def f(s):
        return float(_box_sdf_brute(p0 + s * (p1 - p0), centre, R, h))

    best = _golden_min(f)
    if best > 1e-9:
        assert d == pytest.approx(best, abs=1e-9)
        # t is where the minimum is attained
        assert f(float(t)) == pytest.approx(float(d), abs=1e-9)
    else:
        # touching or entering the box: a value <= 0, never below the true minimum
        assert d <= 1e-12
        assert d >= best - 1e-9


@settings(max_examples=200, deadline=None)
@given(vec3, vec3, vec3, st.floats(0.05, 0.5))
def test_segment_sphere_distance_matches_dense_sampling(p0, p1, c, r):
    d, t = segment_sphere_distance(p0, p1, c, r)
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    sampled = np.linalg.norm(p0 + s * (p1 - p0) - c, axis=1) - r
    spacing = np.linalg.norm(p1 - p0) / 20000
    assert sampled.min() - spacing <= d <= sampled.min() + 1e-12
    assert np.linalg.norm(p0 + t * (p1 - p0) - c) - r == pytest.approx(float(d), abs=1e-12)


def test_box_distance_broadcasts_over_segments_and_boxes():
    p0 = np.zeros((4, 1, 3))
    p1 = np.zeros((4, 1, 3)) + [0.0, 0.0, 1.0]
    centres = np.array([[1.0, 0.0, 0.5], [2.0, 0.0, 0.5]])
    d, t = segment_box_distance(p0, p1, centres, np.eye(3), [0.5, 0.5, 0.5])
    assert d.shape == (4, 2)
    assert np.allclose(d, [[0.5, 1.5]] * 4)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-3.0, 3.0)] * 6), min_size=1, max_size=5))
def test_batch_frames_equal_fk_all(qs):
    Q = np.array(qs)
    frames = batch_frames(PUMA, Q)
    for q, F in zip(Q, frames):
        assert np.allclose(F, PUMA.fk_all(q, include_tool=True), atol=1e-12)


def test_wall_from_scene_is_a_box_behind_its_face():
    scene = scene_from_dict({'walls': [{'point': [0.55, -0.15, 0.1], 'normal': [-1, 0, 0],
                                        'size': [1.2, 1.0], 'thickness': 0.02}]})
    obs = Obstacles.from_scene(scene)
    # a point 1 cm in front of the face (x = 0.54), in the middle of the wall
    d, _ = segment_box_distance([0.54, -0.15, 0.1], [0.54, -0.15, 0.1], obs.box_centres[0],
                                obs.box_rotations[0], obs.box_half_extents[0])
    assert float(d) == pytest.approx(0.01, abs=1e-12)


def test_clearance_of_each_capsule_matches_its_own_geometry():
    # one sphere; each capsule's clearance is point-to-segment distance minus both radii
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.1, 'position': [0.3, 0.4, 0.5]}]}))
    q = np.array([0.3, -0.4, 0.5, 0.2, 0.6, -0.1])
    dist, points, frames = link_clearances(ARM, obs, q)
    origins = frames[:, :3, 3]
    c = np.array([0.3, 0.4, 0.5])
    for i in range(6):
        a, b = origins[i], origins[i + 1]
        s = np.linspace(0, 1, 100001)[:, None]
        brute = np.linalg.norm(a + s * (b - a) - c, axis=1).min() - 0.1 - RADII[i]
        assert dist[i, 0] == pytest.approx(brute, abs=1e-6)
        # the reported point is on the axis and attains the distance
        assert np.linalg.norm(points[i, 0] - c) - 0.1 - RADII[i] == pytest.approx(
            dist[i, 0], abs=1e-12)
    assert arm_clearance(ARM, obs, q) == pytest.approx(dist.min())


def test_home_is_clear_of_the_default_wall_and_pushing_through_it_is_not():
    from robo_teleop.config.paths import config_path
    from robo_teleop.config.scene import load_scene
    obs = Obstacles.from_scene(load_scene(config_path('scenes/default.yaml')))
    home = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    assert not in_collision(ARM, obs, home)
    # stretched straight forward the arm reaches about x = 0.95 m, through the wall at 0.55
    forward = np.radians([0.0, 0.0, -90.0, 0.0, 0.0, 0.0])
    assert PUMA.fk(forward)[0, 3] > 0.6
    assert in_collision(ARM, obs, forward)
    assert list(in_collision(ARM, obs, [home, forward])) == [False, True]


def test_margin_inflates_the_test():
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.1, 'position': [0.3, 0.4, 0.5]}]}))
    q = np.zeros(6)
    c = arm_clearance(ARM, obs, q)
    assert c > 0
    assert not in_collision(ARM, obs, q, margin=c * 0.99)
    assert in_collision(ARM, obs, q, margin=c * 1.01)


def test_edge_check_finds_a_collision_between_free_ends():
    # sweeping joint 1 by 1.2 rad carries the arm through a sphere placed halfway
    q_a = np.radians([-35.0, -30.0, 40.0, 0.0, -30.0, 0.0])
    q_b = q_a + [1.2, 0, 0, 0, 0, 0]
    mid = 0.5 * (q_a + q_b)
    tip = PUMA.fk(mid)[:3, 3]
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.05, 'position': tip.tolist()}]}))
    assert not in_collision(ARM, obs, q_a) and not in_collision(ARM, obs, q_b)
    assert not edge_is_free(ARM, obs, q_a, q_b, resolution=0.02)
    # every interpolated configuration is checked: the free one is free at each
    away = q_a + [0, 0, 0.0, 0, 0.3, 0]
    path = interpolate_edge(q_a, away, resolution=0.02)
    assert edge_is_free(ARM, obs, q_a, away, resolution=0.02) == (
        not np.any(in_collision(ARM, obs, path)))


def test_a_path_is_judged_point_by_point_and_edge_by_edge():
    q_a = np.radians([-35.0, -30.0, 40.0, 0.0, -30.0, 0.0])
    q_b = q_a + [1.2, 0, 0, 0, 0, 0]
    tip = PUMA.fk(0.5 * (q_a + q_b))[:3, 3]
    obs = Obstacles.from_scene(scene_from_dict({'spheres': [
        {'radius': 0.05, 'position': tip.tolist()}]}))
    away = q_a + [0, 0, 0.0, 0, 0.3, 0]
    assert path_collision_reason(ARM, obs, [q_a, away], resolution=0.02) is None
    # free ends, the edge between them through the sphere
    assert path_collision_reason(ARM, obs, [away, q_a, q_b], resolution=0.02) == \
        'the path between points 1 and 2 meets the scene'
    assert path_collision_reason(ARM, obs, [q_a, 0.5 * (q_a + q_b)], resolution=0.02) == \
        'point 1 of 2 meets the scene'
    assert path_collision_reason(ARM, Obstacles.from_bodies([]), [q_a, q_b],
                                 resolution=0.02) is None
    with pytest.raises(ValueError, match='positions'):
        path_collision_reason(ARM, obs, [[0.0] * 5], resolution=0.02)


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-3.0, 3.0)] * 6), st.tuples(*[st.floats(-1.0, 1.0)] * 6))
def test_certified_margin_bounds_how_far_the_arm_moves_between_checks(q, direction):
    # a joint change of at most resolution / 2 per joint moves no frame origin (and so no
    # point of any capsule axis) farther than the certified margin
    resolution = 0.02
    q = np.array(q)
    dq = np.array(direction) * resolution / 2
    before = PUMA.fk_all(q, include_tool=True)[:, :3, 3]
    after = PUMA.fk_all(q + dq, include_tool=True)[:, :3, 3]
    assert np.max(np.linalg.norm(after - before, axis=1)) <= certified_margin(ARM, resolution)


def test_certified_margin_is_tight_enough_to_be_useful():
    # stretched out, joint 2 alone moves the tool by about its 1.03 m lever arm
    q = np.radians([0.0, 0.0, -90.0, 0.0, 0.0, 0.0])
    moved = PUMA.fk(q + [0, 0.01, 0, 0, 0, 0])[:3, 3] - PUMA.fk(q)[:3, 3]
    assert certified_margin(ARM, 0.02) < 4 * np.linalg.norm(moved)


def test_interpolation_respects_the_resolution():
    path = interpolate_edge([0.0, 1.0, 2.0], [0.5, 0.0, 2.2], resolution=0.03)
    assert np.max(np.abs(np.diff(path, axis=0))) <= 0.03 + 1e-15
    assert np.allclose(path[0], [0.0, 1.0, 2.0]) and np.allclose(path[-1], [0.5, 0.0, 2.2])


def test_no_obstacles_means_no_collision():
    empty = Obstacles.from_scene(scene_from_dict({}))
    assert empty.count == 0
    assert arm_clearance(ARM, empty, np.zeros(6)) == np.inf
    assert edge_is_free(ARM, empty, np.zeros(6), np.ones(6), resolution=0.1)


# --- bad input -------------------------------------------------------------------------

def test_bad_radii():
    with pytest.raises(ValueError, match=r'radii must have shape \(6\)'):
        ArmModel(PUMA, [0.1] * 5)
    with pytest.raises(ValueError, match='radii must be >= 0'):
        ArmModel(PUMA, [0.1, 0.1, -0.1, 0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match='radii contains NaN'):
        ArmModel(PUMA, [0.1, 0.1, np.nan, 0.1, 0.1, 0.1])


def test_bad_configurations():
    obs = Obstacles.from_scene(scene_from_dict({}))
    with pytest.raises(ValueError, match=r'Q must have shape \(N, 6\)'):
        arm_clearance(ARM, obs, np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r'Q must have shape \(6\), got \(5,\)'):
        arm_clearance(ARM, obs, np.zeros(5))
    with pytest.raises(ValueError, match='Q contains NaN'):
        in_collision(ARM, obs, [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match=r'qb must have shape \(6\)'):
        edge_is_free(ARM, obs, np.zeros(6), np.zeros(5), resolution=0.1)


def test_bad_resolution_and_margin():
    obs = Obstacles.from_scene(scene_from_dict({}))
    with pytest.raises(ValueError, match='resolution must be > 0'):
        edge_is_free(ARM, obs, np.zeros(6), np.ones(6), resolution=0.0)
    with pytest.raises(ValueError, match='margin must be >= 0'):
        in_collision(ARM, obs, np.zeros(6), margin=-0.1)
    with pytest.raises(ValueError, match='resolution must be finite'):
        interpolate_edge([0.0], [1.0], resolution=float('inf'))


def test_bad_primitives():
    with pytest.raises(ValueError, match='half_extents must be > 0'):
        segment_box_distance(np.zeros(3), np.ones(3), np.zeros(3), np.eye(3), [0.1, 0.0, 0.1])
    with pytest.raises(ValueError, match=r'rotation must have shape \(\.\.\., 3, 3\)'):
        segment_box_distance(np.zeros(3), np.ones(3), np.zeros(3), np.eye(2), [0.1] * 3)
    with pytest.raises(ValueError, match='radius must be > 0'):
        segment_sphere_distance(np.zeros(3), np.ones(3), np.zeros(3), -1.0)
    with pytest.raises(ValueError, match=r'p0 must have shape \(\.\.\., 3\)'):
        segment_sphere_distance(np.zeros(2), np.ones(3), np.zeros(3), 1.0)
    with pytest.raises(ValueError, match='box_half_extents and sphere_radii must be > 0'):
        Obstacles(np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)), np.zeros((0, 3)),
                  np.zeros(0))
