"""Fixture files: the shipped ones, and every way a file can be wrong."""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from robo_teleop.config.device import load_device_config
from robo_teleop.config.fixtures import DEFAULT_FIXTURES, load_fixtures
from robo_teleop.config.paths import config_dir
from robo_teleop.core.teleop.virtual_fixtures import guide_gains

PARAMS = load_device_config()
FIXTURE_FILES = sorted((config_dir() / 'fixtures').glob('*.yaml'))
WALL = yaml.safe_load((config_dir() / DEFAULT_FIXTURES).read_text())


def test_the_virtual_wall_is_met_pushing_forward_from_home():
    wall, = load_fixtures()
    assert (wall.kind, wall.frame, wall.shape.shape_name) == ('forbidden', 'master_base',
                                                              'plane')
    assert wall.stiffness == PARAMS.max_stiffness
    home = PARAMS.home_position
    assert wall.shape.signed_distance(home) == pytest.approx(0.200 - home[0])   # 12 mm free
    assert wall.shape.signed_distance(home + [0.02, 0.0, 0.0]) < 0.0 < \
        wall.shape.signed_distance(home - [0.02, 0.0, 0.0])


@pytest.mark.parametrize('path', FIXTURE_FILES, ids=lambda p: p.name)
def test_every_shipped_file_loads_within_the_device_maxima(path):
    fixtures = load_fixtures(path)
    assert fixtures
    for f in fixtures:
        assert f.stiffness <= PARAMS.max_stiffness and f.damping <= PARAMS.max_damping


def test_the_shipped_guides_use_the_sai_primitives_gains():
    kp, kv = guide_gains(max_stiffness=PARAMS.max_stiffness, max_damping=PARAMS.max_damping)
    guides = [f for f in load_fixtures('fixtures/guides.yaml') if f.kind == 'guide']
    assert guides and all((f.stiffness, f.damping) == (kp, kv) for f in guides)


def test_limits_can_be_given_instead_of_the_devices():
    with pytest.raises(ValueError, match=r'stiffness must be in \(0, 300\]'):
        load_fixtures(max_stiffness=300.0)
    assert load_fixtures(max_stiffness=1000.0, max_damping=10.0)[0].stiffness == 400.0


def entry(raw):
    return raw['fixtures'][0]


@pytest.mark.parametrize('mutate, message', [
    (lambda r: entry(r).update(stiffness=400.5),
     r"fixtures\[0\]\.stiffness must be in \(0, 400\] N/m \(the device's stable maximum\), "
     r"got 400\.5"),
    (lambda r: entry(r).update(damping=4.5), r'fixtures\[0\]\.damping must be in \[0, 4\]'),
    (lambda r: entry(r).update(stiffness=-1.0), r'fixtures\[0\]\.stiffness must be in'),
    (lambda r: entry(r).update(stiffness='stiff'), r'fixtures\[0\]\.stiffness must be a finite'),
    (lambda r: entry(r).update(friction=-0.1), r'fixtures\[0\]\.friction must be >= 0'),
    (lambda r: entry(r).update(shape='cone'), r'fixtures\[0\]\.shape must be one of plane, box'),
    (lambda r: entry(r).update(frame='world'),
     r'fixtures\[0\]\.frame must be one of master_base, slave_base'),
    (lambda r: entry(r).update(kind='sticky'), r'fixtures\[0\]\.kind must be one of forbidden'),
    (lambda r: entry(r).update(shape='line'), r"fixtures\[0\]\.shape: a forbidden fixture"),
    (lambda r: entry(r).pop('pose'), r"fixtures\[0\]: missing field 'pose'"),
    (lambda r: entry(r).pop('damping'), r"fixtures\[0\]: missing field 'damping'"),
    (lambda r: entry(r).pop('shape'), r"fixtures\[0\]: missing field 'shape'"),
    (lambda r: entry(r)['pose'].pop('normal'), r"fixtures\[0\]\.pose: missing field 'normal'"),
    (lambda r: entry(r).update(colour=[1, 0, 0]), r"fixtures\[0\]: unknown field 'colour'"),
    (lambda r: entry(r).update(size=[1, 1, 1]), r"fixtures\[0\]: unknown field 'size'"),
    (lambda r: entry(r)['pose'].update(rpy=[0, 0, 0]), r"fixtures\[0\]\.pose: unknown field"),
    (lambda r: entry(r)['pose'].update(normal=[0, 0, 0]),
     r'fixtures\[0\]\.pose\.normal must be non-zero'),
    (lambda r: entry(r)['pose'].update(position=[0.2, 0.0]),
     r'fixtures\[0\]\.pose\.position must be a list of 3'),
    (lambda r: entry(r).update(name=''), r'fixtures\[0\]\.name must be a non-empty string'),
    (lambda r: r['fixtures'].append(copy.deepcopy(entry(r))),
     r"fixture names must be unique, 'virtual_wall' is used twice"),
    (lambda r: r.update(walls=[]), r"fixture file: unknown field 'walls'"),
    (lambda r: r.pop('fixtures'), r"fixture file: missing field 'fixtures'"),
    (lambda r: r.update(fixtures={'a': 1}), r'fixtures must be a list'),
    (lambda r: r['fixtures'].__setitem__(0, 'wall'), r'fixtures\[0\] must be a mapping'),
    (lambda r: r['fixtures'].__setitem__(0, {'shape': 'box', 'kind': 'forbidden',
                                             'frame': 'slave_base', 'stiffness': 100,
                                             'damping': 1, 'size': [0.1, -0.1, 0.1],
                                             'pose': {'position': [0, 0, 0]}}),
     r'fixtures\[0\]\.size must be > 0 m on every axis'),
    (lambda r: r['fixtures'].__setitem__(0, {'shape': 'cylinder', 'kind': 'forbidden',
                                             'frame': 'slave_base', 'stiffness': 100,
                                             'damping': 1, 'radius': 0.1,
                                             'pose': {'position': [0, 0, 0]}}),
     r"fixtures\[0\]: missing field 'length'"),
], ids=lambda v: v if isinstance(v, str) else '')
def test_a_bad_file_is_refused_naming_the_file_and_the_field(tmp_path, mutate, message):
    raw = copy.deepcopy(WALL)
    mutate(raw)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match=rf'bad\.yaml: {message}'):
        load_fixtures(bad)


def test_an_unreadable_or_malformed_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match='cannot read'):
        load_fixtures(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('fixtures: [{shape: plane\n')
    with pytest.raises(ValueError, match=r'bad\.yaml: not valid YAML'):
        load_fixtures(bad)
    bad.write_text('- 1\n')
    with pytest.raises(ValueError, match=r'bad\.yaml: must hold a mapping'):
        load_fixtures(bad)


def test_a_later_bad_entry_refuses_the_whole_file(tmp_path):
    raw = copy.deepcopy(WALL)
    second = copy.deepcopy(entry(raw))
    second.update(name='second', stiffness=1e4)
    raw['fixtures'].append(second)
    bad = tmp_path / 'two.yaml'
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match=r'two\.yaml: fixtures\[1\]\.stiffness'):
        load_fixtures(bad)
    np.testing.assert_array_equal(load_fixtures()[0].shape.normal, [-1.0, 0.0, 0.0])
