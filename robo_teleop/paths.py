"""Where the package's data lives: config/ in a source checkout, else share/."""
from __future__ import annotations

from pathlib import Path

PACKAGE = 'robo_teleop'


def config_dir() -> Path:
    """The config/ folder: the checkout's (editable install) or the installed share/."""
    source = Path(__file__).resolve().parents[1] / 'config'
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(PACKAGE)) / 'config'


def config_path(relative: str | Path) -> Path:
    """A path under config/ unless ``relative`` is absolute or exists as given."""
    p = Path(relative)
    if p.is_absolute() or p.exists():
        return p
    return config_dir() / p
