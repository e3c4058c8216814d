"""Fixture files (``config/fixtures/*.yaml``) -> :class:`~robo_teleop.core.teleop.Fixture`.

The file format is documented in
:func:`robo_teleop.core.teleop.virtual_fixtures.fixtures_from_dict`, in
``config/fixtures/virtual_wall.yaml`` and in docs/virtual_fixtures.md. Relative
paths are looked up under ``config/``. Stiffness and damping are checked against
the device's stable maxima (``config/devices/touch.yaml`` unless given).
"""
from __future__ import annotations

from pathlib import Path

from robo_teleop.config.device import DEFAULT_DEVICE, load_device_config
from robo_teleop.config.paths import load_yaml_dict
from robo_teleop.core.teleop.virtual_fixtures import Fixture, fixtures_from_dict

__all__ = [
    'DEFAULT_FIXTURES',
    'load_fixtures',
]

DEFAULT_FIXTURES = 'fixtures/virtual_wall.yaml'


def load_fixtures(path: str | Path = DEFAULT_FIXTURES, *, max_stiffness: float | None = None,
                  max_damping: float | None = None,
                  device: str | Path = DEFAULT_DEVICE) -> tuple[Fixture, ...]:
    """Read and check a fixture file; ValueError naming the file and the bad field.

    ``max_stiffness`` (N/m) and ``max_damping`` (N s/m) default to the ``device``
    file's stable maxima; unknown keys are refused.

    >>> wall, = load_fixtures()
    >>> wall.name, wall.frame, wall.kind, wall.stiffness
    ('virtual_wall', 'master_base', 'forbidden', 400.0)
    """
    resolved, data = load_yaml_dict(path)
    if max_stiffness is None or max_damping is None:
        params = load_device_config(device)
        max_stiffness = params.max_stiffness if max_stiffness is None else max_stiffness
        max_damping = params.max_damping if max_damping is None else max_damping
    return fixtures_from_dict(data, source=str(resolved), max_stiffness=max_stiffness,
                              max_damping=max_damping)
