"""Artificial potential field planning in the workspace (Spong, Hutchinson & Vidyasagar).

``U(q) = U_att(q) + U_rep(q)`` acts on control points of the arm; each
workspace force ``F_i`` at a point ``o_i(q)`` becomes joint torques through
that point's linear Jacobian, ``tau = sum_i J_vi(q)^T F_i``, and the planner
descends ``U`` with normalised steps ``q <- q + alpha tau / ||tau||``.

Attraction pulls points fixed on the arm (the origins of the DH frames and
two points on the tool frame's x and y axes, so the tool's orientation is
pulled too) to where they are at the goal, ``e_i = o_i(q) - o_i(q_f)``:

- ``'parabolic'`` well: ``U = 1/2 zeta ||e||^2``, ``F = -zeta e``;
- ``'conic'`` well: ``U = zeta ||e||``, ``F = -zeta e / ||e||``;
- ``'combined'`` (Spong): parabolic within ``d`` of the goal, conic (with the
  same force at ``d``) beyond, ``F = -d zeta e / ||e||``.

Repulsion acts between every link capsule and every obstacle of
:mod:`robo_teleop.core.planning.collision`, at the floating control point of the link
nearest that obstacle, with ``rho`` the clearance and ``b`` the nearest point
of the obstacle (ERRATA, Spong)::

    F_rep = eta (1/rho - 1/rho0) (1/rho^2) grad rho   for rho <= rho0, else 0,
    grad rho = (o - b) / ||o - b||

zero at the border of the region of influence, unbounded at the surface.

Gradient descent stops in local minima. As in Spong's algorithm the planner
detects one when the configuration has not left a small region
(``stall_radius``) over the last ``stall_steps`` steps, and escapes with a
random walk of ``walk_steps`` steps of up to ``walk_size`` rad per joint
(seeded). Obstacles near the goal push the minimum of ``U`` off ``q_f``
itself, so at a local minimum within ``capture_radius`` of the goal a free
straight edge to it finishes first. It reports failure after ``max_random_walks`` walks or
``max_iterations`` steps. A step that would bring the arm within ``margin``
of an obstacle is halved, and refused after a few halvings (treated as a
local minimum).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.validation import (
    as_count,
    as_finite_array,
    as_finite_scalar,
    as_positive_scalar,
)
from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    _check_margin,
    _check_resolution,
    _edges_free,
    _min_clearance,
    link_clearances,
)

__all__ = [
    'ATTRACTIVE',
    'PotentialFieldResult',
    'attractive_force',
    'attractive_control_points',
    'point_jacobian',
    'potential_field_plan',
    'potential_field_torques',
    'repulsive_force',
]

ATTRACTIVE = ('parabolic', 'conic', 'combined')

DEFAULT_ALPHA = 0.01             # rad per step
DEFAULT_EPSILON = 0.03           # rad: ||q - q_f|| below this is the goal
DEFAULT_ZETA = 1.0
DEFAULT_D = 0.1                  # m, combined well: parabolic within, conic beyond
DEFAULT_ETA = 1e-4
DEFAULT_RHO0 = 0.15              # m, region of influence of an obstacle
DEFAULT_TOOL_AXIS_LENGTH = 0.1   # m, attractive points on the tool's x and y axes
DEFAULT_MAX_ITERATIONS = 3000
DEFAULT_STALL_STEPS = 30
DEFAULT_MAX_RANDOM_WALKS = 10
DEFAULT_WALK_STEPS = 20
#: At a local minimum this close (rad) to the goal, a free straight edge finishes.
DEFAULT_CAPTURE_RADIUS = 0.25
#: Clearances below this (m) count as this, so the repulsion stays finite.
RHO_MIN = 1e-4
_STEP_HALVINGS = 3


@dataclass(frozen=True, eq=False)
class PotentialFieldResult:
    """Outcome of :func:`potential_field_plan`.

    ``path`` (M, n) every configuration visited, from the start (to the goal
    on success); ``iterations`` gradient steps taken, ``random_walks`` escapes
    used, ``local_minima`` detected; ``reason`` says why it failed.
    """

    success: bool
    reason: str
    path: np.ndarray
    iterations: int
    random_walks: int
    local_minima: int


# --- forces ------------------------------------------------------------------------------

def attractive_force(o, o_goal, *, zeta: float = DEFAULT_ZETA, kind: str = 'combined',
                     d: float = DEFAULT_D) -> np.ndarray:
    """Attractive forces (P, 3) on points ``o`` (P, 3) towards ``o_goal`` (P, 3), m.

    ``kind`` is one of :data:`ATTRACTIVE` (see the module docstring); the
    conic force is 0 at the goal itself.

    >>> attractive_force([[0.3, 0.0, 0.0]], [[0.0, 0.0, 0.0]], kind='parabolic', zeta=2.0)
    array([[-0.6, -0. , -0. ]])
    >>> attractive_force([[0.3, 0.0, 0.0]], [[0.0, 0.0, 0.0]], kind='combined', d=0.1)
    array([[-0.1, -0. , -0. ]])
    """
    o = as_finite_array(o, 'o', (None, 3))
    o_goal = as_finite_array(o_goal, 'o_goal', o.shape)
    zeta = as_positive_scalar(zeta, 'zeta')
    d = as_positive_scalar(d, 'd')
    if kind not in ATTRACTIVE:
        raise ValueError(f'kind must be one of {ATTRACTIVE}, got {kind!r}')
    return _attractive(o, o_goal, zeta, kind, d)


def _attractive(o, o_goal, zeta, kind, d):
    e = o - o_goal
    if kind == 'parabolic':
        return -zeta * e
    norm = np.linalg.norm(e, axis=-1, keepdims=True)
    unit = np.divide(e, norm, out=np.zeros_like(e), where=norm > 0.0)
    if kind == 'conic':
        return -zeta * unit
    return np.where(norm <= d, -zeta * e, -d * zeta * unit)


def repulsive_force(rho, grad_rho, *, eta: float = DEFAULT_ETA,
                    rho0: float = DEFAULT_RHO0) -> np.ndarray:
    """Repulsive forces (P, 3) for clearances ``rho`` (P,) m and unit gradients
    ``grad_rho`` (P, 3) (ERRATA): ``eta (1/rho - 1/rho0) (1/rho^2) grad rho`` for
    ``rho <= rho0``, else 0. Clearances below :data:`RHO_MIN` count as it.

    >>> repulsive_force([0.05, 0.2], [[1.0, 0.0, 0.0]] * 2, eta=1e-3, rho0=0.1)
    array([[4., 0., 0.],
           [0., 0., 0.]])
    """
    rho = as_finite_array(rho, 'rho', (None,))
    grad_rho = as_finite_array(grad_rho, 'grad_rho', (len(rho), 3))
    eta = as_positive_scalar(eta, 'eta')
    rho0 = as_positive_scalar(rho0, 'rho0')
    return _repulsive(rho, grad_rho, eta, rho0)


def _repulsive(rho, grad_rho, eta, rho0):
    r = np.maximum(rho, RHO_MIN)
    magnitude = np.where(rho <= rho0, eta * (1.0 / r - 1.0 / rho0) / (r * r), 0.0)
    return magnitude[:, None] * grad_rho




# --- control points and their Jacobians -------------------------------------------------

def attractive_control_points(chain: SerialChain, *,
                              tool_axis_length: float = DEFAULT_TOOL_AXIS_LENGTH):
    """Attractive control points: ``(frames (P,), offsets (P, 3))``, point k fixed at
    ``offsets[k]`` (m) in frame ``frames[k]`` of ``fk_all(include_tool=True)``.

    The origins of frames 1..n and of the tool frame, and two points on the
    tool frame's x and y axes: together they fix the arm's posture and the
    tool's pose.

    >>> from robo_teleop.config.robot import load_chain
    >>> frames, offsets = attractive_control_points(load_chain('puma560'))
    >>> frames.tolist(), offsets[-1].tolist()
    ([1, 2, 3, 4, 5, 6, 7, 7, 7], [0.0, 0.1, 0.0])
    """
    L = as_positive_scalar(tool_axis_length, 'tool_axis_length')
    n = chain.n
    frames = np.array(list(range(1, n + 2)) + [n + 1, n + 1])
    offsets = np.zeros((len(frames), 3))
    offsets[-2, 0] = L
    offsets[-1, 1] = L
    return frames, offsets


def point_jacobian(chain: SerialChain, frames, point, link: int) -> np.ndarray:
    """Linear Jacobian J_v (3, n) of a point fixed to link ``link`` (1..n), m/rad.

    ``frames`` (n+2, 4, 4) from ``fk_all(q, include_tool=True)``, ``point``
    (3,) in the base frame. Column j <= link: ``z_{j-1} x (p - o_{j-1})`` for
    a revolute joint, ``z_{j-1}`` for a prismatic one; 0 beyond the link.

    >>> from robo_teleop.config.robot import load_chain
    >>> from robo_teleop.core.kinematics.jacobian import geometric_jacobian
    >>> puma = load_chain('puma560')
    >>> q = [0.1, -0.5, 0.3, 0.2, 0.7, -0.4]
    >>> F = puma.fk_all(q, include_tool=True)
    >>> bool(np.allclose(point_jacobian(puma, F, F[-1, :3, 3], 6),
    ...                  geometric_jacobian(puma, q)[:3]))
    True
    """
    frames = as_finite_array(frames, 'frames', (chain.n + 2, 4, 4))
    point = as_finite_array(point, 'point', (3,))
    if int(link) != link or not 1 <= link <= chain.n:
        raise ValueError(f'link must be an integer in [1, {chain.n}], got {link!r}')
    return _point_jacobian(chain, frames, point, int(link))


def _point_jacobian(chain: SerialChain, frames: np.ndarray, point: np.ndarray,
                    link: int) -> np.ndarray:
    J = np.zeros((3, chain.n))
    z = frames[:link, :3, 2]
    o = frames[:link, :3, 3]
    J[:, :link] = np.cross(z, point - o).T
    for j in range(link):
        if chain.joint_types[j] == 'prismatic':
            J[:, j] = z[j]
    return J


def _closest_on_obstacles(obstacles: Obstacles, points: np.ndarray) -> np.ndarray:
    """Closest obstacle points (L, O, 3) to ``points`` (L, O, 3) (obstacle k for column k)."""
    out = np.empty_like(points)
    B = len(obstacles.box_centres)
    if B:
        c, R, h = obstacles.box_centres, obstacles.box_rotations, obstacles.box_half_extents
        local = np.einsum('oji,loj->loi', R, points[:, :B] - c)
        out[:, :B] = np.einsum('oij,loj->loi', R, np.clip(local, -h, h)) + c
    if obstacles.count > B:
        c, r = obstacles.sphere_centres, obstacles.sphere_radii
        v = points[:, B:] - c
        norm = np.linalg.norm(v, axis=-1, keepdims=True)
        unit = np.divide(v, norm, out=np.zeros_like(v), where=norm > 0.0)
        out[:, B:] = c + r[:, None] * unit
    return out


def _torques(arm: ArmModel, obstacles: Obstacles, q: np.ndarray, goal_points: np.ndarray,
             control: tuple[np.ndarray, np.ndarray], zeta: float, kind: str, d: float,
             eta: float, rho0: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques (n,) and the attractive points' errors (P,) at ``q``."""
    chain = arm.chain
    if obstacles.count:
        rho, near, frames = link_clearances(arm, obstacles, q)
    else:
        frames = chain.fk_all(q, include_tool=True)
    points = _control_points(frames, control)
    F = _attractive(points, goal_points, zeta, kind, d)
    tau = np.zeros(chain.n)
    link_of_frame = np.minimum(np.maximum(control[0], 1), chain.n)
    for p, f, link in zip(points, F, link_of_frame):
        tau += _point_jacobian(chain, frames, p, int(link)).T @ f
    if obstacles.count:
        close = rho <= rho0
        if np.any(close):
            b = _closest_on_obstacles(obstacles, near)
            v = near - b
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            # Inside a box the nearest point is the axis point itself: push away from
            # the obstacle's centre instead.
            centres = np.concatenate([obstacles.box_centres, obstacles.sphere_centres])
            away = near - centres
            v = np.where(norm > 0.0, v, away)
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            grad = np.divide(v, norm, out=np.zeros_like(v), where=norm > 0.0)
            rows, cols = np.nonzero(close)
            F_rep = _repulsive(rho[rows, cols], grad[rows, cols], eta, rho0)
            for r, p, f in zip(rows, near[rows, cols], F_rep):
                link = int(arm.segment_links[r])
                tau += _point_jacobian(chain, frames, p, link).T @ f
    return tau, np.linalg.norm(points - goal_points, axis=1)


def _control_points(frames: np.ndarray, control: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    idx, offsets = control
    F = frames[idx]
    return F[:, :3, 3] + np.einsum('pij,pj->pi', F[:, :3, :3], offsets)


def potential_field_torques(arm: ArmModel, obstacles: Obstacles, q, q_goal, *,
                            zeta: float = DEFAULT_ZETA, attractive: str = 'combined',
                            d: float = DEFAULT_D, eta: float = DEFAULT_ETA,
                            rho0: float = DEFAULT_RHO0,
                            tool_axis_length: float = DEFAULT_TOOL_AXIS_LENGTH) -> np.ndarray:
    """``tau = sum J_v^T (F_att + F_rep)`` (n,) at ``q`` for the goal ``q_goal`` (n,).

    Equals ``-grad U(q)`` (each force is minus the gradient of its potential
    at its point, and J_v maps joint motion to that point's motion).

    >>> from robo_teleop.core.planning.collision import ArmModel, Obstacles
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> from robo_teleop.config.robot import load_chain
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> free = Obstacles.from_scene(scene_from_dict({}))
    >>> q = np.array([0.1, -0.5, 0.3, 0.2, 0.7, -0.4])
    >>> potential_field_torques(arm, free, q, q).tolist()  # at the goal, no force
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    chain = arm.chain
    q = np.asarray(chain.check_q(q))
    q_goal = np.asarray(chain.check_q(q_goal, 'q_goal'))
    if attractive not in ATTRACTIVE:
        raise ValueError(f'attractive must be one of {ATTRACTIVE}, got {attractive!r}')
    control = attractive_control_points(chain, tool_axis_length=tool_axis_length)
    goal_points = _control_points(chain.fk_all(q_goal, include_tool=True), control)
    tau, _ = _torques(arm, obstacles, q, goal_points, control, as_positive_scalar(zeta, 'zeta'),
                      attractive, as_positive_scalar(d, 'd'), as_positive_scalar(eta, 'eta'),
                      as_positive_scalar(rho0, 'rho0'))
    return tau


# --- the planner --------------------------------------------------------------------------

def potential_field_plan(arm: ArmModel, obstacles: Obstacles, q_start, q_goal, *,
                         alpha: float = DEFAULT_ALPHA, epsilon: float = DEFAULT_EPSILON,
                         zeta: float = DEFAULT_ZETA, attractive: str = 'combined',
                         d: float = DEFAULT_D, eta: float = DEFAULT_ETA,
                         rho0: float = DEFAULT_RHO0,
                         tool_axis_length: float = DEFAULT_TOOL_AXIS_LENGTH,
                         max_iterations: int = DEFAULT_MAX_ITERATIONS,
                         stall_steps: int = DEFAULT_STALL_STEPS,
                         stall_radius: float | None = None,
                         max_random_walks: int = DEFAULT_MAX_RANDOM_WALKS,
                         walk_steps: int = DEFAULT_WALK_STEPS,
                         walk_size: float | None = None,
                         capture_radius: float = DEFAULT_CAPTURE_RADIUS, margin: float = 0.0,
                         resolution: float = 0.02, seed: int = 0) -> PotentialFieldResult:
    """Descend the potential field from ``q_start`` to ``q_goal`` (n,) (Spong's algorithm).

    Steps ``q <- q + alpha tau / ||tau||`` (``alpha`` rad), clipped into the
    joint limits, until ``||q - q_goal|| < epsilon`` (then a last straight
    step to the goal, checked at ``resolution``). Local minima: no step left
    a ball of ``stall_radius`` (default ``3 alpha``) in ``stall_steps`` steps;
    one within ``capture_radius`` rad of the goal ends with a straight step to
    it if that edge is free; others are escaped by a random walk (``walk_steps`` steps of up to
    ``walk_size`` rad per joint, default ``5 alpha``; colliding steps are
    skipped), at most ``max_random_walks`` times. The other parameters are
    the potentials' (module docstring). Start or goal outside the limits
    raise ValueError; in collision, or not reached, give ``success=False``.

    >>> from robo_teleop.core.planning.collision import ArmModel, Obstacles
    >>> from robo_teleop.core.planning.scene import scene_from_dict
    >>> from robo_teleop.config.robot import load_chain
    >>> arm = ArmModel(load_chain('puma560'), [0.05] * 6)
    >>> free = Obstacles.from_scene(scene_from_dict({}))
    >>> q0 = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    >>> result = potential_field_plan(arm, free, q0, q0 + 0.3)
    >>> result.success, bool(np.allclose(result.path[-1], q0 + 0.3)), result.local_minima
    (True, True, 0)
    """
    chain = arm.chain
    n = chain.n
    q = np.asarray(chain.check_q(q_start, 'q_start'), dtype=float)
    q_goal = np.asarray(chain.check_q(q_goal, 'q_goal'), dtype=float)
    for name, value in (('q_start', q), ('q_goal', q_goal)):
        if not chain.within_limits(value):
            bad = [j + 1 for j in range(n)
                   if not chain.lower[j] <= value[j] <= chain.upper[j]]
            raise ValueError(f'{name} is outside the joint limits at joint(s) {bad}')
    alpha = as_positive_scalar(alpha, 'alpha')
    epsilon = as_positive_scalar(epsilon, 'epsilon')
    if attractive not in ATTRACTIVE:
        raise ValueError(f'attractive must be one of {ATTRACTIVE}, got {attractive!r}')
    zeta, d, eta, rho0 = (as_positive_scalar(v, k) for k, v in
                          (('zeta', zeta), ('d', d), ('eta', eta), ('rho0', rho0)))
    max_iterations = as_count(max_iterations, 'max_iterations', 1)
    stall_steps = as_count(stall_steps, 'stall_steps', 2)
    max_random_walks = as_count(max_random_walks, 'max_random_walks', 0)
    walk_steps = as_count(walk_steps, 'walk_steps', 1)
    stall_radius = 3.0 * alpha if stall_radius is None else as_positive_scalar(stall_radius,
                                                                      'stall_radius')
    walk_size = 5.0 * alpha if walk_size is None else as_positive_scalar(walk_size, 'walk_size')
    capture_radius = as_finite_scalar(capture_radius, 'capture_radius')
    if capture_radius < 0:
        raise ValueError(f'capture_radius must be >= 0, got {capture_radius:g}')
    margin = _check_margin(margin)
    resolution = _check_resolution(resolution)
    seed = as_count(seed, 'seed', 0)

    for name, value in (('start', q), ('goal', q_goal)):
        c = float(_min_clearance(arm, obstacles, value[None])[0])
        if c <= margin:
            return PotentialFieldResult(False, f'the {name} configuration is in collision '
                                        f'(clearance {c:.4g} m <= margin {margin:g} m)',
                                        q[None].copy(), 0, 0, 0)
    control = attractive_control_points(chain, tool_axis_length=tool_axis_length)
    goal_points = _control_points(chain.fk_all(q_goal, include_tool=True), control)
    rng = np.random.default_rng(seed)
    lower, upper = chain.lower, chain.upper
    path = [q.copy()]
    since_escape = 0          # steps since the start or the last random walk
    walks = minima = 0

    def free(qa: np.ndarray, qb: np.ndarray) -> bool:
        # The whole step is checked, so the path is a chain of free edges.
        return bool(_edges_free(arm, obstacles, qa[None], qb[None], resolution, margin)[0])

    for it in range(1, max_iterations + 1):
        if np.linalg.norm(q - q_goal) < epsilon:
            if _edges_free(arm, obstacles, q[None], q_goal[None], resolution, margin)[0]:
                path.append(q_goal.copy())
                return PotentialFieldResult(True, 'ok', np.array(path), it - 1, walks, minima)
        tau, _ = _torques(arm, obstacles, q, goal_points, control, zeta, attractive, d, eta,
                          rho0)
        norm = float(np.linalg.norm(tau))
        moved = False
        if norm > 0.0:
            step = alpha
            for _ in range(_STEP_HALVINGS + 1):
                qn = np.clip(q + step * tau / norm, lower, upper)
                if free(q, qn):
                    q, moved = qn, True
                    break
                step *= 0.5
        if moved:
            path.append(q.copy())
            since_escape += 1
        window = np.array(path[-stall_steps - 1:])
        stalled = not moved or (
            since_escape >= stall_steps
            and np.max(np.linalg.norm(window - window[0], axis=1)) < stall_radius)
        if stalled:
            minima += 1
            if np.linalg.norm(q - q_goal) <= capture_radius and _edges_free(
                    arm, obstacles, q[None], q_goal[None], resolution, margin)[0]:
                path.append(q_goal.copy())
                return PotentialFieldResult(True, 'ok', np.array(path), it, walks, minima)
            if walks >= max_random_walks:
                return PotentialFieldResult(
                    False, f'stuck in a local minimum after {walks} random walks (budget '
                    f'{max_random_walks}), {it} iterations: ||q - q_goal|| = '
                    f'{np.linalg.norm(q - q_goal):.3g} rad at q = {np.round(q, 3).tolist()}',
                    np.array(path), it, walks, minima)
            walks += 1
            for _ in range(walk_steps):
                qn = np.clip(q + rng.uniform(-walk_size, walk_size, n), lower, upper)
                if free(q, qn):
                    q = qn
                    path.append(q.copy())
            since_escape = 0
    return PotentialFieldResult(
        False, f'did not reach the goal within max_iterations = {max_iterations}: '
        f'||q - q_goal|| = {np.linalg.norm(q - q_goal):.3g} rad after {walks} random walks',
        np.array(path), max_iterations, walks, minima)
