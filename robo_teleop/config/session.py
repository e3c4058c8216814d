"""Operator-session YAML files (``config/sessions/*.yaml``) -> :class:`OperatorSession`.

A session is a scripted operator: waypoints of the hand's target, button
presses, and the hand's gains. Errors name the file and the field.
"""
from __future__ import annotations

from pathlib import Path

from robo_teleop.config.paths import load_yaml_dict
from robo_teleop.core.device.virtual_hand import OperatorSession

__all__ = ['DEFAULT_SESSION', 'load_session']

DEFAULT_SESSION = 'sessions/default.yaml'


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
