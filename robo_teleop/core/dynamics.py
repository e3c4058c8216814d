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

import weakref

import numpy as np

from robo_teleop.core.serial_chain import SerialChain
from robo_teleop.core.validation import as_finite_array

__all__ = ['STANDARD_GRAVITY', 'gravity_torques']

STANDARD_GRAVITY = (0.0, 0.0, -9.80665)   # m/s^2 in slave_base (REP 103: z up)

# Per chain, its links as plain floats (mass, centre of mass, prismatic?): reading
# them from numpy arrays on every call cost more than the arithmetic.
_LINKS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _links(chain: SerialChain) -> tuple[tuple[float, float, float, float, bool], ...]:
    links = _LINKS.get(chain)
    if links is None:
        links = _LINKS[chain] = tuple(
            (float(chain.mass[k]), *chain.com[k].tolist(), chain.joint_types[k] == 'prismatic')
            for k in range(chain.n))
    return links


def gravity_torques(chain: SerialChain, q, *, gravity=STANDARD_GRAVITY) -> np.ndarray:
    """g(q) (n,) in N m (N for prismatic joints): the torques that hold ``q`` still.

    ``gravity`` (3,) m/s^2 is expressed in the chain's base frame. Scalar
    arithmetic from the tool back to the base (the suffix sums above): on 6
    joints it is four times faster than the same sums as numpy arrays, and
    the bilateral controller calls it every cycle.

    >>> chain = SerialChain.from_dict({'name': 'pendulum', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0},
    ...      'link': {'mass': 2.0, 'com': [-0.5, 0.0, 0.0]}}]})
    >>> float(gravity_torques(chain, [0.0], gravity=[0.0, -9.81, 0.0])[0])  # 2 kg at 0.5 m
    9.81
    """
    frames = chain.fk_all(q).tolist()     # validates q; frames 0..n in the base
    gx, gy, gz = (STANDARD_GRAVITY if gravity is STANDARD_GRAVITY
                  else as_finite_array(gravity, 'gravity', (3,)).tolist())
    links = _links(chain)
    n = chain.n
    tau = [0.0] * n
    Wx = Wy = Wz = Mx = My = Mz = 0.0
    for k in range(n - 1, -1, -1):        # link k + 1, from the tool inwards
        r0, r1, r2 = frames[k + 1][:3]
        m, cx, cy, cz, prismatic = links[k]
        px = r0[0] * cx + r0[1] * cy + r0[2] * cz + r0[3]     # centre of mass in the base
        py = r1[0] * cx + r1[1] * cy + r1[2] * cz + r1[3]
        pz = r2[0] * cx + r2[1] * cy + r2[2] * cz + r2[3]
        fx, fy, fz = -m * gx, -m * gy, -m * gz                 # F_k = -m_k g0
        Wx, Wy, Wz = Wx + fx, Wy + fy, Wz + fz
        Mx, My, Mz = Mx + py * fz - pz * fy, My + pz * fx - px * fz, Mz + px * fy - py * fx
        s0, s1, s2 = frames[k][:3]                             # frame k = joint k+1's axis
        zx, zy, zz, ox, oy, oz = s0[2], s1[2], s2[2], s0[3], s1[3], s2[3]
        if prismatic:
            tau[k] = zx * Wx + zy * Wy + zz * Wz
        else:
            tau[k] = (zx * (Mx - (oy * Wz - oz * Wy)) + zy * (My - (oz * Wx - ox * Wz))
                      + zz * (Mz - (ox * Wy - oy * Wx)))
    return np.array(tau)
