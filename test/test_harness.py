"""The harness itself: private domain, in-process spinning, isolation between sessions."""
from __future__ import annotations

import os
import subprocess
import sys
import time

from ros_harness import Collector, wait_until
from std_msgs.msg import String

from robo_teleop.ros.qos import RELIABLE_QOS

PUBLISHER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('isolation_probe')
pub = node.create_publisher(String, sys.argv[1], 10)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    pub.publish(String(data='hello'))
    rclpy.spin_once(node, timeout_sec=0.05)
node.destroy_node()
rclpy.shutdown()
"""


def test_session_has_its_own_domain_and_localhost_discovery():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert int(os.environ['ROS_DOMAIN_ID']) != 0


def test_in_process_nodes_talk_over_dds(ros_context, spin):
    from rclpy.node import Node
    talker = Node('talker', context=ros_context)
    listener = Node('listener', context=ros_context)
    pub = talker.create_publisher(String, 'harness/chatter', RELIABLE_QOS)
    got = Collector(listener, String, 'harness/chatter', RELIABLE_QOS)
    spin(talker, listener)
    assert wait_until(lambda: pub.get_subscription_count() == 1, 5.0)
    for i in range(5):
        pub.publish(String(data=f'm{i}'))
    msgs = got.wait_for(5, timeout=5.0)
    assert [m.data for m in msgs] == [f'm{i}' for i in range(5)]


def _run_publisher(topic: str, domain: int, seconds: float) -> subprocess.Popen:
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain)}
    return subprocess.Popen([sys.executable, '-c', PUBLISHER, topic, str(seconds)], env=env)


def test_sessions_with_different_domains_do_not_see_each_other(ros_context, spin):
    from rclpy.node import Node
    ours = int(os.environ['ROS_DOMAIN_ID'])
    other = ours + 101   # outside the range test sessions claim, so never in use
    observer = Node('observer', context=ros_context)
    got_other = Collector(observer, String, 'harness/other_domain', 10)
    got_same = Collector(observer, String, 'harness/same_domain', 10)
    spin(observer)
    foreign = _run_publisher('/harness/other_domain', other, 4.0)
    local = _run_publisher('/harness/same_domain', ours, 4.0)
    try:
        got_same.wait_for(3, timeout=10.0)   # the control: same domain is seen
        time.sleep(1.0)
        assert observer.count_publishers('/harness/other_domain') == 0
        assert observer.count_publishers('/harness/same_domain') == 1
        assert len(got_other) == 0
    finally:
        foreign.wait(timeout=20)
        local.wait(timeout=20)


def test_a_rerun_reason_is_the_error_and_its_end_or_a_stuck_nodes_python_stacks():
    from conftest import rerun_reason

    failure = '\n'.join(['def test(): ...', 'E   AssertionError: rms 2.4 mm',
                         *(f'E   line {i}' for i in range(30))])
    reason = rerun_reason(failure).splitlines()
    assert reason[0] == 'E   AssertionError: rms 2.4 mm' and reason[-1] == 'E   line 29'
    assert len(reason) == 13
    stuck = '\n'.join(['E   AssertionError: master_device ignored SIGINT for 15.0 s:',
                       'E   [master_device] started', *(f'E     File "x.py", line {i}'
                                                       for i in range(80)),
                       'E   native stacks (gdb):', *(f'E   #{i} in ??' for i in range(40))])
    stuck = "    raise AssertionError('native stacks (gdb):')\n" + stuck   # in the source too
    reason = rerun_reason(stuck).splitlines()
    assert reason[0].endswith('ignored SIGINT for 15.0 s:')
    assert reason[-1] == 'E     File "x.py", line 79' and not any('#' in r for r in reason)
    assert len(reason) == 61
