"""Tests for robo_teleop.core.planning.scene: scene data, wall geometry, validation messages."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.planning.scene import (
    DEFAULT_STIFFNESS,
    Box,
    Contact,
    Sphere,
    Wall,
    scene_from_dict,
    wall_frame,
)

WALL = {'name': 'front', 'point': [0.55, 0.0, 0.2], 'normal': [-1.0, 0.0, 0.0],
        'size': [1.2, 1.0]}

unit_vectors = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(lambda v: v / np.linalg.norm(v))


def test_full_scene_reads_every_kind_with_defaults_and_overrides():
    scene = scene_from_dict({
        'name': 'lab', 'description': 'two things',
        'contact': {'stiffness': 2000.0, 'damping': 10.0, 'friction': 0.3},
        'boxes': [{'size': [0.1, 0.2, 0.3], 'position': [0.5, 0, 0], 'rpy': [0, 0, math.pi / 2],
                   'stiffness': 8000.0}],
        'spheres': [{'name': 'ball', 'radius': 0.05, 'position': [0.4, 0.1, 0.0],
                     'colour': [1, 0, 0, 1]}],
        'walls': [WALL],
    })
    assert scene.name == 'lab' and scene.description == 'two things'
    box, = scene.boxes
    assert box.name == 'box_0'
    assert box.contact == Contact(stiffness=8000.0, damping=10.0, friction=0.3)
    np.testing.assert_allclose(box.rotation @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    ball, = scene.spheres
    assert ball.colour == (1.0, 0.0, 0.0, 1.0)
    assert ball.contact == Contact(stiffness=2000.0, damping=10.0, friction=0.3)
    wall, = scene.walls
    assert wall.name == 'front' and wall.thickness > 0
    assert [b.name for b in scene.bodies()] == ['box_0', 'ball', 'front']
    assert isinstance(scene.bodies()[2], Box)


def test_empty_scene_is_allowed():
    scene = scene_from_dict({})
    assert scene.bodies() == ()
    assert scene_from_dict(None).bodies() == ()


def test_default_contact_when_nothing_is_given():
    sphere = scene_from_dict({'spheres': [{'radius': 0.1, 'position': [0, 0, 1]}]}).spheres[0]
    assert isinstance(sphere, Sphere)
    assert sphere.contact.stiffness == DEFAULT_STIFFNESS


@settings(max_examples=200, deadline=None)
@given(unit_vectors)
def test_wall_frame_is_a_rotation_with_x_along_the_normal(n):
    R = wall_frame(n)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R[:, 0], n, atol=1e-12)


def test_vertical_wall_keeps_its_height_vertical_and_a_floor_gets_world_x():
    np.testing.assert_allclose(wall_frame([0.0, 1.0, 0.0])[:, 2], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(wall_frame([0.0, 0.0, 1.0])[:, 2], [1, 0, 0], atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(unit_vectors, st.floats(0.001, 0.2), st.tuples(*[st.floats(-1, 1)] * 3))
def test_wall_box_face_passes_through_point_and_body_lies_behind(n, thickness, point):
    wall = Wall('w', np.array(point), n, np.array([1.0, 0.5]), thickness=thickness)
    box = wall.to_box()
    # Centre behind the face by half the thickness; the touched face (+x of the
    # box) contains the wall's point.
    assert wall.signed_distance(box.position) == pytest.approx(-thickness / 2, abs=1e-12)
    face_centre = box.position + box.rotation[:, 0] * box.size[0] / 2
    np.testing.assert_allclose(face_centre, point, atol=1e-12)
    assert box.size.tolist() == pytest.approx([thickness, 1.0, 0.5])


def test_wall_normal_is_normalised():
    wall = scene_from_dict({'walls': [{**WALL, 'normal': [-3.0, 0.0, 0.0]}]}).walls[0]
    np.testing.assert_allclose(wall.normal, [-1, 0, 0])
    assert wall.signed_distance([0.45, 0.0, 0.0]) == pytest.approx(0.1)


def test_scene_arrays_are_read_only():
    wall = scene_from_dict({'walls': [WALL]}).walls[0]
    with pytest.raises(ValueError):
        wall.point[0] = 1.0


@pytest.mark.parametrize('data, message', [
    ({'walls': [{**WALL, 'normal': [0, 0, 0]}]},
     r'walls\[0\]\.normal must be non-zero'),
    ({'walls': [WALL, {**WALL, 'name': 'b', 'size': [1.0]}]},
     r'walls\[1\]\.size must be a list of 2 finite numbers'),
    ({'walls': [{**WALL, 'size': [1.0, -1.0]}]}, r'walls\[0\]\.size must be > 0'),
    ({'walls': [{**WALL, 'thickness': 0}]}, r'walls\[0\]\.thickness must be > 0'),
    ({'walls': [{k: v for k, v in WALL.items() if k != 'point'}]},
     r"walls\[0\]: missing field 'point'"),
    ({'boxes': [{'size': [0.1, 0.1], 'position': [0, 0, 0]}]},
     r'boxes\[0\]\.size must be a list of 3'),
    ({'boxes': [{'size': [0.1, 0.1, 0.1], 'position': [0, float('nan'), 0]}]},
     r'boxes\[0\]\.position must be a list of 3 finite numbers'),
    ({'boxes': [{'size': [0.1, 0.1, 0.1], 'position': [0, 0, 0], 'rpy': 'up'}]},
     r'boxes\[0\]\.rpy must be a list of 3'),
    ({'spheres': [{'radius': -0.1, 'position': [0, 0, 0]}]}, r'spheres\[0\]\.radius must be > 0'),
    ({'spheres': [{'radius': True, 'position': [0, 0, 0]}]},
     r'spheres\[0\]\.radius must be a finite number'),
    ({'spheres': [{'radius': 0.1, 'position': [0, 0, 0], 'stiffness': 0}]},
     r'spheres\[0\]\.stiffness must be > 0'),
    ({'spheres': [{'radius': 0.1, 'position': [0, 0, 0], 'damping': -1}]},
     r'spheres\[0\]\.damping must be >= 0'),
    ({'spheres': [{'radius': 0.1, 'position': [0, 0, 0], 'colour': [1, 0, 0, 2]}]},
     r'spheres\[0\]\.colour must have every entry in \[0, 1\]'),
    ({'spheres': [{'radius': 0.1, 'position': [0, 0, 0], 'color': [1, 0, 0, 1]}]},
     r"spheres\[0\]: unknown field 'color'"),
    ({'spheres': [{'radius': 0.1, 'position': [0, 0, 0], 'name': ''}]},
     r'spheres\[0\]\.name must be a non-empty string'),
    ({'spheres': 'ball'}, r'spheres must be a list'),
    ({'spheres': ['ball']}, r'spheres\[0\] must be a mapping'),
    ({'contact': {'friction': -0.5}}, r'contact\.friction must be >= 0'),
    ({'contact': {'stiff': 1.0}}, r"contact: unknown field 'stiff'"),
    ({'walls': [WALL], 'spheres': [{'name': 'front', 'radius': 0.1, 'position': [0, 0, 0]}]},
     r"body names must be unique, 'front' is used twice"),
    ({'wall': [WALL]}, r"scene: unknown field 'wall'"),
    ({'name': 3}, r'name must be a string'),
    ([WALL], r'scene must be a mapping'),
])
def test_bad_scene_is_refused_naming_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        scene_from_dict(data, source='my_scene.yaml')
    with pytest.raises(ValueError, match=r'^my_scene\.yaml: '):
        scene_from_dict(data, source='my_scene.yaml')


def test_wall_frame_refuses_bad_normals():
    with pytest.raises(ValueError, match='normal must be a finite non-zero 3-vector'):
        wall_frame([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='normal must be a finite non-zero 3-vector'):
        wall_frame([1.0, 0.0])
