"""Virtual fixtures: forbidden regions and guides, their geometry and their enforcement.

A virtual fixture (Rosenberg; Abbott, Marayong and Okamura) is a software constraint
on the operator's motion. A *forbidden region* (a half-space behind a plane, a box,
a sphere or a capped cylinder) must never be entered: the master renders its
surface (:mod:`robo_teleop.core.device.haptic_rendering`) and the controller keeps
the slave's target out of it (:func:`enforce_fixtures`). A *guide* (a line or a
plane) is stiff across and free along: the master feels a spring towards it and
the slave's target is projected onto it.

Each fixture's geometry lives in one frame, ``master_base`` or ``slave_base``,
and maps to the other through the teleoperation scaling of
:class:`~robo_teleop.core.teleop.clutch.ClutchedScaling`, ``x_s = mu x_m - x_offset``
(:func:`master_to_slave_fixtures`, :func:`slave_to_master_fixtures`). Its
``stiffness`` (N/m) and ``damping`` (N s/m) are always what the operator feels at
the handle, whatever the frame: the device's stable maxima bound exactly those
numbers, and the slave side enforces the fixture as a hard constraint, which
needs no stiffness of its own. Mapping a fixture so leaves them unchanged.

Both sides move a *proxy* (the god-object of Zilles and Salisbury) with
:func:`slide_proxy`: from where it was towards a goal, stopping at the first
surface it would enter and sliding on that surface's tangent plane, so it never
crosses a forbidden region however far the goal jumps in one step. Every forbidden
shape is convex, so a tangent plane never cuts into it and sliding stays outside.

Lengths are in metres. File format: :func:`fixtures_from_dict`.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from robo_teleop.core.math.rotations import rpy_to_rot
from robo_teleop.core.math.validation import (
    as_finite_array,
    as_non_negative_scalar,
    as_positive_scalar,
    check_rotation,
)

__all__ = [
    'FRAMES',
    'KINDS',
    'SHAPES',
    'BoxShape',
    'CylinderShape',
    'Enforcement',
    'Fixture',
    'LineShape',
    'PlaneShape',
    'ProxyMotion',
    'SphereShape',
    'enforce_fixtures',
    'fixtures_from_dict',
    'guide_gains',
    'master_to_slave_fixtures',
    'nearest_free_point',
    'slave_to_master_fixtures',
    'slide_proxy',
]

FRAMES = ('master_base', 'slave_base')
KINDS = ('forbidden', 'guide')
SHAPES = ('plane', 'box', 'sphere', 'cylinder', 'line')
#: The shapes each kind may take: a region needs an inside, a guide a surface or a line.
_KIND_SHAPES = {'forbidden': ('plane', 'box', 'sphere', 'cylinder'), 'guide': ('line', 'plane')}

#: A point this far (m) inside a surface still counts as on it: rounding puts a contact
#: point a few 1e-17 m either side, and a sliding proxy must not wedge on that.
SKIN = 1e-9
#: Contacts one proxy step may meet: a box corner takes three, a curved surface a few
#: re-aims more; beyond this the proxy stays where the last contact left it (still outside).
MAX_CONTACTS = 12
#: Gram determinant below which constraint normals count as parallel (no unique line).
_PARALLEL = 1e-12
#: A KKT point may violate another constraint by this much (m) and still be feasible.
_FEASIBLE = 1e-12
#: Pushing a point out of overlapping regions: passes before giving up.
_PUSH_PASSES = 8

_EMPTY = (math.inf, -math.inf, None)


def _ro(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


def _unit(value, name: str) -> np.ndarray:
    v = as_finite_array(value, name, (3,))
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise ValueError(f'{name} must be non-zero, got {v.tolist()}')
    return _ro(v / norm)


# --- shapes ----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PlaneShape:
    """A plane through ``point`` (3,) m with unit ``normal`` (3,) (normalised here).

    As a forbidden region it is the half-space behind the normal (the normal points
    into free space); as a guide, the plane itself.

    >>> wall = PlaneShape(point=[0.2, 0.0, 0.0], normal=[-1.0, 0.0, 0.0])
    >>> wall.signed_distance([0.15, 0.0, 0.0])       # 5 cm in front: free
    0.05
    >>> wall.closest_point([0.21, 0.0, 0.0])[0]       # 1 cm behind: out through the face
    array([0.2, 0. , 0. ])
    """

    point: np.ndarray
    normal: np.ndarray
    shape_name: ClassVar[str] = 'plane'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'point', _ro(as_finite_array(self.point, 'point', (3,))))
        object.__setattr__(self, 'normal', _unit(self.normal, 'normal'))

    def signed_distance(self, p) -> float:
        """Distance (m) of ``p`` (3,) in front of the plane, negative behind it."""
        return float(self.normal @ (as_finite_array(p, 'p', (3,)) - self.point))

    def closest_point(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The nearest point (3,) on the plane to ``p`` (3,) and the plane's normal there."""
        p = as_finite_array(p, 'p', (3,))
        return p - (self.normal @ (p - self.point)) * self.normal, self.normal.copy()

    def across(self, v) -> np.ndarray:
        """The part (3,) of vector ``v`` across the plane: along its normal."""
        return (self.normal @ v) * self.normal

    def inflated(self, margin: float) -> PlaneShape:
        """The half-space grown by ``margin`` m towards free space (negative: shrunk)."""
        return PlaneShape(point=self.point + margin * self.normal, normal=self.normal)

    def transformed(self, *, scale: float, shift) -> PlaneShape:
        """The plane under ``p -> scale p + shift`` (scale > 0)."""
        return PlaneShape(point=scale * self.point + shift, normal=self.normal)

    def _interval(self, p0: np.ndarray, d: np.ndarray, margin: float):
        s0 = float(self.normal @ (p0 - self.point)) - margin
        rate = float(self.normal @ d)
        if rate == 0.0:
            return (-math.inf, math.inf, self.normal) if s0 <= 0.0 else _EMPTY
        t = -s0 / rate
        return (t, math.inf, self.normal) if rate < 0.0 else (-math.inf, t, self.normal)


@dataclass(frozen=True, eq=False)
class BoxShape:
    """A solid box: centre ``centre`` (3,) m, full edge lengths ``size`` (3,) m (> 0) along
    the columns of ``rotation`` (3, 3) (the box axes in the fixture's frame).

    >>> box = BoxShape(centre=[0.0, 0.0, 0.0], size=[0.2, 0.2, 0.02])
    >>> box.signed_distance([0.0, 0.0, 0.005])        # inside, 5 mm from the top face
    -0.005
    >>> box.closest_point([0.0, 0.0, 0.005])[1]       # so out through the top
    array([0., 0., 1.])
    """

    centre: np.ndarray
    size: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: _ro(np.eye(3)))
    shape_name: ClassVar[str] = 'box'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'centre', _ro(as_finite_array(self.centre, 'centre', (3,))))
        size = as_finite_array(self.size, 'size', (3,))
        if np.any(size <= 0.0):
            raise ValueError(f'size must be > 0 m on every axis, got {size.tolist()}')
        object.__setattr__(self, 'size', _ro(size))
        object.__setattr__(self, 'rotation', _ro(check_rotation(self.rotation, 'rotation')))

    @property
    def half_extents(self) -> np.ndarray:
        """Half the edge lengths (3,) m."""
        return self.size / 2.0

    def _local(self, p) -> np.ndarray:
        return self.rotation.T @ (as_finite_array(p, 'p', (3,)) - self.centre)

    def signed_distance(self, p) -> float:
        """Distance (m) of ``p`` (3,) outside the box, negative inside."""
        q = np.abs(self._local(p)) - self.half_extents
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(float(q.max()), 0.0))

    def closest_point(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The nearest surface point (3,) to ``p`` (3,) and the outward normal (3,) there."""
        q = self._local(p)
        h = self.half_extents
        clamped = np.clip(q, -h, h)
        gap = q - clamped
        if np.any(gap):
            n = gap / np.linalg.norm(gap)
        else:
            axis = int(np.argmin(h - np.abs(q)))
            side = 1.0 if q[axis] >= 0.0 else -1.0
            clamped[axis] = side * h[axis]
            n = np.zeros(3)
            n[axis] = side
        return self.centre + self.rotation @ clamped, self.rotation @ n

    def inflated(self, margin: float) -> BoxShape:
        """The box grown by ``margin`` m on every face (its corners stay square: it
        contains the rounded box at that distance)."""
        return BoxShape(centre=self.centre, size=self.size + 2.0 * margin, rotation=self.rotation)

    def transformed(self, *, scale: float, shift) -> BoxShape:
        """The box under ``p -> scale p + shift`` (scale > 0)."""
        return BoxShape(centre=scale * self.centre + shift, size=scale * self.size,
                        rotation=self.rotation)

    def _interval(self, p0: np.ndarray, d: np.ndarray, margin: float):
        # Slabs (Kay and Kajiya): the line is inside between the latest entry and the
        # earliest exit over the three axes; it enters through the latest entry's face.
        q0 = (self.rotation.T @ (p0 - self.centre)).tolist()
        qd = (self.rotation.T @ d).tolist()
        h = (self.half_extents + margin).tolist()
        t_in, t_out, axis = -math.inf, math.inf, -1
        for i in range(3):
            if h[i] <= 0.0:
                return _EMPTY
            if qd[i] == 0.0:
                if abs(q0[i]) > h[i]:
                    return _EMPTY
                continue
            t1, t2 = (-h[i] - q0[i]) / qd[i], (h[i] - q0[i]) / qd[i]
            lo, hi = (t1, t2) if qd[i] > 0.0 else (t2, t1)
            if lo > t_in:
                t_in, axis = lo, i
            t_out = min(t_out, hi)
        normal = None if axis < 0 else -math.copysign(1.0, qd[axis]) * self.rotation[:, axis]
        return t_in, t_out, normal


@dataclass(frozen=True, eq=False)
class SphereShape:
    """A solid sphere of ``radius`` m (> 0) about ``centre`` (3,) m.

    >>> SphereShape(centre=[0.0, 0.0, 0.0], radius=0.05).signed_distance([0.0, 0.08, 0.0])
    0.03
    """

    centre: np.ndarray
    radius: float
    shape_name: ClassVar[str] = 'sphere'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'centre', _ro(as_finite_array(self.centre, 'centre', (3,))))
        object.__setattr__(self, 'radius', as_positive_scalar(self.radius, 'radius'))

    def signed_distance(self, p) -> float:
        """Distance (m) of ``p`` (3,) outside the sphere, negative inside."""
        return float(np.linalg.norm(as_finite_array(p, 'p', (3,)) - self.centre) - self.radius)

    def closest_point(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The nearest surface point (3,) to ``p`` (3,) and the outward normal (3,) there
        (+z from the centre itself)."""
        v = as_finite_array(p, 'p', (3,)) - self.centre
        norm = float(np.linalg.norm(v))
        n = v / norm if norm > 0.0 else np.array([0.0, 0.0, 1.0])
        return self.centre + self.radius * n, n

    def inflated(self, margin: float) -> SphereShape:
        """The sphere with its radius grown by ``margin`` m."""
        return SphereShape(centre=self.centre, radius=self.radius + margin)

    def transformed(self, *, scale: float, shift) -> SphereShape:
        """The sphere under ``p -> scale p + shift`` (scale > 0)."""
        return SphereShape(centre=scale * self.centre + shift, radius=scale * self.radius)

    def _interval(self, p0: np.ndarray, d: np.ndarray, margin: float):
        r = self.radius + margin
        if r <= 0.0:
            return _EMPTY
        q0 = p0 - self.centre
        a, b, c = float(d @ d), float(q0 @ d), float(q0 @ q0) - r * r
        if a == 0.0:
            return (-math.inf, math.inf, None) if c <= 0.0 else _EMPTY
        disc = b * b - a * c
        if disc <= 0.0:
            return _EMPTY
        root = math.sqrt(disc)
        t_in = (-b - root) / a
        n = q0 + t_in * d
        return t_in, (-b + root) / a, n / np.linalg.norm(n)


@dataclass(frozen=True, eq=False)
class CylinderShape:
    """A solid capped cylinder: ``radius`` m and ``length`` m (> 0) along the z column of
    ``rotation`` (3, 3), centred at ``centre`` (3,) m.

    >>> post = CylinderShape(centre=[0.0, 0.0, 0.0], radius=0.02, length=0.1)
    >>> post.signed_distance([0.05, 0.0, 0.0]), post.signed_distance([0.0, 0.0, 0.04])
    (0.03, -0.01)
    """

    centre: np.ndarray
    radius: float
    length: float
    rotation: np.ndarray = field(default_factory=lambda: _ro(np.eye(3)))
    shape_name: ClassVar[str] = 'cylinder'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'centre', _ro(as_finite_array(self.centre, 'centre', (3,))))
        object.__setattr__(self, 'radius', as_positive_scalar(self.radius, 'radius'))
        object.__setattr__(self, 'length', as_positive_scalar(self.length, 'length'))
        object.__setattr__(self, 'rotation', _ro(check_rotation(self.rotation, 'rotation')))

    def _local(self, p) -> np.ndarray:
        return self.rotation.T @ (as_finite_array(p, 'p', (3,)) - self.centre)

    def signed_distance(self, p) -> float:
        """Distance (m) of ``p`` (3,) outside the cylinder, negative inside."""
        q = self._local(p)
        gaps = np.array([math.hypot(q[0], q[1]) - self.radius, abs(q[2]) - self.length / 2.0])
        return float(np.linalg.norm(np.maximum(gaps, 0.0)) + min(float(gaps.max()), 0.0))

    def closest_point(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The nearest surface point (3,) to ``p`` (3,) and the outward normal (3,) there."""
        q = self._local(p)
        rho = math.hypot(q[0], q[1])
        radial = np.array([q[0] / rho, q[1] / rho, 0.0]) if rho > 0.0 else np.array([1.0, 0, 0])
        half = self.length / 2.0
        axial = np.array([0.0, 0.0, 1.0 if q[2] >= 0.0 else -1.0])
        if rho > self.radius or abs(q[2]) > half:
            on = min(rho, self.radius) * radial + np.array([0.0, 0.0, np.clip(q[2], -half, half)])
            n = (q - on) / np.linalg.norm(q - on)
        elif self.radius - rho < half - abs(q[2]):
            on, n = self.radius * radial + np.array([0.0, 0.0, q[2]]), radial
        else:
            on, n = np.array([q[0], q[1], axial[2] * half]), axial
        return self.centre + self.rotation @ on, self.rotation @ n

    def inflated(self, margin: float) -> CylinderShape:
        """The cylinder grown by ``margin`` m radially and at both caps."""
        return CylinderShape(centre=self.centre, radius=self.radius + margin,
                             length=self.length + 2.0 * margin, rotation=self.rotation)

    def transformed(self, *, scale: float, shift) -> CylinderShape:
        """The cylinder under ``p -> scale p + shift`` (scale > 0)."""
        return CylinderShape(centre=scale * self.centre + shift, radius=scale * self.radius,
                             length=scale * self.length, rotation=self.rotation)

    def _interval(self, p0: np.ndarray, d: np.ndarray, margin: float):
        r, half = self.radius + margin, self.length / 2.0 + margin
        if r <= 0.0 or half <= 0.0:
            return _EMPTY
        q0 = self.rotation.T @ (p0 - self.centre)
        qd = self.rotation.T @ d
        # the caps' slab along the axis
        if qd[2] == 0.0:
            if abs(q0[2]) > half:
                return _EMPTY
            slab = (-math.inf, math.inf)
        else:
            t1, t2 = (-half - q0[2]) / qd[2], (half - q0[2]) / qd[2]
            slab = (min(t1, t2), max(t1, t2))
        # the infinite cylinder of the side
        a = float(qd[0] ** 2 + qd[1] ** 2)
        b = float(q0[0] * qd[0] + q0[1] * qd[1])
        c = float(q0[0] ** 2 + q0[1] ** 2) - r * r
        if a == 0.0:
            if c > 0.0:
                return _EMPTY
            side = (-math.inf, math.inf)
        else:
            disc = b * b - a * c
            if disc <= 0.0:
                return _EMPTY
            root = math.sqrt(disc)
            side = ((-b - root) / a, (-b + root) / a)
        t_out = min(slab[1], side[1])
        if slab[0] >= side[0]:
            if slab[0] == -math.inf:
                return -math.inf, t_out, None
            cap = -math.copysign(1.0, qd[2])
            return slab[0], t_out, cap * self.rotation[:, 2]
        x = q0 + side[0] * qd
        radial = np.array([x[0], x[1], 0.0]) / math.hypot(x[0], x[1])
        return side[0], t_out, self.rotation @ radial


@dataclass(frozen=True, eq=False)
class LineShape:
    """A straight line through ``point`` (3,) m along unit ``direction`` (3,) (normalised
    here): a guide only, it has no inside.

    >>> line = LineShape(point=[0.0, 0.0, 0.1], direction=[1.0, 0.0, 0.0])
    >>> line.closest_point([0.3, 0.02, 0.1])[0]
    array([0.3, 0. , 0.1])
    """

    point: np.ndarray
    direction: np.ndarray
    shape_name: ClassVar[str] = 'line'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'point', _ro(as_finite_array(self.point, 'point', (3,))))
        object.__setattr__(self, 'direction', _unit(self.direction, 'direction'))

    def signed_distance(self, p) -> float:
        """Distance (m) of ``p`` (3,) from the line (never negative)."""
        return float(np.linalg.norm(self.across(as_finite_array(p, 'p', (3,)) - self.point)))

    def closest_point(self, p) -> tuple[np.ndarray, np.ndarray]:
        """The foot (3,) of ``p`` (3,) on the line and the unit direction (3,) from it to
        ``p`` (zeros when ``p`` is on the line)."""
        p = as_finite_array(p, 'p', (3,))
        foot = self.point + ((p - self.point) @ self.direction) * self.direction
        gap = p - foot
        norm = float(np.linalg.norm(gap))
        return foot, gap / norm if norm > 0.0 else np.zeros(3)

    def across(self, v) -> np.ndarray:
        """The part (3,) of vector ``v`` across the line: perpendicular to it."""
        return v - (self.direction @ v) * self.direction

    def transformed(self, *, scale: float, shift) -> LineShape:
        """The line under ``p -> scale p + shift`` (scale > 0)."""
        return LineShape(point=scale * self.point + shift, direction=self.direction)


_Shape = PlaneShape | BoxShape | SphereShape | CylinderShape | LineShape
_Region = PlaneShape | BoxShape | SphereShape | CylinderShape


# --- fixtures --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, kw_only=True)
class Fixture:
    """One virtual fixture: a ``shape`` in ``frame`` (one of :data:`FRAMES`), its ``kind``
    (:data:`KINDS`), and what the operator feels at the handle: ``stiffness`` N/m (> 0),
    ``damping`` N s/m (>= 0) and Coulomb ``friction`` (>= 0, forbidden regions).

    >>> wall = Fixture(shape=PlaneShape(point=[0.2, 0, 0], normal=[-1, 0, 0]), kind='forbidden',
    ...                frame='master_base', stiffness=400.0, damping=2.0, name='wall')
    >>> wall.shape.shape_name, wall.stiffness
    ('plane', 400.0)
    >>> Fixture(shape=wall.shape, kind='guide', frame='world', stiffness=1.0, damping=0.0)
    Traceback (most recent call last):
    ...
    ValueError: frame must be one of master_base, slave_base, got 'world'
    """

    shape: _Shape
    kind: str
    frame: str
    stiffness: float
    damping: float
    friction: float = 0.0
    name: str = ''

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'kind must be one of {", ".join(KINDS)}, got {self.kind!r}')
        if self.frame not in FRAMES:
            raise ValueError(f'frame must be one of {", ".join(FRAMES)}, got {self.frame!r}')
        shape_name = getattr(self.shape, 'shape_name', None)
        if shape_name not in _KIND_SHAPES[self.kind]:
            raise ValueError(f'shape of a {self.kind} fixture must be one of '
                             f'{", ".join(_KIND_SHAPES[self.kind])}, got {shape_name!r}')
        object.__setattr__(self, 'stiffness', as_positive_scalar(self.stiffness, 'stiffness'))
        object.__setattr__(self, 'damping', as_non_negative_scalar(self.damping, 'damping'))
        object.__setattr__(self, 'friction', as_non_negative_scalar(self.friction, 'friction'))
        if not isinstance(self.name, str):
            raise ValueError(f'name must be a string, got {self.name!r}')

    def in_frame(self, frame: str, *, mu: float, offset) -> Fixture:
        """This fixture with its geometry in ``frame``, through ``x_s = mu x_m - offset``
        (``offset`` (3,) m in ``slave_base``, as :attr:`ClutchedScaling.offset`); the
        stiffness, damping and friction are kept (they are felt at the handle)."""
        if frame not in FRAMES:
            raise ValueError(f'frame must be one of {", ".join(FRAMES)}, got {frame!r}')
        if frame == self.frame:
            return self
        mu = as_positive_scalar(mu, 'mu')
        offset = as_finite_array(offset, 'offset', (3,))
        if frame == 'slave_base':
            shape = self.shape.transformed(scale=mu, shift=-offset)
        else:
            shape = self.shape.transformed(scale=1.0 / mu, shift=offset / mu)
        return Fixture(shape=shape, kind=self.kind, frame=frame, stiffness=self.stiffness,
                       damping=self.damping, friction=self.friction, name=self.name)


def slave_to_master_fixtures(fixtures: Iterable[Fixture], *, mu: float, offset
                             ) -> tuple[Fixture, ...]:
    """Every fixture in ``master_base``: ``slave_base`` geometry through
    ``x_m = (x_s + offset) / mu`` (``offset`` (3,) m as :attr:`ClutchedScaling.offset`),
    ``master_base`` fixtures unchanged. Re-map after every clutch release (the offset moves).

    >>> box = Fixture(shape=BoxShape(centre=[0.6, 0, 0.2], size=[0.1, 0.1, 0.1]),
    ...               kind='forbidden', frame='slave_base', stiffness=300.0, damping=2.0)
    >>> m, = slave_to_master_fixtures([box], mu=2.0, offset=[-0.2, 0.0, 0.0])
    >>> m.frame, m.shape.centre, m.shape.size, m.stiffness
    ('master_base', array([0.2, 0. , 0.1]), array([0.05, 0.05, 0.05]), 300.0)
    """
    return tuple(f.in_frame('master_base', mu=mu, offset=offset) for f in fixtures)


def master_to_slave_fixtures(fixtures: Iterable[Fixture], *, mu: float, offset
                             ) -> tuple[Fixture, ...]:
    """Every fixture in ``slave_base``: ``master_base`` geometry through
    ``x_s = mu x_m - offset``, ``slave_base`` fixtures unchanged.

    >>> wall = Fixture(shape=PlaneShape(point=[0.2, 0, 0.13], normal=[-1, 0, 0]),
    ...                kind='forbidden', frame='master_base', stiffness=400.0, damping=2.0)
    >>> master_to_slave_fixtures([wall], mu=2.0, offset=[-0.2, 0.0, 0.0])[0].shape.point
    array([0.6 , 0.  , 0.26])
    """
    return tuple(f.in_frame('slave_base', mu=mu, offset=offset) for f in fixtures)


def guide_gains(*, max_stiffness: float, max_damping: float) -> tuple[float, float]:
    """Default guide gains (N/m, N s/m), sai-primitives' rule: ``kp`` half the device's
    maximum stiffness, ``kv = 2 sqrt(kp)`` capped at its maximum damping.

    >>> guide_gains(max_stiffness=400.0, max_damping=4.0)
    (200.0, 4.0)
    """
    kp = as_positive_scalar(max_stiffness, 'max_stiffness') / 2.0
    return kp, min(2.0 * math.sqrt(kp), as_non_negative_scalar(max_damping, 'max_damping'))


# --- the proxy -------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ProxyMotion:
    """Where :func:`slide_proxy` left the proxy: ``position`` (3,) m, the indices of the
    regions holding it (``touched``, first contact first) and their outward ``normals``
    at the contacts (unit (3,) each). Empty when it reached the goal freely."""

    position: np.ndarray
    touched: tuple[int, ...] = ()
    normals: tuple[np.ndarray, ...] = ()


def _first_entry(p: np.ndarray, d: np.ndarray, regions: Sequence[_Region]):
    """(t, outward normal, index) of the first region the segment ``p + t d``, t in [0, 1],
    enters deeper than :data:`SKIN`, placed on its true surface; None if it enters none."""
    best = None
    for index, region in enumerate(regions):
        t_in, t_out, _ = region._interval(p, d, -SKIN)
        if not (t_in < t_out and t_out > 0.0 and t_in < 1.0):
            continue
        t, _, normal = region._interval(p, d, 0.0)
        t = min(max(t, 0.0), 1.0)
        if normal is None:
            normal = region.closest_point(p)[1]
        if best is None or t < best[0]:
            best = (t, normal, index)
    return best


def _project_onto_half_spaces(g: np.ndarray, planes: list[tuple[np.ndarray, float]]):
    """The nearest point to ``g`` with ``n . x >= b`` for every (n, b) in ``planes`` (a
    small QP: the first active set, smallest first, whose KKT point is feasible), or None
    when the planes are too degenerate for one."""
    if len(planes) == 1:                       # the usual contact, in closed form
        n, offset = planes[0]
        return g + max(offset - float(n @ g), 0.0) * n
    A = np.array([n for n, _ in planes])
    b = np.array([offset for _, offset in planes])
    if np.all(A @ g - b >= 0.0):
        return g
    for size in (1, 2, 3):
        for active in itertools.combinations(range(len(planes)), size):
            As = A[list(active)]
            gram = As @ As.T
            if abs(np.linalg.det(gram)) < _PARALLEL:
                continue
            lam = np.linalg.solve(gram, b[list(active)] - As @ g)
            if np.any(lam < 0.0):
                continue
            x = g + As.T @ lam
            if np.all(A @ x - b >= -_FEASIBLE):
                return x
    return None


def slide_proxy(proxy, goal, regions: Sequence[_Region], *,
                max_contacts: int = MAX_CONTACTS) -> ProxyMotion:
    """Move a proxy from ``proxy`` (3,) m towards ``goal`` (3,) m without entering any of
    the forbidden ``regions`` (shapes, all in one frame): the god-object step.

    The proxy moves straight at the goal; at the first surface it would enter it stops,
    takes that surface's tangent plane as a constraint, and heads for the goal projected
    onto all the constraints met so far (so a box edge or corner holds it on two or three
    faces). When it reaches such a projected goal freely it re-aims at the true goal, so
    on a curved surface it settles at the point nearest the goal. ``proxy`` must start
    outside every region (:func:`nearest_free_point`); it then ends outside, at most
    :data:`SKIN` inside a surface, however far the goal is.

    >>> slab = BoxShape(centre=[0.25, 0.0, 0.0], size=[0.002, 1.0, 1.0])  # 2 mm thin
    >>> m = slide_proxy([0.2, 0.0, 0.0], [0.3, 0.01, 0.0], [slab])       # a 10 cm jump
    >>> m.position.round(6) + 0.0, m.touched, m.normals[0]
    (array([0.249, 0.01 , 0.   ]), (0,), array([-1., -0., -0.]))
    """
    p = as_finite_array(proxy, 'proxy', (3,)).copy()
    goal = as_finite_array(goal, 'goal', (3,))
    regions = tuple(regions)
    planes: list[tuple[np.ndarray, float]] = []
    touched: list[int] = []
    aim, re_aimed = goal, False
    for _ in range(max_contacts):
        d = aim - p
        if not np.any(d):
            break
        hit = _first_entry(p, d, regions)
        if hit is None:
            p = aim.copy()
            if aim is goal:
                planes, touched = [], []
                break
            aim, re_aimed = goal, True     # the surface may curve away: aim at the goal again
            continue
        if re_aimed:
            planes, touched, re_aimed = [], [], False
        t, normal, index = hit
        p = p + t * d
        planes.append((normal, float(normal @ p)))
        touched.append(index)
        projected = _project_onto_half_spaces(goal, planes)
        if projected is None:
            break
        aim = projected
    return ProxyMotion(position=p, touched=tuple(touched), normals=tuple(n for n, _ in planes))


def nearest_free_point(point, regions: Sequence[_Region]) -> np.ndarray:
    """``point`` (3,) m moved out of every region it is inside, each time through the
    nearest surface (regions that overlap may take a few passes); unchanged if free.

    >>> nearest_free_point([0.0, 0.0, 0.01], [SphereShape(centre=[0.0, 0.0, 0.0], radius=0.05)])
    array([0.  , 0.  , 0.05])
    """
    p = as_finite_array(point, 'point', (3,)).copy()
    for _ in range(_PUSH_PASSES):
        inside = [r for r in regions if r.signed_distance(p) < -SKIN]
        if not inside:
            break
        for region in inside:
            if region.signed_distance(p) < -SKIN:
                p = region.closest_point(p)[0]
    return p


# --- slave-side enforcement ------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Enforcement:
    """The enforced target: ``position`` (3,) m; ``constrained`` when a fixture moved it;
    ``normal`` (3,), the unit direction from the requested target to ``position`` (zeros
    when unmoved); ``penetration`` m, how far the requested target was (inside a forbidden
    region, or off the guides); ``holding``, the names of the fixtures that moved it."""

    position: np.ndarray
    constrained: bool
    normal: np.ndarray
    penetration: float
    holding: tuple[str, ...] = ()


def enforce_fixtures(target, fixtures: Sequence[Fixture], *, previous=None,
                     tool_radius: float = 0.0, frame: str = 'slave_base') -> Enforcement:
    """Keep a position target (3,) m on the guides and out of the forbidden regions.

    The target is projected onto each guide in turn (two guides should agree, a line
    lying in a plane, or the later one wins), then a proxy slides from ``previous`` (the
    last enforced target, (3,) m) towards it with :func:`slide_proxy`, the regions grown
    by ``tool_radius`` m so a tool sphere of that radius stays out too (boxes and
    cylinders grow with square edges: conservative). Where the proxy slid round an edge,
    the step is cut where the straight line from ``previous`` would enter a region. So
    neither the target nor the straight move to it enters a region, however far the
    request moves in a step. Without
    ``previous`` (the first cycle), or if ``previous`` is inside a region, the start is
    moved out through the nearest surface first. Forbidden regions win over guides. All
    ``fixtures`` must be in ``frame`` (map them first with :func:`master_to_slave_fixtures`).

    >>> box = Fixture(shape=BoxShape(centre=[0.6, 0.0, 0.2], size=[0.1, 0.1, 0.1]),
    ...               kind='forbidden', frame='slave_base', stiffness=400.0, damping=2.0,
    ...               name='block')
    >>> e = enforce_fixtures([0.6, 0.0, 0.24], [box], previous=[0.6, 0.0, 0.3])
    >>> e.position.round(6), e.holding, round(e.penetration, 6)
    (array([0.6 , 0.  , 0.25]), ('block',), 0.01)
    """
    target = as_finite_array(target, 'target', (3,))
    tool_radius = as_non_negative_scalar(tool_radius, 'tool_radius')
    fixtures = tuple(fixtures)
    for i, f in enumerate(fixtures):
        if f.frame != frame:
            raise ValueError(f'fixtures[{i}] ({f.name or f.shape.shape_name}) is in {f.frame}, '
                             f'not {frame}: map it first')
    start = None if previous is None else as_finite_array(previous, 'previous', (3,))
    goal = target
    holding = []
    for f in fixtures:
        if f.kind == 'guide':
            projected = f.shape.closest_point(goal)[0]
            if np.any(projected != goal):
                holding.append(f.name)
            goal = projected
    forbidden = [f for f in fixtures if f.kind == 'forbidden']
    regions = [f.shape.inflated(tool_radius) if tool_radius else f.shape for f in forbidden]
    start = nearest_free_point(goal if start is None else start, regions)
    motion = slide_proxy(start, goal, regions)
    position = motion.position
    # The proxy may have slid round an edge, but the tool moves straight to its new target:
    # cut that straight move short at the first surface it would enter.
    cut = _first_entry(start, position - start, regions) if np.any(position != start) else None
    if cut is not None:
        position = start + cut[0] * (position - start)
    holding += [forbidden[i].name for i in dict.fromkeys(motion.touched)]
    gap = position - target
    penetration = float(np.linalg.norm(gap))
    constrained = penetration > 0.0
    normal = gap / penetration if constrained else np.zeros(3)
    return Enforcement(position=position, constrained=constrained, normal=normal,
                       penetration=penetration, holding=tuple(holding))


# --- reading fixtures from plain data --------------------------------------------------

_TOP_KEYS = ('name', 'description', 'fixtures')
_COMMON_KEYS = ('name', 'shape', 'kind', 'frame', 'pose', 'stiffness', 'damping', 'friction')
_SHAPE_KEYS = {'plane': (), 'line': (), 'box': ('size',), 'sphere': ('radius',),
               'cylinder': ('radius', 'length')}
_POSE_KEYS = {'plane': ('position', 'normal'), 'line': ('position', 'direction'),
              'box': ('position', 'rpy'), 'sphere': ('position',),
              'cylinder': ('position', 'rpy')}
_OPTIONAL_POSE_KEYS = ('rpy',)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_keys(entry, where: str, known: Sequence[str], required: Sequence[str]) -> None:
    if not isinstance(entry, Mapping):
        raise ValueError(f'{where} must be a mapping, got {entry!r}')
    unknown = [str(k) for k in entry if k not in known]
    if unknown:
        raise ValueError(f'{where}: unknown field {unknown[0]!r} (known: {", ".join(known)})')
    for key in required:
        if key not in entry:
            raise ValueError(f'{where}: missing field {key!r}')


def _number(entry: Mapping, key: str, where: str) -> float:
    v = entry[key]
    if not _is_number(v):
        raise ValueError(f'{where}.{key} must be a finite number, got {v!r}')
    return float(v)


def _vector(entry: Mapping, key: str, where: str) -> np.ndarray:
    v = entry[key]
    if (not isinstance(v, Sequence) or isinstance(v, str) or len(v) != 3
            or not all(_is_number(x) for x in v)):
        raise ValueError(f'{where}.{key} must be a list of 3 finite numbers, got {v!r}')
    return np.array(v, dtype=float)


def _shape(entry: Mapping, shape: str, where: str) -> _Shape:
    pose_where = f'{where}.pose'
    pose_keys = _POSE_KEYS[shape]
    pose = entry['pose']
    _check_keys(pose, pose_where, pose_keys,
                [k for k in pose_keys if k not in _OPTIONAL_POSE_KEYS])
    position = _vector(pose, 'position', pose_where)
    rotation = rpy_to_rot(*_vector(pose, 'rpy', pose_where)) if 'rpy' in pose else np.eye(3)
    sizes = {key: _number(entry, key, where) for key in _SHAPE_KEYS[shape] if key != 'size'}
    for key, value in sizes.items():
        if value <= 0.0:
            raise ValueError(f'{where}.{key} must be > 0 m, got {value:g}')
    if shape == 'box':
        size = _vector(entry, 'size', where)
        if np.any(size <= 0.0):
            raise ValueError(f'{where}.size must be > 0 m on every axis, got {size.tolist()}')
        return BoxShape(centre=position, size=size, rotation=rotation)
    if shape == 'sphere':
        return SphereShape(centre=position, radius=sizes['radius'])
    if shape == 'cylinder':
        return CylinderShape(centre=position, radius=sizes['radius'], length=sizes['length'],
                             rotation=rotation)
    key = 'normal' if shape == 'plane' else 'direction'
    axis = _vector(pose, key, pose_where)
    if not np.any(axis):
        raise ValueError(f'{pose_where}.{key} must be non-zero, got {axis.tolist()}')
    if shape == 'plane':
        return PlaneShape(point=position, normal=axis)
    return LineShape(point=position, direction=axis)


def _limit(value, name: str) -> float:
    x = float(value)
    if math.isnan(x) or x <= 0.0:
        raise ValueError(f'{name} must be > 0 (inf: no limit), got {value!r}')
    return x


def _fixture(entry, where: str, index: int, max_stiffness: float,
             max_damping: float) -> Fixture:
    if not isinstance(entry, Mapping):
        raise ValueError(f'{where} must be a mapping, got {entry!r}')
    shape = entry.get('shape')
    if shape not in SHAPES:
        if 'shape' not in entry:
            raise ValueError(f'{where}: missing field \'shape\'')
        raise ValueError(f'{where}.shape must be one of {", ".join(SHAPES)}, got {shape!r}')
    _check_keys(entry, where, (*_COMMON_KEYS, *_SHAPE_KEYS[shape]),
                ('shape', 'kind', 'frame', 'pose', 'stiffness', 'damping', *_SHAPE_KEYS[shape]))
    for key, allowed in (('kind', KINDS), ('frame', FRAMES)):
        if entry[key] not in allowed:
            raise ValueError(f'{where}.{key} must be one of {", ".join(allowed)}, '
                             f'got {entry[key]!r}')
    kind = entry['kind']
    if shape not in _KIND_SHAPES[kind]:
        raise ValueError(f'{where}.shape: a {kind} fixture must be one of '
                         f'{", ".join(_KIND_SHAPES[kind])}, got {shape!r}')
    name = entry.get('name', f'{shape}_{index}')
    if not isinstance(name, str) or not name:
        raise ValueError(f'{where}.name must be a non-empty string, got {name!r}')
    stiffness = _number(entry, 'stiffness', where)
    damping = _number(entry, 'damping', where)
    friction = _number(entry, 'friction', where) if 'friction' in entry else 0.0
    if not 0.0 < stiffness <= max_stiffness:
        raise ValueError(f'{where}.stiffness must be in (0, {max_stiffness:g}] N/m (the '
                         f'device\'s stable maximum), got {stiffness:g}')
    if not 0.0 <= damping <= max_damping:
        raise ValueError(f'{where}.damping must be in [0, {max_damping:g}] N s/m (the '
                         f'device\'s stable maximum), got {damping:g}')
    if friction < 0.0:
        raise ValueError(f'{where}.friction must be >= 0, got {friction:g}')
    return Fixture(shape=_shape(entry, shape, where), kind=kind, frame=entry['frame'],
                   stiffness=stiffness, damping=damping, friction=friction, name=name)


def fixtures_from_dict(data: Mapping, *, source: str = 'fixtures',
                       max_stiffness: float = math.inf,
                       max_damping: float = math.inf) -> tuple[Fixture, ...]:
    """Build and check the fixtures of a parsed fixture file (``config/fixtures/*.yaml``).

    ``data`` has optional ``name`` and ``description`` and a list ``fixtures``; each
    entry has ``shape`` (:data:`SHAPES`), ``kind`` (:data:`KINDS`), ``frame``
    (:data:`FRAMES`), ``pose``, ``stiffness`` N/m, ``damping`` N s/m, optional
    ``friction`` (Coulomb coefficient, default 0) and ``name`` (default
    ``<shape>_<index>``), and the shape's size:

    =========  =========================================  ===============================
    shape      pose                                       size
    =========  =========================================  ===============================
    plane      ``position`` (a point), ``normal`` (out)   none
    line       ``position`` (a point), ``direction``      none
    box        ``position`` (centre), optional ``rpy``    ``size`` [x, y, z] full edges
    sphere     ``position`` (centre)                      ``radius``
    cylinder   ``position`` (centre), optional ``rpy``    ``radius``, ``length`` along z
    =========  =========================================  ===============================

    Lengths in m, ``rpy`` in rad (:func:`~robo_teleop.core.math.rotations.rpy_to_rot`).
    Stiffness and damping above ``max_stiffness`` / ``max_damping`` (the device's stable
    maxima) are refused. Any problem (a missing, unknown or bad field, an unknown shape,
    kind or frame) raises ValueError prefixed by ``source`` and naming the field; nothing
    is returned half-built.

    >>> wall, = fixtures_from_dict({'fixtures': [{
    ...     'shape': 'plane', 'kind': 'forbidden', 'frame': 'master_base',
    ...     'pose': {'position': [0.2, 0.0, 0.13], 'normal': [-1, 0, 0]},
    ...     'stiffness': 400.0, 'damping': 2.0}]}, max_stiffness=400.0)
    >>> wall.name, wall.shape.normal
    ('plane_0', array([-1.,  0.,  0.]))
    >>> fixtures_from_dict({'fixtures': [{'shape': 'sphere', 'kind': 'forbidden'}]},
    ...                    source='f.yaml')
    Traceback (most recent call last):
    ...
    ValueError: f.yaml: fixtures[0]: missing field 'frame'
    """
    max_stiffness = _limit(max_stiffness, 'max_stiffness')
    max_damping = _limit(max_damping, 'max_damping')
    try:
        _check_keys(data, 'fixture file', _TOP_KEYS, ('fixtures',))
        for key in ('name', 'description'):
            if key in data and not isinstance(data[key], str):
                raise ValueError(f'{key} must be a string, got {data[key]!r}')
        entries = data['fixtures']
        if not isinstance(entries, Sequence) or isinstance(entries, str):
            raise ValueError(f'fixtures must be a list, got {entries!r}')
        fixtures = tuple(_fixture(entry, f'fixtures[{i}]', i, max_stiffness, max_damping)
                         for i, entry in enumerate(entries))
        names = [f.name for f in fixtures]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f'fixture names must be unique, {duplicates[0]!r} is used twice')
        return fixtures
    except ValueError as exc:
        raise ValueError(f'{source}: {exc}') from None
