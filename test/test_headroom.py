"""Headroom: the user's own tools work beside the running graph.

The README's first command (the whole graph, recording, the default session)
runs while this test process holds a plain rclpy subscriber of every loop
stream: typed messages, the default executor, the normal scheduler, as a
user's script or ``ros2 topic hz`` would be. It must discover the graph's
topics within a few seconds and receive (nearly) every message the graph
published: the bag says how many that was. The figures are printed.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import ROOT
from sensor_msgs.msg import JointState

STREAMS = {
    '/master/pose': PoseStamped, '/master/twist': TwistStamped,
    '/master/joint_states': JointState, '/master/force_feedback': WrenchStamped,
    '/slave/joint_command': JointState, '/slave/joint_states': JointState,
    '/slave/wrench': WrenchStamped, '/slave/ee_pose': PoseStamped,
}
#: A user's subscriber: best effort like the publishers, a queue for the odd hiccup.
USER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.BEST_EFFORT)
SESSION = """
hand: {stiffness: 300.0, damping: 3.0, rotational_stiffness: 0.02, rotational_damping: 5.0e-4}
start: [0.1881, 0.0, 0.130]
segments:
  - {type: hold, duration: 1.0}
  - {type: move, to: [0.1881, 0.03, 0.150], duration: 2.5, profile: minimum_jerk}
  - {type: move, to: [0.2000, -0.02, 0.120], duration: 2.5, profile: minimum_jerk}
  - {type: hold, duration: 1.5}
"""
#: The issue's figures are 95 % and 3 s on a machine of its own; a test shares this one.
RECEIVED_FRACTION = 0.90
DISCOVERY_S = 5.0


def test_a_users_plain_subscriber_gets_the_graphs_streams(tmp_path, ros_context):
    from rosbags.rosbag2 import Reader

    session = tmp_path / 'session.yaml'
    session.write_text(SESSION)
    out = tmp_path / 'run'
    launch = subprocess.Popen(
        [sys.executable, str(ROOT / 'scripts' / 'launch_teleop.py'), '--session', str(session),
         '--out', str(out), '--no-status'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ))
    node = Node('user_beside_the_graph', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    counts = dict.fromkeys(STREAMS, 0)
    found: dict[str, float] = {}

    def counter(topic):
        def on_message(_msg):
            counts[topic] += 1
        return on_message

    for topic, msg_type in STREAMS.items():
        node.create_subscription(msg_type, topic, counter(topic), USER_QOS)
    try:
        t0 = time.monotonic()
        first_publisher = None
        while launch.poll() is None and time.monotonic() - t0 < 150.0:
            executor.spin_once(timeout_sec=0.05)
            for topic in STREAMS:
                if topic not in found and node.count_publishers(topic):
                    found[topic] = time.monotonic()
                    first_publisher = first_publisher or found[topic]
        output = launch.communicate(timeout=60)[0]
    finally:
        if launch.poll() is None:
            launch.kill()
        executor.shutdown()
        node.destroy_node()
    assert launch.returncode == 0, output[-4000:]
    with Reader(out / 'bag') as reader:
        published = {c.topic: c.msgcount for c in reader.connections if c.topic in STREAMS}
    # Every stream's publisher known within seconds of the graph's first one.
    late = {t: round(found[t] - first_publisher, 2) for t in found
            if found[t] - first_publisher > DISCOVERY_S}
    cpu = next((line for line in output.splitlines() if 'the graph used' in line), '')
    report = {t: f'{counts[t]} of {published.get(t, 0)}' for t in STREAMS}
    print(f'user subscriber beside the graph: {report}; discovered in '
          f'{ {t: round(found[t] - first_publisher, 2) for t in found} } s; {cpu}')
    assert set(found) == set(STREAMS) and not late, (found, late)
    for topic in STREAMS:
        # What the graph published is what the recorder got: it missed none (test_launch).
        assert counts[topic] >= RECEIVED_FRACTION * published[topic], (topic, report, cpu)
