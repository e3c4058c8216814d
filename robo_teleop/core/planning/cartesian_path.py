"""Cartesian straight-line motion: position on a line, orientation by SLERP, joints by IK.

The tool moves from pose ``T0 = (R0, p0)`` to ``Tf = (Rf, pf)`` along::

    p(s) = p0 + s (pf - p0),    R(s) = slerp(R0, Rf, s),    s in [0, 1]

(:func:`line_poses`). SLERP turns about one fixed axis at a constant rate, so
the tool twist is ``[sdot (pf - p0); sdot theta k]`` with ``theta k`` the
rotation vector of ``Rf R0^T``. :func:`cartesian_path` samples the line and
solves each pose with the closed-form IK (:func:`robo_teleop.core.kinematics.ik.ik_closest`)
seeded by the previous solution, and refuses the line (``success=False``
with the reason) where a pose is unreachable, the solution leaves the start's
IK branch, a joint jumps, or the arm comes near a shoulder, elbow or wrist
singularity (:func:`robo_teleop.core.kinematics.jacobian.singularities`).

Time: :func:`limited_time_scaling` gives the fastest ``s(t)`` of a profile
under limits on ``sdot`` and ``sddot`` (or checks a requested duration);
:func:`cartesian_trajectory` takes those limits from the linear and angular
speed and acceleration limits, samples ``s(t)`` at a fixed rate, and gives
joint velocities ``qd = J^-1 xi`` and accelerations ``qdd = J^-1 (xi_dot -
J_dot qd)`` at each sample; if a joint would exceed its own limits the whole
motion is slowed down uniformly (``s(t / k)``), which keeps the path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.kinematics.ik import ik_closest, ik_decoupled
from robo_teleop.core.kinematics.jacobian import geometric_jacobian, singularities
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.quaternions import quat_slerp, quat_to_rot, rot_to_quat
from robo_teleop.core.math.rotations import rot_to_rotvec
from robo_teleop.core.math.transforms import check_transform
from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, as_positive_scalar
from robo_teleop.core.planning.multi_axis import (
    JointSpaceTrajectory,
    knots_to_trajectory,
    min_duration,
)
from robo_teleop.core.planning.profiles import PROFILES, Profile, lspb_profile, time_scaling

__all__ = [
    'CartesianPath',
    'CartesianTrajectory',
    'cartesian_path',
    'cartesian_trajectory',
    'limited_time_scaling',
    'line_poses',
]

#: Position step (m) and rotation step (rad) between samples of a checked line.
DEFAULT_MAX_STEP = 0.005
DEFAULT_MAX_ANGLE_STEP = 0.02
#: Singularity measures (dimensionless, see core.jacobian.singularities) below
#: this refuse a line: |sin| of about 1.1 deg from the wrist singularity.
DEFAULT_SINGULARITY_TOL = 0.02
#: Largest joint change (rad) between neighbouring samples: more is a flip.
DEFAULT_MAX_JOINT_STEP = 0.2
#: Step (s) of the central difference that gives J_dot qd.
_JDOT_STEP = 1e-6
#: Relative margin when slowing a motion down to its joint limits.
_STRETCH_MARGIN = 1e-6
_MAX_STRETCHES = 8


@dataclass(frozen=True, eq=False)
class CartesianPath:
    """Samples of a straight tool line and their joint values.

    ``s`` (M,), ``poses`` (M, 4, 4) in the base frame, ``q`` (K, n) the IK
    solutions of the first K samples (K = M on success), all on ``branch``.
    On failure ``reason`` says why and ``failed_at`` is the ``s`` where;
    ``min_singularity_measure`` is the smallest shoulder/elbow/wrist measure
    met on the solved samples.
    """

    success: bool
    reason: str
    s: np.ndarray
    poses: np.ndarray
    q: np.ndarray
    branch: tuple[str, str, str] | None
    failed_at: float | None = None
    min_singularity_measure: float = math.inf


@dataclass(frozen=True, eq=False)
class CartesianTrajectory:
    """A timed straight line: ``trajectory`` (knots at the sample rate, quintic
    Hermite between them, as a trajectory controller executes it) and the
    checked ``path``. ``success``/``reason`` as for :class:`CartesianPath`;
    ``trajectory`` is None on failure. ``stretch`` >= 1 is how much the motion
    was slowed down to keep the joints within their limits."""

    success: bool
    reason: str
    trajectory: JointSpaceTrajectory | None
    path: CartesianPath
    scaling: Profile | None = None
    stretch: float = 1.0


# --- geometry -----------------------------------------------------------------------

def _ends(T_start, T_goal):
    T0 = check_transform(T_start, 'T_start')
    Tf = check_transform(T_goal, 'T_goal')
    return T0, Tf


def _line_poses(T0: np.ndarray, Tf: np.ndarray, s: np.ndarray) -> np.ndarray:
    q0 = rot_to_quat(T0[:3, :3])
    qf = rot_to_quat(Tf[:3, :3])
    quats = quat_slerp(q0, qf, s)
    poses = np.zeros((len(s), 4, 4))
    poses[:, 3, 3] = 1.0
    poses[:, :3, 3] = T0[:3, 3] + s[:, None] * (Tf[:3, 3] - T0[:3, 3])
    for k, quat in enumerate(quats):
        poses[k, :3, :3] = quat_to_rot(quat)
    return poses


def line_poses(T_start, T_goal, s) -> np.ndarray:
    """Poses (M, 4, 4) at path parameters ``s`` (M,) in [0, 1]: a straight line in
    position, SLERP in orientation.

    >>> from robo_teleop.core.math.transforms import make_transform
    >>> from robo_teleop.core.math.rotations import rot_z
    >>> P = line_poses(np.eye(4), make_transform(rot_z(1.0), [1.0, 2.0, 0.0]), [0.0, 0.5])
    >>> P[1, :3, 3].tolist(), bool(np.allclose(P[1, :3, :3], rot_z(0.5)))
    ([0.5, 1.0, 0.0], True)
    """
    T0, Tf = _ends(T_start, T_goal)
    s = as_finite_array(s, 's', (None,))
    if np.any(s < 0) or np.any(s > 1):
        raise ValueError(f's must lie in [0, 1], got {s}')
    return _line_poses(T0, Tf, s)


def _extent(T0: np.ndarray, Tf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (3,) m and rotation vector (3,) rad (base frame) of the line."""
    return Tf[:3, 3] - T0[:3, 3], rot_to_rotvec(Tf[:3, :3] @ T0[:3, :3].T)




def _failed(reason: str, s, poses, qs, branch, at, measure, n) -> CartesianPath:
    q = np.array(qs).reshape(len(qs), n)
    return CartesianPath(False, reason, s, poses, q, branch, at, measure)


def _branch_blocked(chain: SerialChain, T: np.ndarray, branch) -> str:
    """Why the IK left ``branch`` at pose ``T``: the joint that leaves its limits there."""
    for sol in ik_decoupled(chain, T):
        if sol.branch == tuple(branch) and not sol.within_limits:
            out = [j + 1 for j in range(chain.n)
                   if not chain.lower[j] <= sol.q[j] <= chain.upper[j]]
            joints = ', '.join(str(j) for j in out) or '?'
            return f'the {"/".join(branch)} IK branch hits the limits of joint {joints}'
    return f'the line leaves the {"/".join(branch)} IK branch'


def _solve_line(chain: SerialChain, poses: np.ndarray, s: np.ndarray, q_seed: np.ndarray, *,
                singularity_tol: float, max_joint_step: float) -> CartesianPath:
    qs: list[np.ndarray] = []
    branch = None
    measure = math.inf
    q_prev = q_seed
    for k, (sk, T) in enumerate(zip(s, poses)):
        result = ik_closest(chain, T, q_prev)
        where = f'at s = {sk:.4g} (tool at {np.round(T[:3, 3], 4).tolist()} m)'
        if not result.success:
            return _failed(f'unreachable {where}: {result.reason}', s, poses, qs, branch,
                           float(sk), measure, chain.n)
        if branch is None:
            branch = result.branch
        elif result.branch != branch:
            return _failed(f'{_branch_blocked(chain, T, branch)} {where}; only the '
                           f'{"/".join(result.branch)} branch reaches it', s, poses, qs,
                           branch, float(sk), measure, chain.n)
        sing = singularities(chain, result.q, tol=singularity_tol)
        measures = {n: getattr(sing, n + '_measure') for n in ('shoulder', 'elbow', 'wrist')}
        measure = min(measure, *measures.values())
        if sing.any:
            values = ', '.join(f'{n} {measures[n]:.3g}' for n in sing.names)
            return _failed(f'the line passes near the {" and ".join(sing.names)} singularity '
                           f'{where}: measure {values} < singularity_tol = '
                           f'{singularity_tol:g}', s, poses, qs, branch, float(sk), measure,
                           chain.n)
        if k > 0:
            jump = np.abs(result.q - q_prev)
            j = int(np.argmax(jump))
            if jump[j] > max_joint_step:
                nearest = min(measures, key=measures.get)
                return _failed(f'joint {j + 1} jumps by {jump[j]:.3g} rad {where}, more than '
                               f'max_joint_step = {max_joint_step:g} rad: a flip near the '
                               f'{nearest} singularity (measure {measures[nearest]:.3g})',
                               s, poses, qs, branch, float(sk), measure, chain.n)
        qs.append(result.q)
        q_prev = result.q
    return CartesianPath(True, 'ok', s, poses, np.array(qs), branch, None, measure)


def cartesian_path(chain: SerialChain, T_start, T_goal, q_seed, *,
                   max_step: float = DEFAULT_MAX_STEP,
                   max_angle_step: float = DEFAULT_MAX_ANGLE_STEP,
                   singularity_tol: float = DEFAULT_SINGULARITY_TOL,
                   max_joint_step: float = DEFAULT_MAX_JOINT_STEP) -> CartesianPath:
    """Sample the straight line ``T_start`` -> ``T_goal`` (4, 4) and solve it on one IK branch.

    Samples are evenly spaced in ``s`` and at most ``max_step`` m and
    ``max_angle_step`` rad apart. The first is solved with ``q_seed`` (n,)
    as the seed (pass the current joint values when ``T_start`` is the
    current pose: the solution then equals them), which fixes the branch;
    each next one is seeded with the previous solution. Unreachable poses,
    a branch change, a joint step above ``max_joint_step`` rad or a
    singularity measure below ``singularity_tol`` end it with
    ``success=False`` and the reason.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q0 = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    >>> T0 = puma.fk(q0); Tf = T0.copy(); Tf[:3, 3] += [0.05, 0.1, 0.0]
    >>> path = cartesian_path(puma, T0, Tf, q0)
    >>> path.success, len(path.s), bool(np.allclose(path.q[0], q0))  # 1 + ceil(0.1118 / 0.005)
    (True, 24, True)
    """
    T0, Tf = _ends(T_start, T_goal)
    q_seed = np.asarray(chain.check_q(q_seed, 'q_seed'))
    max_step = as_positive_scalar(max_step, 'max_step')
    max_angle_step = as_positive_scalar(max_angle_step, 'max_angle_step')
    singularity_tol = as_finite_scalar(singularity_tol, 'singularity_tol')
    if singularity_tol < 0:
        raise ValueError(f'singularity_tol must be >= 0, got {singularity_tol:g}')
    max_joint_step = as_positive_scalar(max_joint_step, 'max_joint_step')
    dp, rotvec = _extent(T0, Tf)
    # The slack keeps an exact multiple of the step (up to rounding) from adding a sample.
    M = 1 + max(1, math.ceil(np.linalg.norm(dp) / max_step * (1 - 1e-12)),
                math.ceil(np.linalg.norm(rotvec) / max_angle_step * (1 - 1e-12)))
    s = np.linspace(0.0, 1.0, M)
    return _solve_line(chain, _line_poses(T0, Tf, s), s, q_seed,
                       singularity_tol=singularity_tol, max_joint_step=max_joint_step)


# --- time ------------------------------------------------------------------------------

def limited_time_scaling(profile: str, sdot_max: float, sddot_max: float, *,
                         duration: float | None = None, V: float | None = None) -> Profile:
    """Time scaling ``s(t)`` from 0 to 1 of ``profile`` with ``|sdot| <= sdot_max`` (1/s)
    and ``|sddot| <= sddot_max`` (1/s^2).

    With ``duration=None`` it is the fastest one (its duration is
    :func:`robo_teleop.core.planning.multi_axis.min_duration` of a unit move; 'lspb'
    is then the minimum-time trapezoid). A given ``duration`` (s) must be at
    least that long; for 'lspb' a cruise speed ``V`` (1/s) may be given with
    it (feasible for ``1/T < V <= 2/T``, ERRATA), else the blend
    acceleration is ``sddot_max``. 'min_time' takes no duration. The
    'linear' profile jumps to its speed at the ends, so ``sddot_max`` does
    not bound it.

    >>> s = limited_time_scaling('quintic', 1.0, 10.0)
    >>> s.duration  # 15/8 / sdot_max, since sqrt(5.77 / 10) < 1.875
    1.875
    >>> limited_time_scaling('lspb', 1.0, 10.0, duration=1.5, V=0.5)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: V = 0.5 is too small for an LSPB: it must lie in (|qf - q0|/T, ...
    """
    if profile not in PROFILES:
        raise ValueError(f'unknown profile {profile!r}; known profiles: {", ".join(PROFILES)}')
    sdot_max = as_positive_scalar(sdot_max, 'sdot_max')
    sddot_max = as_positive_scalar(sddot_max, 'sddot_max')
    T_min = float(min_duration(profile, 1.0, sdot_max, sddot_max))
    if V is not None and (profile != 'lspb' or duration is None):
        raise ValueError('V (cruise speed) applies only to the lspb profile with a duration')
    if duration is None:
        if profile == 'min_time':
            return time_scaling('min_time', v_max=sdot_max, a_max=sddot_max)
        if profile == 'lspb':
            return lspb_profile(0.0, 1.0, 0.0, T_min, acceleration=sddot_max)
        return time_scaling(profile, T_min)
    if profile == 'min_time':
        raise ValueError('min_time computes its own duration: pass duration=None')
    duration = as_finite_scalar(duration, 'duration')
    if duration <= 0:
        raise ValueError(f'duration must be > 0 (t0 = tf is singular), got {duration:g}')
    if duration < T_min * (1 - 1e-12):
        raise ValueError(f'duration = {duration:g} s is too short: the limits need at least '
                         f'{T_min:.6g} s for this motion')
    if profile == 'lspb':
        s = (lspb_profile(0.0, 1.0, 0.0, duration, V=V) if V is not None else
             lspb_profile(0.0, 1.0, 0.0, duration, acceleration=sddot_max))
        peak_v, peak_a = s.params['V'], s.params['acceleration']
        if peak_v > sdot_max * (1 + 1e-9) or peak_a > sddot_max * (1 + 1e-9):
            raise ValueError(f'lspb with V = {peak_v:.6g} 1/s over {duration:g} s needs blend '
                             f'acceleration {peak_a:.6g} 1/s^2: beyond the limits '
                             f'{sdot_max:.6g} 1/s, {sddot_max:.6g} 1/s^2')
        return s
    return time_scaling(profile, duration)


def _check_lspb_speed(V: float, extent: float, T: float, unit: str) -> None:
    """ERRATA: an LSPB blend exists only for ``extent / T < V <= 2 extent / T``."""
    lo, hi = extent / T, 2.0 * extent / T
    interval = f'({lo:.6g}, {hi:.6g}] {unit} for {extent:.6g} over T = {T:g} s'
    if T > 0 and V <= lo:
        raise ValueError(f'lspb speed V = {V:g} {unit} is too small for an LSPB: it must lie '
                         f'in {interval}')
    if T > 0 and V > hi * (1 + 1e-12):
        raise ValueError(f'lspb speed V = {V:g} {unit} is too large for an LSPB: it must lie '
                         f'in {interval} (the upper bound is bang-bang)')


def _stretched(s: Profile, k: float) -> Profile:
    """The same time scaling run k times slower: s(t / k)."""
    coeffs = s.coeffs / (k ** np.arange(s.coeffs.shape[1]))
    return Profile(s.kind, 0.0, 1.0, s.breaks * k, coeffs, s.params)


def cartesian_trajectory(chain: SerialChain, T_start, T_goal, q_seed, *,
                         profile: str = 'quintic', v_max: float, a_max: float,
                         w_max: float, dw_max: float, joint_v_max, joint_a_max,
                         rate_hz: float, duration: float | None = None,
                         V: float | None = None,
                         singularity_tol: float = DEFAULT_SINGULARITY_TOL,
                         max_joint_step: float = DEFAULT_MAX_JOINT_STEP) -> CartesianTrajectory:
    """A timed straight tool line from ``T_start`` to ``T_goal``, joints on one IK branch.

    Limits: tool speed ``v_max`` (m/s) and acceleration ``a_max`` (m/s^2),
    angular speed ``w_max`` (rad/s) and acceleration ``dw_max`` (rad/s^2),
    and per joint ``joint_v_max``, ``joint_a_max`` (scalars or (n,), rad/s,
    rad/s^2). ``profile`` shapes ``s(t)`` (:func:`limited_time_scaling`,
    with ``duration`` and ``V`` in m/s along the line, or rad/s for a pure
    rotation). Samples every ``1 / rate_hz`` s plus the end; each is solved
    and checked as in :func:`cartesian_path`. If the joints would break
    their limits the motion is slowed down (``stretch``) unless ``duration``
    was given, which then fails. The start and goal poses must differ.

    >>> from robo_teleop.config.robot import load_chain
    >>> puma = load_chain('puma560')
    >>> q0 = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
    >>> T0 = puma.fk(q0); Tf = T0.copy(); Tf[:3, 3] += [0.1, 0.0, 0.0]
    >>> out = cartesian_trajectory(puma, T0, Tf, q0, v_max=0.2, a_max=1.0, w_max=1.0,
    ...                            dw_max=5.0, joint_v_max=2.0, joint_a_max=10.0,
    ...                            rate_hz=100.0)
    >>> out.success, out.trajectory.duration  # 1.875 * 0.1 m / 0.2 m/s
    (True, 0.9375)
    """
    T0, Tf = _ends(T_start, T_goal)
    n = chain.n
    q_seed = np.asarray(chain.check_q(q_seed, 'q_seed'))
    limits = {name: as_positive_scalar(value, name) for name, value in
              (('v_max', v_max), ('a_max', a_max), ('w_max', w_max), ('dw_max', dw_max),
               ('rate_hz', rate_hz))}
    jv = np.broadcast_to(as_finite_array(joint_v_max, 'joint_v_max'), (n,)).astype(float)
    ja = np.broadcast_to(as_finite_array(joint_a_max, 'joint_a_max'), (n,)).astype(float)
    if np.any(jv <= 0) or np.any(ja <= 0):
        raise ValueError(f'joint_v_max and joint_a_max must be > 0, got {jv}, {ja}')
    dp, rotvec = _extent(T0, Tf)
    L, theta = float(np.linalg.norm(dp)), float(np.linalg.norm(rotvec))
    if L == 0.0 and theta == 0.0:
        raise ValueError('T_start and T_goal are the same pose: nothing to move (t0 = tf)')
    sdot_max = min(limits['v_max'] / L if L else math.inf,
                   limits['w_max'] / theta if theta else math.inf)
    sddot_max = min(limits['a_max'] / L if L else math.inf,
                    limits['dw_max'] / theta if theta else math.inf)
    V_s = None
    if V is not None:
        V = as_positive_scalar(V, 'V')
        extent, unit = (L, 'm/s') if L else (theta, 'rad/s')
        if duration is not None:
            _check_lspb_speed(V, extent, as_finite_scalar(duration, 'duration'), unit)
        V_s = V / extent
    scaling = limited_time_scaling(profile, sdot_max, sddot_max, duration=duration, V=V_s)
    xi_unit = np.concatenate([dp, rotvec])      # tool twist per unit sdot
    stretch = 1.0
    for _ in range(_MAX_STRETCHES):
        T = scaling.duration
        steps = math.floor(T * limits['rate_hz'] * (1 + 1e-12))
        t = np.arange(steps + 1) / limits['rate_hz']
        if T - t[-1] > 1e-9 / limits['rate_hz']:
            t = np.append(t, T)
        t[-1] = T
        s, sd, sdd = scaling.sample(t)
        s = np.clip(s, 0.0, 1.0)
        path = _solve_line(chain, _line_poses(T0, Tf, s), s, q_seed,
                           singularity_tol=singularity_tol, max_joint_step=max_joint_step)
        if not path.success:
            return CartesianTrajectory(False, path.reason, None, path, scaling, stretch)
        qd = np.empty((len(t), n))
        qdd = np.empty((len(t), n))
        for i, q in enumerate(path.q):
            J = geometric_jacobian(chain, q)
            qd[i] = np.linalg.solve(J, sd[i] * xi_unit)
            h = _JDOT_STEP
            Jdot_qd = (geometric_jacobian(chain, q + h * qd[i])
                       - geometric_jacobian(chain, q - h * qd[i])) @ qd[i] / (2 * h)
            qdd[i] = np.linalg.solve(J, sdd[i] * xi_unit - Jdot_qd)
        # Slowing down by k divides velocities by k and accelerations by k^2.
        need = np.maximum(np.max(np.abs(qd), axis=0) / jv,
                          np.sqrt(np.max(np.abs(qdd), axis=0) / ja))
        k = float(np.max(need))
        if k <= 1.0:
            traj = knots_to_trajectory(t, path.q, qd, qdd)
            return CartesianTrajectory(True, 'ok', traj, path, scaling, stretch)
        if duration is not None:
            j = int(np.argmax(need))
            reason = (f'duration = {duration:g} s is too short for the joint limits: joint '
                      f'{j + 1} would need {k:.3g} times more time')
            return CartesianTrajectory(False, reason, None, path, scaling, stretch)
        k *= 1 + _STRETCH_MARGIN
        stretch *= k
        scaling = _stretched(scaling, k)
    return CartesianTrajectory(False, f'could not keep the joints within their limits after '
                               f'slowing down {stretch:.3g} times', None, path, scaling, stretch)
