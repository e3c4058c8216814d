"""The package's boundaries: core subpackages name their API, and nobody reaches past it.

Inside one core subpackage, modules may share private helpers; across
subpackages, and from anywhere outside core, only public names are imported.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'robo_teleop'
CORE_SUBPACKAGES = ('math', 'kinematics', 'device', 'planning', 'teleop')
SCANNED = ('robo_teleop', 'scripts', 'benchmarks', 'test')


def owner(path: Path) -> str:
    """The unit a file belongs to: ``robo_teleop.core.<sub>`` for core, else its folder."""
    rel = path.relative_to(ROOT).with_suffix('')
    parts = rel.parts
    if parts[:2] == ('robo_teleop', 'core') and len(parts) > 3:
        return '.'.join(parts[:3])
    return '.'.join(parts[:-1])


def private_imports(path: Path) -> list[tuple[int, str, str]]:
    """(line, module, name) for each underscore name imported from another unit."""
    tree = ast.parse(path.read_text(), filename=str(path))
    mine = owner(path)
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                and node.module.startswith('robo_teleop')):
            continue
        parts = node.module.split('.')
        theirs = '.'.join(parts[:3]) if parts[:2] == ['robo_teleop', 'core'] else node.module
        if theirs == mine:
            continue
        found += [(node.lineno, node.module, a.name) for a in node.names
                  if a.name.startswith('_') and not a.name.startswith('__')]
    return found


def python_files() -> list[Path]:
    return sorted(p for top in SCANNED for p in (ROOT / top).rglob('*.py'))


def test_no_module_imports_a_private_name_from_another_unit():
    offenders = [f'{p.relative_to(ROOT)}:{line}: {module}.{name}'
                 for p in python_files() for line, module, name in private_imports(p)]
    assert not offenders, 'private names imported across boundaries:\n' + '\n'.join(offenders)


def test_the_boundary_check_catches_a_cross_package_private_import(monkeypatch):
    fake = PACKAGE / 'core' / 'teleop' / 'planted_for_test.py'
    monkeypatch.setattr(Path, 'read_text', lambda self, *a, **k: (
        'from robo_teleop.core.kinematics.jacobian import _jacobian_kernel\n'
        'from robo_teleop.core.teleop.clutch import _private_ok\n'))
    assert private_imports(fake) == [(1, 'robo_teleop.core.kinematics.jacobian',
                                      '_jacobian_kernel')]


@pytest.mark.parametrize('sub', CORE_SUBPACKAGES)
def test_each_core_subpackage_names_exactly_its_modules_public_api(sub):
    package = importlib.import_module(f'robo_teleop.core.{sub}')
    names = set()
    for path in sorted((PACKAGE / 'core' / sub).glob('*.py')):
        if path.name == '__init__.py' or path.stem == 'codegen':
            continue
        module = importlib.import_module(f'robo_teleop.core.{sub}.{path.stem}')
        names |= set(module.__all__)
        for name in module.__all__:
            assert getattr(package, name) is getattr(module, name), f'{sub}.{name}'
    assert set(package.__all__) == names
