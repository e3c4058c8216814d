"""One source for every parameter: the params files hold overrides only, the docs name all.

Each node declares its parameters once (``PARAMETERS``, with the core's settings
dataclass fields among them); ``config/nodes/<node>.yaml`` may only change a
declared default, and ``docs/configuration.md`` lists every declared name.
"""
from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import pytest
import yaml

from robo_teleop.core.params import params_of
from robo_teleop.core.planning.planner import PlanSettings
from robo_teleop.core.teleop.teleop_controller import TeleopConfig
from robo_teleop.ros.base_node import REALTIME_BUDGET, REALTIME_PRIORITY, TeleopNode

ROOT = Path(__file__).resolve().parents[1]
NODES = ('master_device', 'slave_sim', 'kinematics', 'trajectory_generator',
         'bilateral_controller', 'recorder', 'link', 'live_view')


def declared(node: str) -> dict:
    module = importlib.import_module(f'robo_teleop.nodes.{node}')
    (cls,) = [c for c in vars(module).values() if isinstance(c, type)
              and issubclass(c, TeleopNode) and c.__module__ == module.__name__]
    return {p.name: p for p in (REALTIME_PRIORITY, REALTIME_BUDGET, *cls.PARAMETERS)}


def restates_default(value, default) -> bool:
    if isinstance(value, bool) or isinstance(default, bool):
        return type(value) is type(default) and value == default
    if isinstance(default, float) and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        return float(value) == default
    return value == default


@pytest.mark.parametrize('node', NODES)
def test_params_file_holds_only_overrides_of_declared_parameters(node):
    specs = declared(node)
    table = yaml.safe_load((ROOT / 'config' / 'nodes' / f'{node}.yaml').read_text())
    assert list(table) == [node]
    values = table[node]['ros__parameters']
    assert not set(values) - set(specs), f'undeclared: {set(values) - set(specs)}'
    same = [k for k, v in values.items() if restates_default(v, specs[k].default)]
    assert not same, f'{node}.yaml restates the declared defaults of {same}'


def test_the_override_check_can_fail():
    assert restates_default(1000, 1000.0) and restates_default([1, 2], [1, 2])
    assert not restates_default(True, 1.0) and not restates_default(0.5, 0.65)


@pytest.mark.parametrize('node', NODES)
def test_every_declared_parameter_is_documented(node):
    text = (ROOT / 'docs' / 'configuration.md').read_text()
    missing = [name for name in declared(node) if f'`{name}`' not in text]
    assert not missing, f'docs/configuration.md does not name {node}: {missing}'


@pytest.mark.parametrize('node, settings', [('bilateral_controller', TeleopConfig),
                                            ('trajectory_generator', PlanSettings)])
def test_a_node_declares_its_core_settings_with_the_same_names_and_defaults(node, settings):
    specs = declared(node)
    rows = params_of(settings)
    assert rows
    defaults = {f.name: f.default for f in dataclasses.fields(settings)}
    for p in rows:
        assert specs[p.name] == p
        value = defaults[p.name]
        assert (list(value) if isinstance(value, tuple) else value) == p.default
