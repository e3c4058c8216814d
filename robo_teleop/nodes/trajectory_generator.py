"""Smooth feasible joint trajectories to goals: profiles, Cartesian lines, planners.

Topics and services (docs/design.md, "Interfaces"):

- in ``slave/joint_states`` (sensor_msgs/JointState, best effort): the current
  state, the start of every trajectory. Goals are refused while none has
  arrived for ``joint_state_timeout_s``.
- in ``trajectory/goal`` (sensor_msgs/JointState, reliable): a joint goal,
  matched by name (``joint_1`` ... ``joint_6``), positions only.
- in ``trajectory/goal_pose`` (geometry_msgs/PoseStamped, reliable): a tool
  goal, a pose of ``slave_ee`` in ``slave_base`` (``header.frame_id``
  ``slave_base``, ``world`` or empty). **Deviation from the design** (docs/design.md), which
  puts both goal types on ``trajectory/goal``: a topic has one type, and
  rclpy refuses a second subscription of another type on the same name in
  one node (``RCLError: Failed to create subscription: invalid allocator``),
  so poses have their own topic.
- out ``trajectory/joint_trajectory`` (trajectory_msgs/JointTrajectory,
  reliable): points every ``1 / sample_rate_hz`` s plus the end, with
  positions, velocities and accelerations, ``joint_1`` ... ``joint_6``,
  starting at rest at the current joint state (``time_from_start`` 0) and
  ending at the goal; ``header.stamp`` is zero (start on arrival, which is
  what the controller does).
- service ``~/plan`` (nav_msgs/GetPlan, i.e. ``/trajectory_generator/plan``):
  a Cartesian straight line from ``start`` (a start with an empty
  ``header.frame_id`` means the current tool pose) to ``goal``, as a nav_msgs/Path
  of poses every ``cartesian_step_m`` in ``slave_base``, checked on one IK
  branch, clear of singularities and (``check_collisions``) of the scene;
  an empty path when refused, the reason on ``teleop/status``.
- service ``~/home`` (std_srvs/Trigger): a trajectory from the current state
  to ``home_q`` (by default the robot table's home, as slave_sim's) with
  the current planner ('cartesian' goes home in joint space, 'direct').

The planners (``planner``: direct, cartesian, potential_field, prm), the
timing (``profile``, limits, ``duration_s``, ``lspb_speed``) and the collision
policy (``check_collisions``, ``link_radii``, ``clearance_margin``,
``check_resolution``) are :mod:`robo_teleop.core.planning.planner`'s, which
this node feeds with its parameters of the same names.

Bad input (docs/design.md, "Bad input and faults") is refused with the reason logged and on
``teleop/status``, and nothing is published: NaN/Inf, wrong joint names, a
goal outside the joint limits or unreachable, the goal equal to the current
state (t0 = tf), an infeasible LSPB speed or too short a duration, a start
or goal in collision, a planner that finds no path within its budget.
Goals are planned off the executor thread, one at a time: a PRM plan can take
seconds, and meanwhile the node keeps its status, parameters and services. A
goal (or ``~/home``) that arrives while one is being planned is refused (goals
are not queued; status ``planning`` names the one in hand).
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain, load_home_q, load_link_radii
from robo_teleop.config.scene import load_scene
from robo_teleop.core.params import params_of
from robo_teleop.core.planning.collision import Obstacles
from robo_teleop.core.planning.planner import (
    PlanResult,
    PlanSettings,
    joint_limits_reason,
    plan_joint_path,
    plan_line,
)
from robo_teleop.core.planning.scene import Scene
from robo_teleop.ros.base_node import OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import JointStateDecoder
from robo_teleop.ros.conversions import (
    arrays_to_joint_trajectory,
    joint_state_to_arrays,
    pose_to_transform,
    transform_to_pose,
)
from robo_teleop.ros.params import Param, joint_array_reason
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS
from robo_teleop.ros.runner import run_node

NODE_NAME = 'trajectory_generator'
BASE_FRAME = 'slave_base'
# world = slave_base by default (docs/design.md, "Frames, units and QoS")
POSE_FRAMES = ('', 'slave_base', 'world')

#: Joint acceleration limits at a_max_scale = 1 (the robot file has none), rad/s^2.
DEFAULT_A_MAX = [3.0, 3.0, 3.0, 6.0, 6.0, 6.0]

_LISTS = {'a_max': 'positive', 'home_q': 'limits', 'link_radii': 'non_negative'}


class Refused(Exception):
    """A goal that cannot be planned: the message is the reason."""


class TrajectoryGenerator(TeleopNode):
    """Smooth feasible joint trajectories to goals: profiles, Cartesian lines, planners."""

    PARAMETERS = (
        *params_of(PlanSettings),
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/',
              read_only=True),
        Param('scene', 'scenes/default.yaml', 'obstacles, relative to config/', read_only=True),
        Param('a_max', DEFAULT_A_MAX, 'joint acceleration limits at a_max_scale = 1',
              'rad/s^2'),
        Param('home_q', load_home_q().tolist(),
              "home configuration (default: the robot table's joint homes)", 'rad'),
        Param('joint_state_timeout_s', 1.0, 'refuse goals when the joint state is older',
              's', range=(0.01, 60.0)),
        Param('link_radii', load_link_radii().tolist(),
              "capsule radius of each link (default: the robot table's)", 'm'),
    )

    def __init__(self, **node_kwargs) -> None:
        self.chain = None
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self.chain = load_chain(config_path(self.param('robot')))
        except (OSError, ValueError) as exc:
            raise StartupError(f'robot: {exc}') from None
        self.names = list(self.chain.joint_names)
        for name in _LISTS:
            reason = self.validate_parameter(name, self.param(name))
            if reason:
                raise StartupError(reason)
        try:
            self.scene: Scene = load_scene(config_path(self.param('scene')))
        except ValueError as exc:
            raise StartupError(f'scene: {exc}') from None
        self.obstacles = Obstacles.from_scene(self.scene)

        self._state: bytes | None = None     # the latest raw joint state, read on demand
        self._state_decoder = JointStateDecoder(self.names)
        self._state_received_ns = 0          # its arrival (DDS receive time, system clock)
        # Taken from the executor's thread (status) and the planner's (goals).
        self._state_lock = threading.Lock()
        self.plans_ok = 0
        self.plans_refused = 0
        self._last_plan = 'none yet'
        self._last_refusal = ''
        self._last_failed = False
        # The goal being planned (its source), or None; the planner thread's lifetime.
        self._planning: str | None = None
        self._plan_lock = threading.Lock()
        self._closing = False

        self._traj_pub = self.create_publisher(JointTrajectory, 'trajectory/joint_trajectory',
                                               RELIABLE_QOS)
        # 1 kHz, read only when a goal or the status needs it: polled (ros.polled), so no
        # message wakes this node; the newest is taken then and the rest discarded.
        self._state_sub = self.create_polled_subscription(JointState, 'slave/joint_states',
                                                          SENSOR_QOS)
        self.create_subscription(JointState, 'trajectory/goal', self._on_goal, RELIABLE_QOS)
        self.create_subscription(PoseStamped, 'trajectory/goal_pose', self._on_goal_pose,
                                 RELIABLE_QOS)
        self.create_service(GetPlan, '~/plan', self._srv_plan)
        self.create_service(Trigger, '~/home', self._srv_home)
        self.get_logger().info(
            f'{self.chain.name}: planner {self.param("planner")}, profile '
            f'{self.param("profile")}, scene {self.scene.name!r} '
            f'({self.obstacles.count} obstacles)')

    # -- parameters ----------------------------------------------------------------
    def validate_parameter(self, name: str, value) -> str | None:
        kind = _LISTS.get(name)
        if kind is None:
            return None
        return joint_array_reason(name, value, chain=self.chain, kind=kind)

    # -- status ----------------------------------------------------------------------
    def status_values(self) -> dict[str, object]:
        _, age = self._latest_state()
        return {'planner': self.param('planner'), 'profile': self.param('profile'),
                'plans_published': self.plans_ok, 'plans_refused': self.plans_refused,
                'last_plan': self._last_plan, 'last_refusal': self._last_refusal,
                'planning': self._planning or 'idle',
                'joint_state_age_s': age if math.isfinite(age) else 'none'}

    def status_level(self) -> tuple[int, str]:
        if self._last_failed:
            return WARN, f'last goal refused: {self._last_refusal}'
        return OK, 'ready' if self.plans_ok == 0 else 'trajectory published'

    # -- inputs ---------------------------------------------------------------------------
    def _latest_state(self) -> tuple[bytes | None, float]:
        """The newest joint state (CDR bytes, or None) and its age in s."""
        with self._state_lock:
            taken = self._state_sub.take_latest() if not self._closing else None
            if taken is not None:
                self._state, info = taken
                self._state_received_ns = info['received_timestamp']
            state, received_ns = self._state, self._state_received_ns
        if state is None:
            return None, math.inf
        return state, (time.time_ns() - received_ns) * 1e-9

    def _current_q(self) -> np.ndarray:
        state, age = self._latest_state()
        if state is None:
            raise Refused('no joint state on slave/joint_states yet: the start of a '
                          'trajectory is the current state')
        if age > self.param('joint_state_timeout_s'):
            raise Refused(f'the joint state is {age:.2f} s old (joint_state_timeout_s = '
                          f'{self.param("joint_state_timeout_s"):g} s)')
        try:
            _, q, _, _ = self._state_decoder.decode(state)
        except ValueError as exc:
            raise Refused(f'current joint state: {exc}') from None
        return q

    def _on_goal(self, msg: JointState) -> None:
        self._plan_in_background(
            'trajectory/goal', lambda: self._plan(q_goal=self._goal_joints(msg)))

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self._plan_in_background(
            'trajectory/goal_pose', lambda: self._plan(T_goal=self._goal_pose(msg)))

    def _goal_joints(self, msg: JointState) -> np.ndarray:
        try:
            q, _, _ = joint_state_to_arrays(msg, self.names)
        except ValueError as exc:
            raise Refused(str(exc)) from None
        reason = joint_limits_reason(self.chain, q, 'goal')
        if reason:
            raise Refused(reason)
        return q

    def _goal_pose(self, msg: PoseStamped) -> np.ndarray:
        if msg.header.frame_id not in POSE_FRAMES:
            raise Refused(f'goal pose frame_id {msg.header.frame_id!r} is not one of '
                          f'{list(POSE_FRAMES)}')
        try:
            return pose_to_transform(msg.pose)
        except ValueError as exc:
            raise Refused(f'goal pose: {exc}') from None

    # -- one plan at a time, off the executor thread --------------------------------------
    def _claim(self, source: str) -> bool:
        """Take the planner for ``source``; False (and refused) while it plans another."""
        with self._plan_lock:
            busy = self._planning
            if busy is None:
                self._planning = source
        if busy is not None:
            self._refuse(source, f'still planning the goal from {busy} (goals are not queued)')
        return busy is None

    def _plan_in_background(self, source: str, plan) -> None:
        if self._claim(source):
            threading.Thread(target=self._plan_worker, args=(source, plan),
                             name='planner', daemon=True).start()

    def _plan_worker(self, source: str, plan) -> None:
        try:
            self._handle(source, plan)
        except Exception:
            if not self._closing:    # a node destroyed under a running plan: nothing to say
                raise

    def _settings(self, planner: str | None = None) -> PlanSettings:
        settings = PlanSettings.from_parameters(self.param)
        return settings if planner is None else replace(settings, planner=planner)

    def _plan(self, *, planner: str | None = None, **goal) -> PlanResult:
        """Plan from the current joint state to ``q_goal=`` or ``T_goal=``."""
        q0 = self._current_q()
        return plan_joint_path(self.chain, self.obstacles, q0, settings=self._settings(planner),
                               **goal)

    def _handle(self, source: str, plan) -> bool:
        """Plan (under the claim of :meth:`_claim`) and publish; a refusal is reported and
        publishes nothing. The planner is free again before the outcome is told, so a goal
        sent on hearing it is not refused as 'still planning'."""
        started = time.perf_counter()
        try:
            try:
                result = plan()
                if not result.ok:
                    raise Refused(result.reason)
                p = result.points
                msg = arrays_to_joint_trajectory(self.names, p.time_from_start, p.positions,
                                                 p.velocities, p.accelerations)
            finally:
                self._planning = None
        except (Refused, ValueError) as exc:
            self._refuse(source, str(exc))
            return False
        if self._closing:
            return False
        self._traj_pub.publish(msg)
        self.plans_ok += 1
        self._last_failed = False
        elapsed = time.perf_counter() - started
        self._last_plan = (f'{result.planner}/{self.param("profile")}: '
                           f'{result.duration:.3f} s, {len(msg.points)} points, '
                           f'planned in {elapsed * 1e3:.0f} ms')
        self.get_logger().info(f'published a trajectory: {self._last_plan}')
        return True

    def _refuse(self, source: str, reason: str, *, label: str = '') -> None:
        """Count and report a refused goal or request; ``label`` heads its status line."""
        self.plans_refused += 1
        self._last_refusal = label + reason
        self._last_failed = True
        self.reject(source, reason)

    # -- services ---------------------------------------------------------------------------
    def _srv_home(self, request, response):
        # Answered when planned (the caller learns the outcome), so on the executor thread.
        planner = self.param('planner')
        home = np.asarray(self.param('home_q'), dtype=float)
        response.success = False
        if self._claim('home'):
            response.success = self._handle(
                'home', lambda: self._plan(
                    q_goal=home, planner='direct' if planner == 'cartesian' else planner))
        response.message = (f'trajectory to home_q {np.round(home, 4).tolist()} rad published'
                            if response.success else f'refused: {self._last_refusal}')
        return response

    def _srv_plan(self, request, response):
        response.plan = Path()
        response.plan.header.frame_id = BASE_FRAME
        response.plan.header.stamp = self.get_clock().now().to_msg()
        try:
            poses = self._plan_line(request.start, request.goal)
        except (Refused, ValueError) as exc:
            self._refuse('plan', str(exc), label='plan: ')
            return response
        for T in poses:
            ps = PoseStamped()
            ps.header = response.plan.header
            ps.pose = transform_to_pose(T)
            response.plan.poses.append(ps)
        self._last_failed = False
        self._last_plan = f'cartesian ~/plan: {len(poses)} poses'
        return response

    def _plan_line(self, start: PoseStamped, goal: PoseStamped) -> np.ndarray:
        q_now = None
        try:
            q_now = self._current_q()
        except Refused:
            pass
        if not start.header.frame_id and q_now is None:
            raise Refused('a start pose without frame_id means the current tool pose, but '
                          'there is no current joint state')
        T_start = self._goal_pose(start) if start.header.frame_id else None
        T_goal = self._goal_pose(goal)
        seed = q_now if q_now is not None else self.param('home_q')
        result = plan_line(self.chain, self.obstacles, T_goal, q_seed=seed, T_start=T_start,
                           settings=self._settings())
        if not result.ok:
            raise Refused(result.reason)
        return result.poses

    def on_shutdown(self) -> None:
        with self._state_lock:
            self._closing = True     # a plan still running publishes nothing
            self._state = None


def main(args=None) -> int:
    return run_node(TrajectoryGenerator, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
