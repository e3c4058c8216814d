"""The slave arm in PyBullet: torque-driven joints, friction, gravity, a wrist F/T sensor.

The arm is loaded from a URDF string (generated from the DH config, so the
simulator and the kinematics cannot disagree) with a fixed base. PyBullet
gives every joint a velocity motor by default; here that motor is the joint's
*friction*: a velocity constraint towards zero whose force is bounded by
``coulomb + viscous * |qdot|``. It sticks below the Coulomb level, slides
with a resisting torque above it, and, being a constraint, stays stable for
the PUMA's very light wrist where an explicit ``-b qdot`` torque at 1 ms would
not. With both at zero the default motors are simply disabled. Actuation is
``TORQUE_CONTROL`` only, so whatever the servo commands is what the joints get.

F/T sensor at the wrist: PyBullet's joint force/torque sensor on the last
actuated joint (joint 6), between the wrist and everything distal to it (the
last link, which carries the tool, and the tool frame ``slave_ee``). PyBullet
reports the wrench the wrist applies to that link, about the link's centre of
mass, in its inertial axes; the weight of the distal links is tared out (as a
real sensor is zeroed with its tool mounted, from the tool's mass and centre
of mass), so what :meth:`ArmSim.tool_wrench` returns is the wrench the
**environment exerts on the tool**, in ``slave_ee`` axes, torque about the
``slave_ee`` origin. At rest it equals the sum of the contact forces on the
tool link (and their moments); while the tool accelerates it also carries the
tool's inertial force (about 0.1 kg times its acceleration on the PUMA).
"""
from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from robo_teleop.core.planning.scene import Scene
from robo_teleop.sim.scene import add_scene

__all__ = ['ArmSim', 'ContactPoint', 'GuiUnavailable', 'SceneBodyState']

STANDARD_GRAVITY = 9.80665   # m/s^2
# PyBullet caps joint speed at 100 rad/s by default; far above any arm's, kept.
_JOINT_INFO_NAME, _JOINT_INFO_TYPE, _JOINT_INFO_CHILD = 1, 2, 12


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rotate(R, v) -> tuple[float, float, float]:
    """``R v`` for ``R`` a row-major 9-tuple (as PyBullet gives it)."""
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


def _rotate_back(R, v) -> tuple[float, float, float]:
    """``R^T v`` for ``R`` a row-major 9-tuple."""
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2], R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


class GuiUnavailable(RuntimeError):
    """The PyBullet GUI was requested where no display exists."""


@dataclass(frozen=True)
class ContactPoint:
    """One contact of the arm with a scene body, as PyBullet reports it.

    ``position`` (3,) m on the arm, ``normal`` (3,) unit from the body to the
    arm, ``force`` (3,) N the body exerts on the arm (normal plus friction),
    ``depth`` m (> 0 when penetrating), all in world.
    """

    link: str
    body: str
    position: np.ndarray
    normal: np.ndarray
    force: np.ndarray
    depth: float


@dataclass(frozen=True)
class SceneBodyState:
    """A scene body as PyBullet has it: world ``position`` (3,) m and ``rotation`` (3, 3),
    ``kind`` ('box' or 'sphere'), ``dimensions`` (box: full edges (3,) m; sphere:
    radius first), ``mass`` kg (0: static), ``friction``, contact ``stiffness`` N/m and
    ``damping`` N s/m."""

    position: np.ndarray
    rotation: np.ndarray
    kind: str
    dimensions: np.ndarray
    mass: float
    friction: float
    stiffness: float
    damping: float


class ArmSim:
    """A fixed-base arm from ``urdf`` with joints ``joint_names`` in a PyBullet world.

    ``time_step`` s of every :meth:`step`, ``gravity`` m/s^2 along -z,
    ``tool_link`` the URDF link of the tool frame (its fixed joint carries the
    F/T sensor), ``gui`` opens the PyBullet GUI (raises :class:`GuiUnavailable`
    without ``$DISPLAY``).
    """

    def __init__(self, urdf: str, joint_names: Sequence[str], *, time_step: float = 1e-3,
                 gravity: float = STANDARD_GRAVITY, tool_link: str = 'slave_ee',
                 gui: bool = False) -> None:
        if not (math.isfinite(time_step) and time_step > 0):
            raise ValueError(f'time_step must be > 0 s, got {time_step}')
        if gui and not os.environ.get('DISPLAY'):
            raise GuiUnavailable('gui requested but no display ($DISPLAY is not set)')
        self.time_step = time_step
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self._closed = False
        try:
            self._load(urdf, joint_names, gravity, tool_link)
        except BaseException:
            self.close()
            raise

    def _load(self, urdf: str, joint_names: Sequence[str], gravity: float,
              tool_link: str) -> None:
        c = self.client
        pb.setGravity(0.0, 0.0, -gravity, physicsClientId=c)
        pb.setTimeStep(self.time_step, physicsClientId=c)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / 'arm.urdf'
            path.write_text(urdf)
            self.body = pb.loadURDF(str(path), useFixedBase=True,
                                    flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        base_name = pb.getBodyInfo(self.body, physicsClientId=c)[0].decode()
        by_name, tool_index, self._link_names = {}, None, {-1: base_name}
        for j in range(pb.getNumJoints(self.body, physicsClientId=c)):
            info = pb.getJointInfo(self.body, j, physicsClientId=c)
            by_name[info[_JOINT_INFO_NAME].decode()] = (j, info[_JOINT_INFO_TYPE])
            child = info[_JOINT_INFO_CHILD].decode()
            self._link_names[j] = child
            if child == tool_link:
                tool_index = j
        missing = [n for n in joint_names if n not in by_name]
        if missing:
            raise ValueError(f'URDF has no joints {missing} (has {sorted(by_name)})')
        if tool_index is None:
            raise ValueError(f'URDF has no link {tool_link!r}')
        self.joint_names = tuple(joint_names)
        self.n = len(joint_names)
        self.joints = [by_name[n][0] for n in joint_names]
        self.tool_index = tool_index
        self.tool_link = tool_link
        self._link_index = {name: i for i, name in self._link_names.items()}
        for link in range(-1, pb.getNumJoints(self.body, physicsClientId=c)):
            # PyBullet damps every link's motion by default (0.04): unmodelled friction.
            pb.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0,
                              physicsClientId=c)
        # The sensor sits in the last actuated joint; in a serial chain every
        # link after it is distal (the tool link and any fixed frames).
        self.sensor_joint = self.joints[-1]
        pb.enableJointForceTorqueSensor(self.body, self.sensor_joint, True, physicsClientId=c)
        self._distal_masses = [
            (k, m) for k in range(self.sensor_joint, pb.getNumJoints(self.body, physicsClientId=c))
            if (m := pb.getDynamicsInfo(self.body, k, physicsClientId=c)[0]) > 0.0]
        self.tool_links = frozenset(
            self._link_names[k] for k in range(self.sensor_joint, len(self._link_names) - 1))
        self.gravity = gravity
        self._zeros = [0.0] * self.n
        self.coulomb = np.zeros(self.n)
        self.viscous = np.zeros(self.n)
        self.steps = 0
        self.q = np.zeros(self.n)
        self.qdot = np.zeros(self.n)
        self.bodies: dict[str, int] = {}
        self._body_names: dict[int, str] = {}
        self.set_friction(self.coulomb, self.viscous)
        self.read()

    # -- configuration ------------------------------------------------------
    def set_friction(self, coulomb, viscous) -> None:
        """Joint friction: Coulomb ``coulomb`` (n,) N m and viscous ``viscous`` (n,) N m s/rad,
        both >= 0 (zeros: frictionless, default motors disabled)."""
        coulomb = np.asarray(coulomb, dtype=float)
        viscous = np.asarray(viscous, dtype=float)
        for name, v in (('coulomb', coulomb), ('viscous', viscous)):
            if v.shape != (self.n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f'{name} friction must be {self.n} finite values >= 0, got {v}')
        self.coulomb, self.viscous = coulomb, viscous
        self._apply_friction()

    def add_scene(self, scene: Scene) -> None:
        """Build the scene's bodies in this world."""
        ids = add_scene(scene, self.client)
        self.bodies.update(ids)
        self._body_names.update({uid: name for name, uid in ids.items()})

    # -- state --------------------------------------------------------------
    def reset(self, q, qdot=None) -> None:
        """Teleport the joints to ``q`` (n,) rad with velocity ``qdot`` (default 0)."""
        qdot = self._zeros if qdot is None else qdot
        for j, qj, vj in zip(self.joints, q, qdot):
            pb.resetJointState(self.body, j, float(qj), float(vj), physicsClientId=self.client)
        self.read()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """True joint positions (n,) rad and velocities (n,) rad/s (also kept as .q, .qdot)."""
        states = pb.getJointStates(self.body, self.joints, physicsClientId=self.client)
        self.q = np.array([s[0] for s in states])
        self.qdot = np.array([s[1] for s in states])
        return self.q, self.qdot

    @property
    def sim_time(self) -> float:
        """Simulated seconds since start: steps x time_step."""
        return self.steps * self.time_step

    # -- dynamics -----------------------------------------------------------
    def gravity_torques(self, q) -> np.ndarray:
        """Joint torques (n,) N m that hold the arm still at ``q`` against gravity
        (PyBullet inverse dynamics with zero velocity and acceleration)."""
        return np.array(pb.calculateInverseDynamics(
            self.body, [float(v) for v in q], self._zeros, self._zeros,
            physicsClientId=self.client))

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix (n, n) kg m^2 at ``q``."""
        return np.array(pb.calculateMassMatrix(self.body, [float(v) for v in q],
                                               physicsClientId=self.client))

    def _apply_friction(self) -> None:
        forces = (self.coulomb + self.viscous * np.abs(self.qdot)).tolist()
        pb.setJointMotorControlArray(self.body, self.joints, pb.VELOCITY_CONTROL,
                                     targetVelocities=self._zeros, forces=forces,
                                     physicsClientId=self.client)

    def step(self, tau) -> None:
        """Apply motor torques ``tau`` (n,) N m for one time step and advance the physics.

        The friction bound follows the velocity of the last :meth:`read`.
        """
        if self.viscous.any():
            self._apply_friction()
        pb.setJointMotorControlArray(self.body, self.joints, pb.TORQUE_CONTROL,
                                     forces=[float(t) for t in tau],
                                     physicsClientId=self.client)
        pb.stepSimulation(physicsClientId=self.client)
        self.steps += 1

    # -- sensing ------------------------------------------------------------
    def link_pose(self, link: str | None = None) -> np.ndarray:
        """World pose (4, 4) of URDF ``link``'s frame (default: the tool link).

        PyBullet computes it in single precision (about 1e-7).
        """
        index = self.tool_index if link is None else self._link_index[link]
        if index == -1:
            pos, quat = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        else:
            state = pb.getLinkState(self.body, index, computeForwardKinematics=True,
                                    physicsClientId=self.client)
            pos, quat = state[4], state[5]
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def tool_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(force (3,) N, torque (3,) N m): the wrench the environment exerts on the tool,
        in the tool frame, torque about its origin, tool weight tared out."""
        # Plain floats: this runs every physics step, and numpy's per-call cost on
        # 3-vectors would triple it.
        c = self.client
        reaction = pb.getJointState(self.body, self.sensor_joint, physicsClientId=c)[2]
        link, tool = pb.getLinkStates(self.body, [self.sensor_joint, self.tool_index],
                                      computeForwardKinematics=True, physicsClientId=c)
        com = link[0]
        R_com = pb.getMatrixFromQuaternion(link[1])
        # What the wrist applies to the distal links balances the environment's
        # wrench and their weight (at rest): solve for the environment's part.
        fx, fy, fz = _rotate(R_com, reaction[0:3])
        mx, my, mz = _rotate(R_com, reaction[3:6])      # about the link's centre of mass
        force, torque = [-fx, -fy, -fz], [-mx, -my, -mz]
        for k, mass in self._distal_masses:
            weight = (0.0, 0.0, -mass * self.gravity)
            force[2] -= weight[2]
            if k != self.sensor_joint:
                com_k = pb.getLinkState(self.body, k, computeForwardKinematics=True,
                                        physicsClientId=c)[0]
                arm = [a - b for a, b in zip(com_k, com)]
                torque = [t - m for t, m in zip(torque, _cross(arm, weight))]
        arm = [a - b for a, b in zip(com, tool[4])]
        torque = [t + m for t, m in zip(torque, _cross(arm, force))]   # about the tool origin
        R = pb.getMatrixFromQuaternion(tool[5])
        return np.array(_rotate_back(R, force)), np.array(_rotate_back(R, torque))

    def contacts(self) -> list[ContactPoint]:
        """Every contact of the arm with a scene body, from PyBullet's contact solver."""
        out = []
        for cp in pb.getContactPoints(bodyA=self.body, physicsClientId=self.client):
            if cp[2] == self.body:
                continue
            normal = np.array(cp[7])
            force = (cp[9] * normal + cp[10] * np.array(cp[11]) + cp[12] * np.array(cp[13]))
            out.append(ContactPoint(link=self._link_names.get(cp[3], str(cp[3])),
                                    body=self._body_names.get(cp[2], str(cp[2])),
                                    position=np.array(cp[5]), normal=normal, force=force,
                                    depth=-cp[8]))
        return out

    def scene_body(self, name: str) -> SceneBodyState:
        """What PyBullet holds for scene body ``name``: pose, shape and surface."""
        c, uid = self.client, self.bodies[name]
        position, quat = pb.getBasePositionAndOrientation(uid, physicsClientId=c)
        shape = pb.getCollisionShapeData(uid, -1, physicsClientId=c)[0]
        dyn = pb.getDynamicsInfo(uid, -1, physicsClientId=c)
        kinds = {pb.GEOM_BOX: 'box', pb.GEOM_SPHERE: 'sphere'}
        return SceneBodyState(
            position=np.array(position),
            rotation=np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3),
            kind=kinds.get(shape[2], str(shape[2])), dimensions=np.array(shape[3]),
            mass=dyn[0], friction=dyn[1], damping=dyn[8], stiffness=dyn[9])

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if not self._closed:
            pb.disconnect(physicsClientId=self.client)
            self._closed = True
