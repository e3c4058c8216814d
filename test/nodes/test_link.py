"""link node over real DDS: the set delay and loss each way, raw and QoS-matched; refusals."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from ros_harness import (
    DEEP_SENSOR_QOS,
    VENV_BIN,
    Collector,
    status_of,
    wait_until,
)
from sensor_msgs.msg import Joy

from robo_teleop.nodes.link import Link
from robo_teleop.ros.qos import RELIABLE_QOS, SENSOR_QOS

PREFIX = '/master_site'
N = 2000                     # 2 s at 1 kHz
DELAY_MS, LOSS = 50.0, 0.1


class Stamped:
    """Keeps (system time received, header stamp) of every message, ns."""

    def __init__(self, node: Node, msg_type, topic: str, qos) -> None:
        self.pairs: list[tuple[int, int]] = []
        self.messages: list = []
        self._lock = threading.Lock()
        self.subscription = node.create_subscription(msg_type, topic, self._on_msg, qos)

    def _on_msg(self, msg) -> None:
        now = time.time_ns()
        with self._lock:
            self.pairs.append((now, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
            self.messages.append(msg)

    def delays_ms(self) -> np.ndarray:
        with self._lock:
            return np.array([(r - s) * 1e-6 for r, s in self.pairs])


def stamp_now(msg) -> None:
    ns = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)


@pytest.fixture
def site(ros_context, spin):
    """Both sites' ends of the carried topics, on one test node."""
    node = Node('sites', context=ros_context)
    io = {
        'pose': node.create_publisher(PoseStamped, f'{PREFIX}/master/pose', SENSOR_QOS),
        'buttons': node.create_publisher(Joy, f'{PREFIX}/master/buttons', RELIABLE_QOS),
        'force': node.create_publisher(WrenchStamped, '/master/force_feedback', SENSOR_QOS),
        # the passivity ports' energies ride the link too: the link learns their type from
        # a publisher (the nodes' own ones in the graph)
        'master_energy': node.create_publisher(Vector3Stamped, f'{PREFIX}/master/port_energy',
                                               SENSOR_QOS),
        'slave_energy': node.create_publisher(Vector3Stamped, '/slave/port_energy', SENSOR_QOS),
        'pose_out': Stamped(node, PoseStamped, '/master/pose', DEEP_SENSOR_QOS),
        'buttons_out': Stamped(node, Joy, '/master/buttons', RELIABLE_QOS),
        'force_out': Stamped(node, WrenchStamped, f'{PREFIX}/master/force_feedback',
                             DEEP_SENSOR_QOS),
        'status': Collector(node, DiagnosticArray, '/teleop/status', RELIABLE_QOS),
    }
    spin(node)
    return node, io


def wait_carried(node: Node, io, timeout: float = 20.0) -> None:
    """Until the link carries every topic and its publishers match our subscriptions."""
    def ready():
        return (status_of(io['status'], 'link').get('waiting_for') == 'none'
                and all(io[k].subscription.get_publisher_count() >= 1
                        for k in ('pose_out', 'buttons_out', 'force_out')))
    assert wait_until(ready, timeout), status_of(io['status'], 'link')


def test_each_way_the_messages_arrive_with_the_set_delay_and_loss(site, node_process):
    node, io = site
    assert (VENV_BIN / 'link').exists(), 'no link executable in the venv: pip install -e .'
    proc = node_process('link', '--ros-args', '-p', f'delay_ms:={DELAY_MS}',
                        '-p', f'loss:={LOSS}', '-p', 'seed:=3')
    wait_carried(node, io)
    # The QoS is the topic's: best effort for the 1 kHz streams, reliable for buttons.
    qos = {t: node.get_publishers_info_by_topic(t)[0].qos_profile.reliability
           for t in ('/master/pose', '/master/buttons', f'{PREFIX}/master/force_feedback')}
    assert qos == {'/master/pose': ReliabilityPolicy.BEST_EFFORT,
                   '/master/buttons': ReliabilityPolicy.RELIABLE,
                   f'{PREFIX}/master/force_feedback': ReliabilityPolicy.BEST_EFFORT}
    pose, force, buttons = PoseStamped(), WrenchStamped(), Joy()
    buttons.buttons = [0, 0, 0]
    start = time.monotonic()
    for k in range(N):
        while (wait := start + k * 1e-3 - time.monotonic()) > 0:
            time.sleep(wait)
        stamp_now(pose)
        io['pose'].publish(pose)
        stamp_now(force)
        io['force'].publish(force)
        if k % 50 == 0:                  # 20 Hz
            stamp_now(buttons)
            io['buttons'].publish(buttons)
    time.sleep(DELAY_MS * 1e-3 + 0.5)
    wait_until(lambda: int(status_of(io['status'], 'link').get('forward.queued', 1)) == 0
               and int(status_of(io['status'], 'link').get('backward.queued', 1)) == 0, 2.0)
    link = status_of(io['status'], 'link')
    print({k: v for k, v in link.items() if k.startswith(('forward', 'backward'))})
    for name, out, sent in (('forward', 'pose_out', N), ('backward', 'force_out', N)):
        delays = io[out].delays_ms()
        print(f'{name}: {len(delays)} of {sent}, delay p1/p50/p99 '
              f'{np.percentile(delays, [1, 50, 99]).round(2)} ms')
        # The set delay, give or take a tick and this busy test process's own lateness.
        assert abs(np.median(delays) - DELAY_MS) < 3.0, name
        assert np.percentile(delays, 1) > DELAY_MS - 1.5, name
        # The set loss: 10 % of 2000 +- 5 sigma (0.034), a few lost on the way besides.
        assert 1 - len(delays) / sent == pytest.approx(LOSS, abs=0.045), name
        # And the link's own figures say so.
        delivered, dropped = int(link[f'{name}.delivered']), int(link[f'{name}.dropped'])
        assert dropped / (delivered + dropped) == pytest.approx(LOSS, abs=0.035), name
        assert int(link[f'{name}.bursts']) > 0.7 * dropped      # independent: short runs
        assert float(link[f'{name}.delay_ms_p50']) == pytest.approx(DELAY_MS, abs=1.0)
        assert float(link[f'{name}.delay_ms_p99']) < DELAY_MS + 3.0
        assert len(delays) >= 0.97 * (delivered - (40 if name == 'forward' else 0))
    # Buttons share the forward direction's loss; reliable, none is lost on the way.
    assert 25 <= len(io['buttons_out'].pairs) <= 40
    assert abs(np.median(io['buttons_out'].delays_ms()) - DELAY_MS) < 3.0
    proc.stop_cleanly()


@pytest.mark.parametrize('args, words', [
    (('-p', 'delay_ms:=5.0', '-p', 'jitter_ms:=10.0'), 'jitter_ms (10) must not exceed'),
    (('-p', 'loss:=1.5'), 'loss'),
    (('-p', 'site_prefix:=/'), 'site_prefix must be an absolute namespace'),
])
def test_a_bad_parameter_set_refuses_to_start(node_process, args, words):
    proc = node_process('link', '--ros-args', *args)
    assert proc.proc.wait(timeout=20) == 1
    assert 'cannot start' in proc.output and words in proc.output, proc.output
    assert 'Traceback' not in proc.output


def test_bad_sets_are_refused_the_link_goes_on_and_status_reports_it(ros_context, spin, site):
    node, io = site
    link = Link(context=ros_context, parameter_overrides=[
        Parameter('delay_ms', value=20.0), Parameter('seed', value=1)])
    spin(link)
    wait_carried(node, io)
    refused = [Parameter('loss', value=1.5),                      # rcl's range
               Parameter('delay_ms', value=-1.0),
               Parameter('jitter_ms', value=30.0),                # over delay_ms
               Parameter('forward_topics', value=['/x']),         # read-only
               Parameter('seed', value='abc')]                    # wrong type
    for p in refused:
        assert not link.set_parameters([p])[0].successful, p.name
    assert (link.param('delay_ms'), link.param('jitter_ms'), link.param('loss')) == \
        (20.0, 0.0, 0.0)
    assert link.rejections['parameter'] >= 1
    # jitter_ms and delay_ms are judged together, whichever the set changes
    assert not link.set_parameters_atomically([Parameter('delay_ms', value=20.0),
                                               Parameter('jitter_ms', value=25.0)]).successful
    assert link.set_parameters_atomically([Parameter('delay_ms', value=30.0),
                                           Parameter('jitter_ms', value=25.0)]).successful
    assert not link.set_parameters([Parameter('delay_ms', value=10.0)])[0].successful
    assert link.set_parameters_atomically([Parameter('delay_ms', value=10.0),
                                           Parameter('jitter_ms', value=0.0)]).successful
    # still carrying, with the new delay
    pose = PoseStamped()
    for _ in range(50):
        stamp_now(pose)
        io['pose'].publish(pose)
        time.sleep(0.002)
    assert wait_until(lambda: len(io['pose_out'].pairs) >= 40, 5.0)
    assert wait_until(lambda: 'jitter_ms' in status_of(io['status'], 'link').get(
        'last_rejection', '') and int(status_of(io['status'], 'link').get(
            'forward.delivered', 0)) >= 40, 3.0)    # a status after the messages
    status = status_of(io['status'], 'link')
    assert float(status['delay_ms']) == 10.0 and int(status['rejected.parameter']) >= 3
    assert status['forward.dropped'] == '0'
    for key in ('forward.delay_ms_p50', 'forward.delay_ms_p99', 'backward.delivered',
                'backward.dropped', 'backward.bursts', 'forward.bursts'):
        assert key in status
    assert status['_message'].startswith('delay 10 +- 0 ms')


def test_a_publisher_that_bypasses_the_link_is_named(ros_context, spin, site):
    node, io = site
    spin(Link(context=ros_context))
    wait_carried(node, io)
    node.create_publisher(PoseStamped, '/master/pose', SENSOR_QOS)   # not remapped
    assert wait_until(lambda: status_of(io['status'], 'link').get('bypassed')
                      == '/master/pose', 5.0)
    assert 'bypassed' in status_of(io['status'], 'link')['_message']
