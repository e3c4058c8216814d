"""Gravity torques of a serial chain: the feed-forward that holds the arm up.

In M(q) qdd + C(q, qd) qd + g(q) = tau, the gravity term is

    g(q) = -sum_k J_v,k(q)^T m_k g0

with J_v,k the linear Jacobian of link k's centre of mass and g0 the gravity
vector. Joint j only feels the links beyond it, so with the suffix sums
W_j = sum_{k>=j} F_k and M_j = sum_{k>=j} p_k x F_k of the forces
F_k = -m_k g0 at the centres of mass p_k, the revolute torque is

    g_j = z_{j-1} . (M_j - o_{j-1} x W_j)

and the prismatic one z_{j-1} . W_j: O(n), no Jacobians built.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.serial_chain import SerialChain
from robo_teleop.core.validation import as_finite_array

__all__ = ['STANDARD_GRAVITY', 'gravity_torques']

STANDARD_GRAVITY = (0.0, 0.0, -9.80665)   # m/s^2 in slave_base (REP 103: z up)


def gravity_torques(chain: SerialChain, q, *, gravity=STANDARD_GRAVITY) -> np.ndarray:
    """g(q) (n,) in N m (N for prismatic joints): the torques that hold ``q`` still.

    ``gravity`` (3,) m/s^2 is expressed in the chain's base frame.

    >>> chain = SerialChain.from_dict({'name': 'pendulum', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0},
    ...      'link': {'mass': 2.0, 'com': [-0.5, 0.0, 0.0]}}]})
    >>> float(gravity_torques(chain, [0.0], gravity=[0.0, -9.81, 0.0])[0])  # 2 kg at 0.5 m
    9.81
    """
    frames = chain.fk_all(q)     # validates q; frames 0..n in the base
    g0 = as_finite_array(gravity, 'gravity', (3,))
    R, o = frames[1:, :3, :3], frames[1:, :3, 3]
    p = np.einsum('kij,kj->ki', R, chain.com) + o           # centres of mass (n, 3)
    F = -chain.mass[:, None] * g0                           # forces to hold each link (n, 3)
    W = np.cumsum(F[::-1], axis=0)[::-1]
    M = np.cumsum(np.cross(p, F)[::-1], axis=0)[::-1]
    z_prev, o_prev = frames[:-1, :3, 2], frames[:-1, :3, 3]
    revolute = np.einsum('ki,ki->k', z_prev, M - np.cross(o_prev, W))
    prismatic = np.einsum('ki,ki->k', z_prev, W)
    is_prismatic = np.array([t == 'prismatic' for t in chain.joint_types])
    return np.where(is_prismatic, prismatic, revolute)
