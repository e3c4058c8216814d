"""Virtual fixtures: shape geometry, the proxy step, slave-side enforcement, frame mapping."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.math.rotations import rpy_to_rot
from robo_teleop.core.teleop.clutch import ClutchedScaling
from robo_teleop.core.teleop.virtual_fixtures import (
    SKIN,
    BoxShape,
    CylinderShape,
    Fixture,
    LineShape,
    PlaneShape,
    SphereShape,
    enforce_fixtures,
    fixtures_from_dict,
    guide_gains,
    master_to_slave_fixtures,
    nearest_free_point,
    slave_to_master_fixtures,
    slide_proxy,
)

coord = st.floats(-0.3, 0.3)
point = st.tuples(coord, coord, coord).map(np.array)
angle = st.floats(-math.pi, math.pi)
rotation = st.tuples(angle, angle, angle).map(lambda rpy: rpy_to_rot(*rpy))
length = st.floats(0.005, 0.2)
shape = st.one_of(
    st.builds(lambda p, n: PlaneShape(point=p, normal=n), point,
              point.filter(lambda n: np.linalg.norm(n) > 1e-3)),
    st.builds(lambda c, s, R: BoxShape(centre=c, size=s, rotation=R), point,
              st.tuples(length, length, length), rotation),
    st.builds(lambda c, r: SphereShape(centre=c, radius=r), point, length),
    st.builds(lambda c, r, h, R: CylinderShape(centre=c, radius=r, length=h, rotation=R),
              point, length, length, rotation),
)


def forbidden(shape, name='', **kw) -> Fixture:
    return Fixture(shape=shape, kind='forbidden', frame='slave_base',
                   stiffness=kw.pop('stiffness', 400.0), damping=kw.pop('damping', 2.0),
                   name=name, **kw)


# -- geometry ------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(shape, point)
def test_the_closest_point_is_on_the_surface_at_the_signed_distance(s, p):
    on, n = s.closest_point(p)
    assert abs(s.signed_distance(on)) < 1e-12
    assert np.linalg.norm(n) == pytest.approx(1.0)
    sd = s.signed_distance(p)
    assert np.linalg.norm(p - on) == pytest.approx(abs(sd), abs=1e-12)
    if abs(sd) > 1e-9:                     # p lies along the normal, outside or inside
        np.testing.assert_allclose((p - on) / sd, n, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(shape, point, point)
def test_a_proxy_never_ends_inside_a_region(s, start, goal):
    start = nearest_free_point(start, [s])
    assert s.signed_distance(start) >= -SKIN
    m = slide_proxy(start, goal, [s])
    assert s.signed_distance(m.position) >= -SKIN
    if s.signed_distance(goal) >= 0.0 and not m.touched:
        np.testing.assert_array_equal(m.position, goal)


def test_the_proxy_reaches_a_free_goal_and_stops_at_a_surface_otherwise():
    box = BoxShape(centre=[0.0, 0.0, 0.0], size=[0.1, 0.1, 0.1])
    free = slide_proxy([0.2, 0.0, 0.0], [0.2, 0.1, 0.0], [box])
    np.testing.assert_array_equal(free.position, [0.2, 0.1, 0.0])
    assert free.touched == ()
    held = slide_proxy([0.0, 0.0, 0.2], [0.01, 0.02, 0.03], [box])
    np.testing.assert_allclose(held.position, [0.01, 0.02, 0.05])
    assert held.touched == (0,)
    np.testing.assert_allclose(held.normals[0], [0.0, 0.0, 1.0])


def test_on_a_sphere_the_proxy_settles_at_the_point_nearest_the_goal():
    ball = SphereShape(centre=[0.0, 0.0, 0.0], radius=0.05)
    p = np.array([0.0, 0.0, 0.06])
    goal = np.array([0.0, 0.03, 0.0])
    for _ in range(20):                    # a held handle, cycle after cycle
        p = slide_proxy(p, goal, [ball]).position
    np.testing.assert_allclose(p, ball.closest_point(goal)[0], atol=1e-5)


# -- slave-side enforcement ----------------------------------------------------------------

def test_100_random_paths_through_a_forbidden_box_never_put_the_tool_inside():
    rng = np.random.default_rng(27)
    tool_radius = 0.01
    box = BoxShape(centre=[0.55, 0.0, 0.2], size=[0.1, 0.06, 0.12],
                   rotation=rpy_to_rot(0.2, -0.3, 0.5))
    fixtures = [forbidden(box, 'box')]
    crossings = 0
    for _ in range(100):
        # from one side to the other through the box, at a random step size
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        start = box.centre - 0.2 * direction + rng.uniform(-0.02, 0.02, 3)
        end = box.centre + 0.2 * direction + rng.uniform(-0.02, 0.02, 3)
        steps = int(rng.integers(4, 80))
        previous = None
        for s in np.linspace(0.0, 1.0, steps):
            target = start + s * (end - start)
            e = enforce_fixtures(target, fixtures, previous=previous, tool_radius=tool_radius)
            assert box.signed_distance(e.position) >= tool_radius - SKIN
            if box.signed_distance(target) < tool_radius:
                assert e.constrained and e.holding == ('box',)
                crossings += 1
            if previous is not None:       # the tool's straight move between targets
                for f in np.linspace(0.0, 1.0, 21):
                    x = previous + f * (e.position - previous)
                    assert box.signed_distance(x) >= tool_radius - SKIN
            previous = e.position
    assert crossings > 300


def test_a_target_outside_every_region_is_left_alone():
    box = BoxShape(centre=[0.55, 0.0, 0.2], size=[0.1, 0.1, 0.1])
    e = enforce_fixtures([0.3, 0.0, 0.2], [forbidden(box)], previous=[0.3, 0.05, 0.2])
    np.testing.assert_array_equal(e.position, [0.3, 0.0, 0.2])
    assert not e.constrained and e.penetration == 0.0 and e.holding == ()


@settings(max_examples=50, deadline=None)
@given(point, point.filter(lambda d: np.linalg.norm(d) > 1e-3))
def test_guides_project_the_target_onto_the_line_and_plane(target, axis):
    base = np.array([0.4, -0.1, 0.2])
    line = Fixture(shape=LineShape(point=base, direction=axis), kind='guide',
                   frame='slave_base', stiffness=200.0, damping=4.0, name='line')
    plane = Fixture(shape=PlaneShape(point=base, normal=axis), kind='guide',
                    frame='slave_base', stiffness=200.0, damping=4.0, name='plane')
    u = axis / np.linalg.norm(axis)
    on_line = enforce_fixtures(target, [line]).position
    on_plane = enforce_fixtures(target, [plane]).position
    assert line.shape.signed_distance(on_line) < 1e-12
    assert abs(plane.shape.signed_distance(on_plane)) < 1e-12
    assert abs((target - on_line) @ u) < 1e-12                       # moved across only
    np.testing.assert_allclose(np.cross(target - on_plane, u), 0.0, atol=1e-12)


def test_a_forbidden_region_wins_over_a_guide():
    line = Fixture(shape=LineShape(point=[0.4, 0.0, 0.2], direction=[1.0, 0.0, 0.0]),
                   kind='guide', frame='slave_base', stiffness=200.0, damping=4.0, name='line')
    box = forbidden(BoxShape(centre=[0.6, 0.0, 0.2], size=[0.1, 0.1, 0.1]), 'box')
    e = enforce_fixtures([0.62, 0.03, 0.2], [line, box], previous=[0.4, 0.0, 0.2])
    np.testing.assert_allclose(e.position, [0.55, 0.0, 0.2])
    assert e.holding == ('line', 'box')


def test_enforcement_refuses_fixtures_in_the_other_frame_and_bad_input():
    wall = Fixture(shape=PlaneShape(point=[0.2, 0, 0], normal=[-1, 0, 0]), kind='forbidden',
                   frame='master_base', stiffness=400.0, damping=2.0, name='wall')
    with pytest.raises(ValueError, match=r'fixtures\[0\] \(wall\) is in master_base'):
        enforce_fixtures([0.3, 0.0, 0.0], [wall])
    with pytest.raises(ValueError, match='target'):
        enforce_fixtures([0.3, np.nan, 0.0], [])
    with pytest.raises(ValueError, match='tool_radius'):
        enforce_fixtures([0.3, 0.0, 0.0], [], tool_radius=-0.01)


# -- frames -------------------------------------------------------------------------------

@settings(max_examples=50, deadline=None)
@given(shape, st.floats(0.2, 5.0), point, point)
def test_mapping_between_frames_follows_the_clutched_scaling(s, mu, master, slave):
    scaling = ClutchedScaling(mu=mu)
    scaling.engage(master=master, slave=slave)
    f = forbidden(s, stiffness=300.0, damping=1.5, friction=0.2)
    m, = slave_to_master_fixtures([f], mu=mu, offset=scaling.offset)
    assert (m.frame, m.stiffness, m.damping, m.friction) == ('master_base', 300.0, 1.5, 0.2)
    probe = np.array([0.01, -0.02, 0.03])
    # a master point is inside the mapped region exactly when its slave target is inside
    x_m = master + probe
    x_s = scaling.slave_target(x_m)
    assert m.shape.signed_distance(x_m) * mu == pytest.approx(s.signed_distance(x_s),
                                                               abs=1e-12)
    back, = master_to_slave_fixtures([m], mu=mu, offset=scaling.offset)
    assert back.frame == 'slave_base'
    assert back.shape.signed_distance(x_s) == pytest.approx(s.signed_distance(x_s), abs=1e-12)
    assert slave_to_master_fixtures([m], mu=mu, offset=scaling.offset)[0] is m


# -- construction --------------------------------------------------------------------------

@pytest.mark.parametrize('make, message', [
    (lambda: BoxShape(centre=[0, 0, 0], size=[0.1, 0.0, 0.1]), 'size must be > 0'),
    (lambda: SphereShape(centre=[0, 0, 0], radius=-1.0), 'radius must be > 0'),
    (lambda: CylinderShape(centre=[0, 0, 0], radius=0.1, length=math.inf), 'length'),
    (lambda: PlaneShape(point=[0, 0, 0], normal=[0, 0, 0]), 'normal must be non-zero'),
    (lambda: LineShape(point=[0, 0], direction=[1, 0, 0]), 'point must have shape'),
    (lambda: BoxShape(centre=[0, 0, 0], size=[1, 1, 1], rotation=2 * np.eye(3)), 'rotation'),
    (lambda: Fixture(shape=LineShape(point=[0, 0, 0], direction=[1, 0, 0]), kind='forbidden',
                     frame='slave_base', stiffness=1.0, damping=0.0), 'shape of a forbidden'),
    (lambda: Fixture(shape=SphereShape(centre=[0, 0, 0], radius=1.0), kind='guide',
                     frame='slave_base', stiffness=1.0, damping=0.0), 'shape of a guide'),
    (lambda: Fixture(shape=SphereShape(centre=[0, 0, 0], radius=1.0), kind='keep_out',
                     frame='slave_base', stiffness=1.0, damping=0.0), 'kind must be one of'),
    (lambda: forbidden(SphereShape(centre=[0, 0, 0], radius=1.0), stiffness=0.0),
     'stiffness must be > 0'),
    (lambda: forbidden(SphereShape(centre=[0, 0, 0], radius=1.0), damping=-1.0),
     'damping must be >= 0'),
    (lambda: forbidden(SphereShape(centre=[0, 0, 0], radius=1.0), friction=np.nan),
     'friction'),
])
def test_bad_shapes_and_fixtures_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_fixtures_from_dict_reads_every_shape():
    data = {'fixtures': [
        {'shape': 'plane', 'kind': 'forbidden', 'frame': 'master_base', 'stiffness': 400.0,
         'damping': 2.0, 'pose': {'position': [0.2, 0, 0.13], 'normal': [-2, 0, 0]}},
        {'shape': 'box', 'kind': 'forbidden', 'frame': 'slave_base', 'stiffness': 300,
         'damping': 1, 'friction': 0.4, 'size': [0.1, 0.2, 0.3], 'name': 'crate',
         'pose': {'position': [0.5, 0, 0.1], 'rpy': [0, 0, math.pi / 2]}},
        {'shape': 'sphere', 'kind': 'forbidden', 'frame': 'slave_base', 'stiffness': 300,
         'damping': 1, 'radius': 0.05, 'pose': {'position': [0.4, 0.2, 0.1]}},
        {'shape': 'cylinder', 'kind': 'forbidden', 'frame': 'slave_base', 'stiffness': 300,
         'damping': 1, 'radius': 0.02, 'length': 0.3, 'pose': {'position': [0.4, -0.2, 0]}},
        {'shape': 'line', 'kind': 'guide', 'frame': 'slave_base', 'stiffness': 200,
         'damping': 4, 'pose': {'position': [0.4, 0, 0.2], 'direction': [0, 0, 3]}},
    ]}
    plane, box, sphere, cylinder, line = fixtures_from_dict(data)
    np.testing.assert_array_equal(plane.shape.normal, [-1.0, 0.0, 0.0])
    assert box.name == 'crate' and box.friction == 0.4 and sphere.name == 'sphere_2'
    np.testing.assert_allclose(box.shape.rotation, rpy_to_rot(0, 0, math.pi / 2))
    assert box.shape.signed_distance([0.59, 0.0, 0.1]) < 0.0 < box.shape.signed_distance(
        [0.5, 0.09, 0.1])                               # turned: its 0.2 m edge along x
    assert cylinder.shape.length == 0.3 and sphere.shape.radius == 0.05
    np.testing.assert_array_equal(line.shape.direction, [0.0, 0.0, 1.0])
    assert plane.friction == 0.0 and line.kind == 'guide'


def test_guide_gains_follow_the_sai_primitives_rule():
    kp, kv = guide_gains(max_stiffness=400.0, max_damping=4.0)
    assert kp == 200.0 and kv == 4.0                    # 2 sqrt(200) = 28.3, capped
    assert guide_gains(max_stiffness=2.0, max_damping=4.0) == (1.0, 2.0)   # not capped
