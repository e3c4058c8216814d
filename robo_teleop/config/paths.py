"""Where the package's data lives (config/ in a source checkout, else share/), and reading it."""
from __future__ import annotations

from pathlib import Path
from typing import Any

PACKAGE = 'robo_teleop'


def config_dir() -> Path:
    """The config/ folder: the checkout's (editable install) or the installed share/."""
    source = Path(__file__).resolve().parents[2] / 'config'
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


def load_yaml_dict(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """Resolve ``path`` (under ``config/`` if relative) and read it as a YAML mapping.

    Raises ValueError naming the file when it cannot be read, is not YAML or
    does not hold a mapping.

    >>> load_yaml_dict('devices/touch.yaml')[1]['rate_hz']
    1000.0
    """
    import yaml

    resolved = config_path(path)
    try:
        text = resolved.read_text()
    except OSError as exc:
        raise ValueError(f'{resolved}: cannot read: {exc.strerror or exc}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'{resolved}: not valid YAML: {exc}') from None
    if not isinstance(data, dict):
        raise ValueError(f'{resolved}: must hold a mapping, got {type(data).__name__}')
    return resolved, data
