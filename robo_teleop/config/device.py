"""Device YAML files -> core objects (the core never imports yaml).

``config/devices/<name>.yaml`` holds the master device's data table (SI units,
see ``config/devices/touch.yaml``). Relative paths are looked up under
``config/`` (the checkout's, or the installed share copy). Errors name the
file and the field.
"""
from __future__ import annotations

from pathlib import Path

from robo_teleop.config.paths import load_yaml_dict
from robo_teleop.core.device.haptic_device import TouchParameters

__all__ = [
    'DEFAULT_DEVICE',
    'load_device_config',
]

DEFAULT_DEVICE = 'devices/touch.yaml'


def load_device_config(path: str | Path = DEFAULT_DEVICE) -> TouchParameters:
    """The device parameters from a device YAML file.

    >>> load_device_config().peak_force
    3.3
    """
    resolved, data = load_yaml_dict(path)
    try:
        return TouchParameters.from_dict(data)
    except ValueError as exc:
        raise ValueError(f'{resolved}: {exc}') from None
