"""Tests for robo_teleop.sim: the PyBullet arm (no ROS) and scene files."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from robots import PUMA as CHAIN

from robo_teleop.config.paths import config_path
from robo_teleop.config.scene import load_scene
from robo_teleop.core.kinematics.ik import ik_closest
from robo_teleop.core.kinematics.urdf import chain_to_urdf
from robo_teleop.core.planning.scene import scene_from_dict
from robo_teleop.core.teleop.joint_servo import JointServo
from robo_teleop.sim.arm_sim import ArmSim, GuiUnavailable

URDF = chain_to_urdf(CHAIN, name='puma560', base_link='slave_base', tool_link='slave_ee')
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
DT = 1e-3
#: PyBullet's link poses are single precision (docs/design.md, "The robots").
FLOAT32_POS, FLOAT32_ROT = 2e-6, 2e-6
KP = np.array([2500.0, 2500.0, 600.0, 40.0, 25.0, 4.0])
KD = np.array([100.0, 100.0, 20.0, 0.4, 0.2, 0.02])


@pytest.fixture
def sim():
    arm = ArmSim(URDF, CHAIN.joint_names, time_step=DT)
    arm.reset(HOME)
    yield arm
    arm.close()


def servo_run(arm: ArmSim, servo: JointServo, steps: int, *, gravity: bool = True,
              command=None) -> None:
    """``steps`` physics steps under the servo, as the node runs them."""
    for _ in range(steps):
        t = arm.sim_time
        if command is not None:
            servo.command(command, t=t)
        g = arm.gravity_torques(arm.q) if gravity else None
        arm.step(servo.torque(arm.q, arm.qdot, t, g))
        arm.read()


def make_servo(**kw) -> JointServo:
    return JointServo(**{'kp': KP, 'kd': KD, 'torque_limit': CHAIN.effort_limit,
                         'timeout_s': 10.0, **kw})


# -- kinematics: the URDF is the DH table -------------------------------------------

@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_tool_link_pose_equals_dh_fk_to_float32(fractions):
    arm = ArmSim(URDF, CHAIN.joint_names)
    try:
        q = np.array([lo + (f + 1) / 2 * (hi - lo) for f, lo, hi in
                      zip(fractions, CHAIN.lower, CHAIN.upper)])
        arm.reset(q)
        T_pb, T_dh = arm.link_pose('slave_ee'), CHAIN.fk(q)
        np.testing.assert_allclose(T_pb[:3, 3], T_dh[:3, 3], atol=FLOAT32_POS)
        np.testing.assert_allclose(T_pb[:3, :3], T_dh[:3, :3], atol=FLOAT32_ROT)
        np.testing.assert_allclose(arm.q, q, atol=1e-12)
    finally:
        arm.close()


# -- actuation ------------------------------------------------------------------------

def test_default_motors_are_off_a_free_joint_coasts():
    arm = ArmSim(URDF, CHAIN.joint_names, gravity=0.0)
    try:
        arm.reset(HOME, [0.0, 0.0, 0.0, 0.0, 0.0, 0.5])
        for _ in range(200):
            arm.step(np.zeros(6))
            arm.read()
        # No motor, no friction, no gravity: joint 6 keeps its speed (PyBullet's default
        # velocity motor would have stopped it within a step).
        assert arm.qdot[5] == pytest.approx(0.5, rel=0.02)
        assert arm.q[5] - HOME[5] == pytest.approx(0.1, rel=0.02)
    finally:
        arm.close()


def test_torque_is_what_moves_the_joint():
    # From rest under a constant torque on joint 1 (the others free, no gravity):
    # qddot = M^-1 tau, M from PyBullet's mass matrix; n semi-implicit Euler steps
    # move the joint by qddot dt^2 n (n + 1) / 2.
    arm = ArmSim(URDF, CHAIN.joint_names, gravity=0.0)
    try:
        arm.reset(HOME)
        tau = np.array([2.0, 0, 0, 0, 0, 0])
        qddot = np.linalg.solve(arm.mass_matrix(HOME), tau)
        n = 50
        for _ in range(n):
            arm.step(tau)
        arm.read()
        np.testing.assert_allclose(arm.q[:3] - HOME[:3], qddot[:3] * DT**2 * n * (n + 1) / 2,
                                   rtol=0.02, atol=1e-7)
    finally:
        arm.close()


def test_coulomb_friction_sticks_below_its_level_and_slides_above():
    arm = ArmSim(URDF, CHAIN.joint_names, gravity=0.0)
    try:
        arm.set_friction([3.0] * 6, [0.0] * 6)
        for tau, moves in ((2.5, False), (4.0, True)):
            arm.reset(HOME)
            for _ in range(300):
                arm.step([tau, 0, 0, 0, 0, 0])
            arm.read()
            assert (abs(arm.q[0] - HOME[0]) > 1e-3) == moves, (tau, arm.q[0] - HOME[0])
        # Sliding: the net torque is tau - fc, so joint 1 moves as under 1 N m.
        m11 = arm.mass_matrix(HOME)[0, 0]
        assert arm.q[0] - HOME[0] == pytest.approx(1.0 / m11 * 0.3**2 / 2, rel=0.1)
    finally:
        arm.close()


def test_viscous_friction_decays_velocity_stably_even_on_the_light_wrist():
    arm = ArmSim(URDF, CHAIN.joint_names, gravity=0.0)
    try:
        # b dt / I = 0.01 * 1e-3 / 4e-5 = 0.25 for joint 6: an explicit -b qdot torque
        # would still be stable here, b = 1 (25 per step) would not be.
        for b in (0.01, 1.0):
            arm.set_friction([0.0] * 6, [b] * 6)
            arm.reset(HOME, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
            speeds = []
            for _ in range(100):
                arm.step(np.zeros(6))
                arm.read()
                speeds.append(arm.qdot[5])
            speeds = np.array(speeds)
            assert np.all(np.abs(speeds) <= 1.0 + 1e-9)
            assert np.all(speeds >= -1e-9)          # never reverses
            assert np.all(np.diff(speeds) <= 1e-3)  # decays (coupling rebounds are tiny)
            assert speeds[-1] < 0.5
    finally:
        arm.close()


def test_gravity_compensation_holds_and_without_it_the_arm_sags(sim):
    servo = make_servo()
    servo.command(HOME, t=0.0)
    servo_run(sim, servo, 2000, gravity=True, command=HOME)
    assert np.max(np.abs(sim.q - HOME)) < 1e-4
    # The same servo without gravity compensation: the shoulder drops by about
    # g(q) / kp (the arm hangs on the PD spring).
    g = sim.gravity_torques(HOME)
    servo_run(sim, servo, 2000, gravity=False, command=HOME)
    sag = sim.q - HOME
    assert abs(sag[1]) > 1e-3
    np.testing.assert_allclose(sag[:3], -g[:3] / KP[:3], rtol=0.2, atol=2e-4)


# -- the F/T sensor and contact ----------------------------------------------------------

def push_into_wall(arm: ArmSim, depth_target: float = 0.02, steps: int = 1500):
    arm.add_scene(load_scene(config_path('scenes/default.yaml')))
    servo = make_servo()
    T = CHAIN.fk(HOME)
    T[0, 3] = 0.55 + depth_target       # behind the wall face x = 0.55
    result = ik_closest(CHAIN, T, HOME)
    assert result.success, result.reason
    servo_run(arm, servo, steps, command=result.q)
    return arm


def test_wall_push_gives_the_contact_force_on_the_wrist_sensor(sim):
    push_into_wall(sim)
    contacts = sim.contacts()
    assert contacts, 'the tool did not reach the wall'
    assert {c.body for c in contacts} == {'front_wall'}
    on_tool = [c for c in contacts if c.link in sim.tool_links]
    assert on_tool == contacts, f'contact on {[c.link for c in contacts]}, not on the tool'
    contact_force = sum((c.force for c in on_tool), np.zeros(3))
    force, torque = sim.tool_wrench()
    R = sim.link_pose()[:3, :3]
    world_force = R @ force
    # Sign: the wall pushes the tool back along its outward normal (-x).
    assert world_force[0] < -5.0
    # Size: what PyBullet's contact solver reports (the arm is at rest).
    np.testing.assert_allclose(world_force, contact_force, atol=0.02 * np.linalg.norm(
        contact_force) + 0.05)
    # Torque about the tool origin: r x F of the contact points.
    p0 = sim.link_pose()[:3, 3]
    moment = sum((np.cross(c.position - p0, c.force) for c in on_tool), np.zeros(3))
    np.testing.assert_allclose(R @ torque, moment, atol=0.02 * np.linalg.norm(moment) + 0.01)


def test_contact_force_follows_the_wall_stiffness(sim):
    push_into_wall(sim)
    contacts = [c for c in sim.contacts() if c.link in sim.tool_links]
    normal = sum((c.force for c in contacts), np.zeros(3))[0]
    stiffness = load_scene(config_path('scenes/default.yaml')).walls[0].contact.stiffness
    # Soft contact, at rest: Bullet makes each contact point a spring k delta. The
    # round tool tip touches at one point, so the wall is exactly as stiff as the
    # scene says (a flat tool face would touch at several, each a spring).
    assert len(contacts) == 1
    assert -normal == pytest.approx(stiffness * contacts[0].depth, rel=0.05)


def test_free_tool_reads_zero_wrench_in_any_pose(sim):
    servo = make_servo()
    servo_run(sim, servo, 500, command=HOME)
    force, torque = sim.tool_wrench()
    np.testing.assert_allclose(force, 0.0, atol=1e-3)
    np.testing.assert_allclose(torque, 0.0, atol=1e-3)


# -- scenes ----------------------------------------------------------------------------------

def test_scene_bodies_are_where_the_file_says(sim):
    scene = scene_from_dict({
        'boxes': [{'name': 'b', 'size': [0.1, 0.2, 0.3], 'position': [0.5, 0.1, 0.0],
                   'rpy': [0.1, 0.2, 0.3], 'stiffness': 1234.0, 'damping': 12.0,
                   'friction': 0.7}],
        'spheres': [{'name': 's', 'radius': 0.05, 'position': [0.3, 0.3, 0.3]}]})
    sim.add_scene(scene)
    box = sim.scene_body('b')
    assert box.kind == 'box' and box.mass == 0.0     # static
    np.testing.assert_allclose(box.position, [0.5, 0.1, 0.0], atol=1e-9)
    np.testing.assert_allclose(box.rotation, scene.boxes[0].rotation, atol=1e-6)
    np.testing.assert_allclose(box.dimensions, [0.1, 0.2, 0.3], atol=1e-9)
    assert (box.friction, box.stiffness, box.damping) == pytest.approx((0.7, 1234.0, 12.0))
    ball = sim.scene_body('s')
    assert ball.kind == 'sphere' and ball.dimensions[0] == pytest.approx(0.05)
    np.testing.assert_allclose(ball.position, [0.3, 0.3, 0.3], atol=1e-9)


def test_default_wall_is_built_with_its_face_at_x_0_55(sim):
    sim.add_scene(load_scene(config_path('scenes/default.yaml')))
    wall = sim.scene_body('front_wall')
    face = wall.position + wall.rotation[:, 0] * wall.dimensions[0] / 2
    assert face[0] == pytest.approx(0.55, abs=1e-9)
    np.testing.assert_allclose(wall.rotation[:, 0], [-1.0, 0.0, 0.0], atol=1e-9)


def test_every_shipped_scene_loads():
    scenes = sorted(config_path('scenes').glob('*.yaml'))
    assert any(p.name == 'default.yaml' for p in scenes)
    for path in scenes:
        load_scene(path)


def test_default_scene_has_a_wall_within_reach_in_front_of_home():
    wall = load_scene(config_path('scenes/default.yaml')).walls[0]
    tool = CHAIN.fk(HOME)[:3, 3]
    gap = wall.signed_distance(tool)
    assert 0.05 < gap < 0.3
    # The point on the wall straight ahead of the tool is reachable.
    T = CHAIN.fk(HOME)
    T[:3, 3] = tool - wall.normal * gap
    assert ik_closest(CHAIN, T, HOME).success


def test_bad_scene_files_name_the_file_and_the_field(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('walls:\n  - point: [0.5, 0, 0]\n    normal: [0, 0, 0]\n    size: [1, 1]\n')
    with pytest.raises(ValueError, match=r'bad\.yaml: walls\[0\]\.normal must be non-zero'):
        load_scene(bad)
    broken = tmp_path / 'broken.yaml'
    broken.write_text('walls: [\n')
    with pytest.raises(ValueError, match=r'broken\.yaml: not valid YAML'):
        load_scene(broken)
    with pytest.raises(ValueError, match='scene file not found'):
        load_scene(tmp_path / 'missing.yaml')


# -- bad construction --------------------------------------------------------------------------

def test_unknown_joint_or_tool_names_are_refused():
    with pytest.raises(ValueError, match=r"URDF has no joints \['joint_9'\]"):
        ArmSim(URDF, ('joint_1', 'joint_9'))
    with pytest.raises(ValueError, match="URDF has no link 'gripper'"):
        ArmSim(URDF, CHAIN.joint_names, tool_link='gripper')


def test_bad_friction_is_refused(sim):
    with pytest.raises(ValueError, match='coulomb friction must be 6 finite values >= 0'):
        sim.set_friction([-1.0] * 6, [0.0] * 6)
    with pytest.raises(ValueError, match='viscous friction must be 6 finite values >= 0'):
        sim.set_friction([0.0] * 6, [math.nan] * 6)


def test_gui_without_a_display_is_refused(monkeypatch):
    monkeypatch.delenv('DISPLAY', raising=False)
    assert 'DISPLAY' not in os.environ
    with pytest.raises(GuiUnavailable, match=r'gui requested but no display \(\$DISPLAY'):
        ArmSim(URDF, CHAIN.joint_names, gui=True)
