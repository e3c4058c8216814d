"""A timed joint trajectory to a goal: the planner choice and the collision policy.

:func:`plan_joint_path` plans from a start configuration (the current joint
state, at rest) to a joint goal or a tool pose with one of :data:`PLANNERS`:

- ``direct``: one straight joint-space segment;
- ``cartesian``: a straight tool line with SLERP, solved by closed-form IK on
  one branch (:func:`~robo_teleop.core.planning.cartesian_path.cartesian_trajectory`);
  a joint goal must be the end of that line on the same branch;
- ``potential_field`` and ``prm``: in configuration space against the
  obstacles, the link capsules of ``link_radii`` along the DH frames; the
  potential field's many small steps are shortened
  (:func:`~robo_teleop.core.planning.prm.shortcut_path`) before timing.

A pose goal for a joint-space planner becomes joints by IK closest to the
start. The path is timed with ``profile``: the fastest within
``v_max_scale`` times the chain's joint velocity limits and ``a_max_scale``
times ``a_max`` (robot files have no acceleration limits), or over
``duration_s`` when it is > 0, for lspb optionally with the cruise speed
``lspb_speed`` (rad/s of the joint that moves most; m/s along a Cartesian
line). Joint-space paths are timed segment by segment, rest to rest at each
waypoint, so they stay on the straight edges that were checked. The result
is sampled every ``1 / sample_rate_hz`` s plus the end and checked against
the joint position, velocity and (except for ``linear``) acceleration limits.

Collision policy (with ``check_collisions``; without it the obstacles are
ignored): every configuration keeps a clearance of ``clearance_margin`` plus
the certified margin of ``check_resolution``
(:func:`~robo_teleop.core.planning.collision.certified_margin`), so an edge
checked at that resolution is free between its samples too. A start or goal
in collision is refused; so is a direct segment or a Cartesian line (every
step between its samples checked as a joint-space edge) that collides, and a
planner that finds no path within its budget. :func:`plan_line` solves and
checks a Cartesian line without timing it (for a path of poses).

Refusals are results, not exceptions: ``ok`` False and the ``reason``, also
for invalid settings and infeasible timings (the ``ValueError`` of the
timing functions).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from robo_teleop.core.kinematics.ik import ik_closest
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.params import param_field
from robo_teleop.core.planning.cartesian_path import cartesian_path, cartesian_trajectory
from robo_teleop.core.planning.collision import (
    ArmModel,
    Obstacles,
    arm_clearance,
    certified_margin,
    edges_free,
)
from robo_teleop.core.planning.multi_axis import JointSpaceTrajectory, TrajectoryPoints, to_points
from robo_teleop.core.planning.potential_field import ATTRACTIVE, potential_field_plan
from robo_teleop.core.planning.prm import path_to_trajectory, prm_plan, shortcut_path
from robo_teleop.core.planning.profiles import PROFILES

__all__ = [
    'PLANNERS',
    'PlanResult',
    'PlanSettings',
    'joint_limits_reason',
    'plan_joint_path',
    'plan_line',
]

PLANNERS = ('direct', 'cartesian', 'potential_field', 'prm')
#: A goal this close (rad, every joint) to the start is no motion (t0 = tf).
SAME_STATE_TOL = 1e-9
#: Sampled trajectories are checked against the limits with this relative slack.
LIMIT_SLACK = 1e-6
#: A goal's joints this close (rad) to the end of a Cartesian line are the same.
CARTESIAN_GOAL_TOL = 1e-6
#: Joint positions this far (rad) outside the limits fail the sampled trajectory's check.
_POSITION_SLACK = 1e-9
_NO_OBSTACLES = Obstacles.from_bodies([])


@dataclass(frozen=True, kw_only=True, eq=False)
class PlanSettings:
    """How to plan and time. The :func:`~robo_teleop.core.params.param_field` fields are
    trajectory_generator's parameters of that name, declared from here; ``a_max`` and
    ``link_radii`` (n,) have no default, they belong to the robot. Units: rad, s, m; see
    the module docstring for their use."""

    a_max: np.ndarray                       # (n,) rad/s^2 at a_max_scale = 1
    link_radii: np.ndarray                  # (n,) m, capsule radius of each link
    planner: str = param_field('direct', 'path planner', choices=PLANNERS)
    profile: str = param_field('quintic', 'time profile', choices=PROFILES)
    sample_rate_hz: float = param_field(100.0, 'trajectory point rate', 'Hz', range=(1.0, 1000.0))
    v_max_scale: float = param_field(0.5, "fraction of the robot's joint velocity limits",
                                     range=(0.01, 1.0))
    a_max_scale: float = param_field(1.0, 'fraction of a_max', range=(0.01, 1.0))
    duration_s: float = param_field(0.0, 'trajectory duration (0: as fast as the limits allow)',
                                    's', range=(0.0, 3600.0))
    lspb_speed: float = param_field(
        0.0, 'lspb cruise speed with duration_s (0: from the limits); rad/s of the joint '
        'that moves most, m/s on a Cartesian line', range=(0.0, 100.0))
    cartesian_v_max: float = param_field(0.1, 'tool speed limit on Cartesian lines', 'm/s',
                                         range=(0.001, 2.0))
    cartesian_a_max: float = param_field(0.5, 'tool acceleration limit on Cartesian lines', 'm/s^2',
                                         range=(0.001, 20.0))
    cartesian_w_max: float = param_field(0.5, 'tool angular speed limit', 'rad/s',
                                         range=(0.001, 10.0))
    cartesian_dw_max: float = param_field(2.0, 'tool angular acceleration limit', 'rad/s^2',
                                          range=(0.001, 100.0))
    cartesian_step_m: float = param_field(0.005, 'pose spacing of ~/plan paths', 'm',
                                          range=(0.0001, 0.5))
    singularity_tol: float = param_field(0.02, 'refuse lines whose singularity measures drop below',
                                         range=(0.0, 0.5))
    check_collisions: bool = param_field(True, 'check paths against the scene')
    clearance_margin: float = param_field(0.01,
        'clearance kept from obstacles on top of the certified margin', 'm', range=(0.0, 0.5))
    check_resolution: float = param_field(0.02, 'largest joint step between collision checks',
                                          'rad', range=(0.001, 0.5))
    prm_samples: int = param_field(200, 'PRM samples per batch', range=(1, 100000))
    prm_max_samples: int = param_field(2000, 'PRM budget: samples in all', range=(0, 1000000))
    prm_neighbours: int = param_field(10, 'PRM k nearest neighbours', range=(1, 100))
    prm_seed: int = param_field(0, 'PRM random seed', range=(0, 2 ** 31 - 1))
    prm_shortcut_iterations: int = param_field(50, 'random shortcut attempts', range=(0, 100000))
    pf_step: float = param_field(0.01, 'potential field step alpha', 'rad', range=(1e-4, 0.5))
    pf_attractive: str = param_field('combined', 'attractive well', choices=ATTRACTIVE)
    pf_zeta: float = param_field(1.0, 'attractive gain zeta', range=(1e-6, 1e6))
    pf_d: float = param_field(0.1, 'combined well: parabolic within this distance', 'm',
                              range=(1e-4, 10.0))
    pf_eta: float = param_field(1e-4, 'repulsive gain eta', range=(1e-12, 1e3))
    pf_rho0: float = param_field(0.15, 'repulsive region of influence', 'm', range=(1e-3, 2.0))
    pf_max_iterations: int = param_field(3000, 'potential field budget: steps', range=(1, 1000000))
    pf_max_random_walks: int = param_field(10, 'potential field budget: random walks',
                                           range=(0, 10000))
    pf_seed: int = param_field(0, 'random-walk seed', range=(0, 2 ** 31 - 1))

    def __post_init__(self) -> None:
        for name, value, known in (('planner', self.planner, PLANNERS),
                                   ('profile', self.profile, PROFILES),
                                   ('pf_attractive', self.pf_attractive, ATTRACTIVE)):
            if value not in known:
                raise ValueError(f'unknown {name} {value!r}; known: {", ".join(known)}')
        for name in ('a_max', 'link_radii'):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_parameters(cls, get: Callable[[str], object]) -> PlanSettings:
        """Every field read by its name, e.g. ``get=node.param``."""
        return cls(**{f.name: get(f.name) for f in fields(cls)})

    def joint_limits(self, chain: SerialChain) -> tuple[np.ndarray, np.ndarray]:
        """Joint velocity (rad/s) and acceleration (rad/s^2) limits (n,) for ``chain``."""
        return self.v_max_scale * chain.velocity_limit, self.a_max_scale * self.a_max

    def _timing(self) -> dict:
        if self.lspb_speed > 0 and (self.duration_s <= 0 or self.profile != 'lspb'):
            raise _Refusal('lspb_speed applies to profile lspb with duration_s > 0')
        return {'duration': self.duration_s if self.duration_s > 0 else None,
                'V': self.lspb_speed if self.lspb_speed > 0 else None}


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The outcome of :func:`plan_joint_path` or :func:`plan_line`.

    ``ok`` False: ``reason`` says why and the arrays are None. Otherwise
    ``path`` (K, n) rad holds the joint knots (the planner's waypoints, the
    Cartesian line's IK solutions), ``trajectory`` their timing and ``points``
    its samples (:func:`plan_joint_path`), or ``poses`` (K, 4, 4) the line's
    tool poses (:func:`plan_line`). The collision check: ``collisions_checked``
    (False with ``check_collisions`` off or no obstacles), the clearance
    ``margin`` (m) it kept and ``clearance``, the smallest clearance (m) at the
    knots (+inf unchecked, NaN when refused).
    """

    ok: bool
    reason: str
    planner: str
    path: np.ndarray | None = None
    trajectory: JointSpaceTrajectory | None = None
    points: TrajectoryPoints | None = None
    poses: np.ndarray | None = None
    collisions_checked: bool = False
    margin: float = math.nan
    clearance: float = math.nan

    @property
    def duration(self) -> float:
        """The trajectory's duration (s); 0 without one."""
        return self.trajectory.duration if self.trajectory is not None else 0.0


class _Refusal(Exception):
    """A goal that cannot be planned: the message is the reason."""


@dataclass(frozen=True, eq=False)
class _World:
    """The collision policy's inputs: the capsules, the obstacles checked, the edge
    resolution (rad) and the clearance margin (m) kept."""

    arm: ArmModel
    obstacles: Obstacles
    resolution: float
    margin: float

    @classmethod
    def make(cls, chain: SerialChain, obstacles: Obstacles, s: PlanSettings) -> _World:
        arm = ArmModel(chain, s.link_radii)
        margin = s.clearance_margin + certified_margin(arm, s.check_resolution)
        return cls(arm, obstacles if s.check_collisions else _NO_OBSTACLES,
                   s.check_resolution, margin)

    def check_clear(self, q_start: np.ndarray, q_goal: np.ndarray) -> None:
        for what, q in (('start', q_start), ('goal', q_goal)):
            c = arm_clearance(self.arm, self.obstacles, q)
            if c <= self.margin:
                raise _Refusal(f'the {what} configuration is in collision with the scene '
                               f'(clearance {c:.3g} m <= margin {self.margin:.3g} m)')

    def edges_free(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return edges_free(self.arm, self.obstacles, A, B, resolution=self.resolution,
                          margin=self.margin)

    def check_line(self, Q: np.ndarray) -> None:
        """Every step between consecutive samples ``Q`` (K, n), checked as an edge."""
        if self.obstacles.count == 0:
            return
        self.check_clear(Q[0], Q[-1])
        free = self.edges_free(Q[:-1], Q[1:])
        if not np.all(free):
            k = int(np.argmin(free))
            raise _Refusal(f'cartesian: the line collides with the scene (clearance margin '
                           f'{self.margin:.3g} m) after {k} of {len(Q) - 1} steps')

    def result(self, planner: str, path: np.ndarray, **arrays) -> PlanResult:
        return PlanResult(True, '', planner, path, collisions_checked=self.obstacles.count > 0,
                          margin=self.margin,
                          clearance=float(np.min(arm_clearance(self.arm, self.obstacles, path))),
                          **arrays)


def joint_limits_reason(chain: SerialChain, q, what: str) -> str | None:
    """Why ``q`` (n,) rad is outside ``chain``'s joint limits (``what`` names it), or None.

    >>> from robo_teleop.config.robot import load_chain
    >>> joint_limits_reason(load_chain('puma560'), [0.0, 2.5, 0.0, 0.0, 0.0, 0.0], 'goal')
    'goal is outside the joint limits: joint_2 = 2.5 not in [-1.92, 1.92] rad'
    """
    q = np.asarray(q, dtype=float)
    outside = [f'{chain.joint_names[i]} = {q[i]:.4g} not in [{chain.lower[i]:.4g}, '
               f'{chain.upper[i]:.4g}]' for i in range(chain.n)
               if not chain.lower[i] <= q[i] <= chain.upper[i]]
    return f'{what} is outside the joint limits: {"; ".join(outside)} rad' if outside else None


def _within_limits(chain: SerialChain, q, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (chain.n,):
        raise ValueError(f'{what} must have shape ({chain.n},), got {q.shape}')
    reason = joint_limits_reason(chain, q, what)
    if reason:
        raise _Refusal(reason)
    return q


def plan_joint_path(chain: SerialChain, obstacles: Obstacles, q_start, *, q_goal=None,
                    T_goal=None, settings: PlanSettings,
                    start_label: str = 'the current joint state') -> PlanResult:
    """Plan, time, sample and check a trajectory from ``q_start`` (n,) rad, at rest, to
    ``q_goal`` (n,) rad or the tool pose ``T_goal`` (4, 4) in the base frame (m).

    ``obstacles`` are the scene's; ``settings.planner`` picks the planner and
    ``start_label`` names the start in refusals. Returns a :class:`PlanResult`
    whose ``points`` start at ``q_start`` (``time_from_start`` 0) and end at the goal.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> settings = PlanSettings(a_max=[3.0] * 6, link_radii=[0.05] * 6)
    >>> q0 = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    >>> plan = plan_joint_path(puma, Obstacles.from_bodies([]), q0, q_goal=q0 + 0.2,
    ...                        settings=settings)
    >>> # quintic, acceleration-bound: T = sqrt(10 / sqrt(3) * 0.2 rad / 3 rad/s^2)
    >>> plan.ok, plan.path.shape, plan.points.positions.shape, round(plan.duration, 3)
    (True, (2, 6), (64, 6), 0.62)
    >>> plan_joint_path(puma, Obstacles.from_bodies([]), q0, q_goal=q0,
    ...                 settings=settings).reason
    'the goal equals the current joint state: nothing to move (t0 = tf)'
    """
    if (q_goal is None) == (T_goal is None):
        raise TypeError('give one of q_goal and T_goal')
    s = settings
    try:
        world = _World.make(chain, obstacles, s)
        q0 = _within_limits(chain, q_start, start_label)
        if T_goal is not None and s.planner == 'cartesian':
            traj = _cartesian(chain, world, s, q0, np.asarray(T_goal, dtype=float))
        else:
            if T_goal is None:
                q_goal = _within_limits(chain, q_goal, 'goal')
            else:
                ik = ik_closest(chain, T_goal, q0)
                if not ik.success:
                    raise _Refusal(f'goal pose: {ik.reason}')
                q_goal = ik.q
            if np.max(np.abs(q_goal - q0)) <= SAME_STATE_TOL:
                raise _Refusal(f'the goal equals {start_label}: nothing to move (t0 = tf)')
            if s.planner == 'cartesian':
                traj = _cartesian(chain, world, s, q0, chain.fk(q_goal), q_goal)
            else:
                path = _joint_path(world, s, q0, q_goal)
                v, a = s.joint_limits(chain)
                traj = path_to_trajectory(path, profile=s.profile, v_max=v, a_max=a,
                                          **s._timing())
        points = _checked_points(chain, s, traj)
    except (_Refusal, ValueError) as exc:
        return PlanResult(False, str(exc), s.planner)
    return world.result(s.planner, traj.positions if s.planner == 'cartesian' else path,
                        trajectory=traj, points=points)


def plan_line(chain: SerialChain, obstacles: Obstacles, T_goal, *, q_seed,
              settings: PlanSettings, T_start=None) -> PlanResult:
    """A straight tool line from ``T_start`` (4, 4) (None: the tool pose at ``q_seed``) to
    ``T_goal`` (4, 4), poses every ``cartesian_step_m`` m solved on the IK branch of
    ``q_seed`` (n,) rad, clear of singularities (``singularity_tol``) and of ``obstacles``.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q0 = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    >>> T_goal = puma.fk(q0); T_goal[:3, 3] += [0.0, 0.1, 0.0]
    >>> line = plan_line(puma, Obstacles.from_bodies([]), T_goal, q_seed=q0,
    ...                  settings=PlanSettings(a_max=[3.0] * 6, link_radii=[0.05] * 6))
    >>> line.ok, line.poses.shape, line.path.shape  # 0.1 m / 5 mm
    (True, (21, 4, 4), (21, 6))
    """
    try:
        world = _World.make(chain, obstacles, settings)
        q_seed = np.asarray(q_seed, dtype=float)
        if T_start is None:
            T_start = chain.fk(q_seed)
        path = cartesian_path(chain, T_start, T_goal, q_seed, max_step=settings.cartesian_step_m,
                              singularity_tol=settings.singularity_tol)
        if not path.success:
            raise _Refusal(path.reason)
        world.check_line(path.q)
    except (_Refusal, ValueError) as exc:
        return PlanResult(False, str(exc), 'cartesian')
    return world.result('cartesian', path.q, poses=path.poses)


def _joint_path(world: _World, s: PlanSettings, q0: np.ndarray, q_goal: np.ndarray):
    """Waypoints (K, n) from ``q0`` to ``q_goal`` whose straight edges are free."""
    arm, obstacles, resolution, margin = world.arm, world.obstacles, world.resolution, \
        world.margin
    if s.planner == 'direct':
        world.check_clear(q0, q_goal)
        if not world.edges_free(q0[None], q_goal[None])[0]:
            raise _Refusal('the direct joint-space path collides with the scene (clearance '
                           f'margin {margin:.3g} m): use planner prm or potential_field')
        return np.array([q0, q_goal])
    if s.planner == 'prm':
        result = prm_plan(arm, obstacles, q0, q_goal, samples=s.prm_samples,
                          max_samples=s.prm_max_samples, neighbours=s.prm_neighbours,
                          resolution=resolution, margin=margin, seed=s.prm_seed,
                          shortcut_iterations=s.prm_shortcut_iterations)
        if not result.success:
            raise _Refusal(f'prm: {result.reason}')
        return result.path
    result = potential_field_plan(
        arm, obstacles, q0, q_goal, alpha=s.pf_step, attractive=s.pf_attractive,
        zeta=s.pf_zeta, d=s.pf_d, eta=s.pf_eta, rho0=s.pf_rho0,
        max_iterations=s.pf_max_iterations, max_random_walks=s.pf_max_random_walks,
        margin=margin, resolution=resolution, seed=s.pf_seed)
    if not result.success:
        raise _Refusal(f'potential_field: {result.reason}')
    # Thousands of small steps would each be a rest-to-rest segment: shorten first.
    return shortcut_path(arm, obstacles, result.path, resolution=resolution, margin=margin,
                         iterations=s.prm_shortcut_iterations, seed=s.pf_seed)


def _cartesian(chain: SerialChain, world: _World, s: PlanSettings, q0: np.ndarray,
               T_goal: np.ndarray, q_goal: np.ndarray | None = None) -> JointSpaceTrajectory:
    """A timed straight tool line from the pose at ``q0``; with ``q_goal``, it must end there."""
    v, a = s.joint_limits(chain)
    out = cartesian_trajectory(
        chain, chain.fk(q0), T_goal, q0, profile=s.profile, v_max=s.cartesian_v_max,
        a_max=s.cartesian_a_max, w_max=s.cartesian_w_max, dw_max=s.cartesian_dw_max,
        joint_v_max=v, joint_a_max=a, rate_hz=s.sample_rate_hz,
        singularity_tol=s.singularity_tol, **s._timing())
    if not out.success:
        raise _Refusal(f'cartesian: {out.reason}')
    traj = out.trajectory
    if q_goal is not None and np.max(np.abs(traj.positions[-1] - q_goal)) > CARTESIAN_GOAL_TOL:
        raise _Refusal('cartesian: the straight line ends on another IK solution than the '
                       f'goal joints ({np.round(traj.positions[-1], 4).tolist()} rad): '
                       'use planner direct for this goal')
    world.check_line(traj.positions)
    return traj


def _checked_points(chain: SerialChain, s: PlanSettings,
                    traj: JointSpaceTrajectory) -> TrajectoryPoints:
    """Samples every ``1 / sample_rate_hz`` s plus the end, within the joint limits."""
    points = to_points(traj, s.sample_rate_hz)
    v, a = s.joint_limits(chain)
    pos = points.positions
    if np.any(pos < chain.lower - _POSITION_SLACK) or np.any(pos > chain.upper + _POSITION_SLACK):
        raise _Refusal('the trajectory leaves the joint limits (internal check)')
    if np.any(np.abs(points.velocities) > v * (1 + LIMIT_SLACK)):
        raise _Refusal('the trajectory exceeds the velocity limits (internal check)')
    if s.profile != 'linear' and np.any(np.abs(points.accelerations) > a * (1 + LIMIT_SLACK)):
        raise _Refusal('the trajectory exceeds the acceleration limits (internal check)')
    return points
