"""ros.fastdds_shm: a half-made shared-memory port no longer hangs the next participant."""
from __future__ import annotations

import os
import signal
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.node import Node
from ros_harness import Collector, Spinner, has_status_from, wait_until

from robo_teleop.ros.fastdds_shm import SHM_DIR, clear_orphaned_shm_ports, orphaned_shm_ports
from robo_teleop.ros.qos import RELIABLE_QOS

PORT_SIZE = 206000    # what config/fastdds_profile.xml's port makes


def _port(folder, n, header, *, age_s=60.0, size=PORT_SIZE):
    path = folder / f'fastrtps_port{n}'
    path.write_bytes(header + bytes(size - len(header)) if size else b'')
    stamp = time.time() - age_s
    os.utime(path, (stamp, stamp))
    return path


def test_only_unsized_or_unmarked_ports_older_than_the_age_are_orphans(tmp_path):
    word = lambda v: v.to_bytes(4, 'little')   # noqa: E731
    _port(tmp_path, 7411, b'', size=0)                 # killed before sizing it
    _port(tmp_path, 7413, word(0))                     # sized, never marked
    _port(tmp_path, 7415, word(1))                     # marking began, never ended
    _port(tmp_path, 7417, word(2))                     # initialised: a live or recoverable port
    _port(tmp_path, 7419, word(3))                     # corrupted: boost refuses it, no wait
    _port(tmp_path, 7421, word(0), age_s=0.0)          # being made right now
    (tmp_path / 'fastrtps_port7413_el').write_bytes(b'')
    (tmp_path / 'fastrtps_0123456789abcdef').write_bytes(bytes(64))
    names = [p.name for p in orphaned_shm_ports(tmp_path)]
    assert names == ['fastrtps_port7411', 'fastrtps_port7413', 'fastrtps_port7415']
    assert clear_orphaned_shm_ports(tmp_path) == names
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'fastrtps_0123456789abcdef', 'fastrtps_port7413_el', 'fastrtps_port7417',
        'fastrtps_port7419', 'fastrtps_port7421']
    assert orphaned_shm_ports(tmp_path / 'none') == []


def test_a_node_starts_although_a_killed_process_left_its_port_half_made(node_process):
    # A domain of this test's own (sessions claim 1-100): participant 0's user port there.
    domain = int(os.environ['ROS_DOMAIN_ID']) + 110
    n = 7411 + 250 * domain
    (SHM_DIR / f'fastrtps_port{n}').unlink(missing_ok=True)   # an earlier run's
    port = _port(SHM_DIR, n, bytes(4))
    proc = node_process('kinematics', env={'ROS_DOMAIN_ID': str(domain)})
    # Without the clean-up it waits in rclpy's node constructor forever (seen: 11 min).
    assert wait_until(lambda: f'removed /dev/shm/{port.name}' in proc.output, 30.0), proc.output
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    spinner = Spinner(context)
    try:
        probe = Node('probe', context=context)
        status = Collector(probe, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
        spinner.add(probe)
        spinner.start()
        assert wait_until(lambda: has_status_from(status, 'kinematics'), 20.0), proc.output
    finally:
        spinner.stop()
        context.try_shutdown()
    proc.stop_cleanly(signal.SIGINT)
