"""scripts/ros_introspect.py: list, info, hz and echo against a real graph, and its formatter."""
from __future__ import annotations

import importlib.util
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hypothesis import given
from hypothesis import strategies as st
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from robo_teleop.ros.qos import LATCHED_QOS, SENSOR_QOS

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'scripts' / 'ros_introspect.py'
RATE_HZ = 200.0

_spec = importlib.util.spec_from_file_location('ros_introspect', SCRIPT)
ri = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ri)


def run(*args: str, timeout: float = 40) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def joint_state(i: int) -> JointState:
    msg = JointState(name=['joint_1', 'joint_2'], position=[0.5, -0.25 * i], velocity=[],
                     effort=[1e-9, float('inf')])
    msg.header.stamp.sec, msg.header.frame_id = i, 'slave_base'
    return msg


# -- the formatter --------------------------------------------------------------------------

def test_echo_output_is_yaml_with_the_message_values():
    out = ri.message_to_yaml(joint_state(3))
    assert yaml.safe_load(out) == {
        'header': {'stamp': {'sec': 3, 'nanosec': 0}, 'frame_id': 'slave_base'},
        'name': ['joint_1', 'joint_2'], 'position': [0.5, -0.75], 'velocity': [],
        'effort': [1e-9, math.inf]}
    assert out.splitlines()[:3] == ['header:', '  stamp:', '    sec: 3']


def test_nested_message_lists_print_as_yaml_list_items():
    msg = DiagnosticArray(status=[
        DiagnosticStatus(level=DiagnosticStatus.WARN, name='/recorder', message='1 dropped',
                         values=[KeyValue(key='bag', value=''), KeyValue(key='n', value='7')]),
        DiagnosticStatus(name='/kinematics')])
    parsed = yaml.safe_load(ri.message_to_yaml(msg))
    assert parsed['status'][0] == {
        'level': 1, 'name': '/recorder', 'message': '1 dropped', 'hardware_id': '',
        'values': [{'key': 'bag', 'value': ''}, {'key': 'n', 'value': '7'}]}
    assert parsed['status'][1]['name'] == '/kinematics'


def test_long_sequences_and_strings_are_cut_unless_full():
    msg = JointState(position=list(np.arange(300.0)), name=['x' * 500])
    cut = yaml.safe_load(ri.message_to_yaml(msg))
    assert cut['position'] == list(np.arange(128.0)) + ['...']
    assert cut['name'] == ['x' * 128 + '...']
    full = yaml.safe_load(ri.message_to_yaml(msg, truncate=None))
    assert full['position'] == list(np.arange(300.0)) and full['name'] == ['x' * 500]


@given(st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=0xFFFF,
                                      exclude_categories=('Cs',)), max_size=40))
def test_any_string_field_reads_back_as_itself(text):
    assert yaml.safe_load(ri.message_to_yaml(String(data=text), truncate=None)) == {
        'data': text}


@given(st.lists(st.floats(allow_nan=False), max_size=10))
def test_any_float_reads_back_as_itself(values):
    assert yaml.safe_load(ri.message_to_yaml(JointState(position=values)))['position'] == (
        values or [])


def test_rate_statistics_of_known_periods():
    times = np.cumsum([0.0, 0.01, 0.01, 0.02, 0.01])
    stats = ri.rate_stats(times)
    assert stats['rate'] == pytest.approx(4 / 0.05)
    assert (stats['min'], stats['max'], stats['n']) == (pytest.approx(0.01),
                                                        pytest.approx(0.02), 5)
    assert stats['std'] == pytest.approx(np.std([0.01, 0.01, 0.02, 0.01]))
    assert ri.rate_stats(np.array([1.0])) is None
    assert 'no messages' in ri.format_rate('/x', None, 2.0)


def test_bad_arguments_exit_2_with_a_reason(capsys):
    for args, reason in ((['echo', '/x', '--count', '0'], 'must be >= 1'),
                         (['hz', '/x', '--window', '-1'], 'must be > 0'),
                         (['frobnicate'], 'invalid choice')):
        with pytest.raises(SystemExit) as exc:
            ri.parse_args(args)
        assert exc.value.code == 2 and reason in capsys.readouterr().err
    proc = run('echo', '/x', '--count', '0')
    assert proc.returncode == 2 and 'must be >= 1' in proc.stderr


# -- against a graph ------------------------------------------------------------------------

@pytest.fixture
def graph(ros_context, spin):
    node = Node('introspect_test', context=ros_context)
    pub = node.create_publisher(JointState, '/test/joint_states', SENSOR_QOS)
    latched = node.create_publisher(String, '/test/latched', LATCHED_QOS)
    latched.publish(String(data='hello: world'))
    count = [0]

    def tick():
        pub.publish(joint_state(count[0]))
        count[0] += 1

    node.create_timer(1.0 / RATE_HZ, tick)
    spin(node)
    return node


def test_list_shows_nodes_topics_types_and_counts(graph):
    proc = run('list')
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert '  /introspect_test' in lines
    assert ('  /test/joint_states  sensor_msgs/msg/JointState  publishers: 1  subscribers: 0'
            in lines)
    assert '  /test/latched  std_msgs/msg/String  publishers: 1  subscribers: 0' in lines
    assert not any('ros_introspect_' in line for line in lines)


def test_info_names_the_publisher_and_its_qos(graph):
    proc = run('info', 'test/joint_states')
    assert proc.returncode == 0, proc.stderr
    assert 'type: sensor_msgs/msg/JointState' in proc.stdout
    assert '  /introspect_test  best_effort volatile' in proc.stdout


def test_echo_prints_count_messages_and_the_latched_one(graph):
    proc = run('echo', '/test/joint_states', '--count', '3')
    assert proc.returncode == 0, proc.stderr
    docs = [yaml.safe_load(d) for d in proc.stdout.split('---\n') if d.strip()]
    assert len(docs) == 3
    secs = [d['header']['stamp']['sec'] for d in docs]
    assert secs == sorted(secs) and len(set(secs)) == 3
    assert docs[0] == yaml.safe_load(ri.message_to_yaml(joint_state(secs[0])))
    latched = run('echo', '/test/latched', '--count', '1')
    assert yaml.safe_load(latched.stdout.split('---')[0]) == {'data': 'hello: world'}


def test_hz_measures_the_publishing_rate(graph):
    proc = run('hz', '/test/joint_states', '--window', '2', '--duration', '3')
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    rate = float(last.split('average rate ')[1].split(' Hz')[0])
    # A timer on a shared 2-core machine: loose bounds, but a wrong QoS would give 0.
    assert 0.6 * RATE_HZ < rate < 1.2 * RATE_HZ, last


def test_a_missing_topic_exits_1_naming_it(graph):
    proc = run('echo', '/no/such/topic', '--wait', '1')
    assert proc.returncode == 1
    assert 'topic /no/such/topic has no publisher (waited 1 s)' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_ctrl_c_stops_hz_cleanly(graph):
    proc = subprocess.Popen([sys.executable, str(SCRIPT), 'hz', '/test/joint_states'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 20
    line = ''
    while 'average rate' not in line and time.monotonic() < deadline:
        line = proc.stdout.readline()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert 'average rate' in line
    assert proc.returncode == 0 and 'Traceback' not in err
