"""Inverse kinematics in closed form, by kinematic decoupling.

Kinematic decoupling (course notes, "Inverse kinematics") for a PUMA-type arm
with a spherical wrist (``SerialChain.decoupling_issue()`` is None):

1. wrist centre ``o_c = o - R w`` (``w`` = wrist centre to tool origin in the
   flange frame: ``o_c = o - d6 R z`` for the PUMA);
2. inverse position: theta1 from the shoulder offset ``d2 + d3``, theta3 from
   the law of cosines, theta2 from the planar arm;
3. inverse orientation: ``R_6^3 = (R_3^0)^T R`` and the wrist angles as the
   Euler-like decomposition that the DH alphas of joints 4-6 give (ZYZ up to
   signs for the PUMA).

Up to 8 solutions, labelled by branch ``(shoulder, elbow, wrist)``:

- shoulder ``'right'`` / ``'left'``: the wrist centre is in front of (x >= 0) or
  behind the shoulder in frame 1 (q = 0 of the PUMA is ``'right'``);
- elbow ``'up'`` / ``'down'``: the elbow (origin of frame 2) is above or below
  the line from the shoulder to the wrist centre, "above" meaning along +z0;
- wrist ``'noflip'`` / ``'flip'``: ``sin(theta5) >= 0`` or ``< 0``.

Every solution this module returns as a success has been checked by forward
kinematics to reproduce the target (position and rotation errors within
``tol``); anything else is reported, never returned as a silent wrong answer.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product

import numpy as np

from robo_teleop.core.kinematics import codegen as cg
from robo_teleop.core.kinematics.serial_chain import (
    _BATCH_CHUNK,
    SerialChain,
)
from robo_teleop.core.math.transforms import check_transform
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar

__all__ = [
    'BRANCHES',
    'IkResult',
    'IkSolution',
    'ik_batch',
    'ik_closest',
    'ik_decoupled',
]

SHOULDER = ('right', 'left')
ELBOW = ('up', 'down')
WRIST = ('noflip', 'flip')
#: All 8 branches (shoulder, elbow, wrist), in the order ``ik_decoupled`` returns them.
BRANCHES: tuple[tuple[str, str, str], ...] = tuple(product(SHOULDER, ELBOW, WRIST))
_SIGN = {'right': 1.0, 'left': -1.0, 'up': 1.0, 'down': -1.0, 'noflip': 1.0, 'flip': -1.0}

#: Default check that a solution reproduces the target: position error (m)
#: and rotation angle error (rad) both at most this.
VERIFY_TOL = 1e-9
#: ``|sin(theta5)|`` below this is the wrist singularity: only theta4 + theta6
#: (or theta4 - theta6) is defined, and theta4 keeps its reference value.
WRIST_SINGULAR_TOL = 1e-12
#: ``|sin(q5)|`` of the seed below this (about 17 deg): ``ik_closest`` takes the
#: nearer of the two wrist solutions rather than the seed's wrist label, so a
#: path through q5 = 0 continues smoothly instead of flipping q4 and q6 by pi.
WRIST_CROSSING_SIN = 0.3
#: Wrist centre this close (m) to the axis z0, with no shoulder offset: theta1 is free.
SHOULDER_SINGULAR_TOL = 1e-12
#: Rounding allowance in the reach tests (cosine of the elbow angle, squared
#: distances relative to their size) before a target counts as unreachable.
REACH_TOL = 1e-10
#: Joint values this far (rad) outside a limit, from rounding, are clamped onto it.
LIMIT_TOL = 1e-10

_TWO_PI = 2.0 * math.pi


@dataclass(slots=True)
class IkSolution:
    """One closed-form solution: joint values ``q`` (6,), its branch label and limit check."""

    q: np.ndarray
    branch: tuple[str, str, str]
    within_limits: bool


@dataclass(slots=True)
class IkResult:
    """Outcome of an IK request (not frozen only because that halves its creation cost).

    ``success`` is True only when ``q`` reproduces the target within the
    tolerance (checked by forward kinematics), within joint limits. Otherwise
    ``reason`` says why (``'unreachable: ...'``, ``'joint limits: ...'``,
    ``'not converged: ...'``) and ``q`` is the best attempt or None.
    """

    success: bool
    q: np.ndarray | None
    reason: str
    branch: tuple[str, str, str] | None = None
    position_error: float = math.nan
    rotation_error: float = math.nan
    iterations: int = 0


# --- target validation ----------------------------------------------------------

def _pose12(T, name: str = 'T', *, quick: bool = False) -> list[float]:
    """The 12 upper entries of a homogeneous ``T`` (4, 4), row by row, validated.

    A rotation block off SO(3) by less than the validation tolerance is
    projected back onto it, so the solution can reproduce it exactly.
    ``quick`` skips the rotation check on the fast path: for callers whose
    success needs FK to reproduce T (which a non-rotation cannot pass) and who
    call again without ``quick`` before reporting a failure.
    """
    if type(T) is np.ndarray and T.shape == (4, 4) and T.dtype == np.float64:
        (a, b, c, x), (d, e, f, y), (g, h, i, z), last = T.tolist()
        if last == [0.0, 0.0, 0.0, 1.0] and math.isfinite(a + b + c + d + e + f + g + h + i
                                                          + x + y + z):
            if quick:
                return [a, b, c, x, d, e, f, y, g, h, i, z]
            # Columns 0, 1 orthonormal and column 2 their cross product: R in SO(3).
            err = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
                      abs(a * b + d * e + g * h), abs(d * h - g * e - c),
                      abs(g * b - a * h - f), abs(a * e - d * b - i))
            if err <= 1e-14:
                return [a, b, c, x, d, e, f, y, g, h, i, z]
    M = check_transform(T, name)
    R = M[:3, :3]
    for _ in range(2):  # Newton steps of the polar decomposition: error squares each time
        R = 0.5 * R @ (3.0 * np.eye(3) - R.T @ R)
    return np.column_stack([R, M[:3, 3]]).ravel().tolist()


def _compose12(A: Sequence[float], B: Sequence[float]) -> list[float]:
    """Product of two rigid transforms given as 12 entries each."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = B
    return [a0 * b0 + a1 * b4 + a2 * b8, a0 * b1 + a1 * b5 + a2 * b9,
            a0 * b2 + a1 * b6 + a2 * b10, a0 * b3 + a1 * b7 + a2 * b11 + a3,
            a4 * b0 + a5 * b4 + a6 * b8, a4 * b1 + a5 * b5 + a6 * b9,
            a4 * b2 + a5 * b6 + a6 * b10, a4 * b3 + a5 * b7 + a6 * b11 + a7,
            a8 * b0 + a9 * b4 + a10 * b8, a8 * b1 + a9 * b5 + a10 * b9,
            a8 * b2 + a9 * b6 + a10 * b10, a8 * b3 + a9 * b7 + a10 * b11 + a11]


def _inverse12(T: np.ndarray) -> list[float]:
    R, p = T[:3, :3], T[:3, 3]
    return np.column_stack([R.T, -R.T @ p]).ravel().tolist()


def _pose_errors(t: Sequence[float], f: Sequence[float]) -> tuple[float, float]:
    """Position error (m) and rotation angle error (rad, first order) of pose f against t."""
    pos = math.sqrt((t[3] - f[3]) ** 2 + (t[7] - f[7]) ** 2 + (t[11] - f[11]) ** 2)
    # For a small rotation error theta, |R_t - R_f|_F = sqrt(2) theta.
    rot = math.sqrt(0.5 * ((t[0] - f[0]) ** 2 + (t[1] - f[1]) ** 2 + (t[2] - f[2]) ** 2
                           + (t[4] - f[4]) ** 2 + (t[5] - f[5]) ** 2 + (t[6] - f[6]) ** 2
                           + (t[8] - f[8]) ** 2 + (t[9] - f[9]) ** 2 + (t[10] - f[10]) ** 2))
    return pos, rot


# --- the closed-form solver ---------------------------------------------------------

class _Decoupled:
    """Closed-form IK of one decouplable chain: constants folded in once."""

    def __init__(self, chain: SerialChain) -> None:
        issue = chain.decoupling_issue()
        if issue is not None:
            raise ValueError(f'closed-form IK: chain {chain.name!r} is not decouplable '
                             f'({issue}); use ik_dls')
        self.chain = chain
        self.fk12 = chain._kernels['pose_tuple']
        self.offset = chain.theta_offset.tolist()
        self.lower = chain.lower.tolist()
        self.upper = chain.upper.tolist()
        eye = np.eye(4)
        self.plain = bool(np.array_equal(chain.base, eye) and np.array_equal(chain.tool, eye))
        self.base_inv = _inverse12(chain.base)
        self.tool_inv = _inverse12(chain.tool)
        self.solve = self._make_solve()
        self.joints = self._make_joints()

    def _make_solve(self):
        """Write the branch solver out for this chain's constants and compile it."""
        ch = self.chain
        a1, d1 = float(ch.a[0]), float(ch.d[0])
        sa1 = cg.snap(math.sin(ch.alpha[0]))
        D = float(ch.d[1] + ch.d[2])  # shoulder offset along z1 = z2
        a2 = float(ch.a[1])
        a3, d4 = float(ch.a[2]), float(ch.d[3])
        sa3 = cg.snap(math.sin(ch.alpha[2]))
        L3 = math.hypot(a3, d4)  # forearm: elbow axis to wrist centre, seen along z2
        beta = math.atan2(sa3 * d4, a3)  # theta3 at which the forearm lies along x2
        # Elbow 'up' (n_el = +1) puts sin(theta3 - beta) on this side, times n_sh.
        up_sign = -sa1 * math.copysign(1.0, a2)
        s4, s5 = cg.snap(math.sin(ch.alpha[3])), cg.snap(math.sin(ch.alpha[4]))
        ca6, sa6 = cg.snap(math.cos(ch.alpha[5])), cg.snap(math.sin(ch.alpha[5]))
        # Wrist centre to flange-frame origin, in flange (DH frame 6) axes.
        w = (float(ch.a[5]), float(ch.d[5]) * sa6, float(ch.d[5]) * ca6)
        self.a2, self.L3, self.beta = a2, L3, beta
        self.a1, self.sa1, self.up_sign = a1, sa1, up_sign

        lines: list[str] = []

        def let(name: str, poly) -> dict:
            """Assign a polynomial to ``name`` (aliases and constants need no line)."""
            if len(poly) == 1:
                (m, c), = poly.items()
                if len(m) == 1 and c in (1.0, -1.0):
                    return poly
            lines.append(f'{name} = {cg.code(poly)}')
            return cg.var(name)

        def signed(k: float, expr: str) -> str:
            return expr if k == 1.0 else f'-({expr})' if k == -1.0 else f'{k!r} * ({expr})'

        r = [[cg.var(f'r{i}{j}') for j in range(3)] for i in range(3)]
        p = [cg.var(n) for n in ('px', 'py', 'pz')]
        # 1. Wrist centre o_c = o - R w.
        xc, yc, zc = (let(n, cg.add(p[i], *(cg.scale(r[i][j], -w[j]) for j in range(3))))
                      for i, n in enumerate(('xc', 'yc', 'zc')))
        lines += [f'rho2 = {cg.code(cg.mul(xc, xc))} + {cg.code(cg.mul(yc, yc))}',
                  f'rr2 = rho2 - {D * D!r}',
                  'if rr2 < 0.0:',
                  f'    if rr2 < -REACH_TOL * (rho2 + {D * D!r}):',
                  '        return _inside(rho2)',
                  '    rr2 = 0.0']
        # 2. Inverse position: theta1 from the shoulder offset D = d2 + d3 ...
        th1 = f'atan2({cg.code(yc)}, {cg.code(xc)}) + atan2({sa1 * D!r}, n_sh * sqrt(rr2))'
        if D * D < SHOULDER_SINGULAR_TOL ** 2:
            lines += [f'if rho2 < {SHOULDER_SINGULAR_TOL ** 2!r}:',
                      '    th1 = th1_ref  # wrist centre on z0: any theta1 will do',
                      f'else:\n    th1 = {th1}']
        else:
            lines.append(f'th1 = {th1}')
        lines += ['c1 = cos(th1)', 's1 = sin(th1)']
        c1, s1 = cg.var('c1'), cg.var('s1')
        # ... the planar arm in frame 1, theta3 by the law of cosines, then theta2.
        x1 = let('x1', cg.add(cg.mul(c1, xc), cg.mul(s1, yc), cg.const(-a1)))
        y1 = let('y1', cg.add(cg.scale(zc, sa1), cg.const(-sa1 * d1)))
        lines += [f'K = ({cg.code(cg.mul(x1, x1))} + {cg.code(cg.mul(y1, y1))} '
                  f'- {a2 * a2 + L3 * L3!r})'
                  f' * {1.0 / (2.0 * a2 * L3)!r}',
                  'if K > 1.0 or K < -1.0:',
                  f'    if abs(K) > {1.0 + REACH_TOL!r}:',
                  f'        return _far({cg.code(x1)}, {cg.code(y1)})',
                  '    K = 1.0 if K > 0.0 else -1.0',
                  f'sig = {signed(up_sign, "n_el * n_sh * sqrt(1.0 - K * K)")}',
                  f'th3 = {beta!r} + atan2(sig, K)',
                  f'th2 = atan2({cg.code(y1)}, {cg.code(x1)}) '
                  f'- atan2({L3!r} * sig, {a2!r} + {L3!r} * K)',
                  'th23 = th2 + th3',
                  'c23 = cos(th23)',
                  's23 = sin(th23)']
        c23, s23 = cg.var('c23'), cg.var('s23')
        # 3. Inverse orientation. Columns of R_3^0 = Rz(th1) Rx(alpha1) Rz(th2 + th3) Rx(alpha3):
        u0 = [let('u00', cg.mul(c1, c23)), let('u01', cg.mul(s1, c23)),
              let('u02', cg.scale(s23, sa1))]
        u1 = [let('u10', cg.scale(s1, sa1 * sa3)), let('u11', cg.scale(c1, -sa1 * sa3))]
        u2 = [let('u20', cg.scale(cg.mul(c1, s23), sa3)),
              let('u21', cg.scale(cg.mul(s1, s23), sa3)),
              let('u22', cg.scale(c23, -sa1 * sa3))]
        # column 2 of the flange rotation with Rx(alpha6) taken off:
        v2 = [let(f'v2{i}', cg.add(cg.scale(r[i][1], sa6), cg.scale(r[i][2], ca6)))
              for i in range(3)]
        col0 = [r[i][0] for i in range(3)]
        # entries of M = (R_3^0)^T R_6^0 Rx(alpha6)^T that the wrist angles need:
        for name, u, v in (('m00', u0, col0), ('m10', u1, col0), ('m20', u2, col0),
                           ('m02', u0, v2), ('m12', u1, v2), ('m22', u2, v2)):
            lines.append(f'{name} = {cg.code(cg.add(*(cg.mul(a, b) for a, b in zip(u, v))))}')
        lines += ['h = sqrt(m02 * m02 + m12 * m12)  # |sin(theta5)|',
                  f'c5 = {signed(-s4 * s5, "m22")}',
                  'sth5 = n_wr * h',
                  'th5 = atan2(sth5, c5)',
                  'cth5 = c5',
                  f'if h > {WRIST_SINGULAR_TOL!r}:',
                  f'    y4 = {signed(s5, "n_wr * m12")}',
                  f'    x4 = {signed(s5, "n_wr * m02")}',
                  '    th4 = atan2(y4, x4)',
                  '    c4 = x4 / h',
                  '    s4 = y4 / h',
                  'else:  # wrist singularity: theta4 keeps its reference',
                  '    th4 = th4_ref',
                  '    c4 = cos(th4)',
                  '    s4 = sin(th4)',
                  '    cth5 = 1.0 if c5 > 0.0 else -1.0',
                  # theta6 from the residual Rz(th6) = (Rz(th4) X4 Rz(th5) X5)^T M: well
                  # conditioned where theta4 alone is not (near the wrist singularity).
                  f'cos6 = cth5 * (c4 * m00 + s4 * m10) + {signed(s4, "sth5 * m20")}',
                  f'sin6 = {signed(-s4 * s5, "c4 * m10 - s4 * m00")}',
                  'return th1, th2, th3, th4, th5, atan2(sin6, cos6)']
        source = ('def solve(r, n_sh, n_el, n_wr, th1_ref, th4_ref):\n'
                  '    r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = r\n'
                  + ''.join(f'    {line}\n' for line in '\n'.join(lines).split('\n')))

        def inside(rho2: float) -> str:
            return (f'unreachable: wrist centre {math.sqrt(rho2):.6g} m from axis z0, '
                    f'inside the shoulder offset |d2 + d3| = {abs(D):.6g} m')

        def far(x1: float, y1: float) -> str:
            return (f'unreachable: wrist centre {math.hypot(x1, y1):.6g} m from the shoulder, '
                    f'arm reaches {abs(abs(a2) - L3):.6g} to {abs(a2) + L3:.6g} m')

        self.source = source
        return cg.compile_source(source, 'solve', {
            'atan2': math.atan2, 'sqrt': math.sqrt, 'cos': math.cos, 'sin': math.sin,
            'REACH_TOL': REACH_TOL, '_inside': inside, '_far': far})

    def flange(self, t: list[float]) -> list[float]:
        """Flange (DH frame 6) pose in DH frame 0 for a tool pose in the base frame."""
        if self.plain:
            return t
        return _compose12(_compose12(self.base_inv, t), self.tool_inv)

    def _make_joints(self):
        """Write ``joints(th, ref)`` out with this chain's offsets and limits.

        ``joints`` turns DH angles th into joint values, each the 2 pi
        representative nearest ``ref`` within its limits, or None if some
        joint has none.
        """
        body = ['    th0, th1, th2, th3, th4, th5 = th',
                '    ref0, ref1, ref2, ref3, ref4, ref5 = ref']
        for i in range(6):
            lo, hi, off = self.lower[i], self.upper[i], self.offset[i]
            body += [f'    x{i} = th{i} - {off!r}' if off else f'    x{i} = th{i}',
                     f'    r = ref{i}',
                     f'    if r < {lo!r}:', f'        r = {lo!r}',
                     f'    elif r > {hi!r}:', f'        r = {hi!r}',
                     f'    gap = r - x{i}',
                     f'    if gap > {math.pi!r} or gap < {-math.pi!r}:',
                     f'        x{i} += {_TWO_PI!r} * round(gap * {1.0 / _TWO_PI!r})',
                     f'    if x{i} < {lo!r} or x{i} > {hi!r}:',
                     f'        x{i} = _into_limits(x{i}, {lo!r}, {hi!r})',
                     f'        if x{i} is None:', '            return None']
        body.append('    return [x0, x1, x2, x3, x4, x5]')
        source = 'def joints(th, ref):\n' + '\n'.join(body) + '\n'
        return cg.compile_source(source, 'joints', {'_into_limits': _into_limits})

    def closest(self, t: list[float], s: list[float], tol: float) -> IkResult:
        """``ik_closest`` on validated input: tool pose t (12), seed s (6)."""
        r = t if self.plain else self.flange(t)
        off = self.offset
        # The seed's branch: x1 + a1 = n_sh r is the wrist centre's frame-1 x
        # from the z0 side; the elbow side and sin(theta5) give the others.
        th2, elbow = s[1] + off[1], s[2] + off[2] - self.beta
        n_sh = 1.0 if (self.a2 * math.cos(th2) + self.L3 * math.cos(th2 + elbow)
                       + self.a1 >= 0.0) else -1.0
        n_el = 1.0 if self.up_sign * math.sin(elbow) * n_sh >= 0.0 else -1.0
        n_wr = 1.0 if math.sin(s[4] + off[4]) >= 0.0 else -1.0
        th1_ref, th4_ref = s[0] + off[0], s[3] + off[3]
        th = self.solve(r, n_sh, n_el, n_wr, th1_ref, th4_ref)
        q = None if type(th) is str else self.joints(th, s)
        branch = (n_sh, n_el, n_wr)
        if q is not None and abs(math.sin(s[4] + off[4])) < WRIST_CROSSING_SIN:
            # Near q5 = 0 the wrist label changes as q5 changes sign along a smooth
            # path; keeping it would swing q4 and q6 by pi (the wrist flip). Take
            # whichever wrist solution is nearer the seed instead.
            th_o = self.solve(r, n_sh, n_el, -n_wr, th1_ref, th4_ref)
            q_o = None if type(th_o) is str else self.joints(th_o, s)
            if q_o is not None and (sum((a - b) ** 2 for a, b in zip(q_o, s))
                                    < sum((a - b) ** 2 for a, b in zip(q, s))):
                q, branch = q_o, (n_sh, n_el, -n_wr)
        if q is None:
            # The seed's branch is out: the closest solution of the others.
            reason = th if type(th) is str else ''
            best = math.inf
            for signs in _BRANCH_SIGNS:
                if signs == branch:
                    continue
                th_b = self.solve(r, *signs, th1_ref, th4_ref)
                if type(th_b) is str:
                    reason = reason or th_b
                    continue
                q_b = self.joints(th_b, s)
                if q_b is None:
                    continue
                dist = sum((a - b) ** 2 for a, b in zip(q_b, s))
                if dist < best:
                    best, q, branch = dist, q_b, signs
            if q is None:
                if not reason:
                    reason = 'joint limits: every solution has a joint outside its limits'
                return IkResult(False, None, reason)
        # Independent check by forward kinematics (see _pose_errors).
        f = self.fk12(q)
        pos = math.sqrt((t[3] - f[3]) ** 2 + (t[7] - f[7]) ** 2 + (t[11] - f[11]) ** 2)
        rot = math.sqrt(0.5 * ((t[0] - f[0]) ** 2 + (t[1] - f[1]) ** 2 + (t[2] - f[2]) ** 2
                               + (t[4] - f[4]) ** 2 + (t[5] - f[5]) ** 2 + (t[6] - f[6]) ** 2
                               + (t[8] - f[8]) ** 2 + (t[9] - f[9]) ** 2 + (t[10] - f[10]) ** 2))
        label = _BRANCH_LABEL[branch]
        if pos > tol or rot > tol:
            return IkResult(False, np.array(q), f'verification failed: position error {pos:.3g} '
                            f'm, rotation error {rot:.3g} rad', label, pos, rot)
        return IkResult(True, np.array(q), 'ok', label, pos, rot)


def _into_limits(x: float, lo: float, hi: float) -> float | None:
    """A joint value just outside [lo, hi]: onto the limit if it is rounding, else the
    next 2 pi representative inwards if that one is inside, else None."""
    if lo - LIMIT_TOL <= x <= hi + LIMIT_TOL:
        return lo if x < lo else hi
    x = x + _TWO_PI if x < lo else x - _TWO_PI
    if x < lo - LIMIT_TOL or x > hi + LIMIT_TOL:
        return None
    return lo if x < lo else hi if x > hi else x


_BRANCH_SIGNS = tuple(tuple(_SIGN[x] for x in b) for b in BRANCHES)
_BRANCH_LABEL = dict(zip(_BRANCH_SIGNS, BRANCHES))


def _solver(chain: SerialChain) -> _Decoupled:
    solver = chain._kernels.get('ik')
    if solver is None:
        solver = chain._kernels['ik'] = _Decoupled(chain)
    return solver


def _tol(tol: float) -> float:
    tol = as_finite_scalar(tol, 'tol')
    if tol <= 0.0:
        raise ValueError(f'tol must be > 0, got {tol}')
    return tol


# --- public closed form ------------------------------------------------------------

def ik_decoupled(chain: SerialChain, T, *, tol: float = VERIFY_TOL) -> list[IkSolution]:
    """All closed-form solutions (up to 8) for the tool pose ``T`` (4, 4) in the base frame.

    Each joint angle is the 2 pi representative nearest 0 within its limits;
    ``within_limits`` is False when a joint has none (its principal value is
    kept). At the wrist singularity theta4 = 0 and theta6 takes the rest.
    Every returned solution reproduces ``T`` within ``tol`` (m, rad); an
    unreachable ``T`` gives an empty list.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> sols = ik_decoupled(puma, puma.fk([0.1, -0.5, 0.3, 0.2, 0.7, -0.4]))
    >>> len(sols), sols[0].branch
    (8, ('right', 'up', 'noflip'))
    """
    solver = _solver(chain)
    tol = _tol(tol)
    t = _pose12(T)
    r = solver.flange(t)
    zeros = [0.0] * 6
    out = []
    for signs, label in zip(_BRANCH_SIGNS, BRANCHES):
        th = solver.solve(r, *signs, solver.offset[0], solver.offset[3])
        if type(th) is str:
            continue
        q = solver.joints(th, zeros)
        within = q is not None
        if q is None:
            q = [math.remainder(x - o, _TWO_PI) for x, o in zip(th, solver.offset)]
        pos, rot = _pose_errors(t, solver.fk12(q))
        if pos <= tol and rot <= tol:
            out.append(IkSolution(np.array(q), label, within))
    return out


def ik_closest(chain: SerialChain, T, seed, *, tol: float = VERIFY_TOL) -> IkResult:
    """The closed-form solution for tool pose ``T`` (4, 4) nearest the joint values ``seed`` (6,).

    Stays on the seed's branch (its labels are read off the seed's joint
    values) and only when that branch has no solution within the joint limits
    takes the nearest solution of the others. Each joint angle is the 2 pi
    representative nearest the seed within its limits (q4 and q6 of the PUMA
    have more than one). At the wrist singularity q4 keeps the seed's value
    and q6 takes the rest. Success means checked by FK to within ``tol``
    (m and rad); unreachable targets give ``success=False`` and a reason.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q = np.array([0.1, -0.5, 0.3, 0.2, 0.7, -0.4])
    >>> result = ik_closest(puma, puma.fk(q), q + 0.05)
    >>> result.success, bool(np.allclose(result.q, q)), result.branch
    (True, True, ('right', 'down', 'noflip'))
    >>> far = np.eye(4); far[0, 3] = 2.0
    >>> ik_closest(puma, far, q).reason[:11]
    'unreachable'
    """
    solver = _solver(chain)
    if tol != VERIFY_TOL:
        tol = _tol(tol)
    seed = chain.check_q(seed, 'seed')
    t = _pose12(T, quick=True)
    result = solver.closest(t, seed, tol)
    if not result.success:
        # Only now check T's rotation block: ValueError if it is none, and a
        # retry if it was a near-rotation that _pose12 projects onto SO(3).
        checked = _pose12(T)
        if checked != t:
            result = solver.closest(checked, seed, tol)
    return result


# --- batch closed form ---------------------------------------------------------------

def _check_chunk(F: np.ndarray, start: int) -> None:
    """Rows of F (16, m) (row-major 4x4 entries, already finite) must be homogeneous."""
    last = np.maximum.reduce([np.abs(F[12]), np.abs(F[13]), np.abs(F[14]), np.abs(F[15] - 1.0)])
    bad = np.flatnonzero(last > 1e-6)
    if bad.size:
        raise ValueError(f'Ts[{start + bad[0]}] is not homogeneous: last row must be '
                         f'[0, 0, 0, 1], got {F[12:, bad[0]].tolist()}')
    a, b, c, _, d, e, f, _, g, h, i = F[:11]
    # Columns 0, 1 orthonormal and column 2 their cross product: R in SO(3).
    err = np.maximum.reduce([
        np.abs(a * a + d * d + g * g - 1.0), np.abs(b * b + e * e + h * h - 1.0),
        np.abs(a * b + d * e + g * h), np.abs(d * h - g * e - c),
        np.abs(g * b - a * h - f), np.abs(a * e - d * b - i)])
    bad = np.flatnonzero(err > 1e-6)
    if bad.size:
        raise ValueError(f'Ts[{start + bad[0]}][:3, :3] is not a rotation: |R^T R - I| or '
                         f'|det R - 1| = {err[bad[0]]:.3g} (tol 1e-06)')


def _batch_nearest(x, ref, lo: float, hi: float, ok: np.ndarray) -> np.ndarray:
    """Per entry, the 2 pi representative of x nearest ref within [lo, hi]; clears ok if none."""
    x = x + _TWO_PI * np.round((np.clip(ref, lo, hi) - x) * (1.0 / _TWO_PI))
    out = (x < lo) | (x > hi)
    if out.any():
        rows = np.flatnonzero(out)
        y = x[rows]
        # Rounding at a limit goes onto it; otherwise the next representative inwards.
        y = np.where(y < lo - LIMIT_TOL, y + _TWO_PI, np.where(y > hi + LIMIT_TOL, y - _TWO_PI, y))
        ok[rows] &= (y >= lo - LIMIT_TOL) & (y <= hi + LIMIT_TOL)
        x[rows] = np.clip(y, lo, hi)
    return x


class _BatchSolver:
    """``_Decoupled.solve`` + ``joints`` on numpy columns (one chunk of rows at a time)."""

    def __init__(self, solver: _Decoupled) -> None:
        ch = solver.chain
        self.solver = solver
        self.offset = ch.theta_offset.tolist()
        self.lower, self.upper = ch.lower.tolist(), ch.upper.tolist()

    def __call__(self, F, n_sh, n_el, n_wr, ref):
        """F (16, m): flange poses, row-major entries as columns; ref (6, m) joint values.

        Returns the joint values (6, m) and ok (m,): reachable and within limits.
        """
        s = self.solver
        ch = s.chain
        a1, d1, sa1 = float(ch.a[0]), float(ch.d[0]), s.sa1
        D = float(ch.d[1] + ch.d[2])
        a2, L3, beta = s.a2, s.L3, s.beta
        sa3 = cg.snap(math.sin(ch.alpha[2]))
        s4, s5 = cg.snap(math.sin(ch.alpha[3])), cg.snap(math.sin(ch.alpha[4]))
        ca6, sa6 = cg.snap(math.cos(ch.alpha[5])), cg.snap(math.sin(ch.alpha[5]))
        wx, wy, wz = float(ch.a[5]), float(ch.d[5]) * sa6, float(ch.d[5]) * ca6
        off = self.offset
        r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz = F[:12]
        xc = px - (r00 * wx + r01 * wy + r02 * wz) if wx or wy else px - r02 * wz
        yc = py - (r10 * wx + r11 * wy + r12 * wz) if wx or wy else py - r12 * wz
        zc = pz - (r20 * wx + r21 * wy + r22 * wz) if wx or wy else pz - r22 * wz
        rho2 = xc * xc + yc * yc
        rr2 = rho2 - D * D
        ok = rr2 >= -REACH_TOL * (rho2 + D * D)
        th1 = np.arctan2(yc, xc) + np.arctan2(sa1 * D, n_sh * np.sqrt(np.maximum(rr2, 0.0)))
        if D * D < SHOULDER_SINGULAR_TOL ** 2:
            th1 = np.where(rho2 < SHOULDER_SINGULAR_TOL ** 2, ref[0] + off[0], th1)
        c1, s1 = np.cos(th1), np.sin(th1)
        x1 = c1 * xc + s1 * yc
        if a1:
            x1 -= a1
        y1 = (zc - d1) if sa1 > 0 else (d1 - zc)
        K = (x1 * x1 + y1 * y1 - (a2 * a2 + L3 * L3)) * (1.0 / (2.0 * a2 * L3))
        ok &= np.abs(K) <= 1.0 + REACH_TOL
        K = np.clip(K, -1.0, 1.0)
        sig = (s.up_sign * n_el * n_sh) * np.sqrt(1.0 - K * K)
        th3 = beta + np.arctan2(sig, K)
        th2 = np.arctan2(y1, x1) - np.arctan2(L3 * sig, a2 + L3 * K)
        th23 = th2 + th3
        c23, s23 = np.cos(th23), np.sin(th23)
        k13 = sa1 * sa3
        u00, u01, u02 = c1 * c23, s1 * c23, sa1 * s23
        u20, u21, u22 = (c1 * sa3) * s23, (s1 * sa3) * s23, (-sa1 * sa3) * c23
        if sa6 == 0.0:
            v20, v21, v22 = (r02, r12, r22) if ca6 > 0.0 else (-r02, -r12, -r22)
        else:
            v20, v21, v22 = sa6 * r01 + ca6 * r02, sa6 * r11 + ca6 * r12, sa6 * r21 + ca6 * r22
        m00 = u00 * r00 + u01 * r10 + u02 * r20
        m10 = k13 * (s1 * r00 - c1 * r10)
        m20 = u20 * r00 + u21 * r10 + u22 * r20
        m02 = u00 * v20 + u01 * v21 + u02 * v22
        m12 = k13 * (s1 * v20 - c1 * v21)
        m22 = u20 * v20 + u21 * v21 + u22 * v22
        h = np.sqrt(m02 * m02 + m12 * m12)  # |sin(theta5)|
        c5 = (-s4 * s5) * m22
        sth5 = n_wr * h
        th5 = np.arctan2(sth5, c5)
        y4, x4 = (n_wr * s5) * m12, (n_wr * s5) * m02
        th4 = np.arctan2(y4, x4)
        singular = h <= WRIST_SINGULAR_TOL
        if singular.any():
            th4 = np.where(singular, ref[3] + off[3], th4)
            c4, sn4 = np.cos(th4), np.sin(th4)
            c5 = np.where(singular, np.where(c5 > 0.0, 1.0, -1.0), c5)
        else:
            inv_h = 1.0 / h
            c4, sn4 = x4 * inv_h, y4 * inv_h
        cos6 = c5 * (c4 * m00 + sn4 * m10) + s4 * sth5 * m20
        sin6 = (-s4 * s5) * (c4 * m10 - sn4 * m00)
        th6 = np.arctan2(sin6, cos6)
        Q = np.empty((6, F.shape[1]))
        for i, th in enumerate((th1, th2, th3, th4, th5, th6)):
            if off[i]:
                th = th - off[i]
            Q[i] = _batch_nearest(th, ref[i], self.lower[i], self.upper[i], ok)
        return Q, ok


def _batch_branch_signs(solver: _Decoupled, S: np.ndarray):
    """Branch signs (n_sh, n_el, n_wr), each (m,), of joint values S (6, m)."""
    off = solver.offset
    th2, th3 = S[1] + off[1], S[2] + off[2]
    x1 = solver.a2 * np.cos(th2) + solver.L3 * np.cos(th2 + th3 - solver.beta) + solver.a1
    n_sh = np.where(x1 >= 0.0, 1.0, -1.0)
    n_el = np.where(solver.up_sign * np.sin(th3 - solver.beta) * n_sh >= 0.0, 1.0, -1.0)
    n_wr = np.where(np.sin(S[4] + off[4]) >= 0.0, 1.0, -1.0)
    return n_sh, n_el, n_wr


def _nearer_wrist(batch, fk_rows, F, T_rows, ref, signs, Qc, okc, solver, tol2) -> None:
    """As in ``ik_closest``: near q5 = 0 take the nearer wrist solution (in place)."""
    near = np.flatnonzero(okc & (np.abs(np.sin(ref[4] + solver.offset[4])) < WRIST_CROSSING_SIN))
    if not len(near):
        return
    n_sh, n_el, n_wr = (x[near] for x in signs)
    r = np.ascontiguousarray(ref[:, near])
    Qo, oko = batch(np.ascontiguousarray(F[:, near]), n_sh, n_el, -n_wr, r)
    _verify(fk_rows, Qo, oko, np.ascontiguousarray(T_rows[:, near]), tol2)
    better = oko & (((Qo - r) ** 2).sum(axis=0) < ((Qc[:, near] - r) ** 2).sum(axis=0))
    Qc[:, near[better]] = Qo[:, better]


def ik_batch(chain: SerialChain, Ts, seeds=None, *, branch: Sequence[str] | None = None,
             tol: float = VERIFY_TOL) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised closed-form IK for tool poses ``Ts`` (N, 4, 4): ``(Q (N, 6), ok (N,))``.

    Give either ``seeds`` (N, 6), and each row behaves like ``ik_closest``
    (seed's branch first, the nearest other branch if that one violates the
    limits), or one ``branch`` label such as ``('right', 'up', 'noflip')`` for
    all rows (representatives nearest 0). ``ok`` is True only where the row
    is reachable, within limits and reproduces its target within ``tol``
    (checked by batch FK); other rows of ``Q`` are NaN.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> Q0 = np.array([[0.1, -0.5, 0.3, 0.2, 0.7, -0.4], [0.0, 0.2, -0.3, 1.0, -0.6, 0.5]])
    >>> Q, ok = ik_batch(puma, puma.fk_batch(Q0), Q0 + 0.01)
    >>> ok, bool(np.allclose(Q, Q0))
    (array([ True,  True]), True)
    """
    solver = _solver(chain)
    batch = chain._kernels.get('ik_batch')
    if batch is None:
        batch = chain._kernels['ik_batch'] = _BatchSolver(solver)
    tol = _tol(tol)
    Ts = as_finite_array(Ts, 'Ts', (None, 4, 4))
    N = Ts.shape[0]
    if (seeds is None) == (branch is None):
        raise ValueError('ik_batch needs exactly one of seeds (N, 6) or branch')
    if seeds is not None:
        S = as_finite_array(seeds, 'seeds', (N, 6))
    else:
        if tuple(branch) not in BRANCHES:
            raise ValueError(f'branch must be one of {BRANCHES}, got {branch!r}')
        fixed = tuple(_SIGN[x] for x in branch)
        zeros = np.zeros((6, 1))
    Q = np.empty((N, 6))
    ok = np.empty(N, dtype=bool)
    fk_rows = chain._kernels['batch_rows']
    tol2 = tol * tol
    retry: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for start in range(0, N, _BATCH_CHUNK):
        stop = min(start + _BATCH_CHUNK, N)
        T_rows = np.ascontiguousarray(Ts[start:stop].reshape(-1, 16).T)
        _check_chunk(T_rows, start)
        F = T_rows if solver.plain else np.ascontiguousarray(
            (np.linalg.inv(chain.base) @ Ts[start:stop] @ np.linalg.inv(chain.tool))
            .reshape(-1, 16).T)
        if seeds is not None:
            ref = np.ascontiguousarray(S[start:stop].T)
            signs = _batch_branch_signs(solver, ref)
            Qc, okc = batch(F, *signs, ref)
        else:
            Qc, okc = batch(F, *fixed, zeros)
        _verify(fk_rows, Qc, okc, T_rows, tol2)
        if seeds is not None:
            _nearer_wrist(batch, fk_rows, F, T_rows, ref, signs, Qc, okc, solver, tol2)
        Q[start:stop] = Qc.T
        ok[start:stop] = okc
        if seeds is not None and not okc.all():
            rows = np.flatnonzero(~okc)
            retry.append((rows + start, F[:, rows], T_rows[:, rows]))
    if retry:
        # Rows whose own branch fails: the nearest solution of the other branches.
        rows = np.concatenate([r[0] for r in retry])
        F = np.concatenate([r[1] for r in retry], axis=1)
        T_rows = np.concatenate([r[2] for r in retry], axis=1)
        ref = np.ascontiguousarray(S[rows].T)
        own = np.stack(_batch_branch_signs(solver, ref))
        best = np.full(rows.size, np.inf)
        for other in _BRANCH_SIGNS:
            Qb, okb = batch(F, *other, ref)
            okb &= ~(own == np.array(other)[:, None]).all(axis=0)
            _verify(fk_rows, Qb, okb, T_rows, tol2)
            dist = np.where(okb, ((Qb - ref) ** 2).sum(axis=0), np.inf)
            better = dist < best
            best[better] = dist[better]
            Q[rows[better]] = Qb[:, better].T
            ok[rows[better]] = True
    Q[~ok] = np.nan
    return Q, ok


def _verify(fk_rows, Q: np.ndarray, ok: np.ndarray, T_rows: np.ndarray, tol2: float) -> None:
    """Clear ``ok`` where FK of Q (6, m) misses its target T_rows (16, m) by more than tol."""
    pose = np.empty((12, Q.shape[1]))
    fk_rows(np.where(ok, Q, 0.0), pose)
    d = pose - T_rows[:12]
    d *= d
    pos2 = d[3] + d[7] + d[11]
    rot2 = (d[0:3].sum(axis=0) + d[4:7].sum(axis=0) + d[8:11].sum(axis=0)) * 0.5
    ok &= (pos2 <= tol2) & (rot2 <= tol2)
