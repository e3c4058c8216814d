"""Probabilistic roadmap (PRM) in configuration space, and timing of joint-space paths.

The course notes' recipe, with the collision model of :mod:`robo_teleop.core.planning.collision`:

1. sample configurations uniformly within the joint limits from a seeded
   generator and keep the collision-free ones;
2. connect each node (and the start and goal) to its ``neighbours`` nearest
   (Euclidean in joint space) by straight edges, each checked at every
   interpolated configuration (no joint moving more than ``resolution`` rad
   between checks);
3. search the roadmap for the shortest path (A*, edge cost = length, the
   straight-line distance to the goal as heuristic);
4. when start and goal are not connected, draw another batch of samples, up
   to the budget ``max_samples``;
5. shorten the path: greedily skip every waypoint a free edge can jump, then
   try random shortcuts between points on the path.

The same seed gives the same path. Straight edges between waypoints are what
was checked, so :func:`path_to_trajectory` times the path segment by segment,
rest to rest, each segment on one shared time scaling of its straight line
(every joint follows ``q_a + s(t) (q_b - q_a)``); it serves any joint-space
waypoint path (the potential-field planner's too).
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.math.validation import as_count, as_finite_array, as_finite_scalar
from robo_teleop.core.planning.cartesian_path import _check_lspb_speed, limited_time_scaling
from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    _check_margin,
    _check_resolution,
    _edges_free,
    _min_clearance,
)
from robo_teleop.core.planning.multi_axis import JointSpaceTrajectory
from robo_teleop.core.planning.profiles import PROFILES

__all__ = [
    'PrmResult',
    'Roadmap',
    'path_length',
    'path_to_trajectory',
    'prm_plan',
    'shortcut_path',
    'shortest_path',
]

DEFAULT_SAMPLES = 200
DEFAULT_MAX_SAMPLES = 2000
DEFAULT_NEIGHBOURS = 10
DEFAULT_RESOLUTION = 0.02        # rad between checked configurations on an edge
DEFAULT_SHORTCUT_ITERATIONS = 50
_START, _GOAL = 0, 1             # node indices of the start and goal in a roadmap


@dataclass(frozen=True, eq=False)
class Roadmap:
    """Collision-free ``nodes`` (N, n) (start = 0, goal = 1) and checked free
    ``edges`` (E, 2) with their lengths ``costs`` (E,) (rad)."""

    nodes: np.ndarray
    edges: np.ndarray
    costs: np.ndarray


@dataclass(frozen=True, eq=False)
class PrmResult:
    """Outcome of :func:`prm_plan`.

    ``path`` (M, n) start to goal after shortcutting, ``raw_path`` the
    roadmap's shortest path, both None on failure (then ``reason`` says
    why). ``samples`` drawn, ``edges_checked`` (each at every interpolated
    configuration), ``configurations_checked`` in all.
    """

    success: bool
    reason: str
    path: np.ndarray | None
    raw_path: np.ndarray | None
    roadmap: Roadmap
    samples: int
    edges_checked: int
    configurations_checked: int


# --- graph search ------------------------------------------------------------------------

def shortest_path(nodes, edges, costs, start: int, goal: int) -> list[int] | None:
    """A* over an undirected graph: node indices from ``start`` to ``goal``, or None.

    ``nodes`` (N, n) positions (the heuristic is the Euclidean distance to the
    goal, admissible when ``costs`` (E,) are at least the Euclidean edge
    lengths), ``edges`` (E, 2) index pairs.

    >>> nodes = np.array([[0.0], [3.0], [1.0], [2.0]])
    >>> shortest_path(nodes, [[0, 2], [2, 3], [3, 1], [0, 1]], [1.0, 1.0, 1.0, 5.0], 0, 1)
    [0, 2, 3, 1]
    >>> shortest_path(nodes, [[0, 2]], [1.0], 0, 1) is None
    True
    """
    nodes = as_finite_array(nodes, 'nodes', (None, None))
    N = len(nodes)
    edges = np.asarray(edges, dtype=int).reshape(-1, 2)
    costs = as_finite_array(costs, 'costs', (len(edges),))
    for name, i in (('start', start), ('goal', goal)):
        if not 0 <= i < N:
            raise ValueError(f'{name} must be a node index in [0, {N}), got {i}')
    if np.any(edges < 0) or np.any(edges >= N):
        raise ValueError(f'edges must index nodes in [0, {N})')
    if np.any(costs < 0):
        raise ValueError('costs must be >= 0')
    adjacency: list[list[tuple[int, float]]] = [[] for _ in range(N)]
    for (a, b), c in zip(edges.tolist(), costs.tolist()):
        adjacency[a].append((b, c))
        adjacency[b].append((a, c))
    h = np.linalg.norm(nodes - nodes[goal], axis=1).tolist()
    g = {start: 0.0}
    parent = {start: -1}
    heap = [(h[start], 0, start)]
    counter = 1
    closed = set()
    while heap:
        _, _, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == goal:
            out = [u]
            while parent[out[-1]] != -1:
                out.append(parent[out[-1]])
            return out[::-1]
        closed.add(u)
        for v, c in adjacency[u]:
            cand = g[u] + c
            if cand < g.get(v, math.inf):
                g[v] = cand
                parent[v] = u
                heapq.heappush(heap, (cand + h[v], counter, v))
                counter += 1
    return None


# --- paths ---------------------------------------------------------------------------

def path_length(path) -> float:
    """Sum of the Euclidean joint-space lengths (rad) of a path's segments (M, n).

    >>> path_length([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])
    6.0
    """
    path = as_finite_array(path, 'path', (None, None))
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def _greedy_shortcut(arm, obstacles, path, resolution, margin) -> np.ndarray:
    """From each kept waypoint jump to a far waypoint a free edge reaches: the goal if it
    can, else the farthest found by doubling then bisection (O(log M) checks a jump; free
    edges need not be monotone in the index, so it may not be the very farthest)."""
    def free(i: int, j: int) -> bool:
        return bool(_edges_free(arm, obstacles, path[i][None], path[j][None], resolution,
                                margin)[0])

    last = len(path) - 1
    out, i = [path[0]], 0
    while i < last:
        if free(i, last):
            j = last
        else:
            good, bad, step = i + 1, last, 2      # i -> i + 1 is an edge of the path
            while i + step < bad:
                if not free(i, i + step):
                    bad = i + step
                    break
                good = i + step
                step *= 2
            while bad - good > 1:
                mid = (good + bad) // 2
                good, bad = (mid, bad) if free(i, mid) else (good, mid)
            j = good
        out.append(path[j])
        i = j
    return np.array(out)


def _point_at(path: np.ndarray, cumulative: np.ndarray, u: float) -> tuple[int, np.ndarray]:
    i = int(np.clip(np.searchsorted(cumulative, u, side='right') - 1, 0, len(path) - 2))
    seg = cumulative[i + 1] - cumulative[i]
    w = 0.0 if seg == 0.0 else (u - cumulative[i]) / seg
    return i, path[i] + w * (path[i + 1] - path[i])


def shortcut_path(arm: ArmModel, obstacles: Obstacles, path, *,
                  resolution: float = DEFAULT_RESOLUTION, margin: float = 0.0,
                  iterations: int = DEFAULT_SHORTCUT_ITERATIONS, seed: int = 0) -> np.ndarray:
    """A shorter collision-free path (K, n) with the same ends as ``path`` (M, n).

    Every edge of ``path`` must be free (checked as :func:`robo_teleop.core.
    collision.edge_is_free` does); every edge of the result is. First a
    greedy pass from the start jumps to the farthest waypoint a free edge
    reaches, then ``iterations`` random shortcuts between two points on the
    path (drawn by arc length from a generator seeded with ``seed``) are
    kept when free. Long paths of small steps (a potential field's) shrink
    to a few waypoints in O(M log M) edge checks.

    >>> from robo_teleop.core.planning.collision import ArmModel, Obstacles
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> from robo_teleop.config.robot import load_chain
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> free = Obstacles.from_scene(scene_from_dict({}))
    >>> shortcut_path(arm, free, [[0.0] * 6, [1.0] + [0.0] * 5, [1.0, 1.0, 0, 0, 0, 0]])
    array([[0., 0., 0., 0., 0., 0.],
           [1., 1., 0., 0., 0., 0.]])
    """
    path = as_finite_array(path, 'path', (None, arm.chain.n))
    if len(path) < 2:
        raise ValueError(f'path needs at least 2 waypoints, got {len(path)}')
    resolution = _check_resolution(resolution)
    margin = _check_margin(margin)
    if int(iterations) != iterations or iterations < 0:
        raise ValueError(f'iterations must be an integer >= 0, got {iterations!r}')
    path = _greedy_shortcut(arm, obstacles, path, resolution, margin)
    rng = np.random.default_rng(seed)
    for _ in range(int(iterations)):
        if len(path) < 3:
            break
        cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0),
                                                                     axis=1))])
        u1, u2 = np.sort(rng.uniform(0.0, cumulative[-1], 2))
        i, a = _point_at(path, cumulative, u1)
        j, b = _point_at(path, cumulative, u2)
        if j <= i:
            continue
        if _edges_free(arm, obstacles, a[None], b[None], resolution, margin)[0]:
            path = np.vstack([path[:i + 1], a, b, path[j + 1:]])
            # Drop the zero-length steps a cut at a waypoint can leave.
            keep = np.r_[True, np.any(np.diff(path, axis=0) != 0.0, axis=1)]
            path = path[keep]
    return path


# --- the planner ---------------------------------------------------------------------------

def _knn_pairs(nodes: np.ndarray, k: int) -> np.ndarray:
    """Undirected pairs (i < j) joining each node to its k nearest, sorted."""
    N = len(nodes)
    k = min(k, N - 1)
    if k <= 0:
        return np.zeros((0, 2), dtype=int)
    sq = np.sum(nodes * nodes, axis=1)
    D = sq[:, None] + sq[None, :] - 2.0 * nodes @ nodes.T
    np.fill_diagonal(D, np.inf)
    # A stable sort keeps ties in index order, so the roadmap is reproducible.
    nearest = np.argsort(D, axis=1, kind='stable')[:, :k]
    rows = np.repeat(np.arange(N), k)
    pairs = np.sort(np.stack([rows, nearest.ravel()], axis=1), axis=1)
    return np.unique(pairs, axis=0)


def _edge_configs(A: np.ndarray, B: np.ndarray, resolution: float) -> int:
    return int(np.sum(np.maximum(1, np.ceil(np.max(np.abs(B - A), axis=1) / resolution)) + 1))


def prm_plan(arm: ArmModel, obstacles: Obstacles, q_start, q_goal, *,
             samples: int = DEFAULT_SAMPLES, max_samples: int = DEFAULT_MAX_SAMPLES,
             neighbours: int = DEFAULT_NEIGHBOURS, resolution: float = DEFAULT_RESOLUTION,
             margin: float = 0.0, seed: int = 0,
             shortcut_iterations: int = DEFAULT_SHORTCUT_ITERATIONS) -> PrmResult:
    """Collision-free joint-space path from ``q_start`` to ``q_goal`` (n,) by PRM.

    Samples come in batches of ``samples`` until start and goal are connected
    or ``max_samples`` have been drawn (the budget); each node is joined to
    its ``neighbours`` nearest. Edges are free when every configuration on
    them, ``resolution`` rad apart, clears the obstacles by more than
    ``margin`` m. Start or goal outside the joint limits raise ValueError;
    in collision, or not connected within the budget, give ``success=False``
    and the reason. The same ``seed`` gives the same result.

    >>> from robo_teleop.core.planning.collision import ArmModel, Obstacles
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> from robo_teleop.config.robot import load_chain
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> free = Obstacles.from_scene(scene_from_dict({}))
    >>> result = prm_plan(arm, free, np.zeros(6), np.full(6, 0.5))
    >>> result.success, len(result.path), result.samples  # the direct edge is free
    (True, 2, 0)
    """
    chain = arm.chain
    n = chain.n
    q_start = np.asarray(chain.check_q(q_start, 'q_start'))
    q_goal = np.asarray(chain.check_q(q_goal, 'q_goal'))
    for name, q in (('q_start', q_start), ('q_goal', q_goal)):
        if not chain.within_limits(q):
            bad = [j + 1 for j in range(n) if not chain.lower[j] <= q[j] <= chain.upper[j]]
            raise ValueError(f'{name} is outside the joint limits at joint(s) {bad}')
    samples = as_count(samples, 'samples', 1)
    max_samples = as_count(max_samples, 'max_samples', 0)
    neighbours = as_count(neighbours, 'neighbours', 1)
    resolution = _check_resolution(resolution)
    margin = _check_margin(margin)
    seed = as_count(seed, 'seed', 0)
    shortcut_iterations = as_count(shortcut_iterations, 'shortcut_iterations', 0)

    nodes = np.vstack([q_start, q_goal])
    clearance = _min_clearance(arm, obstacles, nodes)
    empty = Roadmap(nodes, np.zeros((0, 2), dtype=int), np.zeros(0))
    for name, c in zip(('start', 'goal'), clearance):
        if c <= margin:
            return PrmResult(False, f'the {name} configuration is in collision (clearance '
                             f'{c:.4g} m <= margin {margin:g} m)', None, None, empty, 0, 0, 2)
    checked: dict[tuple[int, int], bool] = {}
    edges_checked = 0
    configs = 2
    drawn = 0
    rng = np.random.default_rng(seed)
    while True:
        pairs = _knn_pairs(nodes, neighbours)
        if drawn == 0:
            # The direct edge first: the roadmap only matters when it is blocked.
            pairs = np.unique(np.vstack([pairs, [[_START, _GOAL]]]), axis=0)
        new = np.array([p for p in pairs.tolist() if tuple(p) not in checked],
                       dtype=int).reshape(-1, 2)
        if len(new):
            A, B = nodes[new[:, 0]], nodes[new[:, 1]]
            free = _edges_free(arm, obstacles, A, B, resolution, margin)
            edges_checked += len(new)
            configs += _edge_configs(A, B, resolution)
            checked.update(zip(map(tuple, new.tolist()), free.tolist()))
        good = np.array([p for p, ok in checked.items() if ok], dtype=int).reshape(-1, 2)
        costs = np.linalg.norm(nodes[good[:, 0]] - nodes[good[:, 1]], axis=1)
        roadmap = Roadmap(nodes, good, costs)
        route = shortest_path(nodes, good, costs, _START, _GOAL)
        if route is not None:
            raw = nodes[route]
            path = shortcut_path(arm, obstacles, raw, resolution=resolution, margin=margin,
                                 iterations=shortcut_iterations, seed=seed)
            return PrmResult(True, 'ok', path, raw, roadmap, drawn, edges_checked, configs)
        if drawn >= max_samples:
            reached = _reachable(len(nodes), good, _START)
            return PrmResult(False, f'no path within the budget of {max_samples} samples: '
                             f'{len(nodes) - 2} free nodes, {len(good)} free edges, the start '
                             f'reaches {reached - 1} other nodes but not the goal', None, None,
                             roadmap, drawn, edges_checked, configs)
        batch = min(samples, max_samples - drawn)
        Q = rng.uniform(chain.lower, chain.upper, (batch, n))
        drawn += batch
        configs += batch
        Q = Q[_min_clearance(arm, obstacles, Q, margin) > margin]
        nodes = np.vstack([nodes, Q])


def _reachable(N: int, edges: np.ndarray, start: int) -> int:
    adjacency: list[list[int]] = [[] for _ in range(N)]
    for a, b in edges.tolist():
        adjacency[a].append(b)
        adjacency[b].append(a)
    seen, stack = {start}, [start]
    while stack:
        for v in adjacency[stack.pop()]:
            if v not in seen:
                seen.add(v)
                stack.append(v)
    return len(seen)


# --- timing ----------------------------------------------------------------------------------

def path_to_trajectory(path, *, profile: str = 'quintic', v_max, a_max, t0: float = 0.0,
                       duration: float | None = None,
                       V: float | None = None) -> JointSpaceTrajectory:
    """Time a joint-space waypoint path (M, n): straight segments, rest to rest at each waypoint.

    Each segment ``q_a -> q_b`` runs on one time scaling ``s(t)`` of
    ``profile`` (every joint ``q_a + s (q_b - q_a)``, so it stays on the
    checked straight edge), the fastest one with every joint within its
    ``v_max`` (rad/s) and ``a_max`` (rad/s^2) (scalars or (n,)):
    ``|sdot| <= min_j v_max_j / |dq_j|``, ``|sddot| <= min_j a_max_j / |dq_j|``.
    A ``duration`` (s) stretches every segment by the same factor to that
    total; it must be at least the fastest total. ``V`` (rad/s, lspb only, a
    single segment with a ``duration``) is the cruise speed of the joint that
    moves most. Repeated waypoints are dropped; a path that does not move
    raises (t0 = tf).

    >>> traj = path_to_trajectory([[0.0, 0.0], [1.0, 2.0], [1.0, 0.0]], profile='cubic',
    ...                           v_max=3.0, a_max=100.0)
    >>> traj.duration, traj.positions[-1].tolist()  # 1.5 * 2 / 3 per segment
    (2.0, [1.0, 0.0])
    """
    path = as_finite_array(path, 'path', (None, None))
    n = path.shape[1]
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; known profiles: {", ".join(PROFILES)}')
    v = np.broadcast_to(as_finite_array(v_max, 'v_max'), (n,))
    a = np.broadcast_to(as_finite_array(a_max, 'a_max'), (n,))
    if np.any(v <= 0) or np.any(a <= 0):
        raise ValueError(f'v_max and a_max must be > 0, got {v}, {a}')
    t0 = as_finite_scalar(t0, 't0')
    keep = np.r_[True, np.any(np.diff(path, axis=0) != 0.0, axis=1)] if len(path) else []
    path = path[keep]
    if len(path) < 2:
        raise ValueError('the path does not move: start equals goal (t0 = tf)')
    steps = np.diff(path, axis=0)
    if V is not None and (len(steps) != 1 or duration is None or profile != 'lspb'):
        raise ValueError('V (cruise speed) applies to the lspb profile on a single segment '
                         'with a duration')
    scalings = []
    for dq in steps:
        moving = np.abs(dq) > 0.0
        sdot = float(np.min(v[moving] / np.abs(dq[moving])))
        sddot = float(np.min(a[moving] / np.abs(dq[moving])))
        scalings.append((sdot, sddot, limited_time_scaling(profile, sdot, sddot)))
    fastest = sum(s.duration for _, _, s in scalings)
    if duration is not None:
        duration = as_finite_scalar(duration, 'duration')
        if duration <= 0:
            raise ValueError(f'duration must be > 0 (t0 = tf is singular), got {duration:g}')
        if duration < fastest * (1 - 1e-12):
            raise ValueError(f'duration = {duration:g} s is too short: the joint limits need at '
                             f'least {fastest:.6g} s for this path')
        if profile == 'min_time' and duration > fastest * (1 + 1e-12):
            raise ValueError('min_time computes its own duration: use another profile for a '
                             'given duration')
        k = duration / fastest
        V_s = None
        if V is not None:
            lead = float(np.max(np.abs(steps[0])))
            V = as_finite_scalar(V, 'V')
            _check_lspb_speed(V, lead, duration, 'rad/s')
            V_s = V / lead
        if profile != 'min_time':
            scalings = [(sd, sdd, limited_time_scaling(profile, sd, sdd, duration=s.duration * k,
                                                       V=V_s))
                        for sd, sdd, s in scalings]
    times, coeffs = [t0], []
    for q_a, dq, (_, _, s) in zip(path[:-1], steps, scalings):
        start = times[-1]
        for b1, c in zip(s.breaks[1:], s.coeffs):
            block = dq[:, None] * c[None, :]
            block[:, 0] += q_a
            coeffs.append(block)
            times.append(start + b1)
        times[-1] = start + s.tf
    return JointSpaceTrajectory(np.array(times), np.array(coeffs))
