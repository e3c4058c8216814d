"""package.xml declares every module the package imports at run time: a rosdep key for
each that has one, and a comment naming the PyPI package of each that has none."""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# imported module -> its rosdep key (None: no key; package.xml names it in a comment)
PYTHON_KEYS = {
    'numpy': 'python3-numpy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'pybullet': 'python3-pybullet-pip',
    'mcap_ros2': 'mcap-ros2-support',
    'mcap': None,
    'foxglove': None,                    # foxglove-sdk: no rosdep key (a pip install)
    'psutil': 'python3-psutil',          # the loop bench's CPU per process
}
OPTIONAL = {'zstandard'}                 # bag.py's 'zstd' compression, asked for by name


def imported_roots(paths) -> set[str]:
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    # a script may import another script beside it (scripts/ is on its path)
    scripts = {p.stem for p in (ROOT / 'scripts').glob('*.py')}
    return names - set(sys.stdlib_module_names) - {'robo_teleop'} - scripts


def declared() -> tuple[set[str], str]:
    text = (ROOT / 'package.xml').read_text()
    keys = {e.text.strip() for e in ET.fromstring(text).iter('exec_depend')}
    comments = ' '.join(re.findall(r'<!--(.*?)-->', text, re.S))
    return keys, comments


def test_every_run_time_import_is_declared():
    keys, comments = declared()
    code = [*(ROOT / 'robo_teleop').rglob('*.py'), *(ROOT / 'scripts').glob('*.py')]
    missing = []
    for module in sorted(imported_roots(code) - OPTIONAL):
        key = PYTHON_KEYS.get(module, module)      # a ROS package: its own name
        if module in PYTHON_KEYS and key is None:
            if f'"{module}"' not in comments:
                missing.append(f'{module} (no rosdep key: name it in a comment)')
        elif key not in keys:
            missing.append(f'{module} -> <exec_depend>{key}</exec_depend>')
    assert not missing, missing


def test_the_listed_python_dependencies_are_declared_too():
    keys, comments = declared()
    assert {k for k in PYTHON_KEYS.values() if k} <= keys
    assert all(f'"{m}"' in comments for m, k in PYTHON_KEYS.items() if k is None)


def test_the_check_sees_an_undeclared_import(tmp_path):
    (tmp_path / 'x.py').write_text('import os\nimport scipy.linalg\nfrom rclpy.node import Node\n'
                                   'from robo_teleop.bag import BagWriter\n')
    assert imported_roots([tmp_path / 'x.py']) == {'scipy', 'rclpy'}
