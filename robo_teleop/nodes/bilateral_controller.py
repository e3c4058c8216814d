"""The 1 kHz teleoperation loop: scaling, clutch, rate control, bilateral PD, safety.

Subscribes /master/pose, /master/buttons, /slave/joint_states,
/trajectory/joint_trajectory and, with ``feedback: force_reflection``,
/slave/wrench; publishes /slave/joint_command (position, velocity, gravity
feed-forward effort) and /master/force_feedback. The master's velocity for the
PD damping is differentiated from its poses (low-passed at 20 Hz, as the
Touch driver does), which spares a 1 kHz /master/twist subscription.
The cycle runs as soon as a master pose arrives (lowest latency); a timer at
``rate_hz`` runs it when no pose comes (hold, trajectory mode, stale master).
The slave's joint states (and wrench) are polled (ros.polled): each cycle
takes those that came since the last, so only the pose wakes the node.
All the control lives in :class:`robo_teleop.core.teleop.teleop_controller.TeleopController`.

The command's header stamp is the stamp of the master pose it was computed
from, so the master -> command latency can be read off any recording.
Status carries the last 1000 cycles' rate, jitter, latency and cost (the wall
time of the cycle's own work, ``cycle_cost_us_p50/p99``) and, run-long on
the node's own clock, ``run_rate_hz``, ``run_period_ms_p50/p99/max``,
``run_periods_over_5ms`` and ``run_latency_ms_p50/p99`` (master stamp -> the
command sent): the loop's own figures, whatever a starved subscriber receives;
``~/reset_statistics`` (std_srvs/Trigger) restarts them, to measure one phase.
``timer_cycles`` counts the cycles the loop timer ran (no pose drove them);
``engaged`` says whether the master's mapping is aligned with the slave (False
from a mode change or a hold until the next following cycle aligns it).

Faults (docs/design.md, "Bad input and faults"): a slave that jumps (a
``/slave_sim/reset``, a restart, joint states that stop and come back) is
re-aligned to, not driven back (the controller's docstring); ``realignments``
and ``last_realign`` on the status count and tell them, and while the joint
states are lost no command is sent. A trajectory is refused while position or
rate mode is engaged or the e-stop is latched, when any point is outside the
joint limits or any velocity over the velocity limits, and when any point or the
joint edge between two (from the current command on) meets the ``scene``. ``~/estop`` also asks the
drive to stop (``/slave_sim/estop``, asynchronously: the answer is
``drive_estop`` on the status); ``~/reset`` clears the controller's e-stop only,
the drive's is released by ``/slave_sim/release``.
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from robo_teleop.config.fixtures import load_fixtures
from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain, load_link_radii
from robo_teleop.config.scene import load_scene
from robo_teleop.core.math.quaternions import quat_to_rot
from robo_teleop.core.math.timing import LoopStatistics
from robo_teleop.core.params import params_of
from robo_teleop.core.planning.collision import ArmModel, Obstacles, path_collision_reason
from robo_teleop.core.planning.multi_axis import knots_to_trajectory
from robo_teleop.core.teleop.teleop_controller import (
    TeleopConfig,
    TeleopController,
)
from robo_teleop.ros.base_node import ERROR, OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import (
    JointStateDecoder,
    JointStateEncoder,
    Vector3StampedEncoder,
    WrenchStampedEncoder,
    decode_pose_stamped,
    decode_vector3_stamped,
    decode_wrench_stamped,
    raw_stamp_ns,
)
from robo_teleop.ros.conversions import (
    joint_trajectory_to_arrays,
    make_mapping,
    stamp_to_sec,
)
from robo_teleop.ros.params import Param
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from robo_teleop.ros.runner import run_node

NODE_NAME = 'bilateral_controller'
STATS_WINDOW = 1000          # cycles kept for the rate, jitter and latency figures
ZERO3 = np.zeros(3)
WATCH_PERIOD_S = 0.005       # how soon a silent master hands the cycle to the loop timer
DRIVE_ESTOP = '/slave_sim/estop'
DRIVE_RELEASE = '/slave_sim/release'

#: A port's E_in is sent once it has grown this much (J) since last sent (docs/passivity.md).
ENERGY_QUANTUM_J = 1e-5
#: Largest joint step (rad) between the collision checks of a received trajectory: the
#: planner's default check_resolution.
TRAJECTORY_CHECK_RESOLUTION = 0.02

# The controller's settings, declared from TeleopConfig's fields (same names).
CONFIG_PARAMS = params_of(TeleopConfig)
CONFIG_NAMES = frozenset(p.name for p in CONFIG_PARAMS)


class BilateralController(TeleopNode):
    """Adapter: messages -> TeleopController.step() -> /slave/joint_command, force."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'control loop rate', 'Hz', range=(10.0, 2000.0)),
        *CONFIG_PARAMS,
        Param('clutch_button', 0, 'index of the clutch in /master/buttons', '', range=(0, 31)),
        Param('energy_divisor', 1, 'publish slave/port_energy at least every Nth cycle, and '
              'whenever its E_in grew by 10 uJ (the launch sets it with the aux streams)', '',
              range=(1, 1000)),
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/',
              read_only=True),
        Param('scene', 'scenes/default.yaml',
              'obstacles every trajectory is checked against, relative to config/',
              read_only=True),
        Param('fixtures', '', "virtual fixtures enforced on the tool target, relative to "
              "config/ ('': none)", read_only=True),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self.chain = load_chain(config_path(self.param('robot')))
            self.controller = TeleopController(self.chain, self._config_from_params())
            # The trajectory check's collision model: the planner's (the robot file's
            # capsules), against the scene the simulator builds.
            self.arm = ArmModel(self.chain, load_link_radii(config_path(self.param('robot'))))
            self.obstacles = Obstacles.from_scene(load_scene(config_path(self.param('scene'))))
            if self.param('fixtures'):
                self.controller.set_fixtures(load_fixtures(self.param('fixtures')))
        except (OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.names = list(self.chain.joint_names)
        self._master_stamp = 0.0
        self._last_step = None              # monotonic time of the last cycle
        self.reset_statistics()
        self._last = None                   # last StepResult
        self._held_cycles = 0
        self._following_cycles = 0          # cycles the following-error window held
        self._timer_cycles = 0              # cycles the loop timer ran, not a master pose
        self._clutch_button = self._clutch_service = False
        # Both 1 kHz outputs go out as CDR bytes (ros.conversions encoders).
        self._cmd_enc = JointStateEncoder(self.names)
        self._force_enc = WrenchStampedEncoder('master_base')

        self.cmd_pub = self.create_publisher(JointState, 'slave/joint_command', SENSOR_QOS)
        self.force_pub = self.create_publisher(WrenchStamped, 'master/force_feedback',
                                               SENSOR_QOS)
        # The clutched scaling, on every change: master_device renders the slave's
        # fixtures where the hand meets them (latched: a device that starts late gets it).
        self.mapping_pub = self.create_publisher(Float64MultiArray, 'teleop/mapping',
                                                 LATCHED_QOS)
        # The channel's two ports exchange their E_in (docs/passivity.md): the slave port's
        # goes back with every force feedback, the master port's comes with the poses.
        self.energy_pub = self.create_publisher(Vector3Stamped, 'slave/port_energy', SENSOR_QOS)
        self._energy_enc = Vector3StampedEncoder('master_base')
        self._energy_sub = self.create_polled_subscription(Vector3Stamped, 'master/port_energy',
                                                           SENSOR_QOS)
        self._energy_cycles = 0
        self._energy_sent = 0.0
        self._energy_divisor = self.param('energy_divisor')
        self._mapping_sent: tuple | None = None
        # The 1 kHz streams come in raw and are read straight from their CDR bytes.
        self._joint_decoder = JointStateDecoder(self.names)
        self.create_subscription(PoseStamped, 'master/pose', self._on_master_pose, SENSOR_QOS,
                                 raw=True)
        self.create_subscription(Joy, 'master/buttons', self._on_buttons, RELIABLE_QOS)
        # Sampled, not dispatched: each cycle takes the joint states (and wrench) that came
        # since the last (ros.polled); only the master pose wakes the node.
        self._joint_sub = self.create_polled_subscription(JointState, 'slave/joint_states',
                                                          SENSOR_QOS)
        self._wrench_sub = None
        self._subscribe_wrench(self.param('feedback') == 'force_reflection')
        self.create_subscription(JointTrajectory, 'trajectory/joint_trajectory',
                                 self._on_trajectory, RELIABLE_QOS)
        self.create_service(SetBool, '~/enable', self._srv_enable)
        self.create_service(SetBool, '~/clutch', self._srv_clutch)
        self.create_service(Trigger, '~/estop', self._srv_estop)
        self.create_service(Trigger, '~/reset', self._srv_reset)
        # The drive's own latched stop, asked for by ~/estop (never waited for).
        self._drive_estop_client = self.create_client(Trigger, DRIVE_ESTOP)
        self._drive_estop = 'not asked'
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._period = 1.0 / self.param('rate_hz')
        # The loop timer runs the cycle when master poses do not (trajectory and hold
        # modes, a late or silent master). While poses drive the loop it is cancelled
        # (an idle 1 kHz timer costs a few percent of a core); a 200 Hz watch re-arms it.
        self._loop_timer = self.create_timer(self._period, self._on_timer)
        self._loop_on = True
        self.create_timer(WATCH_PERIOD_S, self._on_watch)

    # -- parameters ---------------------------------------------------------------
    def _config_from_params(self) -> TeleopConfig:
        values = {name: self.param(name) for name in CONFIG_NAMES}
        for name in ('workspace_lower', 'workspace_upper'):
            values[name] = tuple(values[name])
        return TeleopConfig(**values)

    def validate_parameter(self, name: str, value) -> str | None:
        if name in ('workspace_lower', 'workspace_upper'):
            if len(value) != 3:
                return f'{name} must have 3 values, got {len(value)}'
            lower, upper = (self.pending_value('workspace_lower'),
                            self.pending_value('workspace_upper'))
            if lower is not None and upper is not None and len(lower) == len(upper) == 3 \
                    and not all(lo < hi for lo, hi in zip(lower, upper)):
                return (f'workspace_lower {list(lower)} must be below workspace_upper '
                        f'{list(upper)} on every axis')
        if name in ('condition_slow', 'condition_stop'):
            slow, stop = self.pending_value('condition_slow'), self.pending_value('condition_stop')
            if slow is not None and stop is not None and not slow < stop:
                # Judged together: a crossed pair would stop the slow-down (and raise) every
                # cycle.
                return f'condition_slow {slow} must be below condition_stop {stop}'
        if name == 'rate_hz' and hasattr(self, 'controller'):
            return 'rate_hz is fixed once the node runs'
        return None

    def _apply_parameters(self, params) -> None:
        cfg = self.controller.config
        for p in params:
            if p.name == 'mode':
                self.controller.set_mode(p.value)
            elif p.name == 'scale':
                self.controller.set_mu(p.value)
            elif p.name == 'passivity':
                self.controller.set_passivity(p.value)
            elif p.name == 'energy_divisor':
                self._energy_divisor = p.value
            elif p.name == 'feedback':
                cfg.feedback = p.value
                self._subscribe_wrench(p.value == 'force_reflection')
            elif p.name in ('workspace_lower', 'workspace_upper'):
                self.controller.set_workspace(self.param('workspace_lower'),
                                              self.param('workspace_upper'))
            elif p.name in CONFIG_NAMES:
                setattr(cfg, p.name, p.value)
                if p.name == 'master_timeout_s':
                    self.controller.master_watchdog.timeout = p.value

    # -- inputs -------------------------------------------------------------------
    def _subscribe_wrench(self, wanted: bool) -> None:
        # Only force reflection reads the wrist sensor: 1 kHz it need not pay for otherwise.
        if wanted and self._wrench_sub is None:
            self._wrench_sub = self.create_polled_subscription(WrenchStamped, 'slave/wrench',
                                                               SENSOR_QOS)
        elif not wanted and self._wrench_sub is not None:
            self.destroy_polled_subscription(self._wrench_sub)
            self._wrench_sub = None

    def _on_master_pose(self, raw: bytes) -> None:
        try:
            stamp, position, quat = decode_pose_stamped(raw)
        except ValueError as exc:
            self.reject('master/pose', str(exc))
            return
        now = time.monotonic()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = quat_to_rot(quat), position
        self._master_stamp = stamp
        self.controller.update_master(T, None, now, stamp=stamp)
        if self.controller.mode in ('position', 'rate'):
            self._cycle(now, raw_stamp_ns(raw))
            if self._loop_on:
                self._loop_timer.cancel()
                self._loop_on = False

    def _on_buttons(self, msg: Joy) -> None:
        index = self.param('clutch_button')
        if index >= len(msg.buttons):
            self.reject('master/buttons', f'no button {index} in {len(msg.buttons)} buttons')
            return
        self._clutch_button = bool(msg.buttons[index])
        # At the press's own instant: the poses may have run ahead of this message.
        self.controller.update_clutch(self._clutch_button or self._clutch_service,
                                      stamp=stamp_to_sec(msg.header.stamp))

    def _on_joint_states(self, raw: bytes) -> None:
        try:
            _, q, qd, _ = self._joint_decoder.decode(raw)
        except ValueError as exc:
            self.reject('slave/joint_states', str(exc))
            return
        self.controller.update_slave(q, qd)

    def _on_wrench(self, raw: bytes) -> None:
        try:
            _, frame, force, _ = decode_wrench_stamped(raw)
        except ValueError as exc:
            self.reject('slave/wrench', str(exc))
            return
        if frame not in ('slave_ee', 'slave_base', ''):
            self.reject('slave/wrench', f'frame {frame!r} is neither slave_ee nor slave_base')
            return
        self.controller.update_wrench(force, frame='slave_ee' if frame == 'slave_ee'
                                      else 'slave_base')

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            refusal = self.controller.trajectory_refusal()   # before the work of reading it
            if refusal:
                raise ValueError(refusal)
            traj = self._trajectory_from_msg(msg)
            self.controller.set_trajectory(traj, time.monotonic())
        except ValueError as exc:
            self.reject('trajectory/joint_trajectory', str(exc))
            return
        if self.param('mode') != 'trajectory':   # keep `ros2 param get mode` truthful
            self.set_parameters([Parameter('mode', value='trajectory')])
        self.get_logger().info(f'executing a trajectory of {len(msg.points)} points, '
                               f'{traj.duration:.2f} s')

    def _trajectory_from_msg(self, msg: JointTrajectory):
        times, pos, vel, acc = joint_trajectory_to_arrays(msg, self.names)
        n = len(self.names)
        # Every point, not only the end; velocities a point leaves out read as zeros. The
        # scene too: the points and the straight joint edges between them (the spline
        # between two knots stays near their edge), from where the command is.
        self.controller.check_trajectory_points(pos, vel)
        self._check_against_scene(pos)
        if times[0] > 0.0:   # start from where the command is now
            start = self.controller.q_cmd if self.controller.q_cmd is not None else pos[0]
            if path_collision_reason(self.arm, self.obstacles, np.vstack([start, pos[0]]),
                                     resolution=TRAJECTORY_CHECK_RESOLUTION):
                raise ValueError('the path from the current command to point 0 meets '
                                 'the scene')
            times = np.r_[0.0, times]
            pos, vel, acc = (np.vstack([start, pos]), np.vstack([np.zeros(n), vel]),
                             np.vstack([np.zeros(n), acc]))
        return knots_to_trajectory(times, pos, vel, acc)

    def _check_against_scene(self, positions: np.ndarray) -> None:
        reason = path_collision_reason(self.arm, self.obstacles, positions,
                                       resolution=TRAJECTORY_CHECK_RESOLUTION)
        if reason:
            raise ValueError(reason)

    # -- services ---------------------------------------------------------------------
    def _srv_enable(self, request, response):
        self.controller.enabled = bool(request.data)
        self.controller.engaged = False
        response.success, response.message = True, f'enabled={self.controller.enabled}'
        return response

    def _srv_clutch(self, request, response):
        # The clutch is held while either the button or the service holds it.
        self._clutch_service = bool(request.data)
        self.controller.update_clutch(self._clutch_button or self._clutch_service)
        response.success, response.message = True, f'clutch={bool(request.data)}'
        return response

    def _srv_estop(self, request, response):
        self.controller.emergency_stop()
        self.get_logger().warning('emergency stop: holding the slave')
        message = 'emergency stop engaged (the trajectory, if any, dropped); call reset to clear'
        # The drive latches a stop of its own: asked for, not waited for (an answer comes
        # through the executor, never on the loop's cycle).
        if self._drive_estop_client.service_is_ready():
            self._drive_estop = 'asked'
            future = self._drive_estop_client.call_async(Trigger.Request())
            future.add_done_callback(self._on_drive_estop)
            message += f'; {DRIVE_ESTOP} called (the drive holds until {DRIVE_RELEASE})'
        else:
            self._drive_estop = 'unavailable'
            message += (f'; {DRIVE_ESTOP} is not available: the drive was not stopped, '
                        'the controller holds the slave')
            self.get_logger().warning(f'{DRIVE_ESTOP} is not available: only the controller '
                                      'holds')
        response.success, response.message = True, message
        return response

    def _on_drive_estop(self, future) -> None:
        try:
            result = future.result()
        except Exception as exc:   # noqa: BLE001 - a failed call is told, not raised
            self._drive_estop = f'failed: {exc}'
        else:
            self._drive_estop = ('latched' if result.success
                                 else f'refused: {result.message}')
        if self._drive_estop != 'latched':
            self.get_logger().warning(f'{DRIVE_ESTOP}: {self._drive_estop}')

    def _srv_reset(self, request, response):
        self.controller.clear_emergency_stop()
        message = 'emergency stop cleared (a dropped trajectory must be sent again)'
        if self._drive_estop in ('asked', 'latched'):
            # This reset is the controller's alone: the drive's stop is released only by its
            # own service (whether someone did since, the controller cannot tell cheaply).
            what = 'latched' if self._drive_estop == 'latched' else 'was asked for'
            message += (f'; the drive {what} the e-stop of the last ~/estop ({DRIVE_ESTOP}) '
                        f'and this reset does not release it: {DRIVE_RELEASE} does')
        response.success, response.message = True, message
        return response

    def reset_statistics(self) -> None:
        self._stats = LoopStatistics(STATS_WINDOW)

    # -- the cycle --------------------------------------------------------------------
    def _on_watch(self) -> None:
        if self._loop_on:
            return
        late = (self._last_step is None
                or time.monotonic() - self._last_step >= 1.5 * self._period)
        if late or self.controller.mode not in ('position', 'rate'):
            self._loop_timer.reset()         # re-arms the cancelled timer
            self._loop_on = True
            self._on_timer()

    def _on_timer(self) -> None:
        # Runs only while no pose drives the cycle: each pose cancels this timer (a tick
        # already queued when it was cancelled is dropped here).
        if self._loop_on:
            self._timer_cycles += 1
            self._cycle(time.monotonic(), None)

    def _take_inputs(self) -> None:
        for raw, _ in self._joint_sub.take_all():
            self._on_joint_states(raw)
        for raw, _ in self._energy_sub.take_all():
            try:
                self.controller.update_master_energy(decode_vector3_stamped(raw)[1][0])
            except ValueError as exc:
                self.reject('master/port_energy', str(exc))
        if self._wrench_sub is not None:
            for raw, _ in self._wrench_sub.take_all():
                self._on_wrench(raw)

    def _cycle(self, now: float, master_stamp_ns: int | None) -> None:
        started = time.perf_counter()
        # A cycle of its own is stamped with the instant it computes for, taken with `now`:
        # a cycle preempted halfway must not send a decision stamped as younger than it is.
        stamp = (master_stamp_ns if master_stamp_ns is not None
                 else self.get_clock().now().nanoseconds)
        self._take_inputs()
        dt = self._period if self._last_step is None else now - self._last_step
        if self._last_step is not None:
            self._stats.add_period(dt)
        self._last_step = now
        result = self.controller.step(now, dt)
        if result is None:
            return
        self._last = result
        if result.hold_reason:
            self._held_cycles += 1
        if 'following' in result.limited:
            self._following_cycles += 1
        if result.send:    # not while the slave's joint states are lost (it may restart)
            self.cmd_pub.publish(self._cmd_enc.encode(stamp, result.q, result.qd,
                                                      result.effort))
        if master_stamp_ns is not None:
            # Master stamp -> command sent, on the node's clock, which is the master's
            # too (sim time with use_sim_time); the force feedback goes out after it.
            self._stats.add_latency(self.get_clock().now().nanoseconds * 1e-9
                                    - self._master_stamp)
        self.force_pub.publish(self._force_enc.encode(stamp, result.force, ZERO3))
        # E_in once it has grown by ENERGY_QUANTUM_J, and every energy_divisor-th cycle
        # (master_device's reason: a lag in energy, not in time).
        self._energy_cycles += 1
        port = self.controller.passivity_port
        if (port.energy_in_j - self._energy_sent >= ENERGY_QUANTUM_J
                or self._energy_cycles >= self._energy_divisor):
            self._energy_cycles = 0
            self._energy_sent = port.energy_in_j
            self.energy_pub.publish(self._energy_enc.encode(
                stamp, (port.energy_in_j, port.energy_out_j, port.energy_observed_j)))
        self._publish_mapping()
        self._stats.add_cost(time.perf_counter() - started)

    def _publish_mapping(self) -> None:
        c = self.controller
        m = c.mapping
        engaged = c.engaged and c.mode == 'position' and not m.clutched and not c.estopped
        key = (m.mu, *m.offset.tolist(), engaged)
        if key != self._mapping_sent:
            self.mapping_pub.publish(make_mapping(m.mu, m.offset, engaged))
            self._mapping_sent = key

    # -- status -----------------------------------------------------------------------
    def status_level(self) -> tuple[int, str]:
        if self._last is None:
            return WARN, 'waiting for /slave/joint_states'
        if self.controller.estopped:
            return ERROR, 'emergency stop'
        if self._last.hold_reason:
            return WARN, f'holding: {self._last.hold_reason}'
        return OK, f'{self.controller.mode}'

    def status_values(self) -> dict[str, object]:
        c, r = self.controller, self._last
        values: dict[str, object] = {'mode': c.mode, 'clutch': c.clutch, 'scale': c.mapping.mu,
                                     'engaged': c.engaged,
                                     'enabled': c.enabled, 'estop': c.estopped,
                                     'held_cycles': self._held_cycles,
                                     'following_cycles': self._following_cycles,
                                     'timer_cycles': self._timer_cycles,
                                     'rate_set_hz': 1.0 / self._period,
                                     'realignments': c.realignments,
                                     'last_realign': c.last_realign or 'none',
                                     'slave_lost': c.slave_lost,
                                     'drive_estop': self._drive_estop}
        # How long since the last master pose arrived (what the stale-input watchdog reads):
        # the status's stamp minus it is when that pose was received.
        if (age := c.master_watchdog.age(time.monotonic())) < float('inf'):
            values['master_age_ms'] = age * 1e3
        values.update(self._stats.figures())
        if r is not None:
            values.update(tracking_error_mm=r.tracking_error * 1e3, condition=r.condition,
                          hold_reason=r.hold_reason or 'none',
                          limited=','.join(r.limited) or 'none',
                          following_error_rad=r.following_error,
                          force_n=float(np.linalg.norm(r.force)))
        port = c.passivity_port
        values.update(passivity=('on' if port.controlling else 'off' if not port.enabled
                                 else "waiting for the master port's energy"),
                      energy_observed_j=port.energy_observed_j,
                      energy_dissipated_j=port.energy_dissipated_j,
                      passivity_drift_mm=1e3 * float(np.linalg.norm(port.drift)))
        if c.fixtures:
            e = c.fixture_state
            values.update(fixtures=len(c.fixtures),
                          fixture_holding=','.join(e.holding) if e and e.holding else 'none',
                          fixture_penetration_mm=1e3 * e.penetration if e else 0.0)
        return values

    def on_shutdown(self) -> None:
        # Leave the slave holding and the hand unloaded.
        stamp = self.get_clock().now().nanoseconds
        if self._last is not None:
            self.cmd_pub.publish(self._cmd_enc.encode(
                stamp, self._last.q, np.zeros(len(self.names)), self._last.effort))
        self.force_pub.publish(self._force_enc.encode(stamp, ZERO3, ZERO3))
        m = self.controller.mapping
        self.mapping_pub.publish(make_mapping(m.mu, m.offset, False))


def main(args=None) -> int:
    return run_node(BilateralController, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
