"""Numeric inverse kinematics for any DH chain: damped least squares.

The closed form (:mod:`robo_teleop.core.kinematics.ik`) needs a spherical
wrist; this works for any chain, from a seed, and reports the same
:class:`~robo_teleop.core.kinematics.ik.IkResult`.
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.kinematics.ik import IkResult, _pose12, _tol
from robo_teleop.core.kinematics.jacobian import _jacobian_kernel
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.rotations import rot_to_rotvec
from robo_teleop.core.math.validation import as_finite_scalar

__all__ = ['ik_dls']


def ik_dls(chain: SerialChain, T, seed, *, tol: float = 1e-10, max_iter: int = 200,
           damping: float = 1e-3, max_damping: float = 0.1, singular_value: float = 0.05,
           max_step: float = 0.5, stall_iter: int = 25) -> IkResult:
    """Numeric IK for any DH chain by damped least squares from ``seed`` (n,).

    Each step solves ``min |J dq - e|^2 + lambda^2 |dq|^2`` (via the SVD of
    the geometric Jacobian) for the pose error ``e = [p_t - p; rotvec(R_t R^T)]``
    in the base frame, limits the step to ``max_step`` (rad or m, 2-norm)
    and clamps into the joint limits. ``lambda^2 = damping^2`` away from
    singularities; as the smallest singular value drops below
    ``singular_value`` it grows smoothly by up to ``max_damping^2``, scaled by
    the error norm (capped at 1) so that the last steps onto a solution stay
    Gauss-Newton. It stops when the error has not dropped by 0.1 % for
    ``stall_iter`` iterations (a local minimum, often at a joint limit).
    Success only when both the position (m) and rotation (rad) errors are at
    most ``tol``.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q = np.array([0.1, -0.5, 0.3, 0.2, 0.7, -0.4])
    >>> result = ik_dls(puma, puma.fk(q), q + 0.1)
    >>> result.success, bool(np.allclose(result.q, q))
    (True, True)
    """
    tol = _tol(tol)
    t = _pose12(T)
    q = chain.clamp_to_limits(chain.check_q(seed, 'seed'))
    for name, value in (('max_iter', max_iter), ('stall_iter', stall_iter)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f'{name} must be an integer >= 1, got {value!r}')
    for name, value in (('damping', damping), ('max_damping', max_damping),
                        ('singular_value', singular_value), ('max_step', max_step)):
        if as_finite_scalar(value, name) < 0.0 or (name in ('singular_value', 'max_step')
                                                   and value == 0.0):
            raise ValueError(f'{name} must be > 0, got {value}')
    Tt = np.array(t + [0.0, 0.0, 0.0, 1.0]).reshape(4, 4)
    R_t, p_t = Tt[:3, :3], Tt[:3, 3]
    lower, upper = chain.lower, chain.upper
    jacobian = _jacobian_kernel(chain)
    pos = rot = best = math.inf
    best_it = 0
    for it in range(max_iter + 1):
        F = chain.fk_fast(q)
        e = np.concatenate([p_t - F[:3, 3], rot_to_rotvec(R_t @ F[:3, :3].T)])
        pos, rot = math.hypot(*e[:3]), math.hypot(*e[3:])
        if pos <= tol and rot <= tol:
            return IkResult(True, q, 'ok', None, pos, rot, it)
        if it == max_iter:
            break
        err = pos + rot
        if err < best * (1.0 - 1e-3):
            best, best_it = err, it
        elif it - best_it >= stall_iter:
            return IkResult(False, q, f'not converged: stalled after {it} iterations at position '
                            f'error {pos:.3g} m, rotation error {rot:.3g} rad', None, pos, rot, it)
        U, s, Vt = np.linalg.svd(jacobian(q.tolist()), full_matrices=False)
        lam2 = damping * damping
        if s[-1] < singular_value:
            lam2 += max_damping ** 2 * (1.0 - (s[-1] / singular_value) ** 2) * min(err, 1.0)
        dq = Vt.T @ (s / (s * s + lam2) * (U.T @ e))
        norm = math.sqrt(float(dq @ dq))
        if norm > max_step:
            dq *= max_step / norm
        q = np.clip(q + dq, lower, upper)
    return IkResult(False, q, f'not converged after {max_iter} iterations: position error '
                    f'{pos:.3g} m, rotation error {rot:.3g} rad', None, pos, rot, max_iter)
