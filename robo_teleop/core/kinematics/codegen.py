"""A tiny symbolic pass that writes a serial chain's kinematics out as Python.

A polynomial (:data:`Poly`) is a dict ``{monomial: coefficient}``, a monomial a
tuple of variable names, ``()`` the constant. Exact zeros vanish, so products
with the zeros of a DH table (``alpha in {0, +-pi/2}``, ``a = 0``, ``d = 0``)
cost nothing at run time. :func:`symbolic_frames` multiplies a chain's link
transforms symbolically and :class:`Emitter` collects the straight-line
assignments; :func:`scalar_source` and :func:`batch_source` wrap them into a
function of scalar ``math`` or of numpy columns, and :func:`compile_source`
compiles it. Used by :mod:`serial_chain` (FK), :mod:`jacobian`,
:mod:`dynamics` and :mod:`ik`.

>>> code(add(mul(var('c0'), const(0.5)), const(1.0)))
'0.5*c0 + 1.0'
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robo_teleop.core.kinematics.serial_chain import SerialChain

__all__ = [
    'HOMOGENEOUS_ROW',
    'SNAP_TOL',
    'Emitter',
    'Poly',
    'add',
    'batch_source',
    'code',
    'compile_source',
    'const',
    'const_frame',
    'cross',
    'flat_pose',
    'is_const',
    'mul',
    'scalar_source',
    'scale',
    'snap',
    'symbolic_frames',
    'var',
]

#: cos/sin(alpha) closer than this to 0 are exact zeros (alpha = +-pi/2 in
#: floating point has cos = 6e-17), so structural zeros stay exact.
SNAP_TOL = 1e-15

# A polynomial is a dict {monomial: coefficient}, a monomial a tuple of
# variable names, () the constant. Exact zeros vanish, so products with the
# zeros of the DH table cost nothing at run time.

Poly = dict


def const(c: float) -> Poly:
    return {(): float(c)} if c != 0.0 else {}


def var(name: str) -> Poly:
    return {(name,): 1.0}


def add(*polys: Poly) -> Poly:
    out: Poly = {}
    for p in polys:
        for m, c in p.items():
            out[m] = out.get(m, 0.0) + c
    return {m: c for m, c in out.items() if c != 0.0}


def scale(p: Poly, k: float) -> Poly:
    return {m: c * k for m, c in p.items()} if k != 0.0 else {}


def mul(p: Poly, q: Poly) -> Poly:
    out: Poly = {}
    for m1, c1 in p.items():
        for m2, c2 in q.items():
            m = tuple(sorted(m1 + m2))
            out[m] = out.get(m, 0.0) + c1 * c2
    return {m: c for m, c in out.items() if c != 0.0}


def cross(a: list[Poly], b: list[Poly]) -> list[Poly]:
    """a x b of two symbolic 3-vectors."""
    return [add(mul(a[(k + 1) % 3], b[(k + 2) % 3]),
                 scale(mul(a[(k + 2) % 3], b[(k + 1) % 3]), -1.0)) for k in range(3)]


def code(p: Poly) -> str:
    """Python source of a polynomial."""
    if not p:
        return '0.0'
    terms = []
    for m, c in p.items():
        if not m:
            terms.append(repr(c))
            continue
        f = '*'.join(m)
        terms.append(f if c == 1.0 else '-' + f if c == -1.0 else f'{c!r}*{f}')
    return ' + '.join(terms).replace('+ -', '- ')


def is_const(p: Poly) -> bool:
    return all(not m for m in p)


class Emitter:
    """Collects straight-line assignments; ``keep`` names a value once."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._count = 0

    def emit(self, name: str, source: str) -> None:
        self.lines.append(f'{name} = {source}')

    def keep(self, p: Poly) -> Poly:
        """Give ``p`` a variable (unless it is a constant or a lone +-variable)."""
        if is_const(p):
            return p
        if len(p) == 1:
            (m, c), = p.items()
            if len(m) == 1 and c in (1.0, -1.0):
                return p
        self._count += 1
        name = f't{self._count}'
        self.emit(name, code(p))
        return var(name)


def snap(x: float) -> float:
    """Exact 0/+-1 for values within SNAP_TOL of them."""
    for exact in (0.0, 1.0, -1.0):
        if abs(x - exact) < SNAP_TOL:
            return exact
    return x


def const_frame(T: np.ndarray) -> tuple[list[list[Poly]], list[Poly]]:
    R = [[const(snap(T[i, j])) for j in range(3)] for i in range(3)]
    p = [const(T[i, 3]) for i in range(3)]
    return R, p


def symbolic_frames(chain: SerialChain, em: Emitter, *, with_tool: bool = True):
    """Frames 0..n (and the tool frame) as symbolic (R rows, p); emits the code.

    The joint variables must be bound to ``q0 .. q{n-1}`` by the caller's code.
    """
    R, p = const_frame(chain.base)
    frames = [(R, p)]
    for i in range(chain.n):
        ca, sa = snap(math.cos(chain.alpha[i])), snap(math.sin(chain.alpha[i]))
        a = float(chain.a[i])
        off = float(chain.theta_offset[i])
        qi = f'q{i}'
        if chain.joint_types[i] == 'revolute':
            arg = f'{qi} + {off!r}' if off else qi
            em.emit(f'c{i}', f'cos({arg})')
            em.emit(f's{i}', f'sin({arg})')
            ct, st = var(f'c{i}'), var(f's{i}')
            d = const(float(chain.d[i]))
        else:
            ct, st = const(snap(math.cos(off))), const(snap(math.sin(off)))
            d = add(var(qi), const(float(chain.d[i])))
        R_new, p_new = [], []
        for k in range(3):
            x, y, z = R[k]
            nx = em.keep(add(mul(x, ct), mul(y, st)))
            u = add(mul(y, ct), scale(mul(x, st), -1.0))
            if ca != 0.0 and sa != 0.0:
                u = em.keep(u)
            ny = em.keep(add(scale(u, ca), scale(z, sa)))
            nz = em.keep(add(scale(z, ca), scale(u, -sa)))
            R_new.append([nx, ny, nz])
            p_new.append(em.keep(add(p[k], scale(nx, a), mul(z, d))))
        R, p = R_new, p_new
        frames.append((R, p))
    if with_tool:
        Rt, pt = const_frame(chain.tool)
        R_tool = [[em.keep(add(*(mul(R[k][m], Rt[m][j]) for m in range(3))))
                   for j in range(3)] for k in range(3)]
        p_tool = [em.keep(add(p[k], *(mul(R[k][m], pt[m]) for m in range(3))))
                  for k in range(3)]
        frames.append((R_tool, p_tool))
    return frames


def flat_pose(R, p) -> list[Poly]:
    """The 12 upper entries of a homogeneous transform, row by row."""
    return [e for k in range(3) for e in (*R[k], p[k])]


HOMOGENEOUS_ROW = '0.0, 0.0, 0.0, 1.0'


def compile_source(source: str, name: str, namespace: dict) -> Callable:
    ns = dict(namespace)
    exec(compile(source, f'<{name}>', 'exec'), ns)  # noqa: S102 (our own generated code)
    return ns[name]


def scalar_source(chain: SerialChain, name: str, body: Callable, *,
                   vectors: tuple[tuple[str, tuple[str, ...]], ...] = ()) -> str:
    """A function ``name(q, ...)`` of scalar ``math`` code; ``body(em)`` returns its result
    source. ``vectors``: further arguments as (name, the scalars it unpacks into)."""
    em = Emitter()
    result = body(em)
    args = ', '.join(f'q{i}' for i in range(chain.n))
    lines = [f'def {name}({", ".join(["q", *(v for v, _ in vectors)])}):', f'    {args}, = q']
    lines += [f'    {", ".join(parts)}, = {v}' for v, parts in vectors]
    lines += [f'    {line}' for line in em.lines]
    lines.append(f'    return {result}')
    return '\n'.join(lines) + '\n'


def batch_source(chain: SerialChain, name: str, outputs: Callable) -> str:
    """A function ``name(Qt, out)`` writing ``outputs(em)`` (a list of
    (index, poly)) into ``out[index]`` for the columns ``Qt`` (n, m) of joint values."""
    em = Emitter()
    entries = outputs(em)
    lines = [f'def {name}(Qt, out):']
    lines += [f'    q{i} = Qt[{i}]' for i in range(chain.n)]
    lines += [f'    {line}' for line in em.lines]
    lines += [f'    out[{index}] = {code(p)}' for index, p in entries]
    return '\n'.join(lines) + '\n'
