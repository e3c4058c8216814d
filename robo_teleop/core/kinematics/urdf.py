"""URDF text generated from a DH chain, so the simulator and the kinematics share one table.

Frames: URDF link ``link_i`` is DH frame ``i-1`` turned by the joint value
``q_i`` about its z axis (joint i's axis, z_{i-1}), so joint ``i+1`` sits in
``link_i`` at the constant part of ``A_i``::

    C_i = Rot_z(theta_offset_i) Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i)

(``A_i = Rot_z(q_i) C_i``; for a prismatic joint ``Trans_z(q_i) C_i``). DH
frame i is therefore ``C_i`` in ``link_i``, which is where the link's inertial
data (given in DH frame i) are moved to. Joint 1 sits at the chain's
``base`` transform in the base link; a fixed joint puts the tool link at
``C_n tool`` in ``link_n``. Numbers are written with full double precision.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.kinematics import codegen as cg
from robo_teleop.core.kinematics.serial_chain import (
    SerialChain,
)
from robo_teleop.core.math.rotations import rot_to_rpy

__all__ = ['UNLIMITED_EFFORT', 'chain_to_urdf', 'link_transform']

#: Written for an effort or velocity limit that the chain leaves infinite
#: (URDF needs a number).
UNLIMITED_EFFORT = 1e9

#: Below this length (m) a DH offset gets no cylinder.
_MIN_SEGMENT = 1e-9


def _rot_x(t: float) -> np.ndarray:
    c, s = cg.snap(math.cos(t)), cg.snap(math.sin(t))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(t: float) -> np.ndarray:
    c, s = cg.snap(math.cos(t)), cg.snap(math.sin(t))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def link_transform(chain: SerialChain, i: int) -> np.ndarray:
    """``C_i`` (4, 4): DH frame ``i+1`` in URDF link ``link_{i+1}`` (``i`` 0-based).

    >>> from robo_teleop.config.robot import load_chain
    >>> link_transform(load_chain('puma560'), 1)[:3, 3]  # a2 along x
    array([0.4318, 0.    , 0.    ])
    """
    if not 0 <= i < chain.n:
        raise ValueError(f'i must be in [0, {chain.n}), got {i}')
    off = float(chain.theta_offset[i])
    C = np.eye(4)
    C[:3, :3] = _rot_z(off) @ _rot_x(float(chain.alpha[i]))
    C[:3, 3] = [chain.a[i] * cg.snap(math.cos(off)), chain.a[i] * cg.snap(math.sin(off)),
                chain.d[i]]
    return C


def _num(x: float) -> str:
    x = float(x)
    return '0' if x == 0.0 else repr(x)


def _vec(v) -> str:
    return ' '.join(_num(x) for x in v)


def _origin(T: np.ndarray) -> str:
    return f'<origin xyz="{_vec(T[:3, 3])}" rpy="{_vec(rot_to_rpy(T[:3, :3]))}"/>'


def _segment(start: np.ndarray, end: np.ndarray, radius: float) -> str:
    """A cylinder from ``start`` to ``end`` (link-frame points), as visual + collision."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = (start + end) / 2
    geometry = f'<geometry><cylinder radius="{_num(radius)}" length="{_num(length)}"/></geometry>'
    return (f'    <visual>{_origin(T)}{geometry}</visual>\n'
            f'    <collision>{_origin(T)}{geometry}</collision>\n')


def _sphere(centre: np.ndarray, radius: float) -> str:
    """A sphere at ``centre`` (link-frame point), as visual + collision."""
    T = np.eye(4)
    T[:3, 3] = centre
    geometry = f'<geometry><sphere radius="{_num(radius)}"/></geometry>'
    return (f'    <visual>{_origin(T)}{geometry}</visual>\n'
            f'    <collision>{_origin(T)}{geometry}</collision>\n')


def _housing(radius: float) -> str:
    """A short cylinder around the joint axis (the link frame's z)."""
    geometry = (f'<geometry><cylinder radius="{_num(radius)}" '
                f'length="{_num(2.0 * radius)}"/></geometry>')
    origin = '<origin xyz="0 0 0" rpy="0 0 0"/>'
    return (f'    <visual>{origin}{geometry}</visual>\n'
            f'    <collision>{origin}{geometry}</collision>\n')


def _inertial(chain: SerialChain, i: int, C: np.ndarray) -> str:
    R = C[:3, :3]
    com = R @ chain.com[i] + C[:3, 3]
    I = R @ chain.inertia[i] @ R.T
    # Rounding in the rotation leaves 1e-17-sized products: keep zeros zero.
    I[np.abs(I) < 1e-15 * max(1.0, float(np.abs(I).max()))] = 0.0
    return (f'    <inertial>\n      <origin xyz="{_vec(com)}" rpy="0 0 0"/>\n'
            f'      <mass value="{_num(chain.mass[i])}"/>\n'
            f'      <inertia ixx="{_num(I[0, 0])}" ixy="{_num(I[0, 1])}" ixz="{_num(I[0, 2])}" '
            f'iyy="{_num(I[1, 1])}" iyz="{_num(I[1, 2])}" izz="{_num(I[2, 2])}"/>\n'
            f'    </inertial>\n')


#: Explicitly massless (the fixed base, the tool frame): without an inertial
#: block PyBullet would give the link 1 kg and 1 kg m^2.
_NO_INERTIA = ('    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
               '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>\n')


def _finite_or(x: float, fallback: float) -> float:
    return float(x) if math.isfinite(x) else fallback


def chain_to_urdf(chain: SerialChain, *, name: str = 'puma560', base_link: str = 'slave_base',
                  tool_link: str = 'slave_ee', link_radius: float = 0.04) -> str:
    """URDF (a string) of ``chain``: links ``link_1..link_n``, joints named as in the chain.

    Each link gets its inertial data and cylinders (visual and collision)
    along its DH offsets d and a plus a housing around its joint axis, of
    ``link_radius`` (m; half of it on the last link, which ends in a sphere
    whose front is the tool point). Joint limits, effort
    and velocity limits come from the chain.

    >>> from robo_teleop.config.robot import load_chain
    >>> text = chain_to_urdf(load_chain('puma560'))
    >>> text.count('<joint '), text.count('type="revolute"'), 'link name="slave_ee"' in text
    (7, 6, True)
    """
    if not (math.isfinite(link_radius) and link_radius > 0.0):
        raise ValueError(f'link_radius must be a positive length, got {link_radius}')
    for label, value in (('name', name), ('base_link', base_link), ('tool_link', tool_link)):
        if not value or any(ch in value for ch in '<>&"\''):
            raise ValueError(f'{label} must be a non-empty XML-safe name, got {value!r}')
    links = [f'link_{i + 1}' for i in range(chain.n)]
    parts = [f'<?xml version="1.0"?>\n<!-- Generated by robo_teleop.core.kinematics.urdf '
             f'from the DH table of {chain.name!r}: do not edit. -->\n<robot name="{name}">\n',
             f'  <link name="{base_link}">\n{_NO_INERTIA}{_housing(1.5 * link_radius)}  </link>\n']
    parent_T = chain.base
    for i in range(chain.n):
        C = link_transform(chain, i)
        lower, upper = float(chain.lower[i]), float(chain.upper[i])
        parts.append(
            f'  <joint name="{chain.joint_names[i]}" type="{chain.joint_types[i]}">\n'
            f'    <parent link="{base_link if i == 0 else links[i - 1]}"/>\n'
            f'    <child link="{links[i]}"/>\n'
            f'    {_origin(parent_T)}\n'
            f'    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_num(lower)}" upper="{_num(upper)}" '
            f'effort="{_num(_finite_or(chain.effort_limit[i], UNLIMITED_EFFORT))}" '
            f'velocity="{_num(_finite_or(chain.velocity_limit[i], UNLIMITED_EFFORT))}"/>\n'
            f'  </joint>\n')
        radius = link_radius if i < chain.n - 1 else link_radius / 2
        body = [_inertial(chain, i, C), _housing(radius)]
        # The link runs d along z, then a along the new x (DH order).
        corner = np.array([0.0, 0.0, float(chain.d[i])])
        last_tip = i == chain.n - 1 and abs(chain.a[i]) <= _MIN_SEGMENT \
            and abs(chain.d[i]) > 2.0 * radius
        if last_tip:
            # A round tip whose front is the tool point: contact with a surface is
            # one point, so the scene's stiffness is what the operator feels (a flat
            # cylinder end touches at several points, each its own spring).
            centre = corner - math.copysign(radius, float(chain.d[i])) * np.array([0, 0, 1.0])
            body += [_segment(np.zeros(3), centre, radius), _sphere(centre, radius)]
        elif abs(chain.d[i]) > _MIN_SEGMENT:
            body.append(_segment(np.zeros(3), corner, radius))
        if abs(chain.a[i]) > _MIN_SEGMENT:
            body.append(_segment(corner, C[:3, 3], radius))
        parts.append(f'  <link name="{links[i]}">\n' + ''.join(body) + '  </link>\n')
        parent_T = C
    parts.append(f'  <joint name="{tool_link}_joint" type="fixed">\n'
                 f'    <parent link="{links[-1]}"/>\n    <child link="{tool_link}"/>\n'
                 f'    {_origin(parent_T @ chain.tool)}\n  </joint>\n'
                 f'  <link name="{tool_link}">\n{_NO_INERTIA}  </link>\n</robot>\n')
    return ''.join(parts)
