"""trajectory_generator over real DDS: goal -> JointTrajectory, planners, services, refusals."""
from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_harness import Collector, status_of, wait_until
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain, load_link_radii
from robo_teleop.config.scene import load_scene
from robo_teleop.core.planning.collision import ArmModel, Obstacles, arm_clearance, interpolate_edge
from robo_teleop.nodes.trajectory_generator import (
    DEFAULT_A_MAX,
    Refused,
    TrajectoryGenerator,
)
from robo_teleop.ros.conversions import (
    make_joint_state,
    pose_to_transform,
    transform_to_pose,
)
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

CHAIN = load_chain('puma560')
NAMES = list(CHAIN.joint_names)
HOME = np.radians([0.0, -55.0, 50.0, 0.0, -75.0, 0.0])
Q_NOW = np.radians([10.0, -50.0, 45.0, 5.0, -70.0, 10.0])
V_MAX = 0.5 * CHAIN.velocity_limit           # default v_max_scale
A_MAX = np.array(DEFAULT_A_MAX)
RATE = 100.0
SLACK = 1e-6
NO_TRAJECTORY_WAIT_S = 1.0


def _seconds(d) -> float:
    return d.sec + d.nanosec * 1e-9


def _arrays(msg: JointTrajectory):
    t = np.array([_seconds(p.time_from_start) for p in msg.points])
    q = np.array([p.positions for p in msg.points])
    v = np.array([p.velocities for p in msg.points])
    a = np.array([p.accelerations for p in msg.points])
    return t, q, v, a


class Rig:
    """The node under test and a user node that plays slave_sim and the operator."""

    def __init__(self, ros_context, spin, **params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = TrajectoryGenerator(context=ros_context, parameter_overrides=overrides)
        user = Node('user', context=ros_context)
        self.user = user
        self.joints = user.create_publisher(JointState, '/slave/joint_states', SENSOR_QOS)
        self.goal = user.create_publisher(JointState, '/trajectory/goal', RELIABLE_QOS)
        self.goal_pose = user.create_publisher(PoseStamped, '/trajectory/goal_pose',
                                               RELIABLE_QOS)
        self.trajectories = Collector(user, JointTrajectory, '/trajectory/joint_trajectory',
                                      RELIABLE_QOS)
        self.status = Collector(user, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
        self.plan = user.create_client(GetPlan, '/trajectory_generator/plan')
        self.home = user.create_client(Trigger, '/trajectory_generator/home')
        self._state_timer = None
        self._state_msg = None
        spin(self.node, user)
        assert wait_until(lambda: self.goal.get_subscription_count() == 1
                          and self.joints.get_subscription_count() == 1
                          and self.trajectories.subscription.get_publisher_count() == 1, 10.0)

    def publish_state(self, q):
        """Keep publishing ``q`` as the current joint state (50 Hz), as slave_sim would."""
        msg = make_joint_state(NAMES, q, np.zeros(6), np.zeros(6))
        if self._state_timer is None:
            self._state_timer = self.user.create_timer(
                0.02, lambda: self.joints.publish(self._state_msg))
        self._state_msg = msg
        self.joints.publish(msg)
        def current():
            try:
                return self.node._current_q()
            except Refused:
                return None
        assert wait_until(lambda: (now := current()) is not None and np.allclose(now, q), 5.0)

    def send_goal(self, q, names=NAMES):
        self.goal.publish(make_joint_state(names, q))

    def send_pose(self, T, frame='slave_base'):
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose = transform_to_pose(T)
        self.goal_pose.publish(msg)

    def refused(self, fragment: str, before: int) -> str:
        """Wait for a refusal containing ``fragment``; assert no trajectory came."""
        assert wait_until(lambda: self.node.plans_refused > before, 15.0), 'nothing refused'
        reason = self.node._last_refusal
        assert fragment in reason, reason
        # the reason reaches /teleop/status
        def on_status():
            for m in self.status.messages[-5:]:
                for s in m.status:
                    values = {kv.key: kv.value for kv in s.values}
                    if s.name == '/trajectory_generator' and fragment in values.get(
                            'last_rejection', ''):
                        return True
            return False
        assert wait_until(on_status, 5.0), 'the reason is not on /teleop/status'
        time.sleep(NO_TRAJECTORY_WAIT_S)
        assert len(self.trajectories) == 0, 'a trajectory was published for a refused goal'
        return reason


def _check_trajectory(msg, q_start, q_goal, *, profile='quintic'):
    assert msg.joint_names == NAMES
    t, q, v, a = _arrays(msg)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.allclose(np.diff(t)[:-1], 1.0 / RATE, atol=1e-9)
    assert np.allclose(q[0], q_start, atol=1e-12), 'does not start at the current state'
    if profile != 'linear':
        assert np.allclose(v[0], 0.0) and np.allclose(v[-1], 0.0)
    assert np.allclose(q[-1], q_goal, atol=1e-9), 'does not end at the goal'
    assert np.all(q >= CHAIN.lower) and np.all(q <= CHAIN.upper)
    assert np.all(np.abs(v) <= V_MAX * (1 + SLACK))
    if profile != 'linear':
        assert np.all(np.abs(a) <= A_MAX * (1 + SLACK))
    return t, q, v, a


# --- round trips ---------------------------------------------------------------------------

def test_joint_goal_round_trip_starts_at_the_current_state_and_ends_at_the_goal(
        ros_context, spin):
    rig = Rig(ros_context, spin)
    rig.publish_state(Q_NOW)
    goal = Q_NOW + np.radians([20.0, -10.0, 10.0, 30.0, 10.0, -40.0])
    rig.send_goal(goal)
    msg = rig.trajectories.wait_for(1, 15.0)[0]
    t, q, v, a = _check_trajectory(msg, Q_NOW, goal)
    # velocities are the derivative of the positions (central differences at 100 Hz)
    fd = (q[2:] - q[:-2]) / (t[2:] - t[:-2])[:, None]
    assert np.allclose(v[1:-1], fd, atol=5e-3)
    # as fast as the limits allow: some joint reaches its speed or acceleration limit
    assert np.max(np.maximum(np.abs(v) / V_MAX, np.abs(a) / A_MAX)) > 0.95
    assert rig.node.plans_ok == 1


def test_prm_goes_around_the_default_wall(ros_context, spin):
    rig = Rig(ros_context, spin, planner='prm')
    start = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    goal = np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    rig.publish_state(start)
    rig.send_goal(goal)
    msg = rig.trajectories.wait_for(1, 30.0)[0]
    _, q, _, _ = _check_trajectory(msg, start, goal)
    arm = ArmModel(CHAIN, load_link_radii('puma560'))
    wall = Obstacles.from_scene(load_scene(config_path('scenes/default.yaml')))
    # the straight joint motion would go through the wall; the published one does not
    direct = interpolate_edge(start, goal, resolution=0.01)
    assert np.min(arm_clearance(arm, wall, direct)) < 0.0
    dense = np.vstack([interpolate_edge(a, b, resolution=0.005) for a, b in zip(q[:-1], q[1:])])
    assert np.min(arm_clearance(arm, wall, dense)) > 0.01


def test_pose_goal_on_a_cartesian_line(ros_context, spin):
    rig = Rig(ros_context, spin, planner='cartesian')
    rig.publish_state(HOME)
    T0 = CHAIN.fk(HOME)
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.08, 0.1, 0.05]
    rig.send_pose(T_goal)
    msg = rig.trajectories.wait_for(1, 15.0)[0]
    t, q, v, a = _arrays(msg)
    assert np.allclose(q[0], HOME, atol=1e-12)
    F = CHAIN.fk_batch(q)
    assert np.allclose(F[-1], pose_to_transform(transform_to_pose(T_goal)), atol=1e-9)
    d = T_goal[:3, 3] - T0[:3, 3]
    s = np.clip((F[:, :3, 3] - T0[:3, 3]) @ d / (d @ d), 0, 1)
    assert np.max(np.linalg.norm(F[:, :3, 3] - (T0[:3, 3] + s[:, None] * d), axis=1)) < 1e-6
    speed = np.linalg.norm(np.diff(F[:, :3, 3], axis=0), axis=1) * RATE
    assert speed.max() <= 0.1 * 1.01                      # cartesian_v_max
    assert np.all(np.abs(v) <= V_MAX * (1 + SLACK))


def test_pose_goal_with_a_joint_planner_uses_ik(ros_context, spin):
    rig = Rig(ros_context, spin, planner='potential_field')
    rig.publish_state(HOME)
    goal = HOME + np.radians([15.0, 5.0, -5.0, 10.0, 10.0, 5.0])
    rig.send_pose(CHAIN.fk(goal))
    msg = rig.trajectories.wait_for(1, 30.0)[0]
    _check_trajectory(msg, HOME, goal)


def test_home_service_and_cartesian_plan_service(ros_context, spin):
    rig = Rig(ros_context, spin, profile='lspb')
    rig.publish_state(Q_NOW)
    assert rig.home.wait_for_service(timeout_sec=10.0)
    future = rig.home.call_async(Trigger.Request())
    assert wait_until(future.done, 15.0)
    assert future.result().success, future.result().message
    msg = rig.trajectories.wait_for(1, 10.0)[0]
    _check_trajectory(msg, Q_NOW, HOME, profile='lspb')

    assert rig.plan.wait_for_service(timeout_sec=10.0)
    T0 = CHAIN.fk(Q_NOW)
    T_goal = T0.copy()
    T_goal[:3, 3] += [0.0, 0.1, 0.0]
    req = GetPlan.Request()            # start without frame_id: the current tool pose
    req.goal.header.frame_id = 'slave_base'
    req.goal.pose = transform_to_pose(T_goal)
    future = rig.plan.call_async(req)
    assert wait_until(future.done, 15.0)
    path = future.result().plan
    assert path.header.frame_id == 'slave_base' and len(path.poses) == 21   # 0.1 m / 5 mm
    P = np.array([pose_to_transform(p.pose) for p in path.poses])
    assert np.allclose(P[0], T0, atol=1e-9) and np.allclose(P[-1], T_goal, atol=1e-9)
    assert np.allclose(P[:, 0, 3], T0[0, 3]) and np.allclose(P[:, 2, 3], T0[2, 3])
    assert np.allclose(np.diff(P[:, 1, 3]), 0.005)


# --- refusals --------------------------------------------------------------------------------

def test_bad_goals_are_refused_with_the_reason_on_status(ros_context, spin):
    rig = Rig(ros_context, spin)
    # no joint state yet: no start
    rig.send_goal(HOME)
    rig.refused('no joint state on slave/joint_states', 0)
    rig.publish_state(Q_NOW)
    n = rig.node.plans_refused
    rig.send_goal([0.0, 2.5, 0.0, 0.0, 0.0, 0.0])
    rig.refused('goal is outside the joint limits: joint_2 = 2.5', n)
    n = rig.node.plans_refused
    rig.send_goal(Q_NOW)
    rig.refused('nothing to move (t0 = tf)', n)
    n = rig.node.plans_refused
    rig.send_goal([0.0, 0.0, math.nan, 0.0, 0.0, 0.0])
    rig.refused('NaN', n)
    n = rig.node.plans_refused
    rig.send_goal(HOME, names=[f'j{i}' for i in range(6)])
    rig.refused('lack', n)
    n = rig.node.plans_refused
    T_far = np.eye(4)
    T_far[:3, 3] = [1.5, 0.0, 0.3]
    rig.send_pose(T_far)
    rig.refused('unreachable', n)
    n = rig.node.plans_refused
    rig.send_pose(CHAIN.fk(HOME), frame='master_base')
    rig.refused("frame_id 'master_base'", n)
    # the status level says the last goal was refused
    assert rig.node.status_level()[1].startswith('last goal refused')


def test_a_stale_joint_state_is_refused_as_a_start_and_its_age_is_on_status(ros_context,
                                                                              spin):
    rig = Rig(ros_context, spin, joint_state_timeout_s=0.3)
    rig.publish_state(Q_NOW)
    rig.user.destroy_timer(rig._state_timer)          # slave_sim goes silent
    time.sleep(0.6)
    rig.send_goal(HOME)
    reason = rig.refused('s old (joint_state_timeout_s = 0.3 s)', 0)
    assert float(reason.split('the joint state is ')[1].split(' s old')[0]) >= 0.6
    age = float(rig.node.status_values()['joint_state_age_s'])
    assert 0.6 < age < 30.0


def test_infeasible_lspb_speed_and_too_short_durations_are_refused(ros_context, spin):
    # over 2 s the joint that moves most (0.5 rad) needs 0.25 < V <= 0.5 rad/s
    rig = Rig(ros_context, spin, profile='lspb', duration_s=2.0, lspb_speed=0.2)
    rig.publish_state(HOME)
    goal = HOME + [0.5, 0.2, 0.0, 0.0, 0.0, 0.0]
    rig.send_goal(goal)
    assert 'lspb speed V = 0.2 rad/s is too small for an LSPB' in rig.refused(
        'is too small for an LSPB', 0)
    rig.node.set_parameters([Parameter('lspb_speed', value=0.4)])
    rig.send_goal(goal)
    msg = rig.trajectories.wait_for(1, 10.0)[0]
    t, _, v, _ = _check_trajectory(msg, HOME, goal, profile='lspb')
    assert t[-1] == pytest.approx(2.0) and np.max(v[:, 0]) == pytest.approx(0.4, rel=1e-6)
    rig.trajectories.clear()
    n = rig.node.plans_refused
    rig.node.set_parameters([Parameter('lspb_speed', value=0.0),
                             Parameter('duration_s', value=0.1)])
    rig.send_goal(goal)
    rig.refused('too short', n)


def test_a_planner_out_of_budget_and_a_blocked_direct_path_are_refused(ros_context, spin):
    # a budget of no samples: only the direct edge, which the wall blocks
    rig = Rig(ros_context, spin, planner='prm', prm_max_samples=0)
    start = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    goal = np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    rig.publish_state(start)
    rig.send_goal(goal)
    rig.refused('no path within the budget of 0 samples', 0)
    n = rig.node.plans_refused
    rig.node.set_parameters([Parameter('planner', value='direct')])
    rig.send_goal(goal)
    rig.refused('the direct joint-space path collides with the scene', n)


def test_bad_parameters_are_refused(ros_context, spin):
    rig = Rig(ros_context, spin)
    results = rig.node.set_parameters([Parameter('home_q', value=[0.0, 3.0, 0.0, 0.0, 0.0, 0.0])])
    assert not results[0].successful and 'outside the joint limits' in results[0].reason
    results = rig.node.set_parameters([Parameter('a_max', value=[1.0, 1.0, 1.0])])
    assert not results[0].successful and 'must have 6 values' in results[0].reason
    results = rig.node.set_parameters([Parameter('planner', value='rrt')])
    assert not results[0].successful


def test_a_long_plan_runs_off_the_executor_and_a_goal_meanwhile_is_refused(ros_context, spin):
    # a fine collision check makes the PRM plan take seconds
    rig = Rig(ros_context, spin, planner='prm', check_resolution=0.005, prm_samples=400)
    start = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    goal = np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    rig.publish_state(start)

    def planning() -> str:
        return status_of(rig.status, 'trajectory_generator').get('planning', '')

    rig.send_goal(goal)
    assert wait_until(lambda: planning() == 'trajectory/goal', 5.0), 'no status while planning'
    before = len(rig.status.messages)
    time.sleep(0.5)                            # the status keeps its 10 Hz while it plans
    assert len(rig.status.messages) - before >= 3
    refused = rig.node.plans_refused
    rig.send_goal(start)                       # a second goal is refused, not queued
    assert wait_until(lambda: rig.node.plans_refused > refused, 5.0)
    assert 'still planning the goal from trajectory/goal' in rig.node._last_refusal
    assert rig.home.wait_for_service(timeout_sec=10.0)
    future = rig.home.call_async(Trigger.Request())   # services answer meanwhile too
    assert wait_until(future.done, 5.0)
    assert not future.result().success and 'still planning' in future.result().message
    msg = rig.trajectories.wait_for(1, 120.0)[0]       # the first goal's plan, still whole
    _check_trajectory(msg, start, goal)
    print(rig.node._last_plan)
    assert wait_until(lambda: planning() == 'idle', 5.0)
    time.sleep(NO_TRAJECTORY_WAIT_S)
    assert len(rig.trajectories) == 1 and rig.node.plans_ok == 1


def test_sigint_in_the_middle_of_a_plan_stops_cleanly_and_publishes_nothing(
        ros_context, spin, node_process):
    user = Node('user', context=ros_context)
    joints = user.create_publisher(JointState, '/slave/joint_states', SENSOR_QOS)
    goal = user.create_publisher(JointState, '/trajectory/goal', RELIABLE_QOS)
    status = Collector(user, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    trajectories = Collector(user, JointTrajectory, '/trajectory/joint_trajectory', RELIABLE_QOS)
    start = np.radians([-60.0, -20.0, -40.0, 0.0, -45.0, 0.0])
    state = make_joint_state(NAMES, start, np.zeros(6), np.zeros(6))
    user.create_timer(0.02, lambda: joints.publish(state))
    spin(user)
    proc = node_process('trajectory_generator', '--ros-args', '-p', 'planner:=prm',
                        '-p', 'check_resolution:=0.005', '-p', 'prm_samples:=400')
    assert wait_until(lambda: goal.get_subscription_count() == 1, 20.0)
    time.sleep(1.0)                                    # its joint state is current
    goal.publish(make_joint_state(NAMES, np.radians([60.0, -20.0, -40.0, 0.0, -45.0, 0.0])))

    assert wait_until(lambda: status_of(status, 'trajectory_generator').get('planning')
                      == 'trajectory/goal', 10.0)
    proc.stop_cleanly(signal.SIGINT)                   # exit 0, no traceback from the planner
    assert len(trajectories) == 0


def test_a_goal_sent_on_hearing_the_last_outcome_is_planned_not_refused(ros_context, spin):
    rig = Rig(ros_context, spin)
    rig.publish_state(Q_NOW)
    for k in range(1, 21):           # each goal the moment the previous trajectory arrives
        rig.send_goal(Q_NOW + np.radians([2.0 * k, 0.0, 0.0, 0.0, 0.0, 0.0]))
        rig.trajectories.wait_for(k, 15.0)
    assert rig.node.plans_ok == 20 and rig.node.plans_refused == 0, rig.node._last_refusal
