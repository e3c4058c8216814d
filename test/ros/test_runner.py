"""ros.runner's Fast DDS profile (where it points, that a user's own wins, what it sets,
and what that does over real shared memory), its stop on SIGINT, and its loop tick."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ros_harness import (
    UNPRIVILEGED,
    VENV_BIN,
    Collector,
    deadline_bandwidth_held,
    fifo_allowed,
    status_of,
    wait_until,
)

from robo_teleop.ros.runner import FASTDDS_PROFILE_ENV, use_fastdds_profile
from robo_teleop.ros.scheduling import (
    REALTIME_GRACE_S,
    REALTIME_WINDOW_S,
    REALTIME_WINDOWS,
    SCHED_DEADLINE,
    deadline_budget,
    thread_policy,
)

NS = {'dds': 'http://www.eprosima.com'}
ROOT = Path(__file__).resolve().parents[2]


def test_the_profile_is_the_config_file_unless_the_user_named_one():
    env: dict[str, str] = {}
    path = Path(use_fastdds_profile(env))
    assert path.is_absolute() and path.is_file() and env[FASTDDS_PROFILE_ENV] == str(path)
    mine = {FASTDDS_PROFILE_ENV: '/etc/my_fastdds.xml'}
    assert use_fastdds_profile(mine) == '/etc/my_fastdds.xml'


def test_the_profile_shortens_the_shared_memory_listeners_wait_and_keeps_both_transports():
    root = ET.parse(use_fastdds_profile({})).getroot()
    descriptors = {d.findtext('dds:transport_id', namespaces=NS): d
                   for d in root.iterfind('.//dds:transport_descriptor', NS)}
    assert {d.findtext('dds:type', namespaces=NS) for d in descriptors.values()} == \
        {'SHM', 'UDPv4'}
    shm = next(d for d in descriptors.values() if d.findtext('dds:type', namespaces=NS) == 'SHM')
    # a listener waits a third of it: 33 ms, not the default's 333 ms stall
    assert int(shm.findtext('dds:healthy_check_timeout_ms', namespaces=NS)) == 100
    participant = root.find('.//dds:participant', NS)
    assert participant.get('is_default_profile') == 'true'
    used = [t.text for t in participant.iterfind('.//dds:userTransports/dds:transport_id', NS)]
    assert used and set(used) <= set(descriptors)
    assert participant.findtext('.//dds:useBuiltinTransports', namespaces=NS) == 'false'


def test_the_profile_widens_the_shared_memory_port_and_segment():
    shm = next(d for d in ET.parse(use_fastdds_profile({})).getroot().iterfind(
        './/dds:transport_descriptor', NS) if d.findtext('dds:type', namespaces=NS) == 'SHM')
    assert int(shm.findtext('dds:port_queue_capacity', namespaces=NS)) >= 4096   # default 512
    assert int(shm.findtext('dds:segment_size', namespaces=NS)) >= 2 * 2**20     # 512 KB


def test_the_profile_announces_each_participant_every_second():
    # A lost first burst of announcements then costs ~1 s of discovery, not 3 s: well
    # inside ros_introspect's listen (LIST_WAIT_S = 3 s).
    participant = ET.parse(use_fastdds_profile({})).getroot().find('.//dds:participant', NS)
    period = participant.find('.//dds:discovery_config/dds:leaseAnnouncement', NS)
    assert int(period.findtext('dds:sec', namespaces=NS)) == 1
    assert participant.find('.//dds:discovery_config/dds:leaseDuration', NS) is None  # 20 s


def test_fast_dds_reads_the_profile_without_an_error(tmp_path):
    # Fast DDS only logs (to stdout) a profile it cannot parse, then runs on its defaults.
    env = {**os.environ, FASTDDS_PROFILE_ENV: use_fastdds_profile({})}
    bad = tmp_path / 'bad.xml'
    bad.write_text(Path(env[FASTDDS_PROFILE_ENV]).read_text().replace(
        '<sec>1</sec>', '<sec>one</sec>'))
    probe = [sys.executable, '-c', 'import rclpy; rclpy.init(); rclpy.create_node("p")']
    for profile, errors in ((env[FASTDDS_PROFILE_ENV], False), (str(bad), True)):
        proc = subprocess.run(probe, env={**env, FASTDDS_PROFILE_ENV: profile},
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, proc.stderr
        assert ('XMLPARSER' in proc.stdout + proc.stderr) == errors, proc.stdout


PUBLISHER = r'''
import sys, time, rclpy, numpy as np
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from robo_teleop.ros.cdr import (
    JointStateEncoder,
)
from robo_teleop.ros.qos import SENSOR_QOS
rclpy.init(); node = rclpy.create_node('burst_publisher')
enc = JointStateEncoder([f'joint_{i}' for i in range(1, 7)])
pubs = [node.create_publisher(JointState, f'burst/t{k}', SENSOR_QOS) for k in range(4)]
ex = EventsExecutor(); ex.add_node(node)
while any(p.get_subscription_count() == 0 for p in pubs):
    ex.spin_once(timeout_sec=0.01)
settle = time.monotonic() + 1.0
while time.monotonic() < settle:
    ex.spin_once(timeout_sec=0.01)
count = [0]
def tick():
    b = enc.encode(node.get_clock().now().nanoseconds, np.zeros(6), np.zeros(6), None)
    for p in pubs:
        p.publish(b)
    count[0] += 1
node.create_timer(0.001, tick)
print('publishing', flush=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
print(count[0], flush=True)
'''
SUBSCRIBER = r'''
import sys, time, json, rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init(); node = rclpy.create_node('burst_subscriber'); got = [0] * 4
qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT)   # as deep as a stall
for k in range(4):
    node.create_subscription(JointState, f'burst/t{k}',
                             lambda raw, k=k: got.__setitem__(k, got[k] + 1), qos, raw=True)
ex = EventsExecutor(); ex.add_node(node)
print('ready', flush=True)
end = time.monotonic() + float(sys.argv[1])
try:
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
except (KeyboardInterrupt, ExternalShutdownException):   # the test's SIGINT: done
    pass   # (rclpy's own handler may have shut the context down first)
print(json.dumps(got), flush=True)
'''


def test_a_reader_stalled_200_ms_loses_nothing_of_four_1khz_topics():
    """The recorder's case (8 topics at 1 kHz into one port), measured, not assumed: 800
    messages wait in the port during each stall; the default port (512) dropped 3.6-5.2 %."""
    seconds, stalls, stall_s = 10.0, 7, 0.2
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(seconds + 20)], env=env,
                           stdout=subprocess.PIPE, text=True)
    pub = None
    try:
        assert sub.stdout.readline().strip() == 'ready'
        pub = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(seconds)], env=env,
                               stdout=subprocess.PIPE, text=True)
        assert pub.stdout.readline().strip() == 'publishing'
        time.sleep(1.0)
        for _ in range(stalls):          # SIGSTOP: its DDS listener threads stop too
            os.kill(sub.pid, signal.SIGSTOP)
            time.sleep(stall_s)
            os.kill(sub.pid, signal.SIGCONT)
            time.sleep(1.0 - stall_s)
        published = int(pub.communicate(timeout=60)[0].split()[-1])
        time.sleep(0.5)
        sub.send_signal(signal.SIGINT)
        got = json.loads(sub.communicate(timeout=60)[0].splitlines()[-1])
    finally:
        # Never leave one stopped or SIGKILLed: a process killed while it holds its
        # shared-memory port's lock leaves the port locked for whoever opens it next.
        for proc in (sub, pub):
            if proc is not None and proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
    assert published > 0.6 * seconds * 1000
    lost = [published - n for n in got]
    assert max(lost) <= 0.002 * published, (published, lost)


OVERLOADED = r'''
import time
from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.runner import run_node

class Overloaded(TeleopNode):
    def __init__(self):
        super().__init__('overloaded')
        self.create_timer(0.001, self._tick)    # 1 kHz of 1.5-ms callbacks: never idle
        self.ticks = 0

    def _tick(self):
        self.ticks += 1
        if self.ticks == 100:
            print('overloaded', flush=True)
        start = time.perf_counter()
        while time.perf_counter() - start < 0.0015:
            pass

raise SystemExit(run_node(Overloaded, 'overloaded'))
'''


def test_an_overloaded_node_still_stops_on_sigint():
    # Its executor always has ready work, so a spin slice never times out: before the
    # stop Future, this node ignored SIGINT (the CI runs' "ignored SIGINT for 15 s").
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    proc = subprocess.Popen([sys.executable, '-c', OVERLOADED], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip().endswith('overloaded')
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        start = time.monotonic()
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - start < 5.0
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGUSR1)   # where it is, in its output
            time.sleep(0.5)
            proc.kill()
            print(proc.communicate()[0])


LOOPED = r'''
import sys, threading, time
from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.runner import run_node

class Looped(TeleopNode):
    def __init__(self):
        super().__init__('looped')
        self.create_loop_timer(0.002, self._tick, steady=sys.argv[1] == 'steady')
        self.ticks, self.off_main = 0, 0
        self.create_timer(0.5, self._report)

    def _tick(self):
        self.ticks += 1
        self.off_main += threading.current_thread() is not threading.main_thread()

    def _report(self):
        print(self.ticks, self.off_main, time.monotonic(), flush=True)

raise SystemExit(run_node(Looped, 'looped'))
'''


def test_run_node_ticks_the_loop_on_its_main_thread_at_its_rate_and_still_serves_timers():
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    for clock in ('steady', 'node'):
        proc = subprocess.Popen([sys.executable, '-c', LOOPED, clock], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            # The 2 Hz report is an ordinary timer: it runs between the loop's ticks.
            reports = [proc.stdout.readline().split() for _ in range(7)]
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=10) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
        (n0, _, t0), (n1, off_main, t1) = reports[2], reports[-1]
        rate = (int(n1) - int(n0)) / (float(t1) - float(t0))
        # 500 Hz: one tick per period, not two (the rclpy timer is gone), none lost
        # beyond what a loaded machine's late ticks skip.
        assert 300.0 < rate < 510.0, (clock, rate, reports)
        assert int(off_main) == 0, (clock, reports)


def test_a_node_spun_by_any_executor_still_ticks_its_loop(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    from robo_teleop.ros.base_node import TeleopNode

    class Looped(TeleopNode):
        def __init__(self):
            super().__init__('looped_in_process', context=ros_context)
            self.ticks = 0
            self.create_loop_timer(0.005, self._tick)

        def _tick(self):
            self.ticks += 1

    node = Looped()
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert node.ticks > 50        # 200 Hz for 1 s
        tick = node.take_loop_tick()
        assert tick is not None and tick.period_s == 0.005 and node.take_loop_tick() is None
        before = node.ticks
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert node.ticks == before   # taken over: the rclpy timer is gone
    finally:
        executor.shutdown()
        node.destroy_node()


def _threads_scheduling(pid: int, *, main: bool = True) -> set[tuple[int, int]]:
    return {(os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
            for t in os.listdir(f'/proc/{pid}/task') if main or int(t) != pid}


def _set_remote_parameter(node, target: str, name: str, value: int | float):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    client = node.create_client(SetParameters, f'/{target}/set_parameters')
    value_msg = (ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
                 if isinstance(value, float) else
                 ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value))
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(parameters=[Parameter(
            name=name, value=value_msg)]))
        assert wait_until(future.done, 10.0)
        return future.result().results[0]
    finally:
        node.destroy_client(client)


def _scheduling_rig(ros_context, spin, node_process, *prefix: str, budget: float = 0.0):
    """kinematics in a process of its own, realtime_priority 20 (and ``budget``), and its
    status."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from robo_teleop.ros.qos import RELIABLE_QOS
    args = ('--ros-args', '--params-file', 'config/nodes/kinematics.yaml',
            '-p', 'realtime_priority:=20', '-p', f'realtime_budget:={budget!r}')
    proc = (node_process(prefix[0], *prefix[1:], str(VENV_BIN / 'kinematics'), *args)
            if prefix else node_process('kinematics', *args))
    user = Node('scheduling_user', context=ros_context)
    status = Collector(user, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(user)
    assert wait_until(lambda: 'scheduling' in status_of(status, 'kinematics'), 30.0), \
        proc.output
    return proc, user, status


def test_run_node_gives_every_thread_of_the_process_the_realtime_priority_and_a_set_changes_it(
        ros_context, spin, node_process):
    if not fifo_allowed():
        pytest.skip('this machine grants no SCHED_FIFO (the refused case is tested below)')
    proc, user, status = _scheduling_rig(ros_context, spin, node_process)
    assert status_of(status, 'kinematics')['scheduling'] == 'fifo 20'
    assert _threads_scheduling(proc.proc.pid) == {(os.SCHED_FIFO, 20)}   # DDS's threads too
    assert not _set_remote_parameter(user, 'kinematics', 'realtime_priority', 99).successful
    assert _threads_scheduling(proc.proc.pid) == {(os.SCHED_FIFO, 20)}
    assert _set_remote_parameter(user, 'kinematics', 'realtime_priority', 0).successful
    assert _threads_scheduling(proc.proc.pid) == {(os.SCHED_OTHER, 0)}
    assert wait_until(lambda: status_of(status, 'kinematics')['scheduling'] == 'other', 5.0)


def _main_thread_scheduling(pid: int) -> tuple[int, float | None]:
    return thread_policy(pid), deadline_budget(pid)


def test_a_budget_puts_the_main_thread_under_sched_deadline_and_a_set_changes_it(
        ros_context, spin, node_process):
    if not fifo_allowed():
        pytest.skip('this machine grants no real-time scheduling')
    proc, user, status = _scheduling_rig(ros_context, spin, node_process, budget=0.3)
    scheduling = status_of(status, 'kinematics')['scheduling']
    if 'no room' in scheduling:
        pytest.skip(f'the machine\'s deadline bandwidth is taken: {scheduling}')
    assert scheduling == 'deadline 300/1000 us'
    pid = proc.proc.pid
    assert _main_thread_scheduling(pid) == (SCHED_DEADLINE, pytest.approx(0.3))
    # DDS's threads, and those started since: a deadline thread's new threads start under
    # the normal scheduler, and the node's watch gives them the priority once a window.
    assert wait_until(lambda: _threads_scheduling(pid, main=False) == {(os.SCHED_FIFO, 20)},
                      REALTIME_GRACE_S + 5.0), _threads_scheduling(pid, main=False)
    for bad in (0.01, 0.95):                                    # refused, nothing changes
        result = _set_remote_parameter(user, 'kinematics', 'realtime_budget', bad)
        assert not result.successful and 'realtime_budget' in result.reason
        assert _main_thread_scheduling(pid) == (SCHED_DEADLINE, pytest.approx(0.3))
    assert _set_remote_parameter(user, 'kinematics', 'realtime_budget', 0.4).successful
    assert _main_thread_scheduling(pid) == (SCHED_DEADLINE, pytest.approx(0.4))
    assert _set_remote_parameter(user, 'kinematics', 'realtime_budget', 0.0).successful
    assert _main_thread_scheduling(pid) == (os.SCHED_FIFO, None)
    assert wait_until(lambda: status_of(status, 'kinematics')['scheduling'] == 'fifo 20', 5.0)
    assert _set_remote_parameter(user, 'kinematics', 'realtime_priority', 0).successful
    assert _threads_scheduling(pid) == {(os.SCHED_OTHER, 0)}


def test_a_budget_the_machine_has_no_room_for_leaves_the_node_under_sched_fifo_till_there_is(
        ros_context, spin, node_process):
    if not fifo_allowed():
        pytest.skip('this machine grants no real-time scheduling')
    with deadline_bandwidth_held():
        proc, user, status = _scheduling_rig(ros_context, spin, node_process, budget=0.5)
        assert 'realtime_budget 0.5 refused' in proc.output and 'no room' in proc.output
        assert status_of(status, 'kinematics')['scheduling'].startswith(
            'fifo 20 (realtime_budget 0.5 refused')
        assert _threads_scheduling(proc.proc.pid) == {(os.SCHED_FIFO, 20)}
        assert proc.alive()
    # The bandwidth free again: the node asks once a window (after its watch's grace).
    assert wait_until(lambda: status_of(status, 'kinematics')['scheduling']
                      == 'deadline 500/1000 us', REALTIME_GRACE_S + 5.0), \
        status_of(status, 'kinematics')
    assert _main_thread_scheduling(proc.proc.pid) == (SCHED_DEADLINE, pytest.approx(0.5))
    assert 'realtime_budget 0.5 granted now' in proc.output


def test_a_refused_priority_is_a_warning_at_start_and_a_refused_set_later(
        ros_context, spin, node_process):
    prefix: tuple[str, ...] = ()
    if fifo_allowed():
        if shutil.which(UNPRIVILEGED[0]) is None:
            pytest.skip('SCHED_FIFO is granted here and setpriv is missing to refuse it')
        prefix = UNPRIVILEGED
    proc, user, status = _scheduling_rig(ros_context, spin, node_process, *prefix)
    assert 'realtime_priority 20 refused' in proc.output     # and the node runs on
    assert status_of(status, 'kinematics')['scheduling'].startswith(
        'other (realtime_priority 20 refused')
    result = _set_remote_parameter(user, 'kinematics', 'realtime_priority', 30)
    assert not result.successful and 'refused by the OS' in result.reason
    assert _threads_scheduling(proc.proc.pid) == {(os.SCHED_OTHER, 0)}
    assert proc.alive()


HOG = r'''
import time
from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.runner import run_node

class Hog(TeleopNode):
    """A 1 kHz loop whose ticks take 0.9 ms: 90 % of a core."""
    def __init__(self):
        super().__init__('hog')
        self.create_loop_timer(0.001, self._tick)

    def _tick(self):
        start = time.perf_counter()
        while time.perf_counter() - start < 0.0009:
            pass

raise SystemExit(run_node(Hog, 'hog'))
'''


def test_a_realtime_process_that_takes_over_its_share_of_a_core_gives_the_priority_back():
    if not fifo_allowed():
        pytest.skip('this machine grants no SCHED_FIFO')
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    proc = subprocess.Popen([sys.executable, '-c', HOG, '--ros-args', '-p',
                             'realtime_priority:=20'], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_until(lambda: _threads_scheduling(proc.pid) == {(os.SCHED_FIFO, 20)},
                          20.0)
        start = time.monotonic()
        limit = REALTIME_GRACE_S + REALTIME_WINDOWS * REALTIME_WINDOW_S
        assert wait_until(lambda: _threads_scheduling(proc.pid) == {(os.SCHED_OTHER, 0)},
                          limit + 20.0)
        # after the grace and the windows (the status timer checks it at 10 Hz)
        assert limit - 1.0 < time.monotonic() - start < limit + 15.0
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=15)[0]
        assert proc.returncode == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
    assert 'realtime_priority 20 given back' in out and 'of a core' in out, out
