"""Virtual fixtures in teleoperation, the whole graph (issue 27): a forbidden box on the slave.

A box in ``slave_base`` just in front of the home tool; the scripted operator makes 100
straight moves, each through the box as the clutched scaling maps it onto the master
(from a random point 20 mm from its centre to about the opposite one). From the bag:

- the slave's tool, the FK of its measured joints (our kinematics, not the node's), never
  enters the box;
- the operator felt it: while the mapped handle was inside, the device rendered the box
  (/master/rendered_wrench): a force of at least FELT_N, at most the device's peak. Its
  direction is the god-object's, towards the proxy on the surface the handle came in by
  (a face, or an edge it slid to); a hand that overpowers the device (15 N against
  3.3 N) and goes right through is pulled back to the face it left behind (the proxy
  never pops through), so the face nearest the handle says nothing.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from robots import PUMA

from robo_teleop.config.device import load_device_config
from robo_teleop.config.robot import load_home_q
from robo_teleop.core.teleop.virtual_fixtures import BoxShape

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'scripts' / 'launch_teleop.py'
MU = 2.0                      # the controller's default scale
PATHS = 100
MOVE_S = 0.15                 # one path; the slave's tool speed limit (0.25 m/s) lags it
RADIUS_M = 0.02               # of the path ends about the box's centre, at the master
HALF_TURN_DEG = 15.0          # each path turns this much at most from straight through
BOX_SIZE = 0.04               # m, on the slave: 20 mm at the master
BOX_AHEAD = 0.03              # its centre ahead of the home tool along x, m
INSIDE_M = 0.001              # a handle this deep is in (at the master): it must feel it
FELT_N = 0.2                  # at least this much
FELT_SHARE = 0.9              # of those samples (entering, the command is one cycle old)


def _rotate_a_little(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    kick = rng.normal(size=3)
    kick -= (kick @ u) * u
    kick /= np.linalg.norm(kick)
    angle = np.radians(rng.uniform(0.0, HALF_TURN_DEG))
    return np.cos(angle) * u + np.sin(angle) * kick


def write_inputs(tmp_path: Path, seed: int = 7) -> tuple[Path, Path, BoxShape, np.ndarray]:
    home_m = load_device_config().home_position
    tool = PUMA.fk(load_home_q('puma560'))[:3, 3]
    centre_s = tool + [BOX_AHEAD, 0.0, 0.0]
    box = BoxShape(centre=centre_s, size=[BOX_SIZE] * 3)
    fixtures = tmp_path / 'box.yaml'
    fixtures.write_text(yaml.safe_dump({'name': 'keep_out', 'fixtures': [{
        'name': 'keep_out', 'shape': 'box', 'kind': 'forbidden', 'frame': 'slave_base',
        'pose': {'position': centre_s.tolist(), 'rpy': [0.0, 0.0, 0.0]},
        'size': [BOX_SIZE] * 3, 'stiffness': 400.0, 'damping': 2.0}]}))
    # The session engages at home (the slave at home): the box's centre maps onto the
    # master BOX_AHEAD / MU ahead of the handle's home.
    centre_m = home_m + [BOX_AHEAD / MU, 0.0, 0.0]
    rng = np.random.default_rng(seed)
    u = np.array([-1.0, 0.0, 0.0])
    segments = [{'type': 'hold', 'duration': 1.0},
                {'type': 'move', 'to': (centre_m + RADIUS_M * u).tolist(), 'duration': 0.5,
                 'profile': 'minimum_jerk'}]
    for _ in range(PATHS):
        u = -_rotate_a_little(u, rng)
        segments.append({'type': 'move', 'to': (centre_m + RADIUS_M * u).tolist(),
                         'duration': MOVE_S, 'profile': 'linear'})
    segments += [{'type': 'move', 'to': home_m.tolist(), 'duration': 0.5,
                  'profile': 'minimum_jerk'}, {'type': 'hold', 'duration': 0.5}]
    session = tmp_path / 'session.yaml'
    session.write_text(yaml.safe_dump({
        'hand': {'stiffness': 300.0, 'damping': 3.0, 'rotational_stiffness': 0.02,
                 'rotational_damping': 5.0e-4},
        'start': home_m.tolist(), 'segments': segments}))
    return fixtures, session, box, centre_m


def test_random_paths_through_a_forbidden_box_never_bring_the_tool_in_and_are_felt(tmp_path):
    from robo_teleop.bag import read_bag
    from robo_teleop.ros.conversions import mapping_to_arrays

    fixtures, session, box, _ = write_inputs(tmp_path)
    out = tmp_path / 'o'
    done = subprocess.run(
        [sys.executable, str(LAUNCH), '--session', str(session), '--fixtures', str(fixtures),
         '--scene', 'scenes/empty.yaml', '--out', str(out), '--no-status', '--no-report',
         '--nodes', 'recorder,slave_sim,bilateral_controller,master_device'],
        cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    tool, poses, rendered, mappings = [], {}, [], []
    for topic, msg, t_ns in read_bag(out / 'bag'):
        if topic == '/slave/joint_states':
            tool.append(PUMA.fk_fast(np.array(msg.position))[:3, 3])
        elif topic == '/master/pose':
            p = msg.pose.position
            poses[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = np.array([p.x, p.y, p.z])
        elif topic == '/master/rendered_wrench':
            f = msg.wrench.force
            rendered.append(((msg.header.stamp.sec, msg.header.stamp.nanosec),
                             np.array([f.x, f.y, f.z])))
        elif topic == '/teleop/mapping':
            mappings.append((t_ns, mapping_to_arrays(msg)))
    # The slave's tool never in the box (the controller keeps its target 5 mm clear).
    clearance = min(box.signed_distance(p) for p in tool)
    assert len(tool) > 10000 and clearance > 0.0, f'the tool went {-clearance * 1e3:.2f} mm in'
    # The mapping the master rendered with: engaged once, from the start, never re-mapped
    # (no clutch in this session).
    engaged = [m for _, m in mappings if m[2]]
    assert engaged and all(np.allclose(m[1], engaged[0][1]) for m in engaged), mappings
    mu, offset, _ = engaged[0]
    mapped = {k: mu * p - offset for k, p in poses.items()}
    # The operator felt it: inside, the box's force.
    peak = load_device_config().peak_force
    felt = inside = 0
    for key, force in rendered:
        if key not in mapped or box.signed_distance(mapped[key]) > -MU * INSIDE_M:
            continue
        inside += 1
        magnitude = float(np.linalg.norm(force))
        assert magnitude <= peak + 1e-6, force
        felt += magnitude >= FELT_N
    assert inside > 50, f'the mapped handle was in the box {inside} times: no test'
    assert felt >= FELT_SHARE * inside, f'felt {felt} of {inside} times inside'
    print(f'fixtures: tool clearance min {clearance * 1e3:.2f} mm; felt {felt}/{inside}')
