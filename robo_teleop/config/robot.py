"""Robot description files (config/robots/*.yaml) to core ``SerialChain`` objects.

The YAML holds the DH table with a ``units:`` block; angles may be written in
degrees there. This module converts them to SI and hands a plain dict to
``SerialChain.from_dict`` (the core never imports yaml).
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np

from robo_teleop.config.paths import config_dir, load_yaml_dict
from robo_teleop.core.kinematics.serial_chain import SerialChain

__all__ = [
    'config_dir',
    'load_chain',
    'load_home_q',
    'load_link_radii',
    'load_robot_dict',
    'robot_config_path',
]

_ANGLE_UNITS = {'deg': math.pi / 180.0, 'rad': 1.0}
_ANGULAR_VELOCITY_UNITS = {'deg/s': math.pi / 180.0, 'rad/s': 1.0}
#: Units that are already SI and so accepted only as written.
_SI_UNITS = {'length': 'm', 'mass': 'kg', 'inertia': 'kg m^2', 'torque': 'N m'}


def robot_config_path(name_or_path: str | Path) -> Path:
    """``config/robots/<name>.yaml`` for a robot name, or the path itself if it is a file.

    >>> robot_config_path('puma560').name
    'puma560.yaml'
    """
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.is_file():
        return path
    return config_dir() / 'robots' / f'{name_or_path}.yaml'


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _scaled(mapping: Any, key: str, factor: float) -> None:
    """Scale ``mapping[key]`` (a number or a list of numbers) in place, if it is one.

    Anything else is left alone for ``SerialChain.from_dict`` to report.
    """
    if not isinstance(mapping, dict) or key not in mapping:
        return
    value = mapping[key]
    if _is_number(value):
        mapping[key] = value * factor
    elif isinstance(value, list) and all(_is_number(v) for v in value):
        mapping[key] = [v * factor for v in value]


def _unit(units: dict, key: str, table: dict[str, float]) -> float:
    if key not in units:
        raise ValueError(f'missing field units.{key}')
    if units[key] not in table:
        raise ValueError(f'units.{key} must be one of {sorted(table)}, got {units[key]!r}')
    return table[units[key]]


def _to_si(data: dict) -> dict:
    """The robot dict with every angle in rad (per its ``units`` block), ``units`` removed."""
    data = copy.deepcopy(data)
    units = data.pop('units', None)
    if not isinstance(units, dict):
        raise ValueError('missing field units (a mapping, e.g. {angle: deg, ...})')
    unknown = sorted(str(k) for k in units if k not in _SI_UNITS
                     and k not in ('angle', 'angular_velocity'))
    if unknown:
        raise ValueError(f'units: unknown field(s) {", ".join(unknown)}')
    for key, si in _SI_UNITS.items():
        if key in units and units[key] != si:
            raise ValueError(f'units.{key} must be {si!r}, got {units[key]!r}')
    angle = _unit(units, 'angle', _ANGLE_UNITS)
    angular_velocity = _unit(units, 'angular_velocity', _ANGULAR_VELOCITY_UNITS)
    for joint in data.get('joints') or []:
        if not isinstance(joint, dict):
            continue
        for key in ('alpha', 'theta_offset'):
            _scaled(joint.get('dh'), key, angle)
        if joint.get('type') == 'revolute':
            for key in ('lower', 'upper'):
                _scaled(joint.get('limits'), key, angle)
            _scaled(joint, 'home', angle)
            _scaled(joint.get('limits'), 'velocity', angular_velocity)
    for pose in ('base', 'tool'):
        _scaled(data.get(pose), 'rpy', angle)
    return data


def load_robot_dict(name_or_path: str | Path = 'puma560') -> dict:
    """The robot YAML as a plain dict in SI units (rad, m, kg), ready for ``from_dict``.

    >>> math.degrees(load_robot_dict('puma560')['joints'][0]['limits']['upper'])
    160.0
    """
    path = robot_config_path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f'robot config not found: {path}')
    path, data = load_yaml_dict(path)
    try:
        return _to_si(data)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from exc


def load_home_q(name_or_path: str | Path = 'puma560') -> np.ndarray:
    """The robot's home configuration (n,) in rad (m for prismatic joints): each joint's
    ``home`` in the robot YAML (0 where a joint has none), within the joint limits.

    >>> np.degrees(load_home_q('puma560')).round(6).tolist()
    [0.0, -55.0, 50.0, 0.0, -75.0, 0.0]
    """
    path = robot_config_path(name_or_path)
    chain = load_chain(path)
    home = []
    for i, joint in enumerate(load_robot_dict(path)['joints']):
        value = joint.get('home', 0.0)
        if not _is_number(value) or not math.isfinite(value):
            raise ValueError(f'{path}: joints[{i}].home must be a finite number, got {value!r}')
        home.append(float(value))
    q = np.array(home)
    if not chain.within_limits(q):
        raise ValueError(f'{path}: home {q.tolist()} is outside the joint limits')
    return q


def load_chain(name_or_path: str | Path = 'puma560') -> SerialChain:
    """Load a robot YAML (a name under ``config/robots/`` or a path) as a ``SerialChain``.

    A missing, ill-typed or unknown field raises ``ValueError`` naming the field and the
    file; every joint must give positive ``velocity`` and ``effort`` limits (a robot file
    that leaves one out would otherwise mean an unlimited joint).

    >>> load_chain('puma560').joint_names[0]
    'joint_1'
    """
    path = robot_config_path(name_or_path)
    data = load_robot_dict(path)
    try:
        return SerialChain.from_dict(data, require_limits=True)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from exc


def load_link_radii(name_or_path: str | Path = 'puma560') -> np.ndarray:
    """The capsule radius (n,) m of each link, from the robot YAML's
    ``collision.link_radii``: the arm's collision model
    (:class:`robo_teleop.core.planning.collision.ArmModel`).

    >>> load_link_radii('puma560').tolist()
    [0.06, 0.05, 0.05, 0.045, 0.045, 0.025]
    """
    path = robot_config_path(name_or_path)
    data = load_robot_dict(path)
    n = len(data.get('joints') or [])
    block = data.get('collision')
    if not isinstance(block, dict) or 'link_radii' not in block:
        raise ValueError(f'{path}: missing field collision.link_radii (m, one per link)')
    unknown = sorted(str(k) for k in block if k != 'link_radii')
    if unknown:
        raise ValueError(f'{path}: collision: unknown field(s) {", ".join(unknown)}')
    radii = block['link_radii']
    if (not isinstance(radii, list) or len(radii) != n
            or not all(_is_number(r) and math.isfinite(r) and r >= 0 for r in radii)):
        raise ValueError(f'{path}: collision.link_radii must be {n} finite radii >= 0 (m), '
                         f'got {radii!r}')
    return np.array(radii, dtype=float)
