"""robo_teleop/core imports nothing but numpy, math and the standard library."""
from __future__ import annotations

import ast
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / 'robo_teleop' / 'core'
ALLOWED = {'numpy'} | set(sys.stdlib_module_names)


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module or '')
    return names


def test_core_is_pure_numpy():
    files = sorted(CORE.rglob('*.py'))
    assert files, 'no core modules found'
    offenders = {}
    for path in files:
        bad = {m for m in imported_modules(path)
               if m.split('.')[0] not in ALLOWED and not m.startswith('robo_teleop.core')}
        if bad:
            offenders[str(path.relative_to(CORE.parent.parent))] = sorted(bad)
    assert not offenders, f'core must import only numpy/math/stdlib: {offenders}'


def test_the_purity_check_catches_a_ros_import(tmp_path):
    bad = tmp_path / 'bad.py'
    bad.write_text('import rclpy\nfrom pybullet import connect\n')
    assert imported_modules(bad) == {'rclpy', 'pybullet'}
