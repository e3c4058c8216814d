"""ros.polled: a subscription in the graph that no executor dispatches, taken on demand."""
from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from ros_harness import wait_until
from std_msgs.msg import String

from robo_teleop.ros.base_node import TeleopNode

TOPIC = '/polled_test'
QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def text(data: bytes) -> str:
    return deserialize_message(data, String).data


def make_pair(ros_context, spin, *, spun: bool = True):
    publisher_node = Node('polled_test_publisher', context=ros_context)
    node = TeleopNode('polled_test_reader', context=ros_context)
    polled = node.create_polled_subscription(String, TOPIC, QOS)
    # The spinner raises at the end of the test if its executor ever dispatched it.
    if spun:
        spin(publisher_node, node)
    else:
        spin(publisher_node)
    pub = publisher_node.create_publisher(String, TOPIC, QOS)
    assert wait_until(lambda: pub.get_subscription_count() == 1
                      and polled.get_publisher_count() == 1, 10.0)
    return publisher_node, node, polled, pub


def test_it_is_in_the_graph_but_no_executor_dispatches_it(ros_context, spin):
    publisher_node, node, polled, pub = make_pair(ros_context, spin)
    infos = publisher_node.get_subscriptions_info_by_topic(TOPIC)
    assert [i.node_name for i in infos] == ['polled_test_reader']
    assert polled.subscription not in list(node.subscriptions)
    for i in range(5):
        pub.publish(String(data=f'm{i}'))
    time.sleep(0.3)               # the spinner ran meanwhile and called nothing
    taken = polled.take_all()
    assert [text(data) for data, _ in taken] == [f'm{i}' for i in range(5)]
    assert polled.take() is None and polled.take_all() == []


def test_messages_carry_the_middlewares_send_and_receive_times(ros_context, spin):
    _, _, polled, pub = make_pair(ros_context, spin)
    before = time.time_ns()
    pub.publish(String(data='stamped'))
    taken: list = []
    assert wait_until(lambda: taken.append(polled.take()) or taken[-1] is not None, 5.0)
    data, info = taken[-1]
    assert text(data) == 'stamped'
    assert before <= info['source_timestamp'] <= info['received_timestamp'] <= time.time_ns()


def test_take_latest_keeps_the_newest_and_empties_the_queue(ros_context, spin):
    _, _, polled, pub = make_pair(ros_context, spin)
    assert polled.take_latest() is None
    for i in range(4):
        pub.publish(String(data=f'm{i}'))
    time.sleep(0.3)
    data, _ = polled.take_latest()
    assert text(data) == 'm3'
    assert polled.take() is None


def test_destroying_it_or_the_node_leaves_the_graph(ros_context, spin):
    _, node, polled, pub = make_pair(ros_context, spin, spun=False)
    node.destroy_polled_subscription(polled)
    assert wait_until(lambda: pub.get_subscription_count() == 0, 5.0)
    again = node.create_polled_subscription(String, TOPIC, QOS)
    assert wait_until(lambda: pub.get_subscription_count() == 1, 5.0)
    assert again.get_publisher_count() == 1
    node.destroy_node()
    assert wait_until(lambda: pub.get_subscription_count() == 0, 5.0)
