"""Scene files (``config/scenes/*.yaml``) -> :class:`~robo_teleop.core.planning.scene.Scene`.

The file format is documented in
:func:`robo_teleop.core.planning.scene.scene_from_dict` and in
``config/scenes/default.yaml``.
"""
from __future__ import annotations

from pathlib import Path

from robo_teleop.config.paths import load_yaml_dict
from robo_teleop.core.planning.scene import Scene, scene_from_dict

__all__ = ['load_scene']


def load_scene(path: str | Path) -> Scene:
    """Read and check a scene file; ValueError naming the file and the bad field."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f'scene file not found: {path}')
    resolved, data = load_yaml_dict(path)
    return scene_from_dict(data, source=str(resolved))
