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

import math
from collections.abc import Callable

import numpy as np

from robo_teleop.core.kinematics import codegen as cg
from robo_teleop.core.kinematics.jacobian import _jacobian_code, _jacobian_columns
from robo_teleop.core.kinematics.serial_chain import (
    SerialChain,
)
from robo_teleop.core.math.validation import as_finite_array

__all__ = ['STANDARD_GRAVITY', 'gravity_torques', 'jacobian_and_gravity']

STANDARD_GRAVITY = (0.0, 0.0, -9.80665)   # m/s^2 in slave_base (REP 103: z up)


def _gravity_code(chain: SerialChain, frames, em: cg.Emitter, g) -> str:
    """The suffix sums above as code for ``array([g_1, ..., g_n])``, from frames
    0..n of ``cg.symbolic_frames`` and ``g`` the gravity as three polynomials."""
    W = [{}, {}, {}]                                           # sum of F_k beyond joint j
    M = [{}, {}, {}]                                           # sum of p_k x F_k
    tau = [''] * chain.n
    for k in range(chain.n - 1, -1, -1):                       # link k + 1, tool inwards
        R, o = frames[k + 1]
        c = [cg.const(float(x)) for x in chain.com[k]]
        p = [em.keep(cg.add(*(cg.mul(R[i][j], c[j]) for j in range(3)), o[i]))
             for i in range(3)]
        F = [cg.scale(gi, -float(chain.mass[k])) for gi in g]    # F_k = -m_k g0
        W = [em.keep(cg.add(W[i], F[i])) for i in range(3)]
        M = [em.keep(cg.add(M[i], pxF)) for i, pxF in enumerate(cg.cross(p, F))]
        R0, o0 = frames[k]                                     # frame k = joint k+1's axis
        z = [R0[i][2] for i in range(3)]
        if chain.joint_types[k] == 'prismatic':
            tau[k] = cg.code(cg.add(*(cg.mul(z[i], W[i]) for i in range(3))))
        else:
            tau[k] = cg.code(cg.add(*(cg.mul(z[i], cg.add(M[i], cg.scale(oxW, -1.0)))
                                  for i, oxW in enumerate(cg.cross(o0, W)))))
    return f'array([{", ".join(tau)}])'


def _gravity_kernel(chain: SerialChain, *, standard: bool = False,
                    with_jacobian: bool = False) -> Callable:
    """The chain's compiled ``f(q, g) -> g(q)`` (n,): the suffix sums above as
    straight-line scalar code (like the FK and Jacobian kernels), built once.
    ``standard``: ``f(q)`` with ``STANDARD_GRAVITY`` folded in, a third of the
    arithmetic gone with its zero components. ``with_jacobian``: ``f -> (J, g(q))``
    with the geometric Jacobian (6, n) from the same frames."""
    key = ('jacobian_' if with_jacobian else '') + ('gravity_standard' if standard else 'gravity')
    kernel = chain._kernels.get(key)
    if kernel is not None:
        return kernel

    def body(em: cg.Emitter) -> str:
        frames = cg.symbolic_frames(chain, em, with_tool=with_jacobian)
        g = ([cg.const(x) for x in STANDARD_GRAVITY] if standard
             else [cg.var('gx'), cg.var('gy'), cg.var('gz')])
        gravity = _gravity_code(chain, frames[:chain.n + 1], em, g)   # frames 0..n
        if not with_jacobian:
            return gravity
        return f'{_jacobian_code(chain, _jacobian_columns(chain, frames, em))}, {gravity}'

    vectors = () if standard else (('g', ('gx', 'gy', 'gz')),)
    source = cg.scalar_source(chain, 'gravity', body, vectors=vectors)
    kernel = cg.compile_source(source, 'gravity',
                               {'cos': math.cos, 'sin': math.sin, 'array': np.array})
    chain._kernels[key] = kernel
    return kernel


def gravity_torques(chain: SerialChain, q, *, gravity=STANDARD_GRAVITY) -> np.ndarray:
    """g(q) (n,) in N m (N for prismatic joints): the torques that hold ``q`` still.

    ``gravity`` (3,) m/s^2 is expressed in the chain's base frame. The suffix
    sums above, compiled per chain into straight-line scalar code: on 6 joints
    about as fast as one FK, and the bilateral controller calls it every cycle.

    >>> chain = SerialChain.from_dict({'name': 'pendulum', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0},
    ...      'link': {'mass': 2.0, 'com': [-0.5, 0.0, 0.0]}}]})
    >>> float(gravity_torques(chain, [0.0], gravity=[0.0, -9.81, 0.0])[0])  # 2 kg at 0.5 m
    9.81
    """
    return _gravity_call(chain, q, gravity, with_jacobian=False)


def jacobian_and_gravity(chain: SerialChain, q, *,
                         gravity=STANDARD_GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """The geometric Jacobian ``J`` (6, n) and ``g(q)`` (n,) at ``q``, in one pass.

    The same values as ``geometric_jacobian(chain, q)`` and
    ``gravity_torques(chain, q, gravity=gravity)`` from one set of frames: a
    loop that needs both at one command (its singularity measure and its
    gravity feed-forward) pays about two thirds of the two calls.

    >>> chain = SerialChain.from_dict({'name': 'pendulum', 'joints': [
    ...     {'name': 'j1', 'type': 'revolute', 'dh': {'a': 1.0, 'd': 0.0, 'alpha': 0.0},
    ...      'limits': {'lower': -3.0, 'upper': 3.0},
    ...      'link': {'mass': 2.0, 'com': [-0.5, 0.0, 0.0]}}]})
    >>> J, g = jacobian_and_gravity(chain, [0.0], gravity=[0.0, -9.81, 0.0])
    >>> J[:, 0], float(g[0])        # dy/dq = 1 m at the tip; 2 kg at 0.5 m (N m)
    (array([0., 1., 0., 0., 0., 1.]), 9.81)
    """
    return _gravity_call(chain, q, gravity, with_jacobian=True)


def _gravity_call(chain: SerialChain, q, gravity, *, with_jacobian: bool):
    # The standard gravity has its own kernel; any other is checked and passed in.
    if gravity is STANDARD_GRAVITY:
        return _gravity_kernel(chain, standard=True, with_jacobian=with_jacobian)(
            chain.check_q(q))
    g = as_finite_array(gravity, 'gravity', (3,)).tolist()
    return _gravity_kernel(chain, with_jacobian=with_jacobian)(chain.check_q(q), g)
