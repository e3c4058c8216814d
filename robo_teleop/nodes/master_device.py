"""The haptic master device driver: handle pose and twist out, force feedback in.

Each cycle (``rate_hz``, default 1 kHz) the node brings the device's world to
now and then runs its driver:

1. the world (:class:`~robo_teleop.core.device.device_world.DeviceWorld`):
   the operator source (``operator``: scripted | replay | keyboard | joy; see
   :mod:`robo_teleop.operators`) gives the hand's target and the buttons, the
   virtual hand pulls the true handle towards it, and the simulated Touch
   integrates up to now with the amplifiers holding the last command; a late
   cycle is integrated in steps of at most ``sim_max_step_s``;
2. the driver (:class:`~robo_teleop.core.device.device_backend.TouchDriver`)
   reads only what hardware gives (encoder registers, pot ADC codes), turns
   them into joint angles and rates, handle pose and twist, and publishes
   them, stamped with the node clock at the moment the device was brought to
   and sampled at;
3. the force feedback (zero when the watchdog fired) plus the force of the
   virtual fixtures (``fixtures``: god-object rendering,
   :class:`~robo_teleop.core.device.haptic_rendering.GodObjectRenderer`, here in
   the loop, never across DDS) becomes ``tau = J^T F`` -> motor currents ->
   amplifier volts, saturated at the device's peak force, written to the
   amplifiers for the next cycle. The ``master_base`` fixtures are rendered
   always; the ``slave_base`` ones through the controller's clutched scaling
   (``teleop/mapping``) while it maps the hand and its force feedback is fresh.

The operator's clock starts with the node, or, with ``wait_for_subscribers``
N > 0, once ``master/pose`` has N subscribers (the launch script sets it to the
controller and the recorder it starts): until then the hand holds at the
session's start, so a scripted or replayed session is neither recorded in part
nor played to a controller that is not listening yet.

Topics (relative names, so remappable):

- ``master/pose`` (PoseStamped, master_handle in ``master_base``), ``master/twist``
  (TwistStamped, ``[v; w]`` of the handle in ``master_base``),
  ``master/joint_states`` (JointState ``master_joint_1..6``: position rad,
  velocity rad/s, effort = the commanded joint torques N m, zero on the
  passive gimbal): every cycle, best effort.
- ``master/rendered_wrench`` (WrenchStamped in ``master_base``): the force the
  amplifier commands make at the handle (feedback and fixtures together, after
  saturation), with the twist and joint states (``aux_divisor``).
- ``teleop/mapping`` (Float64MultiArray, latched, subscribed with slave_base
  fixtures): the controller's scale and clutch offset
  (:data:`~robo_teleop.ros.conversions.MAPPING_LABELS`).
- ``master/buttons`` (Joy, reliable): ``buttons = [clutch, button_1, button_2]``
  (1 = pressed), ``axes`` empty; on every change and at ``buttons_rate_hz``.
- ``master/force_feedback`` (WrenchStamped in ``master_base``, subscribed):
  the force part is rendered (the Touch renders 3-DOF force; the torque is
  ignored). NaN/Inf, a frame other than ``master_base``, or a force above
  ``max_force_n`` is rejected and the force zeroed. No command for
  ``force_timeout_s`` -> zero force (the watchdog; on /teleop/status). Two
  publishers interleaving it (another graph's controller on this domain) ->
  refused and the force zeroed until one has been quiet 0.5 s
  (``ros.sole_sender``; status ``force_rival``, ``force_refused``).
- ``joy`` (Joy, subscribed with ``operator: joy``).

Keyboard bindings (``operator: keyboard``, the node must run in a terminal):
w/s +x/-x, a/d +y/-y, r/f +z/-z (``keyboard_step`` m per press, slewed at
``keyboard_speed``), space toggles the clutch, 1/2 toggle the stylus
buttons, h returns home, Ctrl-C stops the node.
"""
from __future__ import annotations

import atexit
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Float64MultiArray

from robo_teleop.config.device import load_device_config
from robo_teleop.config.fixtures import load_fixtures
from robo_teleop.config.session import load_session
from robo_teleop.core.device.device_backend import TouchDriver
from robo_teleop.core.device.device_world import DeviceWorld
from robo_teleop.core.device.haptic_device import JOINT_NAMES
from robo_teleop.core.device.haptic_rendering import CouplingEnergyObserver, GodObjectRenderer
from robo_teleop.core.math.timing import RollingWindow
from robo_teleop.core.teleop.passivity import (
    DEFAULT_REMOTE_RESERVE_J,
    DEFAULT_RESERVE_J,
    ImpedancePassivityController,
)
from robo_teleop.core.teleop.virtual_fixtures import slave_to_master_fixtures
from robo_teleop.operators import (
    JoyOperator,
    KeyboardOperator,
    ReplayOperator,
    ScriptedOperator,
    workspace_box,
)
from robo_teleop.ros.base_node import OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import (
    JointStateEncoder,
    PoseStampedEncoder,
    TwistStampedEncoder,
    Vector3StampedEncoder,
    WrenchStampedEncoder,
    decode_vector3_stamped,
    decode_wrench_stamped,
)
from robo_teleop.ros.conversions import mapping_to_arrays, ns_to_stamp
from robo_teleop.ros.params import Param
from robo_teleop.ros.qos import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from robo_teleop.ros.runner import run_node
from robo_teleop.ros.sole_sender import SoleSender

NODE_NAME = 'master_device'
BASE_FRAME = 'master_base'
STATS_WINDOW = 1000          # cycles kept for the period and loop-cost figures
STALL_PERIODS = 5            # a period this many times too long: the process was held up
WAIT_PERIOD_S = 0.02         # how often a waiting operator looks for its subscribers
MAX_CATCH_UP_S = 0.5         # a longer gap means the process was stopped: the world waits
WATCHDOG_WAITING, WATCHDOG_OK, WATCHDOG_TIMEOUT = 'waiting', 'ok', 'timeout'
ZERO3 = np.zeros(3)
#: A port's E_in is sent once it has grown this much (J) since last sent (docs/passivity.md).
ENERGY_QUANTUM_J = 1e-5

#: Gamepads: best effort matches every publisher (joy_node's reliable one too), and a
#: queue keeps a quick press and release from being lost between two callbacks.
JOY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.BEST_EFFORT)

#: Parameters that shape the node at start-up; changing them later is refused.
FIXED_PARAMETERS = ('rate_hz', 'operator', 'session', 'device', 'replay_bag', 'replay_topic',
                    'loop_session', 'seed', 'sim_max_step_s', 'joy_topic', 'joy_axes',
                    'joy_buttons', 'wait_for_subscribers',
                    'wait_timeout_s', 'fixtures')


class MasterDevice(TeleopNode):
    """The haptic master device driver: handle pose and twist out, force feedback in."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'device loop rate', 'Hz', range=(10.0, 2000.0)),
        Param('operator', 'scripted', 'operator input source',
              choices=('scripted', 'replay', 'keyboard', 'joy')),
        Param('session', 'sessions/default.yaml', 'scripted session file, relative to config/'),
        Param('force_timeout_s', 0.05, 'zero the force after this long without a command', 's',
              range=(0.001, 10.0)),
        Param('device', 'devices/touch.yaml', 'device data table, relative to config/'),
        Param('max_force_n', 100.0, 'reject force commands above this as absurd (they are '
              'saturated at the device peak force below it)', 'N', range=(0.0, 1.0e4)),
        Param('buttons_rate_hz', 20.0, 'republish master/buttons at least this often', 'Hz',
              range=(10.0, 1000.0)),
        Param('loop_session', False, 'repeat the scripted session or replay; otherwise the '
              'hand holds at the last point'),
        Param('replay_bag', '', 'operator replay: recorded bag folder (or .mcap file)'),
        Param('replay_topic', '/master/pose', 'operator replay: the pose topic in the bag'),
        Param('keyboard_step', 0.002, 'operator keyboard: target step per key press', 'm',
              range=(1.0e-5, 0.05)),
        Param('keyboard_speed', 0.05, 'operator keyboard: speed the target moves at', 'm/s',
              range=(0.001, 0.5)),
        Param('joy_topic', 'joy', 'operator joy: the sensor_msgs/Joy topic'),
        Param('joy_deadzone', 0.05, 'operator joy: stick deadzone (ROS joy convention)', '',
              range=(0.0, 0.9)),
        Param('joy_enable_button', 4, 'operator joy: dead-man button index (-1: none)', '',
              range=(-1, 31)),
        Param('joy_axes', [1, 0, 4], 'operator joy: Joy.axes indices driving x, y, z'),
        Param('joy_buttons', [5, 0, 1], 'operator joy: Joy.buttons indices of the clutch, '
              'button_1, button_2'),
        Param('joy_speed', 0.05, 'operator joy: target speed at full deflection', 'm/s',
              range=(0.001, 0.5)),
        Param('sim_max_step_s', 0.002, 'longest integration step of the simulated device; '
              'a late cycle up to this long is one step, not two', 's', range=(1.0e-5, 0.005)),
        Param('seed', -1, 'seed of the simulated sensor noise (-1: fresh)', '',
              range=(-1, 2**31 - 1)),
        Param('publish_divisor', 1, 'publish master/pose every Nth device cycle (1: every '
              'cycle; the exchange rate of a loop slower than the device, whose servo and '
              'force rendering stay at rate_hz)', '', range=(1, 1000)),
        Param('aux_divisor', 1, 'publish master/twist, master/joint_states and '
              'master/rendered_wrench every Nth cycle (1: every cycle, the design rate), and '
              'master/port_energy at least that often', '', range=(1, 1000)),
        Param('wait_for_subscribers', 0, 'the operator\'s clock starts once master/pose has '
              'this many subscribers (the hand holds at its start until then; 0: at once), so '
              'a scripted or replayed session is not played to nobody', '', range=(0, 64)),
        Param('wait_timeout_s', 30.0, 'start the operator anyway after waiting this long for '
              'the subscribers (with a warning)', 's', range=(0.0, 3600.0)),
        Param('fixtures', '', "virtual fixtures rendered in the device loop, relative to "
              "config/ ('': none); slave_base ones through the controller's teleop/mapping"),
        Param('passivity', True, 'time-domain passivity of the channel to the slave: the '
              'force feedback damped by what the slave port has put in (docs/passivity.md)'),
    )

    def __init__(self, **node_kwargs) -> None:
        self._running = False
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self.params = load_device_config(self.param('device'))
            self.operator = self._make_operator()
            fixtures = (load_fixtures(self.param('fixtures'), device=self.param('device'))
                        if self.param('fixtures') else ())
        except (OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        atexit.register(self.operator.close)   # a keyboard gives the terminal back
        seed = self.param('seed')
        op = self.operator
        self.world = DeviceWorld(self.params, op.sample, op.hand, op.start,
                                 max_step=self.param('sim_max_step_s'),
                                 rng=np.random.default_rng(None if seed < 0 else seed))
        self.backend = self.world.backend
        self.driver = TouchDriver(self.params)
        # The device starts in its inkwell (home), where the encoders are zeroed.
        self.driver.calibrate(self.backend.read_encoder_counts())

        # force feedback and its watchdog
        self._force_cmd = np.zeros(3)
        self._force_time: float | None = None
        self._watchdog = WATCHDOG_WAITING
        self._volts = np.zeros(3)
        self._effort = np.zeros(6)
        self._cache_parameters()

        # Virtual fixtures, rendered here at the device rate (never across DDS): the
        # master_base ones always, the slave_base ones where the controller's mapping
        # puts them while it maps (engaged, not clutched) and its force feedback is fresh.
        self._fixtures_local = tuple(f for f in fixtures if f.frame == BASE_FRAME)
        self._fixtures_slave = tuple(f for f in fixtures if f.frame != BASE_FRAME)
        self._mapping: tuple[float, np.ndarray] | None = None     # (scale, offset)
        self._mapped: tuple | None = None     # the mapping the renderer's fixtures are from
        self.renderer = (GodObjectRenderer.from_device(self._fixtures_local, self.params)
                         if fixtures else None)
        self.coupling = CouplingEnergyObserver()
        self._fixture = None                  # the last RenderedForce
        self._feedback = np.zeros(3)          # the force feedback part of the last command

        # The channel's master port (docs/passivity.md): the feedback it renders against the
        # handle's motion, faded with its credit and damped by what the slave port put in,
        # a harvesting damper (within the device's damping and peak force) filling the two
        # reserves, and the credit beyond its own reserve relayed to the slave's (the
        # joules the slave put in and the hand never took back: drift recovery at rest);
        # until the slave's energy comes it observes only (a controller without passivity
        # starves nobody).
        self.passivity = ImpedancePassivityController(
            max_damping=self.params.max_damping, enabled=self.param('passivity'),
            wait_for_remote=True, reserve_j=DEFAULT_RESERVE_J,
            remote_reserve_j=DEFAULT_REMOTE_RESERVE_J, force_limit=self.params.peak_force,
            relay_surplus=True)
        self._energy_sent = 0.0               # the E_in last sent
        self._x_previous: np.ndarray | None = None

        # loop state and figures
        self._t0 = time.monotonic()
        self._last_cycle: float | None = None
        self._periods = RollingWindow(STATS_WINDOW)
        self._costs = RollingWindow(STATS_WINDOW)
        self.cycles = 0
        self.stalls = 0              # periods over STALL_PERIODS nominal ones
        self.stalled_s = 0.0         # the time they lost beyond one period each
        self._period = 1.0 / self.param('rate_hz')
        self._q = np.array(self.params.geometry.home_joints)
        self._qd = np.zeros_like(self._q)
        self._buttons_sent: tuple[bool, ...] | None = None
        self._buttons_time = -1e9
        self._pose_time = -1e9              # monotonic time of the last pose published
        self._cpu_mark = (time.monotonic(), time.process_time())
        self._cpu_percent = 0.0

        # messages reused every cycle; the three 1 kHz streams go out as CDR bytes
        self._pose_enc = PoseStampedEncoder(BASE_FRAME)
        self._twist_enc = TwistStampedEncoder(BASE_FRAME)
        self._joint_enc = JointStateEncoder(JOINT_NAMES)
        self._buttons_msg = Joy()
        self._buttons_msg.header.frame_id = BASE_FRAME

        self.pose_pub = self.create_publisher(PoseStamped, 'master/pose', SENSOR_QOS)
        self.twist_pub = self.create_publisher(TwistStamped, 'master/twist', SENSOR_QOS)
        self.joint_pub = self.create_publisher(JointState, 'master/joint_states', SENSOR_QOS)
        self.buttons_pub = self.create_publisher(Joy, 'master/buttons', RELIABLE_QOS)
        self.rendered_pub = self.create_publisher(WrenchStamped, 'master/rendered_wrench',
                                                  SENSOR_QOS)
        self._rendered_enc = WrenchStampedEncoder(BASE_FRAME)
        if self._fixtures_slave:
            self.create_subscription(Float64MultiArray, 'teleop/mapping', self._on_mapping,
                                     LATCHED_QOS)
        # 1 kHz: raw, read straight from the CDR bytes (ros.cdr), and polled: each device
        # tick takes what came since the last (ros.polled).
        self._force_sub = self.create_polled_subscription(WrenchStamped, 'master/force_feedback',
                                                          SENSOR_QOS)
        self._force_sender = SoleSender()
        self._energy_sub = self.create_polled_subscription(Vector3Stamped, 'slave/port_energy',
                                                           SENSOR_QOS)
        self.energy_pub = self.create_publisher(Vector3Stamped, 'master/port_energy',
                                                SENSOR_QOS)
        self._energy_enc = Vector3StampedEncoder(BASE_FRAME)
        if isinstance(self.operator, JoyOperator):
            self.create_subscription(Joy, self.param('joy_topic'), self._on_joy, JOY_QOS)
        if isinstance(self.operator, KeyboardOperator):
            self.get_logger().info(KeyboardOperator.bindings_help())
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_loop_timer(self._period, self._on_timer)
        self._wait_timer = self.create_timer(WAIT_PERIOD_S, self._on_wait)
        self._on_wait()
        self._running = True

    # -- set-up ---------------------------------------------------------------------------
    def _make_operator(self):
        kind = self.param('operator')
        loop = self.param('loop_session')
        if kind == 'scripted':
            session = load_session(self.param('session'), start=self.params.home_position)
            return ScriptedOperator(session, loop=loop)
        if kind == 'replay':
            bag = self.param('replay_bag')
            if not bag:
                raise ValueError('operator replay needs replay_bag (a recorded bag folder)')
            return ReplayOperator.from_bag(bag, pose_topic=self.param('replay_topic'),
                                           loop=loop)
        home = self.params.home_position
        lower, upper = workspace_box(home)
        if kind == 'keyboard':
            return KeyboardOperator(home, lower, upper, step=self.param('keyboard_step'),
                                    speed=self.param('keyboard_speed'))
        return JoyOperator(home, lower, upper, axes=self.param('joy_axes'),
                           buttons=self.param('joy_buttons'),
                           enable_button=self.param('joy_enable_button'),
                           deadzone=self.param('joy_deadzone'), speed=self.param('joy_speed'))

    def validate_parameter(self, name: str, value) -> str | None:
        if self._running and name in FIXED_PARAMETERS:
            return f'{name} is fixed once the node runs'
        if name in ('joy_axes', 'joy_buttons') and (
                len(value) != 3 or any(not isinstance(v, int) or v < 0 for v in value)):
            return f'{name} must be 3 indices >= 0, got {list(value)}'
        return None

    def _cache_parameters(self) -> None:
        # Read once per change, not per cycle: get_parameter costs more than the loop can spare.
        self._force_timeout = self.param('force_timeout_s')
        self._max_force = self.param('max_force_n')
        self._buttons_period = 1.0 / self.param('buttons_rate_hz')
        self._aux_divisor = self.param('aux_divisor')
        # A pose when this long has passed since the last: half a cycle short of the divisor.
        self._publish_gap_s = (self.param('publish_divisor') - 0.5) / self.param('rate_hz')

    def _apply_parameters(self, params) -> None:
        self._cache_parameters()
        op = self.operator
        for p in params:
            if p.name == 'passivity':
                self.passivity.enabled = p.value
            if isinstance(op, KeyboardOperator) and p.name == 'keyboard_step':
                op.step = p.value
            elif isinstance(op, KeyboardOperator) and p.name == 'keyboard_speed':
                op.speed = p.value
            elif isinstance(op, JoyOperator) and p.name == 'joy_deadzone':
                op.deadzone = p.value
            elif isinstance(op, JoyOperator) and p.name == 'joy_enable_button':
                op.enable_button = p.value
            elif isinstance(op, JoyOperator) and p.name == 'joy_speed':
                op.speed = p.value

    # -- inputs ---------------------------------------------------------------------------
    def _on_force(self, raw: bytes, info: dict) -> None:
        if not self._force_sender.heard(info.get('publication_sequence_number'),
                                        time.monotonic()):
            # Two controllers on this domain: neither drives the operator's hand (the
            # watchdog then says so) until one has gone quiet.
            self._zero_force()
            if self._force_sender.refused == 1:
                self.get_logger().error('two publishers send master/force_feedback (another '
                                        'graph on this ROS domain?): force zeroed, refused')
            return
        try:
            _, frame, force, _ = decode_wrench_stamped(raw)
            if frame not in ('', BASE_FRAME):
                raise ValueError(f'frame {frame!r} is not {BASE_FRAME!r}')
            norm = float(np.linalg.norm(force))
            if norm > self._max_force:
                raise ValueError(f'|force| {norm:.6g} N is above max_force_n '
                                 f'{self._max_force:g} N')
        except ValueError as exc:
            self._zero_force()
            self.reject('master/force_feedback', f'{exc}; force zeroed')
            return
        self._force_cmd = force
        self._force_time = time.monotonic()

    def _on_slave_energy(self, raw: bytes) -> None:
        try:
            _, energy = decode_vector3_stamped(raw)
            # E_in to spend; E_out says how much of the slave's reserve is left
            self.passivity.receive(energy[0], energy[1])
        except ValueError as exc:
            self.reject('slave/port_energy', str(exc))

    def _on_mapping(self, msg: Float64MultiArray) -> None:
        try:
            scale, offset, engaged = mapping_to_arrays(msg)
        except ValueError as exc:
            self.reject('teleop/mapping', f'{exc}; the slave fixtures are not rendered')
            self._mapping = None
            return
        self._mapping = (scale, offset) if engaged else None

    def _fixtures_now(self) -> None:
        """Give the renderer the fixtures of this moment's mapping (when it changed)."""
        mapping = self._mapping if self._watchdog == WATCHDOG_OK else None
        key = None if mapping is None else (mapping[0], *mapping[1].tolist())
        if key == self._mapped:
            return
        fixtures = self._fixtures_local
        if mapping is not None:
            fixtures += slave_to_master_fixtures(self._fixtures_slave, mu=mapping[0],
                                                 offset=mapping[1])
        self.renderer.set_fixtures(fixtures)
        self._mapped = key

    def _zero_force(self) -> None:
        self._force_cmd = np.zeros(3)
        self._zero_volts()

    def _zero_volts(self) -> None:
        self._volts = np.zeros(3)
        self._effort[:] = 0.0
        self.backend.write_amplifier_commands(self._volts)

    def _on_joy(self, msg: Joy) -> None:
        try:
            self.operator.on_joy(msg.axes, msg.buttons, time.monotonic() - self._t0)
        except ValueError as exc:
            self.reject('joy', str(exc))

    # -- the device loop ------------------------------------------------------------------
    def _on_wait(self) -> None:
        wanted = self.param('wait_for_subscribers')
        have = self.pose_pub.get_subscription_count()
        waited = time.monotonic() - self._t0
        if have < wanted and waited < self.param('wait_timeout_s'):
            return
        self._wait_timer.cancel()
        self.world.start_session()
        if have < wanted:
            self.get_logger().warning(f'only {have} of {wanted} subscribers on master/pose '
                                      f'after {waited:.1f} s: the operator starts anyway')
        elif wanted:
            self.get_logger().info(f'{have} subscribers on master/pose: the operator starts')

    def session_time(self) -> float:
        """The operator's clock (s): world time since it started, 0 while it waits."""
        return self.world.session_time()

    def _on_timer(self) -> None:
        world_t = self.world.t
        if time.monotonic() - self._t0 <= world_t:
            return   # the driver needs time to move on
        # The force feedback first: it drives the amplifiers only from this cycle's
        # _finish on, and taking it after the stamp would put it on the loop's latency.
        start = time.perf_counter()
        for raw, info in self._force_sub.take_all():
            self._on_force(raw, info)
        for raw, _ in self._energy_sub.take_all():
            self._on_slave_energy(raw)
        now = time.monotonic()
        # The simulated device is brought to this moment and sampled at it: the stamp.
        stamp_ns = self.get_clock().now().nanoseconds
        dt = now - self._t0 - world_t
        if self._last_cycle is not None:
            period = now - self._last_cycle
            self._periods.add(period)
            if period > STALL_PERIODS * self._period:
                self.stalls += 1
                self.stalled_s += period - self._period
        self._last_cycle = now
        if dt > MAX_CATCH_UP_S:
            # The process was stopped (SIGSTOP, a debugger): the world waited with it.
            self._t0 += dt - self._period
            dt = self._period
        if self._force_time is not None and now - self._force_time > self._force_timeout:
            if self._watchdog != WATCHDOG_TIMEOUT:
                self._watchdog = WATCHDOG_TIMEOUT
                self._zero_force()
                self.get_logger().warning(
                    f'no force feedback for {self._force_timeout:g} s: force zeroed')
        elif self._force_time is not None:
            self._watchdog = WATCHDOG_OK

        # The pose goes out as soon as it is known: the loop waits on it, not on the rest.
        self._sample(dt)
        pose = self.driver.handle_pose(self._q)
        # Every publish_divisor-th cycle, by time: after a late cycle the next pose goes at
        # once rather than up to a divisor later.
        if now - self._pose_time >= self._publish_gap_s:
            self.pose_pub.publish(self._pose_enc.encode_transform(stamp_ns, pose))
            self._pose_time = now
        v = self._finish(dt, pose[:3, 3])
        if self.cycles % self._aux_divisor == 0:
            self.twist_pub.publish(self._twist_enc.encode(stamp_ns, v[:3], v[3:]))
            self.joint_pub.publish(self._joint_enc.encode(stamp_ns, self._q, self._qd,
                                                          self._effort))
            self.rendered_pub.publish(self._rendered_enc.encode(
                stamp_ns, self.rendered_force() if self._volts.any() else ZERO3, ZERO3))
        # The port's energies: E_in is what the slave port may spend (E_out and E_obs for the
        # record). Sent when E_in has grown by ENERGY_QUANTUM_J, and with the aux streams: a
        # held E_in only errs on the safe side, and held for time (not energy) its lag
        # would make the far side dissipate what the channel never made.
        p = self.passivity
        if (p.energy_in_j - self._energy_sent >= ENERGY_QUANTUM_J
                or self.cycles % self._aux_divisor == 0):
            self.energy_pub.publish(self._energy_enc.encode(
                stamp_ns, (p.energy_in_j, p.energy_out_j, p.energy_observed_j)))
            self._energy_sent = p.energy_in_j
        buttons = self.world.buttons
        if buttons != self._buttons_sent or now - self._buttons_time >= self._buttons_period:
            b = self._buttons_msg
            b.header.stamp = ns_to_stamp(stamp_ns)
            b.buttons = [int(x) for x in buttons]
            self.buttons_pub.publish(b)
            self._buttons_sent, self._buttons_time = buttons, now
        self.cycles += 1
        self._costs.add(time.perf_counter() - start)

    def _sample(self, dt: float) -> None:
        """The world ``dt`` s on and the driver's reading of it (joint angles and rates)."""
        world, backend, driver = self.world, self.backend, self.driver
        world.advance(dt)
        # The driver's side: registers and ADC codes only.
        self._q, self._qd = driver.update(backend.read_encoder_counts(),
                                          backend.read_pot_adc(), world.t)

    def _finish(self, dt: float, x: np.ndarray) -> np.ndarray:
        """The rest of the cycle at the sampled state (the handle at ``x`` (3,) m): the
        amplifier commands for the force feedback and the fixtures together (held until
        the next); the handle's twist (6,)."""
        driver, q, qd = self.driver, self._q, self._qd
        v = driver.handle_twist(q, qd)
        feedback = self._force_cmd if self._watchdog == WATCHDOG_OK else ZERO3
        if self._x_previous is not None and dt > 0.0:
            # The port's velocity as the slave's sees it: the motion between two poses; the
            # harvesting damper on the driver's low-passed one (each encoder tick of a
            # handle held still would be a click of the damper).
            feedback = self.passivity.step(feedback, (x - self._x_previous) / dt, dt,
                                           damping_velocity=v[:3])
        self._x_previous = x
        force = feedback
        if self.renderer is not None and dt > 0.0:
            if self._fixtures_slave:
                self._fixtures_now()
            out = self._fixture = self.renderer.step(x, v[:3], dt=dt)
            self.coupling.update(out.force, v[:3], dt=dt, stored_energy=out.stored_energy)
            force = feedback + out.force
        self._feedback = feedback
        if force.any():
            self._volts, self._effort[:3] = driver.force_to_commands(q, force)
            self.backend.write_amplifier_commands(self._volts)
        elif self._volts.any():
            self._zero_volts()
        return v

    # -- status and shutdown --------------------------------------------------------------
    def rendered_force(self) -> np.ndarray:
        """The handle force (3,) (N) the current amplifier commands make at the measured q."""
        return self.driver.commands_to_force(self._q, self._volts)

    def status_values(self) -> dict[str, object]:
        wall, cpu = time.monotonic(), time.process_time()
        wall0, cpu0 = self._cpu_mark
        if wall - wall0 > 0.5:
            self._cpu_percent = 100.0 * (cpu - cpu0) / (wall - wall0)
            self._cpu_mark = (wall, cpu)
        world = self.world
        session_t = world.session_time()
        values: dict[str, object] = {
            'operator': self.operator.name,
            'session_time_s': session_t,
            'device_time_s': world.t,
            'cycles': self.cycles,
            'stalls': self.stalls,
            'stalled_s': self.stalled_s,
            'watchdog': self._watchdog,
            'force_rival': self._force_sender.rival,
            'force_refused': self._force_sender.refused,
            'force_command_n': float(np.linalg.norm(self._force_cmd)),
            'force_rendered_n': float(np.linalg.norm(self.rendered_force())),
            'hand_force_n': float(np.linalg.norm(world.hand_force)),
            'tracking_error_m': world.tracking_error(),
            'clutch': bool(world.buttons[0]),
            'cpu_percent': self._cpu_percent,
        }
        if self.renderer is not None:
            out = self._fixture
            values.update({
                'fixtures': len(self.renderer.fixtures),
                'fixtures_file': self.param('fixtures'),
                'fixture_force_n': float(np.linalg.norm(out.force)) if out else 0.0,
                'fixture_penetration_mm': 1e3 * out.penetration if out else 0.0,
                'fixture_touching': ','.join(out.touching) if out and out.touching else 'none',
                'slave_fixtures_mapped': self._mapped is not None,
                'coupling_energy_j': self.coupling.dissipated_energy,
            })
        p = self.passivity
        values.update(passivity=('on' if p.controlling else 'off' if not p.enabled
                                 else "waiting for the slave port's energy"),
                      energy_observed_j=p.energy_observed_j,
                      energy_dissipated_j=p.energy_dissipated_j,
                      passivity_damping=p.damping, passivity_force_scale=p.force_scale,
                      passivity_harvest_damping=p.harvest_damping,
                      energy_kept_j=p.energy_kept_j, energy_relayed_j=p.energy_relayed_j)
        duration = getattr(self.operator, 'duration', None)
        if duration is not None:
            values['session_duration_s'] = duration
            values['session_finished'] = self.operator.finished(session_t)
        if periods := self._periods:
            cost_p50, cost_p99 = self._costs.percentiles((50, 99))
            values.update({
                'rate_hz': 1.0 / periods.mean(),
                'period_p99_ms': 1e3 * periods.percentiles((99,))[0],
                'period_max_ms': 1e3 * periods.maximum(),
                'loop_cost_us_p50': 1e6 * cost_p50,
                'loop_cost_us_p99': 1e6 * cost_p99,
            })
        if isinstance(self.operator, JoyOperator):
            values['joy_messages'] = self.operator.messages
            values['joy_enabled'] = self.operator.enabled
        if isinstance(self.operator, KeyboardOperator):
            values['keys_read'] = self.operator.keys_read
        return values

    def status_level(self) -> tuple[int, str]:
        if self._watchdog == WATCHDOG_TIMEOUT:
            return WARN, f'no force feedback for {self._force_timeout:g} s: force zeroed'
        if self._watchdog == WATCHDOG_WAITING:
            return OK, 'running, no force feedback yet'
        return OK, 'running'

    def on_shutdown(self) -> None:
        self._zero_force()
        self.operator.close()


def main(args=None) -> int:
    return run_node(MasterDevice, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
