"""FK of the slave (ee pose, manipulability, singularities) and IK on request.

- /slave/joint_states -> /slave/ee_pose (PoseStamped of slave_ee in slave_base,
  stamped with the joint state's stamp), at the joint-state rate;
- manipulability, condition number and named singularity flags on /teleop/status;
- DH frames as axis markers on /visualization/markers at ``marker_rate_hz``;
- /kinematics/ik_request (PoseStamped of slave_ee in slave_base) ->
  /kinematics/ik_solution (JointState carrying the request's header): the
  closed-form solution closest to the latest joint state; with
  ``ik_branch: all``, one message per solution within the joint limits.
  An unreachable target gets a solution with empty positions, and the reason
  on /teleop/status.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from robo_teleop.config.paths import config_path
from robo_teleop.config.robot import load_chain
from robo_teleop.core.kinematics.ik import ik_closest, ik_decoupled
from robo_teleop.core.kinematics.jacobian import (
    condition_number,
    geometric_jacobian,
    manipulability,
    singularities,
)
from robo_teleop.ros.base_node import OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.cdr import (
    JointStateDecoder,
    PoseStampedEncoder,
    raw_stamp_ns,
)
from robo_teleop.ros.conversions import (
    make_joint_state,
    pose_to_transform,
)
from robo_teleop.ros.params import Param
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS
from robo_teleop.ros.runner import run_node

NODE_NAME = 'kinematics'
BASE_FRAME = 'slave_base'
AXIS_LENGTH = 0.06   # m, drawn length of each frame axis
AXIS_COLOURS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class Kinematics(TeleopNode):
    """Adapter around the core kinematics: joint states in, poses and IK out."""

    PARAMETERS = (
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/',
              read_only=True),
        Param('ik_branch', 'closest', 'which IK solutions to return',
              choices=('closest', 'all')),
        Param('marker_rate_hz', 30.0, 'link-frame marker rate', 'Hz', range=(0.0, 100.0)),
        Param('singularity_tol', 0.05, 'flag a singularity when its measure is below this',
              '', range=(0.0, 1.0)),
        Param('ee_pose_divisor', 1, 'publish slave/ee_pose for every Nth joint state '
              '(1: each, the DESIGN rate)', '', range=(1, 1000)),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self.chain = load_chain(config_path(self.param('robot')))
        except (OSError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.names = list(self.chain.joint_names)
        self.q: np.ndarray | None = None
        self._pose_enc = PoseStampedEncoder(BASE_FRAME)   # 1 kHz out as CDR bytes
        self._states = 0
        self._divisor = self.param('ee_pose_divisor')
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._ik_answered = 0
        self._ik_last = 'none'
        self.pose_pub = self.create_publisher(PoseStamped, 'slave/ee_pose', SENSOR_QOS)
        self.ik_pub = self.create_publisher(JointState, 'kinematics/ik_solution', RELIABLE_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, 'visualization/markers',
                                                RELIABLE_QOS)
        # 1 kHz: raw, read straight from the CDR bytes (ros.conversions fast path).
        self._joint_decoder = JointStateDecoder(self.names)
        self.create_subscription(JointState, 'slave/joint_states', self._on_joint_states,
                                 SENSOR_QOS, raw=True)
        self.create_subscription(PoseStamped, 'kinematics/ik_request', self._on_ik_request,
                                 RELIABLE_QOS)
        self._marker_timer = None
        self._start_markers()

    def _start_markers(self) -> None:
        if self._marker_timer is not None:
            self.destroy_timer(self._marker_timer)
            self._marker_timer = None
        rate = self.param('marker_rate_hz')
        if rate > 0:                      # 0: no markers
            self._marker_timer = self.create_timer(1.0 / rate, self._publish_markers)

    def _on_parameters_set(self, params) -> None:
        names = {p.name for p in params}
        if 'ee_pose_divisor' in names:
            self._divisor = self.param('ee_pose_divisor')
        if 'marker_rate_hz' in names:
            self._start_markers()

    def _on_joint_states(self, raw: bytes) -> None:
        try:
            _, q, _, _ = self._joint_decoder.decode(raw)
        except ValueError as exc:
            self.reject('slave/joint_states', str(exc))
            return
        self.q = q
        self._states += 1
        if self._states % self._divisor:
            return
        self.pose_pub.publish(
            self._pose_enc.encode_transform(raw_stamp_ns(raw), self.chain.fk_fast(q)))

    def _on_ik_request(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id or BASE_FRAME
        if frame != BASE_FRAME:
            self._answer(msg, [], f'frame {frame!r} is not {BASE_FRAME!r}')
            return
        try:
            T = pose_to_transform(msg.pose)
        except ValueError as exc:
            self._answer(msg, [], str(exc))
            return
        if self.param('ik_branch') == 'all':
            solutions = [s for s in ik_decoupled(self.chain, T) if s.within_limits]
            if not solutions:
                self._answer(msg, [], 'unreachable: no solution within the joint limits')
            for s in solutions:
                self._answer(msg, s.q, '', branch=s.branch)
            return
        seed = self.q if self.q is not None else np.zeros(self.chain.n)
        result = ik_closest(self.chain, T, seed)
        if result.success:
            self._answer(msg, result.q, '', branch=result.branch)
        else:
            self._answer(msg, [], result.reason)

    def _answer(self, request: PoseStamped, q, reason: str, branch=None) -> None:
        out = make_joint_state(self.names, q if len(q) else None)
        out.header = request.header
        self.ik_pub.publish(out)
        self._ik_answered += 1
        if reason:
            self.reject('kinematics/ik_request', reason)
            self._ik_last = reason
        else:
            self._ik_last = 'solved ' + '/'.join(branch or ())

    def _publish_markers(self) -> None:
        if self.q is None:
            return
        frames = self.chain.fk_all(self.q, include_tool=True)
        marker = Marker(type=Marker.LINE_LIST, action=Marker.ADD, ns='dh_frames', id=0)
        marker.header.frame_id = BASE_FRAME
        marker.header.stamp = self.get_clock().now().to_msg()
        marker.scale.x = 0.005
        marker.pose.orientation.w = 1.0
        for T in frames:
            o = T[:3, 3]
            for axis, (r, g, b) in enumerate(AXIS_COLOURS):
                tip = o + AXIS_LENGTH * T[:3, axis]
                marker.points += [Point(x=o[0], y=o[1], z=o[2]),
                                  Point(x=tip[0], y=tip[1], z=tip[2])]
                colour = ColorRGBA(r=r, g=g, b=b, a=1.0)
                marker.colors += [colour, colour]
        self.marker_pub.publish(MarkerArray(markers=[marker]))

    def status_level(self) -> tuple[int, str]:
        if self.q is None:
            return WARN, 'waiting for /slave/joint_states'
        flags = singularities(self.chain, self.q, tol=self.param('singularity_tol'))
        if flags.any:
            return WARN, 'near singularity: ' + ', '.join(flags.names)
        return OK, 'running'

    def status_values(self) -> dict[str, object]:
        values: dict[str, object] = {'ik_answered': self._ik_answered, 'ik_last': self._ik_last,
                                     'joint_states_received': self._states}
        if self.q is not None:
            J = geometric_jacobian(self.chain, self.q)
            flags = singularities(self.chain, self.q, tol=self.param('singularity_tol'))
            values.update(manipulability=manipulability(J), condition=condition_number(J),
                          singular=','.join(flags.names) or 'none',
                          shoulder_measure=flags.shoulder_measure,
                          elbow_measure=flags.elbow_measure, wrist_measure=flags.wrist_measure)
        return values


def main(args=None) -> int:
    return run_node(Kinematics, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
