"""The real ROS build path: colcon builds the package; `ros2 run` finds what it needs."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from ros_harness import Collector, NodeProcess, has_status_from, wait_until

from robo_teleop.ros.qos import RELIABLE_QOS

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('master_device', 'slave_sim', 'kinematics', 'trajectory_generator',
               'bilateral_controller', 'recorder')
SKIP = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', 'runs',
                              '__pycache__', '*.egg-info', '.hypothesis', '.ruff_cache')


def test_colcon_build_installs_what_ros2_run_needs(tmp_path, ros_context, spin):
    ws = tmp_path / 'ws'
    shutil.copytree(ROOT, ws / 'src' / 'robo_teleop', ignore=SKIP)
    venv = Path(sys.prefix)   # an ament prefix: the venv is the underlay
    env = {**os.environ, 'PATH': f'{venv / "bin"}:{os.environ["PATH"]}',
           'AMENT_PREFIX_PATH': str(venv)}
    result = subprocess.run(
        [str(venv / 'bin' / 'colcon'), 'build', '--base-paths', 'src',
         '--event-handlers', 'console_direct-'],
        cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]

    prefix = ws / 'install' / 'robo_teleop'
    for exe in EXECUTABLES:
        path = prefix / 'lib' / 'robo_teleop' / exe
        assert path.is_file() and os.access(path, os.X_OK), f'missing executable {path}'
    assert (prefix / 'share' / 'robo_teleop' / 'package.xml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'robo_teleop').is_file()
    assert (prefix / 'share' / 'robo_teleop' / 'config' / 'nodes' / 'kinematics.yaml').is_file()

    # Run one installed executable the way `ros2 run robo_teleop kinematics` would.
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    run_env = {'PYTHONPATH': f'{site}:{os.environ.get("PYTHONPATH", "")}',
               'AMENT_PREFIX_PATH': f'{prefix}:{venv}'}
    probe = Node('probe', context=ros_context)
    status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(probe)
    proc = NodeProcess(str(prefix / 'lib' / 'robo_teleop' / 'kinematics'), env=run_env)
    try:
        assert wait_until(lambda: has_status_from(status, 'kinematics'), 30.0), proc.output
    finally:
        proc.stop_cleanly()
        proc.discard_log()
