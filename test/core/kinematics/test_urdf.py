"""The generated URDF against PyBullet: link poses, Jacobians, inertia, limits.

PyBullet is only a test dependency here; the core module writes plain text.
PyBullet link poses are single precision (about 1e-7), its Jacobian double.
"""
from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest
from robots import PUMA

from robo_teleop.config.robot import load_robot_dict
from robo_teleop.core.kinematics.jacobian import geometric_jacobian
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.kinematics.urdf import chain_to_urdf, link_transform


def _variant() -> SerialChain:
    data = copy.deepcopy(load_robot_dict('puma560'))
    for j, off in zip(data['joints'], (0.3, -0.2, 0.5, 0.1, -0.4, 0.25)):
        j['dh']['theta_offset'] = off
    data['base'] = {'xyz': [0.2, -0.1, 0.6], 'rpy': [0.1, -0.3, 0.8]}
    data['tool'] = {'xyz': [0.01, -0.02, 0.05], 'rpy': [0.4, 0.2, -0.6]}
    return SerialChain.from_dict(data)


def _with_prismatic() -> SerialChain:
    rows = [('revolute', 0.1, 0.2, 0.3, 0.4), ('prismatic', 0.0, 0.3, -1.1, 0.2),
            ('revolute', 0.25, -0.05, math.pi / 2, -0.7), ('revolute', 0.0, 0.1, 0.0, 0.0)]
    return SerialChain.from_dict({
        'name': 'mixed',
        'joints': [{'name': f'j{i}', 'type': t,
                    'dh': {'a': a, 'd': d, 'alpha': al, 'theta_offset': off},
                    'limits': {'lower': -2.0, 'upper': 2.0, 'velocity': 1.0, 'effort': 10.0},
                    'link': {'mass': 1.0 + i, 'com': [0.01 * i, -0.02, 0.03],
                             'inertia': [0.02, 0.03, 0.04, 0.001, -0.002, 0.003]}}
                   for i, (t, a, d, al, off) in enumerate(rows)],
        'base': {'xyz': [0.1, -0.2, 0.3], 'rpy': [0.3, -0.2, 1.0]},
        'tool': {'xyz': [0.0, 0.05, 0.12], 'rpy': [-0.5, 0.1, 0.2]},
    })


CHAINS = {'puma560': PUMA, 'offsets_base_tool': _variant(), 'prismatic': _with_prismatic()}


@pytest.fixture(scope='module')
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _load(client, chain: SerialChain, tmp_path) -> int:
    path = tmp_path / f'{chain.name}.urdf'
    path.write_text(chain_to_urdf(chain))
    return p.loadURDF(str(path), useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                      physicsClientId=client)


def _pose(position, quaternion) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
    T[:3, 3] = position
    return T


def _rot_z(t: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]
    return T


def _trans_z(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = d
    return T


@pytest.mark.parametrize('name', list(CHAINS))
def test_pybullet_agrees_with_fk_and_jacobian(client, tmp_path, name):
    chain = CHAINS[name]
    body = _load(client, chain, tmp_path)
    n = chain.n
    assert p.getNumJoints(body, physicsClientId=client) == n + 1
    rng = np.random.default_rng(1)
    for q in rng.uniform(chain.lower, chain.upper, (25, n)):
        for i in range(n):
            p.resetJointState(body, i, q[i], physicsClientId=client)
        frames = chain.fk_all(q, include_tool=True)
        for i in range(n):
            state = p.getLinkState(body, i, computeForwardKinematics=1, physicsClientId=client)
            # Link i+1 = DH frame i moved by the joint value along/about its z.
            motion = _rot_z(q[i]) if chain.joint_types[i] == 'revolute' else _trans_z(q[i])
            np.testing.assert_allclose(_pose(state[4], state[5]), frames[i] @ motion, atol=2e-6)
            # Centre of mass: config value in DH frame i+1.
            com = frames[i + 1][:3, :3] @ chain.com[i] + frames[i + 1][:3, 3]
            np.testing.assert_allclose(state[0], com, atol=2e-6)
        ee = p.getLinkState(body, n, computeForwardKinematics=1, physicsClientId=client)
        np.testing.assert_allclose(_pose(ee[4], ee[5]), chain.fk(q), atol=2e-6)
        lin, ang = p.calculateJacobian(body, n, [0.0, 0.0, 0.0], q.tolist(), [0.0] * n,
                                       [0.0] * n, physicsClientId=client)
        J = geometric_jacobian(chain, q)
        np.testing.assert_allclose(np.array(lin), J[:3], atol=1e-9)
        np.testing.assert_allclose(np.array(ang), J[3:], atol=1e-9)


@pytest.mark.parametrize('name', list(CHAINS))
def test_pybullet_limits_masses_inertia(client, tmp_path, name):
    chain = CHAINS[name]
    body = _load(client, chain, tmp_path)
    for i in range(chain.n):
        info = p.getJointInfo(body, i, physicsClientId=client)
        assert info[1].decode() == chain.joint_names[i]
        assert info[2] == (p.JOINT_REVOLUTE if chain.joint_types[i] == 'revolute'
                           else p.JOINT_PRISMATIC)
        assert info[8:12] == pytest.approx((chain.lower[i], chain.upper[i], chain.effort_limit[i],
                                            chain.velocity_limit[i]))
        assert info[12].decode() == f'link_{i + 1}'
        dyn = p.getDynamicsInfo(body, i, physicsClientId=client)
        assert dyn[0] == pytest.approx(chain.mass[i])
        # PyBullet keeps principal moments: the eigenvalues of the config tensor.
        np.testing.assert_allclose(sorted(dyn[2]), np.linalg.eigvalsh(chain.inertia[i]),
                                   rtol=1e-6, atol=1e-12)
        shapes = p.getCollisionShapeData(body, i, physicsClientId=client)
        assert shapes, f'link_{i + 1} has no collision geometry'
    tool = p.getDynamicsInfo(body, chain.n, physicsClientId=client)
    assert tool[0] == 0.0  # the tool frame adds no mass


def test_urdf_structure_and_names():
    root = ET.fromstring(chain_to_urdf(PUMA))
    assert root.get('name') == 'puma560'
    assert [link.get('name') for link in root.iter('link')] == [
        'slave_base', *[f'link_{i}' for i in range(1, 7)], 'slave_ee']
    joints = list(root.iter('joint'))
    assert [j.get('name') for j in joints] == [f'joint_{i}' for i in range(1, 7)] + [
        'slave_ee_joint']
    assert joints[-1].get('type') == 'fixed'
    custom = ET.fromstring(chain_to_urdf(PUMA, name='arm', base_link='b', tool_link='t'))
    assert custom.get('name') == 'arm'
    assert {link.get('name') for link in custom.iter('link')} >= {'b', 't'}


def test_link_transform_is_constant_part_of_dh():
    # A_i(q) = Rz(q) C_i for revolute joints.
    chain = CHAINS['offsets_base_tool']
    q = np.array([0.4, -0.3, 0.2, 0.9, -0.5, 1.3])
    frames = chain.fk_all(q)
    for i in range(6):
        np.testing.assert_allclose(np.linalg.inv(frames[i]) @ frames[i + 1],
                                   _rot_z(q[i]) @ link_transform(chain, i), atol=1e-14)


@pytest.mark.parametrize('kwargs, match', [
    ({'link_radius': -0.1}, 'link_radius must be a positive length'),
    ({'link_radius': math.nan}, 'link_radius must be a positive length'),
    ({'name': 'a<b'}, 'name must be a non-empty XML-safe name'),
    ({'tool_link': ''}, 'tool_link must be a non-empty XML-safe name'),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        chain_to_urdf(PUMA, **kwargs)
    with pytest.raises(ValueError, match=r'i must be in \[0, 6\)'):
        link_transform(PUMA, 6)
