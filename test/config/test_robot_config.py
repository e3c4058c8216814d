"""Robot YAML loading: units conversion, default paths, errors naming field and file."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from robo_teleop.config.robot import (
    config_dir,
    load_chain,
    load_home_q,
    load_link_radii,
    load_robot_dict,
    robot_config_path,
)

PUMA_YAML = Path(__file__).resolve().parents[2] / 'config' / 'robots' / 'puma560.yaml'


def test_default_path_is_repository_config():
    assert config_dir() == PUMA_YAML.parents[1]
    assert robot_config_path('puma560') == PUMA_YAML


def test_degrees_in_file_become_radians():
    raw = yaml.safe_load(PUMA_YAML.read_text())
    assert raw['units']['angle'] == 'deg'
    chain = load_chain('puma560')
    for i, joint in enumerate(raw['joints']):
        assert chain.alpha[i] == pytest.approx(math.radians(joint['dh']['alpha']), abs=1e-15)
        assert chain.upper[i] == pytest.approx(math.radians(joint['limits']['upper']))
        assert chain.lower[i] == pytest.approx(math.radians(joint['limits']['lower']))
        assert chain.velocity_limit[i] == pytest.approx(math.radians(joint['limits']['velocity']))
        assert chain.effort_limit[i] == joint['limits']['effort']
        assert chain.mass[i] == joint['link']['mass']
    assert 'units' not in load_robot_dict('puma560')


def test_rad_file_loads_the_same_chain(tmp_path):
    raw = yaml.safe_load(PUMA_YAML.read_text())
    raw['units']['angle'] = 'rad'
    raw['units']['angular_velocity'] = 'rad/s'
    for joint in raw['joints']:
        joint['dh']['alpha'] = math.radians(joint['dh']['alpha'])
        for key in ('lower', 'upper', 'velocity'):
            joint['limits'][key] = math.radians(joint['limits'][key])
        joint['home'] = math.radians(joint['home'])
    path = tmp_path / 'puma_rad.yaml'
    path.write_text(yaml.safe_dump(raw))
    a, b = load_chain(path), load_chain('puma560')
    for name in ('a', 'd', 'alpha', 'lower', 'upper', 'velocity_limit', 'mass', 'inertia'):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-15)
    np.testing.assert_allclose(load_home_q(path), load_home_q('puma560'), atol=1e-15)


def test_home_comes_from_the_table_in_its_units():
    np.testing.assert_allclose(np.degrees(load_home_q('puma560')), [0, -55, 50, 0, -75, 0],
                               atol=1e-12)


@pytest.mark.parametrize('edit, match', [
    (lambda r: r['joints'][1].update(home=170.0), 'outside the joint limits'),
    (lambda r: r['joints'][3].update(home='up'), r'joints\[3\]\.home must be a finite number'),
])
def test_a_bad_home_is_refused_naming_the_file(tmp_path, edit, match):
    path = _write(tmp_path, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_home_q(path)
    assert str(path) in str(info.value)


def _write(tmp_path, edit) -> Path:
    raw = yaml.safe_load(PUMA_YAML.read_text())
    edit(raw)
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize('edit, match', [
    (lambda r: r['joints'][2]['dh'].pop('alpha'), r'missing field joints\[2\]\.dh\.alpha'),
    (lambda r: r['joints'][0]['limits'].pop('lower'), r'missing field joints\[0\]\.limits\.lower'),
    (lambda r: r['joints'][1]['dh'].update(d='x'), r'joints\[1\]\.dh\.d must be a number'),
    (lambda r: r['joints'][1].update(type='hinge'), r'joints\[1\]\.type must be one of'),
    (lambda r: r.pop('units'), 'missing field units'),
    (lambda r: r['units'].pop('angle'), r'missing field units\.angle'),
    (lambda r: r['units'].update(angle='grad'), r'units\.angle must be one of'),
    (lambda r: r['units'].update(length='mm'), r"units\.length must be 'm'"),
])
def test_bad_file_names_field_and_file(tmp_path, edit, match):
    path = _write(tmp_path, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_chain(path)
    assert str(path) in str(info.value)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(FileNotFoundError, match='robot config not found'):
        load_chain(tmp_path / 'nope.yaml')
    path = tmp_path / 'broken.yaml'
    path.write_text('joints: [1, 2\n')
    with pytest.raises(ValueError, match='not valid YAML'):
        load_chain(path)
    path.write_text('- just a list\n')
    with pytest.raises(ValueError, match='must hold a mapping, got list'):
        load_chain(path)


# -- strictness (issue 25 item 6): a misspelled, missing or non-positive limit stops the load --
@pytest.mark.parametrize('edit, match', [
    # misspelled: it used to mean "unlimited"
    (lambda r: r['joints'][2]['limits'].update(velocty=r['joints'][2]['limits'].pop('velocity')),
     r'joints\[2\]\.limits: unknown field\(s\) velocty'),
    (lambda r: r['joints'][0]['limits'].pop('effort'),
     r'missing field joints\[0\]\.limits\.effort'),
    (lambda r: r['joints'][4]['limits'].pop('velocity'),
     r'missing field joints\[4\]\.limits\.velocity'),
    (lambda r: r['joints'][1]['limits'].update(velocity=-110.0),
     r'joints\[1\]\.limits\.velocity must be > 0, got -1\.9'),
    (lambda r: r['joints'][3]['limits'].update(effort=0),
     r'joints\[3\]\.limits\.effort must be > 0, got 0'),
    (lambda r: r.update(payload=2.0), r'robot: unknown field\(s\) payload'),
    (lambda r: r['joints'][0].update(gear=3), r'joints\[0\]: unknown field\(s\) gear'),
    (lambda r: r['joints'][0]['dh'].update(theta=1.0), r'joints\[0\]\.dh: unknown.*theta'),
    (lambda r: r['joints'][5]['link'].update(masss=1.0), r'joints\[5\]\.link: unknown.*masss'),
    (lambda r: r['tool'].update(xzy=[0, 0, 0]), r'tool: unknown field\(s\) xzy'),
    (lambda r: r['units'].update(force='N'), r'units: unknown field\(s\) force'),
])
def test_a_misspelled_missing_or_non_positive_limit_or_unknown_key_is_refused(
        tmp_path, edit, match):
    path = _write(tmp_path, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_chain(path)
    assert str(path) in str(info.value)


def test_a_chain_built_in_code_may_still_leave_limits_out():
    from robo_teleop.core.kinematics.serial_chain import SerialChain
    chain = SerialChain.from_dict({'name': 'r', 'joints': [{
        'name': 'j', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
        'limits': {'lower': -1.0, 'upper': 1.0}}]})
    assert chain.velocity_limit[0] == math.inf
    with pytest.raises(ValueError, match=r'missing field joints\[0\]\.limits\.velocity'):
        SerialChain.from_dict({'name': 'r', 'joints': [{
            'name': 'j', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
            'limits': {'lower': -1.0, 'upper': 1.0}}]}, require_limits=True)


def test_slave_sim_stops_at_start_naming_the_field(tmp_path):
    import subprocess
    import sys
    path = _write(tmp_path, lambda r: r['joints'][2]['limits'].update(
        velocty=r['joints'][2]['limits'].pop('velocity')))
    proc = subprocess.run(
        [sys.executable, '-m', 'robo_teleop.nodes.slave_sim', '--ros-args',
         '-p', f'robot:={path}', '-p', 'gui:=false'],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert 'cannot start' in out and 'joints[2].limits: unknown field(s) velocty' in out, out


def test_link_radii_come_from_the_collision_block():
    radii = load_link_radii('puma560')
    assert radii.shape == (6,) and np.all(radii > 0)
    # the simulator's links are 0.04 m cylinders: every capsule covers them
    assert radii[:5].min() >= 0.04


@pytest.mark.parametrize('edit, match', [
    (lambda r: r.pop('collision'), r'missing field collision\.link_radii'),
    (lambda r: r['collision'].update(link_radii=[0.05] * 5), r'must be 6 finite radii'),
    (lambda r: r['collision'].update(link_radii=[-0.05] * 6), r'must be 6 finite radii'),
    (lambda r: r['collision'].update(radius=1.0), r'collision: unknown field\(s\) radius'),
])
def test_a_bad_collision_block_is_refused_naming_the_file(tmp_path, edit, match):
    path = _write(tmp_path, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_link_radii(path)
    assert str(path) in str(info.value)
