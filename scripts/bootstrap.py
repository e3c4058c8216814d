#!/usr/bin/env python3
"""Set up robo_teleop: a .venv/ at the repository root with everything installed.

Needs only Python 3.10+ and the package index. Idempotent: when .venv/ is
already set up from the same requirements, constraints and setup.py, it
checks that and returns in seconds.

    python3 scripts/bootstrap.py            # set up (or check) .venv/
    python3 scripts/bootstrap.py --force    # reinstall everything
"""
from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / '.venv'
STAMP = VENV / '.robo_teleop-setup'
INPUTS = ('requirements.txt', 'constraints.txt', 'setup.py', 'setup.cfg', 'package.xml')
MIN_PYTHON = (3, 10)


def venv_python() -> Path:
    return VENV / ('Scripts/python.exe' if os.name == 'nt' else 'bin/python')


def fingerprint() -> str:
    h = hashlib.sha256(f'{sys.version_info[:2]}'.encode())
    for name in INPUTS:
        h.update((ROOT / name).read_bytes())
    return h.hexdigest()


def run(*cmd: str | Path) -> None:
    print('+', ' '.join(str(c) for c in cmd), flush=True)
    subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--force', action='store_true', help='reinstall even if up to date')
    args = parser.parse_args()
    if sys.version_info < MIN_PYTHON:
        sys.exit(f'robo_teleop needs Python {".".join(map(str, MIN_PYTHON))}+, '
                 f'this is {sys.version.split()[0]}')
    if not venv_python().exists():
        print(f'creating {VENV}', flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    want = fingerprint()
    if not args.force and STAMP.exists() and STAMP.read_text().strip() == want:
        # Up to date; one cheap import proves the venv still works.
        run(venv_python(), '-c', 'import rclpy, pybullet, numpy, robo_teleop')
        print('.venv is up to date', flush=True)
        return 0
    pip = (venv_python(), '-m', 'pip', '--disable-pip-version-check')
    constraints = ('-c', ROOT / 'constraints.txt')
    run(*pip, 'install', '--upgrade', *constraints, 'pip', 'setuptools')
    run(*pip, 'install', *constraints, '-r', ROOT / 'requirements.txt')
    run(*pip, 'install', *constraints, '--no-deps', '--no-build-isolation', '-e', ROOT)
    run(venv_python(), '-c', 'import rclpy, pybullet, numpy, robo_teleop')
    STAMP.write_text(want + '\n')
    print(f'set up: {VENV}', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
