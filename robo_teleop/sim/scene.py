"""Scenes (:class:`~robo_teleop.core.planning.scene.Scene`) to fixed PyBullet bodies
with soft contact; the files are read by :mod:`robo_teleop.config.scene`.
"""
from __future__ import annotations

import pybullet as pb

from robo_teleop.core.math.quaternions import rot_to_quat
from robo_teleop.core.planning.scene import Box, Scene, Sphere

__all__ = ['add_scene']


def _add_body(body: Box | Sphere, client: int) -> int:
    if isinstance(body, Box):
        half = (body.size / 2.0).tolist()
        collision = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
        visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=body.colour,
                                      physicsClientId=client)
        orientation = rot_to_quat(body.rotation, order='xyzw').tolist()
    else:
        collision = pb.createCollisionShape(pb.GEOM_SPHERE, radius=body.radius,
                                            physicsClientId=client)
        visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=body.radius,
                                      rgbaColor=body.colour, physicsClientId=client)
        orientation = [0.0, 0.0, 0.0, 1.0]
    uid = pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=collision,
                             baseVisualShapeIndex=visual, basePosition=body.position.tolist(),
                             baseOrientation=orientation, physicsClientId=client)
    # Soft contact: Bullet turns stiffness k and damping d into the contact's
    # ERP/CFM, so a penetration delta pushes back with about k delta + d delta'.
    pb.changeDynamics(uid, -1, contactStiffness=body.contact.stiffness,
                      contactDamping=body.contact.damping,
                      lateralFriction=body.contact.friction, physicsClientId=client)
    return uid


def add_scene(scene: Scene, client: int) -> dict[str, int]:
    """Create every body of ``scene`` (static) in PyBullet ``client``; name -> body id."""
    return {body.name: _add_body(body, client) for body in scene.bodies()}
