"""The bilateral teleoperation controller, as a pure object the node adapts.

Each cycle (:meth:`TeleopController.step`, with the measured dt) turns the
newest master and slave state into a slave joint command and a master force:

- ``position``: x_s,des = mu x_m - x_offset (clutched scaling), orientation
  R_align R_m (unscaled, not clutched, rate-limited so nothing jumps);
- ``rate``: v_s,des = gamma deadband(x_m - x_centre), with a centering spring
  F_m = -k (x_m - x_centre) rendered on the master;
- ``trajectory``: a joint trajectory interpolated at the loop rate;
- ``hold``: the last command, held.

Every Cartesian target is clamped to a workspace box, solved by the
closed-form IK closest to the last command (so it stays on one branch and
never flips the wrist), clamped 0.1 rad inside the joint limits, slowed near
singularities (condition number of J), and stepped no faster than the joint
velocity limits over the measured dt. The command never leads the measured
joints by more than ``following_error_limit`` (the following-error window of
a servo drive, CiA 402's 0x6065): a slave that falls behind (its drives
saturated, its simulator starved of CPU, an obstacle) is waited for, so it
never has a long way to jump when it catches up, and a slave whose joint
states stop is not commanded away from. When the master stream is stale, the
controller is disabled or the target is unreachable, it holds and the master
force is zero; the reason is in :attr:`StepResult.hold_reason`. When a stale
stream comes back the mapping is kept: the tool follows the hand at once and
closes the gap the hold opened at ``rejoin_speed``; after a mode change, disable or e-stop the
mapping is re-aligned to where the tool is (no motion at all).

A slave that jumps (a reset or restart of the simulator or the drive, an arm
pushed away) is re-aligned to, not driven back: measured joints further from
the command than the following window (plus ``JUMP_MARGIN``), or joint states
that stop for ``SLAVE_TIMEOUT_S`` and come back, make the controller hold for
``REALIGN_HOLD_S`` with the reason, take its command from the measured joints,
drop a running trajectory and re-engage like after a mode change. The mode
changes only by intent: a trajectory is refused while position or rate mode
is engaged, and while the e-stop is latched (an e-stop also drops the running
trajectory: after the reset a new one must be sent).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robo_teleop.core.kinematics.dynamics import gravity_torques, jacobian_and_gravity
from robo_teleop.core.kinematics.ik import ik_closest
from robo_teleop.core.kinematics.jacobian import (
    condition_number_unchecked,
    geometric_jacobian,
    pose_and_jacobian,
)
from robo_teleop.core.kinematics.serial_chain import SerialChain
from robo_teleop.core.math.rotations import rot_to_rotvec, rotvec_to_rot
from robo_teleop.core.params import param_field
from robo_teleop.core.planning.multi_axis import JointSpaceTrajectory
from robo_teleop.core.teleop.clutch import ClutchedScaling
from robo_teleop.core.teleop.force_feedback import reflected_force
from robo_teleop.core.teleop.passivity import AdmittancePassivityController
from robo_teleop.core.teleop.rate_control import centering_force, rate_command
from robo_teleop.core.teleop.safety import (
    Watchdog,
    WorkspaceBox,
    singularity_speed_scale,
    trajectory_points_reason,
)
from robo_teleop.core.teleop.virtual_fixtures import (
    Enforcement,
    Fixture,
    enforce_fixtures,
    master_to_slave_fixtures,
)

__all__ = ['MODES', 'FEEDBACK', 'StepResult', 'TeleopConfig', 'TeleopController']

MODES = ('position', 'rate', 'trajectory', 'hold')
CLUTCH_HISTORY = 2048     # master poses kept by stamp for the clutch (2 s at 1 kHz)
CLUTCH_MATCH_S = 0.05     # a clutch stamp farther than this from every kept pose: the newest
COS_MARGIN = 1e-12        # well above the rounding of a cosine read off a trace (~1e-15)
FEEDBACK = ('bilateral_pd', 'force_reflection', 'none')
# A slave that jumps is re-aligned to (see the module's docstring).
JUMP_MARGIN = 0.02        # rad past the following window: measured joints there jumped
SLAVE_TIMEOUT_S = 0.5     # joint states silent this long (and SLAVE_STALE_CYCLES cycles): lost
SLAVE_STALE_CYCLES = 20   # (a controller that itself stalled sees fresh states at once)
REALIGN_HOLD_S = 0.3      # the hold after a jump: the arm settles, the status shows why


@dataclass
class TeleopConfig:
    """Controller settings (SI). The marked fields are the node's parameters, same names;
    defaults follow the design's targets and the peers."""

    mode: str = param_field('position', 'operating mode', choices=MODES)
    scale: float = param_field(2.0, 'position scaling mu: slave motion per master motion', '',
                               range=(0.01, 100.0))
    feedback: str = param_field('bilateral_pd', 'force feedback law', choices=FEEDBACK)
    # The PD's gains and the centering spring are rendered by the device: no more than a
    # Touch-class device renders stably (400 N/m, 4 N s/m: docs/performance.md, Targets).
    kp_force: float = param_field(150.0, 'bilateral PD stiffness on the master', 'N/m',
                                  range=(0.0, 400.0))
    kd_force: float = param_field(2.0, 'bilateral PD damping on the master', 'N s/m',
                                  range=(0.0, 4.0))
    reflection_gain: float = param_field(0.1, 'master force per slave contact force', '',
                                         range=(0.0, 1.0))
    force_limit: float = param_field(3.3, 'saturation of the master force (the device peak)',
                                     'N', range=(0.0, 20.0))
    rate_gamma: float = param_field(4.0, 'rate mode: slave speed per master displacement',
                                    '1/s', range=(0.0, 50.0))
    rate_deadband: float = param_field(0.005, 'rate mode deadband', 'm', range=(0.0, 0.05))
    centering_k: float = param_field(100.0, 'rate mode centering spring', 'N/m',
                                     range=(0.0, 400.0))
    # Longer than 0.2 s, a hand that lets go moves the slave a long way before it holds.
    master_timeout_s: float = param_field(
        0.05, 'hold the slave after this long without master input', 's', range=(0.001, 0.2))
    joint_margin: float = param_field(0.1, 'keep commands this far inside the joint limits',
                                      'rad', range=(0.0, 0.5))
    velocity_scale: float = param_field(0.5, 'fraction of the joint velocity limits allowed',
                                        '', range=(0.01, 1.0))
    condition_slow: float = param_field(
        17.0, 'Jacobian condition number where motion slows (MoveIt Servo\'s default); '
        'below condition_stop', '', range=(1.0, 1e6))
    condition_stop: float = param_field(
        30.0, 'condition number where motion towards it stops; above condition_slow', '',
        range=(1.0, 1e6))
    orientation_rate: float = param_field(3.0, 'fastest turn of the tool target', 'rad/s',
                                          range=(0.01, 20.0))
    # The servo's whole following error is torque: a window wider than 0.2 rad lets a
    # stopped arm be driven at its torque limits when it moves again.
    following_error_limit: float = param_field(
        0.05, 'the most the command may lead a measured joint: further, it waits; measured '
        'joints further than this from the command jumped, and are re-aligned to', 'rad',
        range=(0.001, 0.2))
    workspace_lower: tuple = param_field((-0.9, -0.9, -0.4), 'workspace box lower corner', 'm')
    workspace_upper: tuple = param_field((0.9, 0.9, 1.1), 'workspace box upper corner', 'm')
    gravity_feedforward: bool = param_field(
        True, "send g(q) as the command's effort (slave_sim's own compensation off)")
    # The arm follows its target within a few mm (tracking, the servo's lag): a forbidden
    # region is kept this much further from the target than its surface.
    fixture_margin: float = param_field(
        0.005, "clearance the tool target keeps from the fixtures' forbidden regions", 'm',
        range=(0.0, 0.05))
    passivity: bool = param_field(
        True, 'time-domain passivity of the channel to the master (position mode): the '
        "hand's motion is passed on only as far as the master's energy allows")
    # Not parameters: fixed by the loop's design.
    velocity_filter_hz: float = 50.0       # low-pass on the commanded joint velocity
    rejoin_speed: float = 0.05             # m/s: gap closing after a stale stream
    master_velocity_filter_hz: float = 20.0  # low-pass on the differentiated master velocity

    def check(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        if self.feedback not in FEEDBACK:
            raise ValueError(f'feedback must be one of {FEEDBACK}, got {self.feedback!r}')
        for name in ('scale', 'force_limit', 'master_timeout_s', 'velocity_scale',
                     'orientation_rate', 'velocity_filter_hz', 'rejoin_speed',
                     'master_velocity_filter_hz', 'following_error_limit'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        if not self.condition_slow < self.condition_stop:
            raise ValueError(f'condition_slow {self.condition_slow} must be below '
                             f'condition_stop {self.condition_stop}')


@dataclass
class StepResult:
    """One cycle's output: the slave command and the master force."""

    q: np.ndarray                  # joint position command (n,) rad
    qd: np.ndarray                 # joint velocity command (n,) rad/s
    effort: np.ndarray             # gravity feed-forward (n,) N m
    force: np.ndarray              # master force (3,) N in master_base
    hold_reason: str = ''          # why the slave holds ('' while it follows)
    limited: list[str] = field(default_factory=list)   # which limits acted this cycle
    tracking_error: float = 0.0    # |x_s,des - x_s| m, measured slave vs target
    condition: float = float('nan')  # Jacobian condition number at the command
    following_error: float = 0.0   # max |q - q_measured| rad: how far the command leads
    # False while the slave's joint states are lost: send no command then (a slave that
    # restarts must not be driven to the command it had before)
    send: bool = True


class TeleopController:
    """Master state + slave state -> slave command + master force, once per cycle.

    Feed it with the ``update_*`` methods as messages arrive, then call
    :meth:`step` with the current time and the measured dt.

    >>> from robo_teleop.config.robot import load_chain
    >>> chain = load_chain('puma560')
    >>> ctl = TeleopController(chain)                  # position mode, mu = 2
    >>> ctl.update_slave(np.radians([0, -55, 50, 0, -75, 0]))
    >>> T = np.eye(4); T[:3, 3] = [0.19, 0.0, 0.13]    # the handle, in master_base (m)
    >>> ctl.update_master(T, None, now=0.0)
    >>> x0 = chain.fk(ctl.step(0.001, 0.001).q)[:3, 3]  # engaged where the slave is: no jump
    >>> T[1, 3] += 0.001                                # the hand moves 1 mm along y
    >>> for k in range(2, 200):
    ...     ctl.update_master(T, None, now=k * 1e-3)
    ...     ctl.update_slave(ctl.step(k * 1e-3, 0.001).q)    # an ideal slave
    >>> ((chain.fk(ctl.q_cmd)[:3, 3] - x0) * 1e3).round(3) + 0.0   # the tool: 2 mm (mm)
    array([0., 2., 0.])
    """

    def __init__(self, chain: SerialChain, config: TeleopConfig | None = None) -> None:
        self.chain = chain
        self.config = config or TeleopConfig()
        self.config.check()
        self.mode = self.config.mode
        self.mapping = ClutchedScaling(self.config.scale)
        self.box = WorkspaceBox(self.config.workspace_lower, self.config.workspace_upper)
        self.master_watchdog = Watchdog(self.config.master_timeout_s)
        self.enabled = True
        self.estopped = False
        # newest inputs
        self.master_T: np.ndarray | None = None     # (4, 4) handle pose in master_base
        self.master_v = np.zeros(3)
        self.clutch = False
        self.slave_q: np.ndarray | None = None
        self.slave_qd = np.zeros(chain.n)
        self.slave_force = np.zeros(3)              # environment on the tool, slave_base
        # state
        self.q_cmd: np.ndarray | None = None
        self.qd_cmd = np.zeros(chain.n)
        self.R_cmd: np.ndarray | None = None
        self.x_des: np.ndarray | None = None
        self.rate_centre: np.ndarray | None = None
        self.engaged = False
        self.trajectory: JointSpaceTrajectory | None = None
        self.trajectory_start = 0.0
        self._clutch_prev = False
        self._v_max = np.asarray(chain.velocity_limit, dtype=float)
        self._condition = float('nan')
        self._T_slave = np.eye(4)
        self._margin = math.nan                     # _limits_with_margin's, for self._limits
        self._limits = self.chain.lower, self.chain.upper
        self._J_slave = np.zeros((6, chain.n))
        self._T_des = np.eye(4)
        self._rejoining = False
        self._rejoin_gap: np.ndarray | None = None
        self._master_last: float | None = None
        self._force_frame = 'slave_base'
        # Recent master positions by stamp: a clutch event takes the hand where it was at
        # the press, however late its message is handled (see update_clutch).
        self._history_t = np.full(CLUTCH_HISTORY, -np.inf)
        self._history_x = np.zeros((CLUTCH_HISTORY, 3))
        self._history_n = 0
        # The slave's joint states: cycles since the last (update_slave), when it came,
        # whether they stopped; the hold after a jump (_realign).
        self._slave_quiet = 0
        self._slave_seen = 0.0
        self.slave_lost = False
        self._realign_until = -math.inf
        self._realign_reason = ''
        self.realignments = 0          # how many times the slave jumped and was re-aligned to
        self.last_realign = ''         # and the last one's reason
        # Virtual fixtures (set_fixtures): in either frame, mapped into slave_base through
        # the clutched scaling whenever it changes, and enforced on the tool target.
        self.fixtures: tuple[Fixture, ...] = ()
        self.fixture_state: Enforcement | None = None   # the last cycle's enforcement
        self._slave_fixtures: tuple[Fixture, ...] = ()
        self._fixture_mapping: tuple[float, ...] | None = None
        self._fixture_previous: np.ndarray | None = None
        # The channel's slave port (docs/passivity.md): the hand's motion in, the force
        # feedback out, both in the master's units; energy from master_device's port.
        # It controls once the master's energy comes (before: observes only), so a master
        # without passivity is not starved of every joule.
        # A mapping that comes back toward a lagging tool is absorbed first (the tool
        # waits, at no cost), drift feedback takes the rest.
        self.passivity_port = AdmittancePassivityController(enabled=self.config.passivity,
                                                            wait_for_remote=True,
                                                            absorb_drift=True)
        self._x_m_previous: np.ndarray | None = None
        self._force_sent = np.zeros(3)
        # The PD couples the tool to the hand as the channel passes it on (x_m - drift),
        # with the drift's rate low-passed like master_v: see _passive_master.
        self._x_passive: np.ndarray | None = None
        self._drift_rate = np.zeros(3)

    # -- inputs -----------------------------------------------------------------
    def update_master(self, T, v, now: float, *, stamp: float | None = None) -> None:
        """The handle pose (4, 4) and linear velocity (3,) m/s, received at ``now``.

        With ``v`` None the velocity is differentiated from successive poses
        over the measured dt and low-passed at ``master_velocity_filter_hz``.
        ``stamp`` (s, the pose's header stamp) lets a later :meth:`update_clutch`
        find where the hand was at its press.
        """
        if stamp is not None:
            k = self._history_n % CLUTCH_HISTORY
            self._history_t[k] = stamp
            self._history_x[k] = T[:3, 3]
            self._history_n += 1
        if v is None:
            last = self._master_last
            if last is not None and self.master_T is not None and now > last:
                dt = now - last
                raw = (T[:3, 3] - self.master_T[:3, 3]) / dt
                alpha = dt / (dt + 1.0 / (2.0 * math.pi * self.config.master_velocity_filter_hz))
                v = self.master_v + alpha * (raw - self.master_v)
            else:
                v = np.zeros(3)
        self.master_T = T
        self.master_v = v
        self._master_last = now
        self.master_watchdog.feed(now)

    def update_clutch(self, pressed: bool, *, stamp: float | None = None) -> None:
        """The clutch, pressed or not, as of ``stamp`` (s, the master's clock).

        A change takes effect at the hand position of the master pose nearest
        ``stamp``, not at the newest pose: the button and the pose travel on
        different topics, and a controller starved for a moment handles the
        newest pose (best effort, depth 1) before a queued press (reliable), so
        the slave would have followed the first part of the reposition. Without
        a stamp (a service call), or one outside the recent poses, the newest.
        """
        pressed = bool(pressed)
        x = self._master_position_at(stamp)
        if (x is not None and pressed != self._clutch_prev and self.engaged
                and self.mode == 'position'):
            # At once, so that a press and its release handled before the next cycle
            # still add the reposition between them to the offset.
            if pressed:
                self.mapping.press_clutch(x)
            else:
                self.mapping.release_clutch(x)
                self._reset_drift()
            self._clutch_prev = pressed
        self.clutch = pressed

    def _master_position_at(self, stamp: float | None) -> np.ndarray | None:
        n = min(self._history_n, CLUTCH_HISTORY)
        if stamp is None or n == 0:
            return None
        t = self._history_t
        k = int(np.argmin(np.abs(t - stamp)))
        if abs(t[k] - stamp) > CLUTCH_MATCH_S:
            return None
        return self._history_x[k].copy()

    def update_wrench(self, force, *, frame: str = 'slave_base') -> None:
        """The contact force (3,) N on the tool, in ``frame`` ('slave_base' or 'slave_ee')."""
        if frame not in ('slave_base', 'slave_ee'):
            raise ValueError(f"frame must be 'slave_base' or 'slave_ee', got {frame!r}")
        self._force_frame = frame
        self.slave_force = np.asarray(force, dtype=float)

    def update_slave(self, q, qd=None, force=None) -> None:
        self._slave_quiet = 0
        self.slave_q = np.asarray(q, dtype=float)
        if qd is not None:
            self.slave_qd = np.asarray(qd, dtype=float)
        if force is not None:
            self.slave_force = np.asarray(force, dtype=float)

    def emergency_stop(self) -> None:
        """Latch the e-stop: hold, and drop the running trajectory (it does not resume)."""
        self.estopped = True
        self.trajectory = None

    def clear_emergency_stop(self) -> None:
        """Clear the e-stop; the next following cycle re-aligns (a trajectory is sent anew)."""
        self.estopped = False
        self.engaged = False

    def set_mode(self, mode: str) -> None:
        """Change mode; the next cycle re-aligns, so the slave does not jump."""
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
        if mode != self.mode:
            self.mode = mode
            self.engaged = False

    def set_mu(self, mu: float) -> None:
        if self.master_T is not None and self.engaged:
            self.mapping.set_mu(mu, self.master_T[:3, 3])
        else:
            self.mapping.mu = ClutchedScaling._check_mu(mu)
        self.config.scale = mu

    def update_master_energy(self, energy_in_j: float) -> None:
        """The master port's E_in (J) from master_device's newest packet."""
        self.passivity_port.receive(energy_in_j)

    def set_passivity(self, on: bool) -> None:
        """Passivity control on or off (off: the port is still observed)."""
        self.passivity_port.enabled = self.config.passivity = bool(on)
        self._reset_drift()

    def _reset_drift(self) -> None:
        self.passivity_port.reset_drift()
        self._drift_rate = np.zeros(3)
        self._x_passive = None

    def _passive_master(self, x_m: np.ndarray, dt: float) -> np.ndarray:
        """The hand's position as the channel passes it on: its motion since the last cycle
        through the slave port's passivity controller (against the force sent back), less
        the drift that has left."""
        pc = self.passivity_port
        drift = pc.drift
        if self._x_m_previous is not None and dt > 0.0:
            pc.step((x_m - self._x_m_previous) / dt, -self._force_sent, dt)
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * self.config.master_velocity_filter_hz))
            self._drift_rate = self._drift_rate + alpha * ((pc.drift - drift) / dt
                                                           - self._drift_rate)
        self._x_m_previous = x_m.copy()
        # The slave port's force must be the slave side's answer to this position alone:
        # a PD against the raw hand would turn the drift into a spring force the port never
        # paid for (held on the hand after the contact, and the drift never fed back, since
        # its return would then work against that spring).
        self._x_passive = x_m - pc.drift if pc.drift.any() else x_m
        return self._x_passive

    def set_fixtures(self, fixtures) -> None:
        """Enforce ``fixtures`` (:class:`Fixture`, ``master_base`` or ``slave_base``) on
        the tool target from the next cycle: its straight move never enters a forbidden
        region grown by ``fixture_margin``, and it is projected onto the guides.
        ``master_base`` ones are mapped through the current scaling and clutch offset."""
        fixtures = tuple(fixtures)
        for i, f in enumerate(fixtures):
            if not isinstance(f, Fixture):
                raise ValueError(f'fixtures[{i}] must be a Fixture, got {type(f).__name__}')
        self.fixtures = fixtures
        self._fixture_mapping = None
        self._fixture_previous = None
        self.fixture_state = None

    def _enforce_fixtures(self, x_des: np.ndarray, limited: list[str]) -> np.ndarray:
        m = self.mapping
        key = (m.mu, *m.offset.tolist())
        if key != self._fixture_mapping:      # a clutch release or a new scale moved them
            self._slave_fixtures = master_to_slave_fixtures(self.fixtures, mu=m.mu,
                                                            offset=m.offset)
            self._fixture_mapping = key
        e = enforce_fixtures(x_des, self._slave_fixtures, previous=self._fixture_previous,
                             tool_radius=self.config.fixture_margin)
        self._fixture_previous, self.fixture_state = e.position, e
        if e.constrained:
            limited.append('fixture')
        return e.position

    def set_workspace(self, lower, upper) -> None:
        """Move the workspace box (3,) (3,) m; a crossed box raises and changes nothing."""
        self.box = WorkspaceBox(lower, upper)
        self.config.workspace_lower, self.config.workspace_upper = tuple(lower), tuple(upper)

    def trajectory_refusal(self) -> str:
        """Why a trajectory would be refused now ('' when it would be taken): the mode
        changes only by intent, so not while position or rate mode follows the master,
        and not while the e-stop is latched."""
        if self.estopped:
            return 'emergency stop latched: reset it, then send the trajectory'
        if self.engaged and self.mode in ('position', 'rate'):
            return (f'engaged in {self.mode} mode: a trajectory does not change the mode '
                    "(set the parameter mode to 'trajectory' first)")
        return ''

    def check_trajectory_points(self, positions, velocities=None) -> None:
        """Raise ValueError unless every point (K, n) is inside the joint limits and
        every velocity (K, n), if given, within the joint velocity limits."""
        reason = trajectory_points_reason(
            positions, velocities, lower=self.chain.lower, upper=self.chain.upper,
            v_max=self._v_max, names=self.chain.joint_names)
        if reason:
            raise ValueError(reason)

    def set_trajectory(self, traj: JointSpaceTrajectory, now: float) -> None:
        """Execute ``traj`` from ``now`` (its t0 maps to now); switches to trajectory mode.
        Raises ValueError, changing nothing, when :meth:`trajectory_refusal` says so."""
        if traj.n_joints != self.chain.n:
            raise ValueError(f'trajectory has {traj.n_joints} joints, the arm {self.chain.n}')
        refusal = self.trajectory_refusal()
        if refusal:
            raise ValueError(refusal)
        self.trajectory = traj
        self.trajectory_start = now - traj.t0
        self.set_mode('trajectory')

    # -- the cycle --------------------------------------------------------------
    def step(self, now: float, dt: float) -> StepResult | None:
        """One control cycle; None until the slave's joint state is known."""
        if self.slave_q is None:
            return None
        if self.q_cmd is None:                      # first cycle: hold where the arm is
            self.q_cmd = self.chain.clamp_to_limits(self.slave_q)
        # Joint states that stop (a slave that died or restarts) and come back: re-align.
        quiet = self._slave_quiet = self._slave_quiet + 1
        if quiet == 1:
            if self.slave_lost:
                self._realign(now, f'slave joint states back after '
                                   f'{(now - self._slave_seen) * 1e3:.0f} ms (restart?): '
                                   're-aligning')
            self._slave_seen = now
        elif (quiet > SLAVE_STALE_CYCLES and not self.slave_lost
              and now - self._slave_seen > SLAVE_TIMEOUT_S):
            self.slave_lost = True
        dt = max(float(dt), 0.0)
        if self.mode == 'position' and self.config.feedback == 'bilateral_pd':
            # The PD's slave velocity needs J at the measured joints: one pass for both.
            self._T_slave, self._J_slave = pose_and_jacobian(self.chain, self.slave_q)
        else:
            self._T_slave = self.chain.fk_fast(self.slave_q)
        reason = self._hold_reason(now)
        limited: list[str] = []
        target = None                               # the Cartesian target before this cycle
        if reason:
            if reason.startswith('master input stale'):
                self._rejoining = self.engaged      # keep the mapping; glide back to it
                self._rejoin_gap = None
            else:
                self.engaged = False                # re-align when following resumes
            q_new = self.q_cmd
            force = np.zeros(3)
        elif self.mode == 'trajectory':
            q_new, reason = self._trajectory_target(now)
            force = np.zeros(3)
        else:
            target = self.x_des, self.R_cmd
            q_new, reason, force = self._cartesian_cycle(dt, limited)
            if reason:
                q_new, force = self.q_cmd, np.zeros(3)
        # The hot path inlines safety.clamp_to_limits_with_margin, limit_joint_step and
        # force_feedback.saturate_norm (same arithmetic; their argument checks would cost
        # the 1 kHz cycle more than the arithmetic does, on arrays built right here).
        lower, upper = self._limits_with_margin()
        # (np.minimum/np.maximum, and lists compared: np.clip and np.any cost more than
        # the arithmetic on 6 values)
        clipped = np.minimum(np.maximum(q_new, lower), upper)
        at_clipped = clipped.tolist()
        if at_clipped != q_new.tolist():
            limited.append('joint_limits')
        scale, gravity = self._singularity_scale(clipped)
        step = self._v_max * (self.config.velocity_scale * scale * dt)
        q_new = self.q_cmd + np.minimum(np.maximum(clipped - self.q_cmd, -step), step)
        if q_new.tolist() != at_clipped:
            limited.append('velocity' if scale == 1.0 else 'singularity')
        # The following-error window: a command that would lead the measured joints
        # further than the limit waits where it is (moving back towards them is allowed).
        lead = float(np.abs(q_new - self.slave_q).max())
        if lead > self.config.following_error_limit:
            lead_now = float(np.abs(self.q_cmd - self.slave_q).max())
            if lead_now > self.config.following_error_limit + JUMP_MARGIN:
                # Only the measured joints move the command past the window: the slave
                # jumped (a reset, a restart, a push). Take the command from them.
                reason = self._realign(now, f'slave jumped {lead_now:.2f} rad '
                                            '(reset or restart): re-aligning')
                q_new, force = self.q_cmd, np.zeros(3)
                lead = float(np.abs(q_new - self.slave_q).max())
                limited.append('realigned')
            elif lead > lead_now:
                q_new, lead = self.q_cmd, lead_now
                limited.append('following')
                if target is not None and target[0] is not None:
                    # The Cartesian target waits with it (rate mode integrates from it).
                    self.x_des, self.R_cmd = target
        self._update_velocity(q_new, dt)
        self.q_cmd = q_new
        norm = math.sqrt(float(force @ force))
        if norm > self.config.force_limit:
            force = force * (self.config.force_limit / norm)
        x_s = self._T_slave[:3, 3]
        gap = self.x_des - x_s if self.x_des is not None else None
        err = math.sqrt(float(gap @ gap)) if gap is not None else 0.0
        if gravity is None:
            effort = np.zeros(self.chain.n)
        elif q_new.tolist() != at_clipped:         # limited: the command is not where g was
            effort = gravity_torques(self.chain, q_new)
        else:
            effort = gravity
        self._force_sent = force
        return StepResult(q=q_new.copy(), qd=self.qd_cmd.copy(), effort=effort, force=force,
                          hold_reason=reason, limited=limited, tracking_error=err,
                          condition=self._condition, following_error=lead,
                          send=not self.slave_lost)

    def _realign(self, now: float, reason: str) -> str:
        """The slave jumped: command where it is, hold ``REALIGN_HOLD_S`` saying why, drop
        the trajectory, and re-engage the mapping afterwards (no jump of the target)."""
        self.q_cmd = self.chain.clamp_to_limits(self.slave_q)
        self.qd_cmd = np.zeros(self.chain.n)
        self.engaged = False
        self.trajectory = None
        self._rejoining, self._rejoin_gap = False, None
        self.slave_lost = False
        self._realign_until = now + REALIGN_HOLD_S
        self._realign_reason = reason
        self.realignments += 1
        self.last_realign = reason
        return reason

    def _limits_with_margin(self) -> tuple[np.ndarray, np.ndarray]:
        # Kept between cycles: the margin changes only when a parameter is set.
        margin = self.config.joint_margin
        if margin != self._margin:
            self._margin = margin
            self._limits = self.chain.lower + margin, self.chain.upper - margin
        return self._limits

    def _hold_reason(self, now: float) -> str:
        if self.estopped:
            return 'emergency stop'
        if not self.enabled:
            return 'disabled'
        if self.slave_lost:
            return (f'slave joint states stale ({(now - self._slave_seen) * 1e3:.0f} ms): '
                    'holding, no command sent')
        if now < self._realign_until:
            return self._realign_reason
        if self.mode == 'hold':
            return 'hold mode'
        if self.mode in ('position', 'rate'):
            if self.master_T is None:
                return 'no master input yet'
            if self.master_watchdog.stale(now):
                age = self.master_watchdog.age(now)
                return f'master input stale ({age * 1e3:.0f} ms > ' \
                       f'{self.config.master_timeout_s * 1e3:.0f} ms)'
        return ''

    def _engage(self) -> None:
        """Align the master's mapped pose with the slave's commanded pose: no jump."""
        T_cmd = self.chain.fk(self.q_cmd)
        x_m, R_m = self.master_T[:3, 3], self.master_T[:3, :3]
        self.mapping.engage(x_m, T_cmd[:3, 3], master_rotation=R_m, slave_rotation=T_cmd[:3, :3])
        self.x_des = T_cmd[:3, 3].copy()
        self.R_cmd = T_cmd[:3, :3].copy()
        self.rate_centre = x_m.copy()
        self._fixture_previous = self.x_des.copy()   # from the tool, moved out if inside
        self._reset_drift()
        self._x_m_previous = None
        self._rejoining = False
        self._clutch_prev = self.clutch
        if self.clutch:
            self.mapping.press_clutch(x_m)
        self.engaged = True

    def _cartesian_cycle(self, dt: float, limited: list[str]) -> tuple[np.ndarray, str, np.ndarray]:
        if not self.engaged:
            self._engage()
        x_m, R_m = self.master_T[:3, 3], self.master_T[:3, :3]
        cfg = self.config
        if self.mode == 'position':
            if self.clutch and not self._clutch_prev:
                self.mapping.press_clutch(x_m)
            elif not self.clutch and self._clutch_prev:
                self.mapping.release_clutch(x_m)
                self._reset_drift()     # the offset takes the hand as it is
            self._clutch_prev = self.clutch
            x_des = self.mapping.slave_target(self._passive_master(x_m, dt))
        else:   # rate
            v = rate_command(x_m - self.rate_centre, gamma=cfg.rate_gamma,
                             delta=cfg.rate_deadband)
            x_des = self.x_des + v * dt
        if self._rejoining:
            # Back from a stale stream: follow the hand at once, and close the gap
            # the hold opened between the tool and the mapped target at rejoin_speed.
            if self._rejoin_gap is None:
                self._rejoin_gap = x_des - self.x_des
            dist = float(np.linalg.norm(self._rejoin_gap))
            max_step = cfg.rejoin_speed * dt
            if dist > max_step:
                self._rejoin_gap = self._rejoin_gap * (1.0 - max_step / dist)
                x_des = x_des - self._rejoin_gap
                limited.append('rejoining')
            else:
                self._rejoining, self._rejoin_gap = False, None
        x_des, boxed = self.box.clamp(x_des)
        if boxed:
            limited.append('workspace')
        if self.fixtures:
            x_des = self._enforce_fixtures(x_des, limited)
        R_des = self._rate_limited_rotation(self.mapping.slave_orientation(R_m), dt)
        T_des = self._T_des                       # a buffer: ik_closest reads it, keeps none of it
        T_des[:3, :3], T_des[:3, 3] = R_des, x_des
        result = ik_closest(self.chain, T_des, self.q_cmd)
        if not result.success:
            return self.q_cmd, f'unreachable target: {result.reason}', np.zeros(3)
        self.x_des, self.R_cmd = x_des, R_des
        # Position mode: against the hand as passed on (the slave port's position).
        x_f = (self._x_passive if self.mode == 'position' and self._x_passive is not None
               else x_m)
        force = np.zeros(3) if self._rejoining else self._master_force(x_f)
        return result.q, '', force

    def _rate_limited_rotation(self, R_target: np.ndarray, dt: float) -> np.ndarray:
        max_step = self.config.orientation_rate * dt
        # The angle between the two from the trace of R_target R_cmd^T (the sum of the
        # entrywise product): most cycles turn less than the limit and stop here.
        if max_step < math.pi and 0.5 * (float(np.vdot(R_target, self.R_cmd)) - 1.0) \
                > math.cos(max_step) + COS_MARGIN:
            return R_target
        err = rot_to_rotvec(R_target @ self.R_cmd.T)
        angle = math.sqrt(float(err @ err))
        if angle <= max_step:
            return R_target
        return rotvec_to_rot(err * (max_step / angle)) @ self.R_cmd

    def _master_force(self, x_m: np.ndarray) -> np.ndarray:
        cfg = self.config
        if self.mode == 'rate':
            return centering_force(x_m - self.rate_centre, k=cfg.centering_k)
        if self.mapping.clutched or cfg.feedback == 'none':
            return np.zeros(3)   # clutched: the hand repositions freely
        if cfg.feedback == 'force_reflection':
            f = self.slave_force
            if self._force_frame == 'slave_ee':
                f = self._T_slave[:3, :3] @ f
            return reflected_force(f, gain=cfg.reflection_gain)
        v_s = self._J_slave[:3] @ self.slave_qd
        # force_feedback.bilateral_pd_force, inlined for the hot path
        x_m_des = self.mapping.master_target(self._T_slave[:3, 3])
        # the hand's velocity as the slave port passes it on (the drift's rate taken off)
        return (-cfg.kp_force * (x_m - x_m_des)
                - cfg.kd_force * (self.master_v - self._drift_rate - v_s / self.mapping.mu))

    def _trajectory_target(self, now: float) -> tuple[np.ndarray, str]:
        if self.trajectory is None:
            return self.q_cmd, 'no trajectory'
        t = min(now - self.trajectory_start, self.trajectory.tf)
        q, _, _ = self.trajectory.sample(t)
        return np.asarray(q, dtype=float), ''

    def _singularity_scale(self, q_new: np.ndarray) -> tuple[float, np.ndarray | None]:
        """Slow down near singularities, unless the step moves away from them; with
        the gravity feed-forward at ``q_new`` (None without one), from the same frames."""
        cfg = self.config
        if cfg.gravity_feedforward:
            J, gravity = jacobian_and_gravity(self.chain, q_new)
        else:
            J, gravity = geometric_jacobian(self.chain, q_new), None
        self._condition = condition_number_unchecked(J)
        scale = singularity_speed_scale(self._condition, slow_at=cfg.condition_slow,
                                        stop_at=cfg.condition_stop)
        if scale < 1.0:
            here = condition_number_unchecked(geometric_jacobian(self.chain, self.q_cmd))
            if self._condition < here:
                return 1.0, gravity
        return scale, gravity

    def _update_velocity(self, q_new: np.ndarray, dt: float) -> None:
        if dt <= 0:
            return
        raw = (q_new - self.q_cmd) / dt
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * self.config.velocity_filter_hz))
        self.qd_cmd = self.qd_cmd + alpha * (raw - self.qd_cmd)
