"""Device and operator-session YAML files -> core objects (the core never imports yaml).

``config/devices/<name>.yaml`` holds the master device's data table (SI units,
see ``config/devices/touch.yaml``); ``config/sessions/<name>.yaml`` a scripted
operator session with the hand's gains. Relative paths are looked up under
``config/`` (the checkout's, or the installed share copy). Errors name the
file and the field.
"""
from __future__ import annotations

from pathlib import Path

from robo_teleop.core.haptic_device import TouchParameters
from robo_teleop.core.virtual_hand import OperatorSession
from robo_teleop.paths import load_yaml_dict

__all__ = [
    'DEFAULT_DEVICE',
    'DEFAULT_SESSION',
    'load_device_config',
    'load_session',
    'load_yaml_dict',
]

DEFAULT_DEVICE = 'devices/touch.yaml'
DEFAULT_SESSION = 'sessions/default.yaml'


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


def load_session(path: str | Path = DEFAULT_SESSION, *, start=None) -> OperatorSession:
    """An operator session from a session YAML file; ``start`` (m) if the file has none.

    >>> round(load_session().duration, 3) > 0.0
    True
    """
    resolved, data = load_yaml_dict(path)
    try:
        return OperatorSession.from_dict(data, start=start)
    except ValueError as exc:
        raise ValueError(f'{resolved}: {exc}') from None
