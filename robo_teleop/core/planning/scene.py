"""The slave's environment: boxes, spheres and walls the operator can touch and feel.

A scene is plain data, checked once when it is read (docs/design.md, "Bad input and faults": a
bad scene file is refused with a message naming the field). Lengths are in
metres, angles in radians, stiffness in N/m, damping in N s/m, all poses in
``world`` (which coincides with ``slave_base`` by default).

Contact is soft: a body penetrated by ``delta`` pushes back with about
``stiffness * delta + damping * d(delta)/dt`` along its surface normal, so the
haptic master feels a spring of that stiffness (a hard contact would need a
1 kHz loop stiffer than any haptic device can render).

A wall is a thin box given by the face the robot touches: ``point`` lies on
that face, ``normal`` points out of it into free space (towards the robot),
``size`` is its ``[width, height]`` and ``thickness`` how far it extends
behind the face. Its box has local x along ``normal``, local z as close to
world z as the normal allows (world x for a floor or ceiling).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from robo_teleop.core.math.rotations import rpy_to_rot

__all__ = [
    'Box',
    'Contact',
    'Scene',
    'Sphere',
    'Wall',
    'scene_from_dict',
    'wall_frame',
]

#: Default contact of a scene body: a firm but renderable surface.
DEFAULT_STIFFNESS = 5000.0     # N/m
DEFAULT_DAMPING = 50.0         # N s/m
DEFAULT_FRICTION = 0.5         # Coulomb coefficient, tool on surface
DEFAULT_THICKNESS = 0.02       # m, walls
DEFAULT_COLOUR = {'box': (0.55, 0.55, 0.6, 1.0), 'sphere': (0.3, 0.5, 0.8, 1.0),
                  'wall': (0.8, 0.35, 0.3, 0.6)}

#: |normal . z| above this: the wall is a floor or ceiling and its "up" is world x.
_VERTICAL_TOL = 0.99

_CONTACT_KEYS = ('stiffness', 'damping', 'friction')
_KEYS = {
    'box': ('name', 'size', 'position', 'rpy', 'colour', *_CONTACT_KEYS),
    'sphere': ('name', 'radius', 'position', 'colour', *_CONTACT_KEYS),
    'wall': ('name', 'point', 'normal', 'size', 'thickness', 'colour', *_CONTACT_KEYS),
}
_SCENE_KEYS = ('name', 'description', 'contact', 'boxes', 'spheres', 'walls')


def _ro(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Contact:
    """Surface of a body: ``stiffness`` N/m (> 0), ``damping`` N s/m (>= 0),
    ``friction`` Coulomb coefficient (>= 0)."""

    stiffness: float = DEFAULT_STIFFNESS
    damping: float = DEFAULT_DAMPING
    friction: float = DEFAULT_FRICTION


@dataclass(frozen=True, eq=False)
class Box:
    """A fixed box: full edge lengths ``size`` (3,) m, centre ``position`` (3,) m,
    orientation ``rotation`` (3, 3) in world, ``colour`` RGBA in [0, 1]."""

    name: str
    size: np.ndarray
    position: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: _ro(np.eye(3)))
    contact: Contact = Contact()
    colour: tuple[float, float, float, float] = DEFAULT_COLOUR['box']


@dataclass(frozen=True, eq=False)
class Sphere:
    """A fixed sphere of ``radius`` m centred at ``position`` (3,) m."""

    name: str
    radius: float
    position: np.ndarray
    contact: Contact = Contact()
    colour: tuple[float, float, float, float] = DEFAULT_COLOUR['sphere']


@dataclass(frozen=True, eq=False)
class Wall:
    """A wall given by its touched face: a ``point`` on it, its outward unit
    ``normal``, ``size`` [width, height] m and ``thickness`` m behind the face."""

    name: str
    point: np.ndarray
    normal: np.ndarray
    size: np.ndarray
    thickness: float = DEFAULT_THICKNESS
    contact: Contact = Contact()
    colour: tuple[float, float, float, float] = DEFAULT_COLOUR['wall']

    def to_box(self) -> Box:
        """The wall as a :class:`Box` whose +x face is the touched face.

        >>> wall = Wall('w', np.array([0.5, 0, 0]), np.array([-1.0, 0, 0]), np.array([1.0, 2.0]))
        >>> box = wall.to_box()
        >>> box.size.tolist(), box.position.tolist()
        ([0.02, 1.0, 2.0], [0.51, 0.0, 0.0])
        """
        rotation = wall_frame(self.normal)
        centre = self.point - self.normal * (self.thickness / 2.0)
        return Box(name=self.name, size=_ro([self.thickness, *self.size]), position=_ro(centre),
                   rotation=_ro(rotation), contact=self.contact, colour=self.colour)

    def signed_distance(self, p) -> float:
        """Distance of point ``p`` (3,) m in front of the face (negative: behind it).

        >>> Wall('w', np.array([0.5, 0, 0]), np.array([-1.0, 0, 0]), np.array([1.0, 1.0])
        ...      ).signed_distance([0.25, 0.0, 0.0])
        0.25
        """
        return float(np.dot(np.asarray(p, dtype=float) - self.point, self.normal))


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything fixed in the slave's world."""

    name: str
    boxes: tuple[Box, ...] = ()
    spheres: tuple[Sphere, ...] = ()
    walls: tuple[Wall, ...] = ()
    description: str = ''

    def bodies(self) -> tuple[Box | Sphere, ...]:
        """Every body as a box or sphere (walls become boxes), in file order per kind.

        >>> scene_from_dict({'walls': [{'point': [0.5, 0, 0], 'normal': [-1, 0, 0],
        ...                             'size': [1, 1]}]}).bodies()[0].name
        'wall_0'
        """
        return (*self.boxes, *self.spheres, *(w.to_box() for w in self.walls))


def wall_frame(normal) -> np.ndarray:
    """Rotation (3, 3) whose x column is the unit ``normal`` (3,) and whose z column
    is as close to world z as possible (world x when the normal is near vertical).

    >>> wall_frame([-1.0, 0.0, 0.0]).round(12)
    array([[-1.,  0.,  0.],
           [ 0., -1.,  0.],
           [ 0.,  0.,  1.]])
    """
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
        raise ValueError(f'normal must be a finite non-zero 3-vector, got {normal!r}')
    x = n / np.linalg.norm(n)
    up = np.array([1.0, 0.0, 0.0]) if abs(x[2]) > _VERTICAL_TOL else np.array([0.0, 0.0, 1.0])
    z = up - np.dot(up, x) * x
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


# -- reading a scene from plain data -------------------------------------------

def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _number(entry: Mapping, key: str, where: str, default=None, *,
            positive: bool = False, non_negative: bool = False) -> float:
    if key not in entry:
        if default is None:
            raise ValueError(f'{where}: missing field {key!r}')
        return float(default)
    v = entry[key]
    if not _is_number(v):
        raise ValueError(f'{where}.{key} must be a finite number, got {v!r}')
    if positive and v <= 0:
        raise ValueError(f'{where}.{key} must be > 0, got {v!r}')
    if non_negative and v < 0:
        raise ValueError(f'{where}.{key} must be >= 0, got {v!r}')
    return float(v)


def _vector(entry: Mapping, key: str, where: str, n: int, default=None, *,
            positive: bool = False, unit_range: bool = False) -> np.ndarray:
    if key not in entry:
        if default is None:
            raise ValueError(f'{where}: missing field {key!r}')
        return _ro(default)
    v = entry[key]
    if (not isinstance(v, Sequence) or isinstance(v, str) or len(v) != n
            or not all(_is_number(x) for x in v)):
        raise ValueError(f'{where}.{key} must be a list of {n} finite numbers, got {v!r}')
    if positive and any(x <= 0 for x in v):
        raise ValueError(f'{where}.{key} must be > 0 in every entry, got {v!r}')
    if unit_range and any(not 0.0 <= x <= 1.0 for x in v):
        raise ValueError(f'{where}.{key} must have every entry in [0, 1], got {v!r}')
    return _ro(v)


def _check_keys(entry, where: str, known: Sequence[str]) -> None:
    if not isinstance(entry, Mapping):
        raise ValueError(f'{where} must be a mapping, got {entry!r}')
    unknown = [k for k in entry if k not in known]
    if unknown:
        raise ValueError(f'{where}: unknown field {unknown[0]!r} (known: {", ".join(known)})')


def _contact(entry: Mapping, where: str, default: Contact) -> Contact:
    return Contact(
        stiffness=_number(entry, 'stiffness', where, default.stiffness, positive=True),
        damping=_number(entry, 'damping', where, default.damping, non_negative=True),
        friction=_number(entry, 'friction', where, default.friction, non_negative=True))


def _common(entry: Mapping, kind: str, where: str, index: int, contact: Contact) -> dict:
    name = entry.get('name', f'{kind}_{index}')
    if not isinstance(name, str) or not name:
        raise ValueError(f'{where}.name must be a non-empty string, got {name!r}')
    colour = tuple(_vector(entry, 'colour', where, 4, DEFAULT_COLOUR[kind], unit_range=True))
    return {'name': name, 'colour': colour, 'contact': _contact(entry, where, contact)}


def _box(entry: Mapping, where: str, index: int, contact: Contact) -> Box:
    common = _common(entry, 'box', where, index, contact)
    rpy = _vector(entry, 'rpy', where, 3, (0.0, 0.0, 0.0))
    return Box(size=_vector(entry, 'size', where, 3, positive=True),
               position=_vector(entry, 'position', where, 3),
               rotation=_ro(rpy_to_rot(*rpy)), **common)


def _sphere(entry: Mapping, where: str, index: int, contact: Contact) -> Sphere:
    common = _common(entry, 'sphere', where, index, contact)
    return Sphere(radius=_number(entry, 'radius', where, positive=True),
                  position=_vector(entry, 'position', where, 3), **common)


def _wall(entry: Mapping, where: str, index: int, contact: Contact) -> Wall:
    common = _common(entry, 'wall', where, index, contact)
    normal = _vector(entry, 'normal', where, 3)
    norm = float(np.linalg.norm(normal))
    if norm == 0.0:
        raise ValueError(f'{where}.normal must be non-zero, got {normal.tolist()}')
    return Wall(point=_vector(entry, 'point', where, 3), normal=_ro(normal / norm),
                size=_vector(entry, 'size', where, 2, positive=True),
                thickness=_number(entry, 'thickness', where, DEFAULT_THICKNESS, positive=True),
                **common)


_BUILDERS = {'boxes': ('box', _box), 'spheres': ('sphere', _sphere), 'walls': ('wall', _wall)}


def scene_from_dict(data: Mapping, *, source: str = 'scene') -> Scene:
    """Build and check a :class:`Scene` from plain data (a parsed YAML file).

    ``data`` has optional ``name``, ``description``, ``contact`` (scene-wide
    ``stiffness``, ``damping``, ``friction``) and lists ``boxes`` (``size``,
    ``position``, ``rpy``), ``spheres`` (``radius``, ``position``) and
    ``walls`` (``point``, ``normal``, ``size``, ``thickness``); every body may
    set ``name``, ``colour`` (RGBA) and its own contact fields. ``source``
    prefixes error messages (e.g. the file name). Raises ValueError naming
    the field and entry of the first problem found.

    >>> scene = scene_from_dict({'spheres': [{'radius': 0.1, 'position': [0.5, 0, 0]}]})
    >>> scene.spheres[0].name, scene.spheres[0].contact.stiffness
    ('sphere_0', 5000.0)
    >>> scene_from_dict({'walls': [{'point': [0, 0, 0], 'normal': [0, 0, 0], 'size': [1, 1]}]})
    Traceback (most recent call last):
    ...
    ValueError: scene: walls[0].normal must be non-zero, got [0.0, 0.0, 0.0]
    """
    try:
        return _scene(data)
    except ValueError as exc:
        raise ValueError(f'{source}: {exc}') from None


def _scene(data: Mapping) -> Scene:
    if data is None:
        data = {}
    _check_keys(data, 'scene', _SCENE_KEYS)
    name = data.get('name', 'scene')
    description = data.get('description', '')
    for key, value in (('name', name), ('description', description)):
        if not isinstance(value, str):
            raise ValueError(f'{key} must be a string, got {value!r}')
    contact_entry = data.get('contact', {})
    _check_keys(contact_entry, 'contact', _CONTACT_KEYS)
    contact = _contact(contact_entry, 'contact', Contact())
    lists: dict[str, tuple] = {}
    for key, (kind, build) in _BUILDERS.items():
        entries = data.get(key, []) or []
        if not isinstance(entries, Sequence) or isinstance(entries, str):
            raise ValueError(f'{key} must be a list, got {entries!r}')
        built = []
        for i, entry in enumerate(entries):
            where = f'{key}[{i}]'
            _check_keys(entry, where, _KEYS[kind])
            built.append(build(entry, where, i, contact))
        lists[key] = tuple(built)
    names = [b.name for items in lists.values() for b in items]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f'body names must be unique, {duplicates[0]!r} is used twice')
    return Scene(name=name, description=description, **lists)
