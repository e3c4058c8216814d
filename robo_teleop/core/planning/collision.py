"""Geometric collision checks of a serial arm against a scene: capsules, boxes, spheres.

The arm is modelled as capsules along its DH frames: link ``i`` (1-based) is
the segment from the origin of frame ``i-1`` to the origin of frame ``i``,
swept by a sphere of radius ``radii[i-1]`` (a zero-length link, such as the
PUMA's shoulder or wrist centre, is a sphere). A tool offset adds the segment
from frame n to the tool frame, with the last link's radius. Obstacles are
oriented boxes and spheres (a scene's walls are boxes, see
:meth:`robo_teleop.core.planning.scene.Scene.bodies`).

Distances are *clearances*: the distance between the surfaces, negative
when they overlap. A capsule and a box: the segment's signed distance to the
box is a convex function of the segment parameter ``t`` in [0, 1]; outside
the box its square is piecewise quadratic in ``t`` with at most six breaks
(where the segment crosses a face plane), so the minimum is found exactly
from the breaks and the stationary point of each piece. Inside the box the
value found is an upper bound of the signed distance: it is <= 0 exactly
when the segment touches or enters the box, which is what a collision test
needs.

Self-collision of the arm and collisions with the robot's own base are not
modelled.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar
from robo_teleop.core.planning.scene import Box, Scene, Sphere

__all__ = [
    'ArmModel',
    'Obstacles',
    'arm_clearance',
    'batch_frames',
    'certified_margin',
    'edge_is_free',
    'edges_free',
    'in_collision',
    'interpolate_edge',
    'link_clearances',
    'path_collision_reason',
    'segment_box_distance',
    'segment_sphere_distance',
]

#: Configurations per chunk in batch checks: bounds the temporaries (about 100 MB).
_CHUNK = 20000
#: A segment shorter than this (m) is a point: no direction to project on.
_POINT_TOL = 1e-15


# --- obstacles -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Obstacles:
    """Boxes and spheres as arrays, for vectorised checks (m).

    ``box_centres`` (B, 3), ``box_rotations`` (B, 3, 3) (box axes in world),
    ``box_half_extents`` (B, 3); ``sphere_centres`` (S, 3), ``sphere_radii``
    (S,); ``names`` boxes first, then spheres.

    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.1, 'position': [0.5, 0, 0]}]}))
    >>> obs.count, obs.names
    (1, ('sphere_0',))
    """

    box_centres: np.ndarray
    box_rotations: np.ndarray
    box_half_extents: np.ndarray
    sphere_centres: np.ndarray
    sphere_radii: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        B = len(np.asarray(self.box_centres).reshape(-1, 3))
        S = len(np.asarray(self.sphere_centres).reshape(-1, 3))
        fields = (('box_centres', (B, 3)), ('box_rotations', (B, 3, 3)),
                  ('box_half_extents', (B, 3)), ('sphere_centres', (S, 3)),
                  ('sphere_radii', (S,)))
        for name, shape in fields:
            arr = as_finite_array(np.reshape(getattr(self, name), shape), name, shape).copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.box_half_extents <= 0) or np.any(self.sphere_radii <= 0):
            raise ValueError('box_half_extents and sphere_radii must be > 0')
        names = tuple(self.names) or tuple(f'box_{i}' for i in range(B)) + tuple(
            f'sphere_{i}' for i in range(S))
        if len(names) != B + S:
            raise ValueError(f'names must have {B + S} entries, got {len(names)}')
        object.__setattr__(self, 'names', names)

    @property
    def count(self) -> int:
        """Number of obstacles (boxes + spheres)."""
        return len(self.box_centres) + len(self.sphere_centres)

    @classmethod
    def from_bodies(cls, bodies: Sequence[Box | Sphere]) -> Obstacles:
        """From scene bodies (boxes and spheres).

        >>> Obstacles.from_bodies([Box('b', np.ones(3), np.zeros(3))]).box_half_extents
        array([[0.5, 0.5, 0.5]])
        """
        boxes = [b for b in bodies if isinstance(b, Box)]
        spheres = [b for b in bodies if isinstance(b, Sphere)]
        other = [b for b in bodies if not isinstance(b, (Box, Sphere))]
        if other:
            raise ValueError(f'bodies must be Box or Sphere, got {type(other[0]).__name__}')
        return cls(box_centres=np.array([b.position for b in boxes]).reshape(-1, 3),
                   box_rotations=np.array([b.rotation for b in boxes]).reshape(-1, 3, 3),
                   box_half_extents=np.array([b.size / 2.0 for b in boxes]).reshape(-1, 3),
                   sphere_centres=np.array([s.position for s in spheres]).reshape(-1, 3),
                   sphere_radii=np.array([s.radius for s in spheres], dtype=float),
                   names=tuple(b.name for b in boxes) + tuple(s.name for s in spheres))

    @classmethod
    def from_scene(cls, scene: Scene) -> Obstacles:
        """Every body of ``scene`` (walls become boxes).

        >>> from robo_teleop.core.planning.scene import scene_from_dict
        >>> Obstacles.from_scene(scene_from_dict({'walls': [{'point': [0.5, 0, 0],
        ...     'normal': [-1, 0, 0], 'size': [1, 1], 'thickness': 0.02}]})).box_centres
        array([[0.51, 0.  , 0.  ]])
        """
        return cls.from_bodies(scene.bodies())


# --- the arm ---------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ArmModel:
    """A chain with a capsule per link: ``radii`` (n,) m, link i from frame i-1 to frame i.

    ``segments`` (L, 2) are the frame indices (into ``fk_all(include_tool=True)``,
    n+2 frames) at each capsule's ends, ``segment_radii`` (L,) their radii,
    ``segment_links`` (L,) the 1-based link each belongs to (its Jacobian uses
    joints 1..link).

    >>> from robo_teleop.config.robot import load_chain
    >>> arm = ArmModel(load_chain('puma560'), [0.08, 0.06, 0.05, 0.04, 0.04, 0.025])
    >>> arm.segments.tolist()[:2], arm.segment_links.tolist()
    ([[0, 1], [1, 2]], [1, 2, 3, 4, 5, 6])
    """

    chain: SerialChain
    radii: np.ndarray

    def __post_init__(self) -> None:
        n = self.chain.n
        radii = as_finite_array(self.radii, 'radii', (n,)).copy()
        if np.any(radii < 0):
            raise ValueError(f'radii must be >= 0, got {radii}')
        radii.setflags(write=False)
        segments = [(i, i + 1) for i in range(n)]
        seg_radii = list(radii)
        links = list(range(1, n + 1))
        if np.any(self.chain.tool[:3, 3] != 0.0):
            segments.append((n, n + 1))
            seg_radii.append(radii[-1])
            links.append(n)
        set_ = object.__setattr__
        set_(self, 'radii', radii)
        for name, value in (('segments', np.array(segments)),
                            ('segment_radii', np.array(seg_radii, dtype=float)),
                            ('segment_links', np.array(links))):
            value.setflags(write=False)
            set_(self, name, value)


def batch_frames(chain: SerialChain, Q) -> np.ndarray:
    """All frames ``fk_all(q, include_tool=True)`` for joint values ``Q`` (N, n): (N, n+2, 4, 4).

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q = [0.1, -0.5, 0.3, 0.2, 0.7, -0.4]
    >>> bool(np.allclose(batch_frames(puma, [q])[0], puma.fk_all(q, include_tool=True)))
    True
    """
    Q = as_finite_array(Q, 'Q', (None, chain.n))
    return _batch_frames(chain, Q)


def _batch_frames(chain: SerialChain, Q: np.ndarray) -> np.ndarray:
    N, n = Q.shape
    out = np.empty((N, n + 2, 4, 4))
    out[:, 0] = chain.base
    ca, sa = np.cos(chain.alpha), np.sin(chain.alpha)
    for i in range(n):
        if chain.joint_types[i] == 'revolute':
            theta = Q[:, i] + chain.theta_offset[i]
            d = np.full(N, chain.d[i])
        else:
            theta = np.full(N, chain.theta_offset[i])
            d = chain.d[i] + Q[:, i]
        ct, st = np.cos(theta), np.sin(theta)
        A = np.zeros((N, 4, 4))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca[i], st * sa[i], \
            chain.a[i] * ct
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca[i], -ct * sa[i], \
            chain.a[i] * st
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa[i], ca[i], d
        A[:, 3, 3] = 1.0
        out[:, i + 1] = out[:, i] @ A
    out[:, n + 1] = out[:, n] @ chain.tool
    return out


# --- distances -----------------------------------------------------------------------

def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance of local points ``p`` (..., 3) to the box ``|x_k| <= half_k``."""
    q = np.abs(p) - half
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def _segment_box_local(a: np.ndarray, d: np.ndarray, half: np.ndarray):
    """Exact outside minimum of the box distance over the segment ``a + t d``, t in [0, 1],
    in the box's frame (box ``|x_k| <= half_k``); shapes broadcast. Returns (distance, t)."""
    a, d, half = np.broadcast_arrays(a, d, half)
    with np.errstate(divide='ignore', invalid='ignore'):
        hit_hi = (half - a) / d
        hit_lo = (-half - a) / d
    ends = np.zeros(a.shape[:-1] + (2,))
    ends[..., 1] = 1.0
    breaks = np.concatenate([ends, hit_hi, hit_lo], axis=-1)
    breaks = np.sort(np.clip(np.nan_to_num(breaks, nan=0.0, posinf=0.0, neginf=0.0),
                             0.0, 1.0), axis=-1)                          # (..., 8)
    lo, hi = breaks[..., :-1], breaks[..., 1:]                            # (..., 7)
    mid = 0.5 * (lo + hi)
    a_, d_, h = a[..., None, :], d[..., None, :], half[..., None, :]
    pm = a_ + mid[..., None] * d_                                         # (..., 7, 3)
    # On each piece every axis is beyond its upper face, beyond its lower face, or
    # between them; the squared distance is then a quadratic in t.
    target = np.where(pm > h, h, np.where(pm < -h, -h, 0.0))
    active = (pm > h) | (pm < -h)
    dd = np.where(active, d_ * d_, 0.0).sum(axis=-1)
    num = np.where(active, d_ * (target - a_), 0.0).sum(axis=-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        t_star = np.where(dd > 0.0, num / dd, mid)
    t_star = np.clip(t_star, lo, hi)
    cand = np.concatenate([breaks, t_star], axis=-1)                      # (..., 15)
    sdf = _box_sdf(a_ + cand[..., None] * d_, h)
    k = np.argmin(sdf, axis=-1)[..., None]
    return (np.take_along_axis(sdf, k, axis=-1)[..., 0],
            np.take_along_axis(cand, k, axis=-1)[..., 0])


def _segment_box(p0, p1, centre, rotation, half):
    """:func:`_segment_box_local` for world segments and oriented boxes; shapes broadcast."""
    # Local coordinates: x_local = R^T (x - c).
    a = np.einsum('...ji,...j->...i', rotation, p0 - centre)
    d = np.einsum('...ji,...j->...i', rotation, p1 - p0)
    return _segment_box_local(a, d, half)


def segment_box_distance(p0, p1, centre, rotation, half_extents):
    """Distance (m) from the segment ``p0``-``p1`` to an oriented box, and where on the segment.

    ``p0``, ``p1`` (..., 3), ``centre`` (..., 3), ``rotation`` (..., 3, 3) (the
    box's axes in world), ``half_extents`` (..., 3); shapes broadcast. Returns
    ``(distance, t)``: the exact distance when the segment is outside the box
    (the point of closest approach is ``p0 + t (p1 - p0)``), a value <= 0 when
    it touches or enters it.

    >>> # the line x + y = 2 passes the box's edge at (0.5, 0.5) closest at (1, 1)
    >>> d, t = segment_box_distance([2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0],
    ...                             np.eye(3), [0.5, 0.5, 0.5])
    >>> round(float(d), 12) == round(0.5 ** 0.5, 12), float(t)
    (True, 0.5)
    """
    p0 = as_finite_array(p0, 'p0')
    p1 = as_finite_array(p1, 'p1')
    centre = as_finite_array(centre, 'centre')
    rotation = as_finite_array(rotation, 'rotation')
    half = as_finite_array(half_extents, 'half_extents')
    for name, arr, last in (('p0', p0, (3,)), ('p1', p1, (3,)), ('centre', centre, (3,)),
                            ('rotation', rotation, (3, 3)), ('half_extents', half, (3,))):
        if arr.shape[arr.ndim - len(last):] != last:
            raise ValueError(f'{name} must have shape (..., {", ".join(map(str, last))}), '
                             f'got {arr.shape}')
    if np.any(half <= 0):
        raise ValueError(f'half_extents must be > 0, got {half}')
    return _segment_box(p0, p1, centre, rotation, half)


def _segment_sphere(p0, p1, centre, radius):
    d = p1 - p0
    dd = np.sum(d * d, axis=-1)
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.where(dd > _POINT_TOL ** 2, np.sum((centre - p0) * d, axis=-1) / dd, 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = p0 + t[..., None] * d
    return np.linalg.norm(closest - centre, axis=-1) - radius, t


def segment_sphere_distance(p0, p1, centre, radius):
    """Distance (m) from the segment ``p0``-``p1`` (..., 3) to a sphere's surface, and ``t``.

    Negative inside the sphere (exact: minus the depth of the deepest point).

    >>> d, t = segment_sphere_distance([0.0, 1.0, 0.0], [2.0, 1.0, 0.0], [1.0, 0.0, 0.0], 0.5)
    >>> float(d), float(t)
    (0.5, 0.5)
    """
    p0 = as_finite_array(p0, 'p0')
    p1 = as_finite_array(p1, 'p1')
    centre = as_finite_array(centre, 'centre')
    radius = as_finite_array(radius, 'radius')
    for name, arr in (('p0', p0), ('p1', p1), ('centre', centre)):
        if arr.shape[-1:] != (3,):
            raise ValueError(f'{name} must have shape (..., 3), got {arr.shape}')
    if np.any(radius <= 0):
        raise ValueError(f'radius must be > 0, got {radius}')
    return _segment_sphere(p0, p1, centre, radius)


# --- the arm against the scene --------------------------------------------------------

def _segment_ends(arm: ArmModel, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    origins = frames[..., :3, 3]
    return origins[..., arm.segments[:, 0], :], origins[..., arm.segments[:, 1], :]


def _clearances(arm: ArmModel, obstacles: Obstacles, frames: np.ndarray):
    """Clearance of every capsule to every obstacle: (dist (..., L, O), t (..., L, O))."""
    p0, p1 = _segment_ends(arm, frames)                                   # (..., L, 3)
    p0, p1 = p0[..., None, :], p1[..., None, :]                           # (..., L, 1, 3)
    parts_d, parts_t = [], []
    if len(obstacles.box_centres):
        d, t = _segment_box(p0, p1, obstacles.box_centres, obstacles.box_rotations,
                            obstacles.box_half_extents)
        parts_d.append(d)
        parts_t.append(t)
    if len(obstacles.sphere_centres):
        d, t = _segment_sphere(p0, p1, obstacles.sphere_centres, obstacles.sphere_radii)
        parts_d.append(d)
        parts_t.append(t)
    if not parts_d:
        shape = p0.shape[:-2] + (0,)
        return np.zeros(shape), np.zeros(shape)
    dist = np.concatenate(parts_d, axis=-1) - arm.segment_radii[:, None]
    return dist, np.concatenate(parts_t, axis=-1)


def _min_clearance(arm: ArmModel, obstacles: Obstacles, Q: np.ndarray,
                   threshold: float | None = None) -> np.ndarray:
    """Minimum clearance (N,) of configurations ``Q`` (N, n); +inf with no obstacles.

    With a ``threshold`` only ``result <= threshold`` is exact: the value is
    computed exactly where it decides that test (a collision check).
    """
    out = np.full(len(Q), np.inf)
    if obstacles.count == 0:
        return out
    for start in range(0, len(Q), _CHUNK):
        stop = min(start + _CHUNK, len(Q))
        frames = _batch_frames(arm.chain, Q[start:stop])
        out[start:stop] = _frames_min_clearance(arm, obstacles, frames[:, :, :3, 3], threshold)
    return out


def _frames_min_clearance(arm: ArmModel, obstacles: Obstacles, origins: np.ndarray,
                          threshold: float | None) -> np.ndarray:
    """Broad phase then exact: the box distance is 1-Lipschitz, so over a segment of
    half-length l it is at least its value at the midpoint minus l, and at most its
    value at any sampled point; only pairs these bounds leave open are solved exactly."""
    r = arm.segment_radii
    s0, s1 = arm.segments[:, 0], arm.segments[:, 1]
    best = np.full(len(origins), np.inf)
    for c, rad in zip(obstacles.sphere_centres, obstacles.sphere_radii):
        d, _ = _segment_sphere(origins[:, s0], origins[:, s1], c, rad)
        best = np.minimum(best, (d - r).min(axis=1))
    for c, R, h in zip(obstacles.box_centres, obstacles.box_rotations,
                       obstacles.box_half_extents):
        local = (origins - c) @ R                                         # (N, F, 3)
        a, e = local[:, s0], local[:, s1]                                 # (N, L, 3)
        mid = 0.5 * (a + e)
        half_len = 0.5 * np.linalg.norm(e - a, axis=-1)
        at_mid = _box_sdf(mid, h) - r
        upper = np.minimum(at_mid, np.minimum(_box_sdf(a, h), _box_sdf(e, h)) - r)
        best = np.minimum(best, upper.min(axis=1))
        lower = at_mid - half_len
        bound = best[:, None] if threshold is None else np.minimum(best[:, None], threshold)
        if threshold is not None:
            # configurations already known to collide need no more work
            bound = np.where(best[:, None] <= threshold, -np.inf, bound)
        rows, cols = np.nonzero((lower < bound) & (upper > lower))
        if rows.size:
            d, _ = _segment_box_local(a[rows, cols], e[rows, cols] - a[rows, cols], h)
            np.minimum.at(best, rows, d - r[cols])
    return best


def _check_margin(margin) -> float:
    margin = as_finite_scalar(margin, 'margin')
    if margin < 0:
        raise ValueError(f'margin must be >= 0, got {margin:g}')
    return margin


def link_clearances(arm: ArmModel, obstacles: Obstacles, q):
    """Per capsule and obstacle at ``q`` (n,): clearance (L, O) m, closest point on the
    capsule's axis (L, O, 3) and the frames (n+2, 4, 4).

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.08, 0.06, 0.05, 0.04, 0.04, 0.025])
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.1, 'position': [0.5, 0.0, 0.5]}]}))
    >>> dist, points, frames = link_clearances(arm, obs, np.zeros(6))
    >>> dist.shape, points.shape, frames.shape
    ((6, 1), (6, 1, 3), (8, 4, 4))
    """
    q = np.asarray(arm.chain.check_q(q))
    frames = arm.chain.fk_all(q, include_tool=True)
    dist, t = _clearances(arm, obstacles, frames)
    p0, p1 = _segment_ends(arm, frames)
    points = p0[:, None, :] + t[..., None] * (p1 - p0)[:, None, :]
    return dist, points, frames


def arm_clearance(arm: ArmModel, obstacles: Obstacles, Q) -> np.ndarray | float:
    """Smallest clearance (m) between the arm's capsules and the obstacles.

    ``Q`` (n,) gives a float, (N, n) an array (N,); +inf when there are no
    obstacles, negative when a capsule overlaps one.

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.0] * 6)
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.1, 'position': [0.0, 0.0, 1.0]}]}))
    >>> # the tool, o5 = (0.4521, -0.15, 0.4318) to o6 0.1 m above, is nearest the sphere
    >>> round(arm_clearance(arm, obs, np.zeros(6)), 4)
    0.5679
    """
    Q = as_finite_array(Q, 'Q')
    single = Q.ndim == 1
    n = arm.chain.n
    Q2 = as_finite_array(Q, 'Q', (n,))[None] if single else as_finite_array(Q, 'Q', (None, n))
    out = _min_clearance(arm, obstacles, Q2)
    return float(out[0]) if single else out


def in_collision(arm: ArmModel, obstacles: Obstacles, Q, *, margin: float = 0.0):
    """True where the arm at ``Q`` ((n,) or (N, n)) comes within ``margin`` m of an obstacle.

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.1, 'position': [0.3, 0.1, 0.0]}]}))
    >>> # at q = 0 the upper arm lies along x, 0.1 m from the centre
    >>> in_collision(arm, obs, np.zeros(6)), in_collision(arm, obs, [[0.0, 1.0, 0, 0, 0, 0]])
    (True, array([False]))
    """
    margin = _check_margin(margin)
    Q = as_finite_array(Q, 'Q')
    n = arm.chain.n
    if Q.ndim == 1:
        return bool(_min_clearance(arm, obstacles, as_finite_array(Q, 'Q', (n,))[None],
                                   margin)[0] <= margin)
    return _min_clearance(arm, obstacles, as_finite_array(Q, 'Q', (None, n)), margin) <= margin


def _steps(qa: np.ndarray, qb: np.ndarray, resolution: float) -> int:
    return max(1, int(np.ceil(np.max(np.abs(qb - qa)) / resolution)))


def certified_margin(arm: ArmModel, resolution: float) -> float:
    """Clearance (m) at every checked configuration that proves a whole edge free.

    Checked configurations are at most ``resolution`` rad apart per joint, so
    every configuration between is within ``resolution / 2`` of one of them.
    Turning joint j by ``dq_j`` moves no point beyond it by more than
    ``R_j |dq_j|``, where ``R_j`` bounds its distance from the axis of joint j
    (from the DH table: the ``a`` and ``d`` offsets beyond that axis and the
    tool offset; a prismatic joint moves points by ``|dq_j|``). So an edge
    checked with ``margin >= (resolution / 2) sum_j R_j`` is free everywhere,
    not only at the samples.

    >>> from robo_teleop.config.robot import load_chain
    >>> round(certified_margin(ArmModel(load_chain('puma560'), [0.05] * 6), 0.02), 4)
    0.0302
    """
    resolution = _check_resolution(resolution)
    chain = arm.chain
    tool = float(np.linalg.norm(chain.tool[:3, 3]))
    reach = 0.0
    for j in range(chain.n):
        if chain.joint_types[j] == 'prismatic':
            reach += 1.0
            continue
        # d_j lies along joint j's own axis and does not move with it.
        beyond = np.abs(chain.a[j:]).sum() + np.abs(chain.d[j + 1:]).sum() + tool
        reach += float(beyond)
    return 0.5 * resolution * reach


def interpolate_edge(qa, qb, *, resolution: float) -> np.ndarray:
    """Configurations (K, n) from ``qa`` to ``qb`` (both included), no joint moving more
    than ``resolution`` rad between neighbours.

    >>> interpolate_edge([0.0, 0.0], [0.25, -0.1], resolution=0.1)[:, 0].tolist()
    [0.0, 0.08333333333333333, 0.16666666666666666, 0.25]
    """
    qa = as_finite_array(qa, 'qa', (None,))
    qb = as_finite_array(qb, 'qb', qa.shape)
    resolution = _check_resolution(resolution)
    s = np.linspace(0.0, 1.0, _steps(qa, qb, resolution) + 1)[:, None]
    return qa + s * (qb - qa)


def _check_resolution(resolution) -> float:
    resolution = as_finite_scalar(resolution, 'resolution')
    if resolution <= 0:
        raise ValueError(f'resolution must be > 0, got {resolution:g}')
    return resolution


def _edges_free(arm: ArmModel, obstacles: Obstacles, A: np.ndarray, B: np.ndarray,
                resolution: float, margin: float) -> np.ndarray:
    """For E edges ``A[e]`` -> ``B[e]`` (E, n): True where every interpolated config is free."""
    E = len(A)
    if E == 0:
        return np.zeros(0, dtype=bool)
    if obstacles.count == 0:
        return np.ones(E, dtype=bool)
    steps = np.maximum(1, np.ceil(np.max(np.abs(B - A), axis=1) / resolution)).astype(int)
    counts = steps + 1
    owner = np.repeat(np.arange(E), counts)
    first = np.cumsum(counts) - counts
    s = (np.arange(counts.sum()) - np.repeat(first, counts)) / np.repeat(steps, counts)
    Q = A[owner] + s[:, None] * (B - A)[owner]
    free = _min_clearance(arm, obstacles, Q, margin) > margin
    return np.logical_and.reduceat(free, first)


def edges_free(arm: ArmModel, obstacles: Obstacles, A, B, *, resolution: float,
               margin: float = 0.0) -> np.ndarray:
    """For E straight joint-space edges ``A[e]`` -> ``B[e]`` (both (E, n), rad): True
    where every configuration of :func:`interpolate_edge` (``resolution`` rad) stays
    clear by more than ``margin`` m; all True without obstacles.

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.05, 'position': [-0.35, -0.15, 0.45]}]}))
    >>> edges_free(arm, obs, np.zeros((2, 6)), [[0, 1.0, 0, 0, 0, 0], [0, 1.6, 0, 0, 0, 0]],
    ...            resolution=0.05).tolist()
    [True, False]
    """
    n = arm.chain.n
    A = as_finite_array(A, 'A', (None, n))
    B = as_finite_array(B, 'B', A.shape)
    resolution = _check_resolution(resolution)
    margin = _check_margin(margin)
    return _edges_free(arm, obstacles, A, B, resolution, margin)


def edge_is_free(arm: ArmModel, obstacles: Obstacles, qa, qb, *, resolution: float,
                 margin: float = 0.0) -> bool:
    """True when the straight joint-space edge ``qa`` -> ``qb`` stays clear by more than
    ``margin`` m at every configuration of :func:`interpolate_edge` (``resolution`` rad).

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.05, 'position': [-0.35, -0.15, 0.45]}]}))
    >>> # raising the shoulder swings the forearm back over the sphere past q2 = 1.3
    >>> edge_is_free(arm, obs, np.zeros(6), [0, 1.0, 0, 0, 0, 0], resolution=0.05)
    True
    >>> edge_is_free(arm, obs, np.zeros(6), [0, 1.6, 0, 0, 0, 0], resolution=0.05)
    False
    """
    n = arm.chain.n
    qa = as_finite_array(qa, 'qa', (n,))
    qb = as_finite_array(qb, 'qb', (n,))
    resolution = _check_resolution(resolution)
    margin = _check_margin(margin)
    return bool(_edges_free(arm, obstacles, qa[None], qb[None], resolution, margin)[0])


def path_collision_reason(arm: ArmModel, obstacles: Obstacles, positions, *,
                          resolution: float, margin: float = 0.0) -> str | None:
    """Why the joint path through ``positions`` (K, n) rad is not clear of the
    obstacles, or None: the first point, or the first straight edge between two
    consecutive points (checked every ``resolution`` rad), that comes within
    ``margin`` m of an obstacle.

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> obs = Obstacles.from_scene(scene_from_dict({'spheres': [
    ...     {'radius': 0.05, 'position': [-0.35, -0.15, 0.45]}]}))
    >>> path_collision_reason(arm, obs, [[0, 1.0, 0, 0, 0, 0], [0, 0.5, 0, 0, 0, 0]],
    ...                       resolution=0.05) is None
    True
    >>> path_collision_reason(arm, obs, [[0, 1.0, 0, 0, 0, 0], [0, 2.0, 0, 0, 0, 0]],
    ...                       resolution=0.05)
    'the path between points 0 and 1 meets the scene'
    """
    n = arm.chain.n
    P = as_finite_array(positions, 'positions', (None, n))
    resolution = _check_resolution(resolution)
    margin = _check_margin(margin)
    if obstacles.count == 0 or len(P) == 0:
        return None
    hit = np.flatnonzero(_min_clearance(arm, obstacles, P, margin) <= margin)
    if hit.size:
        return f'point {int(hit[0])} of {len(P)} meets the scene'
    blocked = np.flatnonzero(~_edges_free(arm, obstacles, P[:-1], P[1:], resolution, margin))
    if blocked.size:
        k = int(blocked[0])
        return f'the path between points {k} and {k + 1} meets the scene'
    return None
