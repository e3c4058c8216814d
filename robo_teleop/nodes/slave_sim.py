"""The slave arm: PyBullet physics, joint servos, F/T sensor, scene.

A real arm under a real joint controller, not a puppet that teleports to
commands. Each physics step (``1 / rate_hz``) the joint servo
(:class:`~robo_teleop.core.teleop.joint_servo.JointServo`) turns the newest
``slave/joint_command`` into torques (PD plus the command's effort
feed-forward, plus gravity compensation when ``gravity_compensation`` is on or
the command is stale), saturated at the robot's torque limits, and
:class:`~robo_teleop.sim.arm_sim.ArmSim` integrates them. A command is matched
by joint name and refused (counted on ``teleop/status``) with NaN/Inf,
unknown, missing or duplicate names, or positions outside the limits; after
``command_timeout_s`` without one the servo holds where the arm is.

The drive's own authority (:mod:`robo_teleop.core.teleop.drive`), whatever a
controller sends: a command with a zero stamp, older than ``command_max_age_s``
or more than 5 ms ahead of the node clock is refused (``rejected.joint_command``);
commands are followed only while ``command_owner`` is the one publisher of
``slave/joint_command`` (the graph is read every ``COMMANDER_CHECK_S``); the
servo's set-point moves towards the command within the joint velocity limits x
``velocity_scale`` and a tool speed of ``max_tool_speed``, and the command's effort
is bounded by the gravity torque at the measured joints plus ``effort_margin``.
``~/estop`` latches a controlled stop (IEC 60204-1 category 2: the set-point
decelerates to rest, then holds with gravity compensation); only ``~/release``
clears it. After an e-stop or a second commander the drive follows only a command
within ``resume_window`` of the measured joints. Gains (``kp``, ``kd``) the 1 ms
explicit step would not keep stable are refused (:func:`gain_bound_reason`, with
the joints' effective inertias at ``home_q``). Status: ``estop``, ``hold_reason``,
``resume_pending``, ``drive_limited``.

Out: ``slave/joint_states`` every step (encoder positions, true velocities,
applied torques), ``slave/wrench`` (the environment's force on the tool in
``slave_ee``, tool weight tared), ``robot_description`` (the URDF PyBullet
loaded, latched), ``visualization/markers`` (scene bodies, contact force) and
``clock`` with ``use_sim_time``. ``~/reset`` goes back to ``home_q``.

Timing: a steady-clock loop at ``rate_hz`` runs as many fixed steps as wall
time has advanced (:class:`~robo_teleop.core.math.timing.StepPacer`); each step
is published stamped with the instant it stands for, so stamps increase
strictly. Status carries ``command_latency_ms_p50/p99`` (a command's stamp to
its arrival) and ``state_latency_ms_p50/p99`` (to the first joint state
computed with it) over the run; ``~/reset_statistics`` restarts them.
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain, load_home_q
from robo_teleop.config.scene import load_scene
from robo_teleop.core.math.timing import LatencyHistogram, StepPacer
from robo_teleop.core.params import params_of
from robo_teleop.core.planning.scene import Scene
from robo_teleop.core.teleop.drive import (
    Drive,
    DriveSettings,
    commander_reason,
    gain_bound_reason,
)
from robo_teleop.core.teleop.joint_servo import EncoderModel, JointServo
from robo_teleop.ros.base_node import ERROR, OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import (
    JointStateDecoder,
    JointStateEncoder,
    WrenchStampedEncoder,
    encode_clock,
    raw_stamp_ns,
)
from robo_teleop.ros.conversions import (
    contacts_to_marker,
    scene_to_markers,
    sec_to_stamp,
)
from robo_teleop.ros.params import Param, joint_array_reason
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from robo_teleop.ros.runner import run_node
from robo_teleop.sim.arm_sim import ArmSim, GuiUnavailable

NODE_NAME = 'slave_sim'
BASE_LINK, TOOL_LINK, WORLD_FRAME = 'slave_base', 'slave_ee', 'world'

#: Simulated time one tick may run to catch up with wall time. A stall longer than
#: this (a loaded machine takes tens of milliseconds from a process now and then)
#: makes simulated time slip instead, counted as dropped steps.
MAX_CATCH_UP_S = 0.1
MARKER_PERIOD_S = 1.0 / 30.0
CONTACT_ARROW_M_PER_N = 0.01
#: Commanded positions may exceed the joint limits by this much (rounding) and are clipped.
LIMIT_TOL = 1e-6

#: Servo gains for the PUMA 560's link inertias (no motor inertia in the model):
#: about 6 Hz for joints 1-3; the light wrist is limited by the 1 ms explicit step.
DEFAULT_KP = [2500.0, 2500.0, 600.0, 40.0, 25.0, 4.0]
DEFAULT_KD = [100.0, 100.0, 20.0, 0.4, 0.2, 0.02]
DEFAULT_FRICTION = [1.0, 1.0, 0.5, 0.02, 0.02, 0.005]
DEFAULT_DAMPING = [1.0, 1.0, 0.5, 0.01, 0.01, 0.002]

_ARRAYS_NON_NEGATIVE = ('kp', 'kd', 'friction', 'damping')
_ARRAYS = (*_ARRAYS_NON_NEGATIVE, 'home_q')
#: How often the publishers of slave/joint_command are read (command_owner).
COMMANDER_CHECK_S = 0.1
#: How soon it is read again while a publisher's node name is not yet discovered.
IDENTIFY_CHECK_S = 0.01
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
IDENTIFYING = 'identifying a new publisher of slave/joint_command'
DRIVE_PARAMS = params_of(DriveSettings)
DRIVE_NAMES = frozenset(p.name for p in DRIVE_PARAMS)


class SlaveSim(TeleopNode):
    """The slave arm: PyBullet physics, joint servos, F/T sensor, scene."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'physics and publishing rate', 'Hz', range=(10.0, 5000.0),
              read_only=True),
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/',
              read_only=True),
        Param('scene', 'scenes/default.yaml', 'scene file, relative to config/', read_only=True),
        Param('gravity_compensation', True, 'add PyBullet inverse-dynamics gravity torques'),
        Param('command_timeout_s', 0.05, 'hold position after this long without a command', 's',
              range=(0.001, 10.0)),
        Param('gui', False, 'open the PyBullet GUI (needs a display)', read_only=True),
        Param('kp', DEFAULT_KP, 'servo position gain per joint', 'N m/rad'),
        Param('kd', DEFAULT_KD, 'servo velocity gain per joint', 'N m s/rad'),
        Param('friction', DEFAULT_FRICTION, 'Coulomb joint friction per joint', 'N m'),
        Param('damping', DEFAULT_DAMPING, 'viscous joint friction per joint', 'N m s/rad'),
        Param('position_noise_std', 0.0, 'encoder noise on published (and servoed) positions',
              'rad',
              range=(0.0, 0.1)),
        Param('encoder_resolution', 0.0, 'encoder quantum of published positions (0: ideal)',
              'rad', range=(0.0, 0.1)),
        Param('home_q', load_home_q().tolist(),
              "home configuration (default: the robot table's joint homes)", 'rad'),
        Param('wrench_divisor', 1, 'publish slave/wrench every Nth physics step (1: every '
              'step, the design rate; force reflection wants every step)', '',
              range=(1, 1000)),
        Param('state_divisor', 1, 'publish slave/joint_states every Nth physics step (1: '
              'every step; the exchange rate of a graph whose loop runs slower than the '
              'physics)', '', range=(1, 1000)),
        Param('throttle_divisor', 10, 'publish slave/joint_states_throttle every Nth physics '
              'step: the joint states for viewers (live_view draws the arm from it), so none '
              'of them reads the 1 kHz stream', '', range=(1, 1000)),
        Param('command_interpolation_s', 0.0, "between commands the servo's set-point moves "
              "along the command's velocity for up to this long (0: held until the next)",
              's', range=(0.0, 0.1)),
        *DRIVE_PARAMS,
    )

    def __init__(self, **node_kwargs) -> None:
        self._n: int | None = None
        self._chain = None
        super().__init__(NODE_NAME, **node_kwargs)
        self._chain = chain = self._load_robot()
        self._n = n = chain.n
        self.joint_names = chain.joint_names
        self._lower_tol, self._upper_tol = chain.lower - LIMIT_TOL, chain.upper + LIMIT_TOL
        for name in _ARRAYS:
            reason = self.validate_parameter(name, self.param(name))
            if reason:
                raise StartupError(reason)
        scene = self._load_scene()
        self.dt = 1.0 / self.param('rate_hz')
        self._pacer = StepPacer(self.dt, max_catch_up_s=MAX_CATCH_UP_S)
        self.urdf = _robot_urdf(chain)
        try:
            self.sim = ArmSim(self.urdf, self.joint_names, time_step=self.dt,
                              tool_link=TOOL_LINK, gui=self.param('gui'))
        except GuiUnavailable as exc:
            raise StartupError(str(exc)) from None
        self.sim.add_scene(scene)
        self.sim.set_friction(self.param('friction'), self.param('damping'))
        # The joints' effective inertias (the others free) at home bound the gains.
        self._inertia = 1.0 / np.diag(np.linalg.inv(
            self.sim.mass_matrix(np.array(self.param('home_q'), dtype=float))))
        reason = gain_bound_reason(self.param('kp'), self.param('kd'), self._inertia, self.dt)
        if reason:
            raise StartupError(reason)
        self.drive = Drive(
            velocity_limit=chain.velocity_limit, lower=chain.lower, upper=chain.upper,
            effort_limit=chain.effort_limit, tool_position=lambda q: chain.fk_fast(q)[:3, 3],
            settings=DriveSettings(**{name: self.param(name) for name in DRIVE_NAMES}))
        self._commander: str | None = None      # why the publishers are not the owner alone
        self._next_commander_check = 0.0
        self._identifying = False
        self.hold_reason: str | None = 'no command yet'
        self.drive_limited = False
        self.servo = JointServo(kp=self.param('kp'), kd=self.param('kd'),
                                torque_limit=chain.effort_limit,
                                timeout_s=self.param('command_timeout_s'))
        self.encoder = EncoderModel(resolution=self.param('encoder_resolution'),
                                    noise_std=self.param('position_noise_std'))
        self.gravity_compensation = self.param('gravity_compensation')
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._home()
        self.tau = np.zeros(n)

        # Counters for /teleop/status.
        self.commands = 0
        self._command_stamp_ns = 0      # of the newest command not yet in a joint state
        self.reset_statistics()
        self._rtf = 0.0
        self._rtf_mark = (time.monotonic(), self.sim.steps)

        self._state_pub = self.create_publisher(JointState, 'slave/joint_states', SENSOR_QOS)
        self._throttle_pub = self.create_publisher(JointState, 'slave/joint_states_throttle',
                                                   SENSOR_QOS)
        self._wrench_pub = self.create_publisher(WrenchStamped, 'slave/wrench', SENSOR_QOS)
        self._clock_pub = (self.create_publisher(ClockMsg, 'clock', SENSOR_QOS)
                           if self.use_sim_time else None)
        self._marker_pub = self.create_publisher(MarkerArray, 'visualization/markers',
                                                 RELIABLE_QOS)
        description = self.create_publisher(String, 'robot_description', LATCHED_QOS)
        description.publish(String(data=self.urdf))
        self._description_pub = description
        # The 1 kHz streams go out as CDR bytes (ros.conversions encoders).
        self._state_enc = JointStateEncoder(self.joint_names)
        self._wrench_enc = WrenchStampedEncoder(TOOL_LINK)
        self._scene_markers = scene_to_markers(scene, WORLD_FRAME)
        # The stiffest surface: what a rigid coupling would let the operator feel (the report).
        self._contact_stiffness = max((b.contact.stiffness for b in scene.bodies()),
                                      default=0.0)

        # 1 kHz: raw, read straight from the CDR bytes (ros.conversions fast path), and
        # polled: each physics tick takes what came since the last (ros.polled), which
        # spares a wake-up and an executor dispatch per command.
        self._command_decoder = JointStateDecoder(self.joint_names, strict=True)
        self._command_sub = self.create_polled_subscription(JointState, 'slave/joint_command',
                                                            SENSOR_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/estop', self._on_estop)
        self.create_service(Trigger, '~/release', self._on_release)
        self._wrench_divisor = self.param('wrench_divisor')
        self._state_divisor = self.param('state_divisor')
        self._throttle_divisor = self.param('throttle_divisor')
        self.servo.set_interpolation(self.param('command_interpolation_s'))
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # Physics runs on the steady clock: with use_sim_time the node's own
        # clock is driven by the /clock this timer publishes.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ros0_ns = 0               # the node clock at the pacer's anchor
        self.create_loop_timer(self.dt, self._tick, steady=True)
        self._marker_timer = self.create_timer(MARKER_PERIOD_S, self._publish_markers,
                                               clock=steady)
        self.get_logger().info(
            f'{chain.name}: {n} joints at {1.0 / self.dt:g} Hz, scene {scene.name!r} '
            f'({len(scene.bodies())} bodies), gravity compensation '
            f'{"on" if self.gravity_compensation else "off"}'
            f'{", sim time on /clock" if self.use_sim_time else ""}')

    # -- start-up -------------------------------------------------------------
    def _load_robot(self):
        try:
            return load_chain(config_path(self.param('robot')))
        except (OSError, ValueError) as exc:
            raise StartupError(f'robot: {exc}') from None

    def _load_scene(self) -> Scene:
        try:
            return load_scene(config_path(self.param('scene')))
        except ValueError as exc:
            raise StartupError(f'scene: {exc}') from None

    def _home(self) -> None:
        home = np.array(self.param('home_q'), dtype=float)
        self.sim.reset(home)
        self.q_measured = self.encoder.read(self.sim.q)
        self.servo.hold(home)
        self.drive.reset(home)

    # -- parameters -------------------------------------------------------------
    def validate_parameter(self, name: str, value) -> str | None:
        if name == 'command_owner':
            owner = str(value).strip()
            if not owner or owner != value or ' ' in owner:
                return f'command_owner must be a node name, got {value!r}'
            return None
        if name not in _ARRAYS:
            return None
        kind = 'limits' if name == 'home_q' else 'non_negative'
        reason = joint_array_reason(name, value, chain=self._chain, kind=kind)
        if reason is None and name in ('kp', 'kd') and hasattr(self, '_inertia'):
            # Judged together: a set of kp alone is checked with the kd in force.
            reason = gain_bound_reason(self.pending_value('kp'), self.pending_value('kd'),
                                       self._inertia, self.dt)
            if reason:
                reason = f'unstable gains refused: {reason}'
        return reason

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name in ('kp', 'kd'):
                self.servo.set_gains(self.param('kp'), self.param('kd'))
            elif p.name in ('friction', 'damping'):
                self.sim.set_friction(self.param('friction'), self.param('damping'))
            elif p.name == 'wrench_divisor':
                self._wrench_divisor = p.value
            elif p.name == 'state_divisor':
                self._state_divisor = p.value
            elif p.name == 'throttle_divisor':
                self._throttle_divisor = p.value
            elif p.name == 'command_interpolation_s':
                self.servo.set_interpolation(p.value)
            elif p.name == 'gravity_compensation':
                self.gravity_compensation = bool(p.value)
            elif p.name == 'command_timeout_s':
                self.servo.set_timeout(p.value)
            elif p.name in ('position_noise_std', 'encoder_resolution'):
                self.encoder.configure(resolution=self.param('encoder_resolution'),
                                       noise_std=self.param('position_noise_std'))
            elif p.name in DRIVE_NAMES:
                self.drive.configure(**{p.name: p.value})
                if p.name == 'command_owner':
                    self._next_commander_check = 0.0      # at the next tick

    # -- input --------------------------------------------------------------------
    def _on_command(self, raw: bytes, received_ns: int, now_ns: int) -> None:
        """One command; ``received_ns``: when the middleware received it (system clock);
        ``now_ns``: the node clock at this tick, which its stamp is judged on."""
        try:
            _, position, velocity, effort = self._command_decoder.decode(raw)
            chain = self._chain
            if np.any((position < self._lower_tol) | (position > self._upper_tol)):
                raise ValueError(f'position outside the joint limits: {position.tolist()}')
            position = np.clip(position, chain.lower, chain.upper)
            stamp_ns = raw_stamp_ns(raw)
            reason = self.drive.admit(stamp_ns * 1e-9, now_ns * 1e-9)
            if reason:
                raise ValueError(reason)
            self.servo.command(position, velocity, effort, t=self.sim.sim_time)
        except ValueError as exc:
            self.reject('joint_command', str(exc))
            return
        self.commands += 1
        # Its arrival, not this tick: DDS's receive time shares the stamps' system clock.
        arrived = now_ns if self.use_sim_time else received_ns
        self._command_latency.add((arrived - stamp_ns) * 1e-9)
        self._command_stamp_ns = stamp_ns

    def _check_commanders(self) -> None:
        """Who publishes slave/joint_command: ``command_owner`` alone, or why not."""
        infos = self.get_publishers_info_by_topic(self._command_sub.topic)
        # A publisher is discovered a moment before its node's name: until it is known
        # the drive holds (not followed, not yet a second commander) and looks again soon.
        self._identifying = any(i.node_name == UNKNOWN_NODE for i in infos)
        if self._identifying:
            self._next_commander_check = time.monotonic() + IDENTIFY_CHECK_S
            return
        names = [f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos]
        reason = commander_reason(names, self.drive.settings.command_owner)
        if reason != self._commander:
            if reason:
                self.get_logger().warning(f'holding: {reason}')
            else:
                self.get_logger().info(
                    f'{self.drive.settings.command_owner} is the one commander again')
        self._commander = reason

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self.drive.estop()
        response.success = True
        response.message = ('e-stop latched: controlled stop, then holding with gravity '
                            'compensation; only /slave_sim/release clears it')
        self.get_logger().warning(response.message)
        return response

    def _on_release(self, request: Trigger.Request, response: Trigger.Response
                    ) -> Trigger.Response:
        was = self.drive.release()
        response.success = True
        window = self.drive.settings.resume_window
        response.message = (f'e-stop released: following again only a command within '
                            f'resume_window {window:g} rad of the joints' if was
                            else 'no e-stop was latched')
        self.get_logger().info(response.message)
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self._home()
        response.success = True
        response.message = f'reset to home_q {np.round(self.param("home_q"), 4).tolist()} rad'
        self.get_logger().info(response.message)
        return response

    def reset_statistics(self) -> None:
        self._command_latency = LatencyHistogram()
        self._state_latency = LatencyHistogram()
        self._pacer.late_ticks = self._pacer.dropped_steps = 0
        self.max_tick_s = 0.0

    # -- the physics loop -------------------------------------------------------------
    def _tick(self) -> None:
        start = time.monotonic()
        if start >= self._next_commander_check:
            self._next_commander_check = start + COMMANDER_CHECK_S
            self._check_commanders()
        taken = self._command_sub.take_all()
        if taken:
            now_ns = self.get_clock().now().nanoseconds
            for raw, info in taken:
                self._on_command(raw, info['received_timestamp'], now_ns)
        if self._pacer.wall0 is None:   # real time anchored at the first tick
            self._ros0_ns = self.get_clock().now().nanoseconds - round(self.dt * 1e9)
        due = self._pacer.due(start, self.sim.steps)
        if due <= 0:
            return
        sim, servo, drive, dt = self.sim, self.servo, self.drive, self.dt
        for _ in range(due):
            q = self.q_measured
            target = servo.target(sim.sim_time)
            reason = drive.gate(None if target is None else target[0], q, self._commander)
            if reason is None and self._identifying:
                reason = IDENTIFYING
            if reason is None and target is not None:
                set_point, velocity = drive.follow(target[0], target[1], dt)
                self.drive_limited = not np.array_equal(set_point, target[0])
                effort = target[2]
                gravity = (sim.gravity_torques(q) if self.gravity_compensation
                           or effort.any() else None)
                if effort.any():
                    effort = drive.bound_effort(effort, gravity)
                if not self.gravity_compensation:
                    gravity = None
                self.hold_reason = None
            else:
                # Holding (a stale command, an e-stop, another commander): the set-point
                # comes to rest within the limits, the sender's feed-forward is gone and
                # the drive holds the arm up itself, whatever gravity_compensation says.
                set_point, velocity = drive.stop(dt)
                effort, gravity = None, sim.gravity_torques(q)
                self.drive_limited = False
                self.hold_reason = reason or self._stale_reason()
            self.tau = servo.pd(set_point, velocity, effort, q, sim.qdot, gravity)
            sim.step(self.tau)
            sim.read()
            self.q_measured = self.encoder.read(sim.q)
            # Each step is published (every state_divisor-th), stamped with the instant it
            # stands for: the steps of a late tick are not all "now", and stamps never go back.
            stamp_ns = self._step_stamp()
            if not self._publish_state(stamp_ns):
                continue
            if self._command_stamp_ns:    # on the clock, not the step's stamp: a late
                # tick's catch-up steps stand for instants before the command came
                self._state_latency.add(
                    (self.get_clock().now().nanoseconds - self._command_stamp_ns) * 1e-9)
                self._command_stamp_ns = 0
        self.max_tick_s = max(self.max_tick_s, time.monotonic() - start)

    def _step_stamp(self) -> int:
        """The time (ns) of the current physics step: simulated time with use_sim_time,
        else the wall instant it stands for (within 1.5 steps of the node clock's now)."""
        if self.use_sim_time:
            return round(self.sim.sim_time * 1e9)
        return self._ros0_ns + round(self._pacer.since_anchor_s(self.sim.steps) * 1e9)

    def _stamp(self):
        if self.use_sim_time:
            return sec_to_stamp(self.sim.sim_time)
        return self.get_clock().now().to_msg()

    def _publish_state(self, stamp_ns: int) -> bool:
        """Publish this step's clock, and its joint state and wrench when their divisors
        say so; whether the joint state went out."""
        if self._clock_pub is not None:
            self._clock_pub.publish(encode_clock(stamp_ns))
        steps = self.sim.steps
        published = steps % self._state_divisor == 0
        throttled = steps % self._throttle_divisor == 0
        if published or throttled:
            state = self._state_enc.encode(stamp_ns, self.q_measured, self.sim.qdot, self.tau)
            if published:
                self._state_pub.publish(state)
            if throttled:
                self._throttle_pub.publish(state)
        if steps % self._wrench_divisor == 0:
            force, torque = self.sim.tool_wrench()
            self._wrench_pub.publish(self._wrench_enc.encode(stamp_ns, force, torque))
        return published

    def _publish_markers(self) -> None:
        stamp = self._stamp()
        markers = list(self._scene_markers)
        for m in markers:
            m.header.stamp = stamp
        markers.append(contacts_to_marker(self.sim.contacts(), stamp, WORLD_FRAME,
                                          m_per_n=CONTACT_ARROW_M_PER_N))
        self._marker_pub.publish(MarkerArray(markers=markers))

    # -- status -------------------------------------------------------------------------
    def status_values(self) -> dict[str, object]:
        now = time.monotonic()
        wall0, steps0 = self._rtf_mark
        if now - wall0 >= 0.5:
            self._rtf = (self.sim.steps - steps0) * self.dt / (now - wall0)
            self._rtf_mark = (now, self.sim.steps)
        t = self.sim.sim_time
        contact = sum((c.force for c in self.sim.contacts()), np.zeros(3))
        force, _ = self.sim.tool_wrench()
        return {
            'sim_time_s': t,
            'real_time_factor': self._rtf,
            'physics_steps': self.sim.steps,
            'late_ticks': self._pacer.late_ticks,
            'dropped_steps': self._pacer.dropped_steps,
            'max_tick_ms': self.max_tick_s * 1e3,
            'commands': self.commands,
            'command_age_s': self.servo.command_age(t),
            'holding': self.hold_reason is not None,
            'hold_reason': self.hold_reason or 'none',
            'estop': self.drive.estopped,
            'resume_pending': self.drive.resume_pending,
            'drive_limited': self.drive_limited,
            'gravity_compensation': self.gravity_compensation,
            'contact_force_n': float(np.linalg.norm(contact)),
            'wrist_force_n': float(np.linalg.norm(force)),
            'contact_stiffness': self._contact_stiffness,
        } | {f'{name}_latency_ms_p{q}': 1e3 * value
             for name, h in (('command', self._command_latency),
                             ('state', self._state_latency)) if h.count
             for q, value in zip((50, 99), h.percentiles((50, 99)))}

    def status_level(self) -> tuple[int, str]:
        if self._n is None or not hasattr(self, 'servo'):
            return ERROR, 'starting'
        if self.drive.estopped:
            return ERROR, 'e-stop: holding position (call /slave_sim/release)'
        if self.hold_reason is not None:
            return WARN, f'holding position: {self.hold_reason}'
        if self._rtf and self._rtf < 0.9:
            return WARN, f'physics behind real time (factor {self._rtf:.2f})'
        return OK, 'following commands'

    def _stale_reason(self) -> str:
        age = self.servo.command_age(self.sim.sim_time)
        return 'no command yet' if math.isinf(age) else f'no command for {age:.3f} s'

    def on_shutdown(self) -> None:
        if hasattr(self, 'sim'):
            self.sim.close()


def _robot_urdf(chain) -> str:
    from robo_teleop.core.kinematics.urdf import chain_to_urdf
    return chain_to_urdf(chain, name=chain.name, base_link=BASE_LINK, tool_link=TOOL_LINK)


def main(args=None) -> int:
    return run_node(SlaveSim, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
