"""Every message <-> numpy conversion of the graph, in one place.

ROS messages carry quaternions as (x, y, z, w); robo_teleop.core uses
(w, x, y, z). The reordering happens here and nowhere else. Readers of
messages validate what they read (finite values, names, sizes, unit
quaternions) and raise ``ValueError`` with a clear reason; the node turns
that into a rejection (docs/design.md, "Bad input and faults").
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, Twist, Wrench
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker

from robo_teleop.core.math.quaternions import quat_to_rot, rot_to_quat
from robo_teleop.core.math.validation import all_finite
from robo_teleop.core.planning.scene import Box, Scene

UNIT_QUAT_TOL = 1e-3   # a PoseStamped's quaternion farther than this from unit is refused

__all__ = [
    'MAPPING_LABELS',
    'contacts_to_marker',
    'make_mapping',
    'mapping_to_arrays',
    'scene_to_markers',
    'arrays_to_joint_trajectory',
    'arrays_to_pose',
    'arrays_to_twist',
    'arrays_to_wrench',
    'joint_state_to_arrays',
    'joint_trajectory_to_arrays',
    'make_joint_state',
    'ns_to_stamp',
    'pose_to_arrays',
    'pose_to_transform',
    'sec_to_duration',
    'sec_to_stamp',
    'stamp_to_sec',
    'transform_to_pose',
    'twist_to_arrays',
    'wrench_to_arrays',
]


# -- time ---------------------------------------------------------------------
def stamp_to_sec(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time."""
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def ns_to_stamp(stamp_ns: int) -> Time:
    """Integer nanoseconds (``Clock.now().nanoseconds``) -> builtin_interfaces/Time, exactly."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def sec_to_duration(t: float) -> Duration:
    """Seconds -> builtin_interfaces/Duration."""
    sec = math.floor(t)
    return Duration(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


# -- joint trajectories -----------------------------------------------------------
def arrays_to_joint_trajectory(names: Sequence[str], times, positions, velocities,
                               accelerations) -> JointTrajectory:
    """(K,) times from start (s) and (K, n) knots -> trajectory_msgs/JointTrajectory."""
    msg = JointTrajectory(joint_names=list(names))
    for t, q, qd, qdd in zip(times, positions, velocities, accelerations):
        msg.points.append(JointTrajectoryPoint(
            positions=np.asarray(q, dtype=float).tolist(),
            velocities=np.asarray(qd, dtype=float).tolist(),
            accelerations=np.asarray(qdd, dtype=float).tolist(),
            time_from_start=sec_to_duration(float(t))))
    return msg


def joint_trajectory_to_arrays(msg: JointTrajectory, names: Sequence[str]
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times (K,) s, positions, velocities, accelerations (K, n)) of ``names``, by name.

    Empty velocities or accelerations of a point read as zeros. Raises
    ValueError for no points, other joint names, points of the wrong size or
    NaN/Inf.
    """
    if not msg.points:
        raise ValueError('trajectory has no points')
    got = list(msg.joint_names)
    if sorted(got) != sorted(names):
        raise ValueError(f'trajectory joints {got} are not {list(names)}')
    order = [got.index(n) for n in names]
    n, K = len(got), len(msg.points)
    pos, vel, acc = (np.zeros((K, n)) for _ in range(3))
    times = np.zeros(K)
    for k, pt in enumerate(msg.points):
        for field, out in (('positions', pos), ('velocities', vel), ('accelerations', acc)):
            values = getattr(pt, field)
            if len(values) == 0 and field != 'positions':
                continue
            if len(values) != n:
                raise ValueError(f'point {k} has {len(values)} {field} for {n} joints')
            out[k] = np.asarray(values, dtype=float)[order]
        times[k] = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
        raise ValueError('trajectory contains NaN or Inf')
    return times, pos, vel, acc


# -- joint states -------------------------------------------------------------
def joint_state_to_arrays(msg: JointState, names: Sequence[str], *,
                          require: Sequence[str] = ('position',)
                          ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """(position, velocity, effort) of ``names``, in that order, matched by name.

    A field left empty in the message comes back as None unless it is in
    ``require``. Raises ValueError for unknown or missing names, fields whose
    length differs from ``msg.name``, or NaN/Inf.
    """
    got = list(msg.name)
    if got == list(names):
        index = None                       # the usual case: same order, no reindexing
    else:
        if len(set(got)) != len(got):
            raise ValueError(f'duplicate joint names {got}')
        try:
            index = [got.index(n) for n in names]
        except ValueError:
            missing = [n for n in names if n not in got]
            raise ValueError(f'joint names {got} lack {missing}') from None
    out = []
    for field in ('position', 'velocity', 'effort'):
        values = getattr(msg, field)
        if len(values) == 0:
            if field in require:
                raise ValueError(f'{field} is empty')
            out.append(None)
            continue
        if len(values) != len(got):
            raise ValueError(f'{field} has {len(values)} values for {len(got)} names')
        arr = np.array(values, dtype=float)
        if index is not None:
            arr = arr[index]
        if not all_finite(arr):
            raise ValueError(f'{field} contains NaN or Inf: {arr}')
        out.append(arr)
    return out[0], out[1], out[2]


def make_joint_state(names: Sequence[str], position=None, velocity=None, effort=None, *,
                     stamp: Time | None = None, frame_id: str = '') -> JointState:
    """A JointState with the given arrays (None leaves a field empty)."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = list(names)
    if position is not None:
        msg.position = np.asarray(position, dtype=float).tolist()
    if velocity is not None:
        msg.velocity = np.asarray(velocity, dtype=float).tolist()
    if effort is not None:
        msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


# -- poses ----------------------------------------------------------------------
def pose_to_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Pose -> (position (3,) m, quaternion (4,) w-x-y-z, normalised)."""
    p, o = pose.position, pose.orientation
    position = np.array([p.x, p.y, p.z])
    quat = np.array([o.w, o.x, o.y, o.z])
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat))):
        raise ValueError(f'pose contains NaN or Inf: position {position}, orientation {quat}')
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > UNIT_QUAT_TOL:
        raise ValueError(f'orientation is not a unit quaternion: norm {norm:.6g}')
    return position, quat / norm


def arrays_to_pose(position, quat_wxyz) -> Pose:
    """(position (3,), quaternion w-x-y-z) -> geometry_msgs/Pose."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    w, x, y, z = (float(v) for v in quat_wxyz)
    pose.orientation.w, pose.orientation.x = w, x
    pose.orientation.y, pose.orientation.z = y, z
    return pose


def pose_to_transform(pose: Pose) -> np.ndarray:
    """geometry_msgs/Pose -> homogeneous transform (4, 4)."""
    position, quat = pose_to_arrays(pose)
    T = np.eye(4)
    T[:3, :3] = quat_to_rot(quat, order='wxyz')
    T[:3, 3] = position
    return T


def transform_to_pose(T: np.ndarray) -> Pose:
    """Homogeneous transform (4, 4) -> geometry_msgs/Pose."""
    return arrays_to_pose(T[:3, 3], rot_to_quat(T[:3, :3], order='wxyz'))


# -- twists and wrenches ----------------------------------------------------------
def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z])


def _set_xyz(target, values) -> None:
    target.x, target.y, target.z = (float(v) for v in values)


def twist_to_arrays(twist: Twist) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Twist -> (linear (3,) m/s, angular (3,) rad/s); refuses NaN/Inf."""
    v, w = _xyz(twist.linear), _xyz(twist.angular)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
        raise ValueError(f'twist contains NaN or Inf: linear {v}, angular {w}')
    return v, w


def arrays_to_twist(linear, angular) -> Twist:
    twist = Twist()
    _set_xyz(twist.linear, linear)
    _set_xyz(twist.angular, angular)
    return twist


def wrench_to_arrays(wrench: Wrench) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/Wrench -> (force (3,) N, torque (3,) N m); refuses NaN/Inf."""
    f, n = _xyz(wrench.force), _xyz(wrench.torque)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(n))):
        raise ValueError(f'wrench contains NaN or Inf: force {f}, torque {n}')
    return f, n


def arrays_to_wrench(force, torque) -> Wrench:
    wrench = Wrench()
    _set_xyz(wrench.force, force)
    _set_xyz(wrench.torque, torque)
    return wrench


# -- markers ------------------------------------------------------------------------
def scene_to_markers(scene: Scene, frame_id: str) -> list[Marker]:
    """One marker per body of ``scene`` (boxes as cubes, spheres), named, in ``frame_id``."""
    markers = []
    for i, body in enumerate(scene.bodies()):
        m = Marker()
        m.header.frame_id = frame_id
        m.ns, m.id, m.action = 'scene', i, Marker.ADD
        p = m.pose.position
        p.x, p.y, p.z = body.position.tolist()
        if isinstance(body, Box):
            m.type = Marker.CUBE
            m.scale.x, m.scale.y, m.scale.z = body.size.tolist()
            x, y, z, w = rot_to_quat(body.rotation, order='xyzw').tolist()
        else:
            m.type = Marker.SPHERE
            m.scale.x = m.scale.y = m.scale.z = 2.0 * body.radius
            x, y, z, w = 0.0, 0.0, 0.0, 1.0
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = x, y, z, w
        m.color.r, m.color.g, m.color.b, m.color.a = body.colour
        m.text = body.name
        markers.append(m)
    return markers


def contacts_to_marker(contacts, stamp: Time, frame_id: str, *, m_per_n: float) -> Marker:
    """An arrow from the mean contact point along the total contact force (``m_per_n`` m per
    N), or a DELETE of it when there is no contact."""
    m = Marker()
    m.header.frame_id = frame_id
    m.header.stamp = stamp
    m.ns, m.id = 'contact_force', 0
    if not contacts:
        m.action = Marker.DELETE
        return m
    force = sum((c.force for c in contacts), np.zeros(3))
    where = np.mean([c.position for c in contacts], axis=0)
    tip = where + force * m_per_n
    m.type, m.action = Marker.ARROW, Marker.ADD
    m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in (where, tip)]
    m.scale.x, m.scale.y, m.scale.z = 0.01, 0.02, 0.02
    m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.8, 0.0, 1.0
    return m


# -- the teleop mapping (/teleop/mapping) -----------------------------------------
#: The fields of /teleop/mapping's Float64MultiArray, in order: the clutched scaling
#: x_s = scale x_m - offset (offset in slave_base, m), and whether it maps now (1: engaged
#: in position mode, not clutched; 0: the hand moves no slave target).
MAPPING_LABELS = ('scale', 'offset_x', 'offset_y', 'offset_z', 'engaged')


def make_mapping(scale: float, offset, engaged: bool) -> Float64MultiArray:
    """The controller's master -> slave mapping as a /teleop/mapping message."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(MAPPING_LABELS),
                                          size=len(MAPPING_LABELS), stride=len(MAPPING_LABELS))]
    msg.data = [float(scale), *(float(v) for v in offset), 1.0 if engaged else 0.0]
    return msg


def mapping_to_arrays(msg: Float64MultiArray) -> tuple[float, np.ndarray, bool]:
    """(scale, offset (3,) m, engaged) from a /teleop/mapping message; ValueError if it
    is not one (wrong length, labels, a scale <= 0, non-finite values)."""
    data = np.asarray(msg.data, dtype=float)
    labels = msg.layout.dim[0].label if msg.layout.dim else ''
    if data.shape != (len(MAPPING_LABELS),) or labels != ','.join(MAPPING_LABELS):
        raise ValueError(f'a mapping is {len(MAPPING_LABELS)} values labelled '
                         f'{",".join(MAPPING_LABELS)!r}, got {data.size} labelled {labels!r}')
    if not all_finite(data) or data[0] <= 0.0 or data[4] not in (0.0, 1.0):
        raise ValueError(f'mapping values must be finite, scale > 0 and engaged 0 or 1, '
                         f'got {data.tolist()}')
    return float(data[0]), data[1:4].copy(), bool(data[4])
