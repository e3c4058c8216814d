"""The recorder's durability (issue 25 item 7): a full disk ends it non-zero with a
complete bag and honest counts; a SIGKILL at any moment loses at most ``chunk_max_s``."""
from __future__ import annotations

import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from ros_harness import Collector, init_context, status_of, wait_until
from std_msgs.msg import Header, String

from robo_teleop.bag import has_footer, read_bag, recover_bag
from robo_teleop.ros.qos import RELIABLE_QOS

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'scripts' / 'launch_teleop.py'
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
CHUNK_MAX_S = 0.25         # the recorder's default
SLACK_S = 0.25             # a drain period, the fsync, a shared machine's stalls
RUNS = 12                  # SIGKILLs, each at a random moment 0.3-1.5 s into a bag


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs mounted at tmp_path/disk (unmounted after), or a skip saying why."""
    mount = tmp_path / 'disk'
    mount.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=4m', 'tmpfs', str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs: {done.stderr.strip() or done.returncode}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], capture_output=True)


def test_a_full_disk_ends_the_recorder_non_zero_and_the_launch_recovers_the_bag(
        ros_context, small_disk):
    node = Node('filler', context=ros_context)
    pub = node.create_publisher(String, '/durability/fill', QOS)
    out_dir = small_disk / 'o'
    proc = subprocess.Popen(
        [sys.executable, str(LAUNCH), '--nodes', 'recorder', '--out', str(out_dir),
         '--no-status', '--duration', '60'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_until(lambda: pub.get_subscription_count() >= 1, 30.0)
        payload = 'x' * 20_000
        sent = 0
        # 20 kB at ~1 kHz fills 4 MB in well under a second of recording
        while proc.poll() is None and sent < 5000:
            msg = String()
            msg.data = f'{sent:06d}' + payload
            pub.publish(msg)
            sent += 1
            time.sleep(0.001)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
        node.destroy_node()
    assert proc.returncode == 1, out[-3000:]
    assert 'launch: recorder died unexpectedly with exit code 3' in out, out[-3000:]
    assert re.search(r'launch: the recorder failed: .*No space left on device', out), \
        out[-3000:]
    bag = out_dir / 'bag'
    assert f'launch: the recorder failed: its bag {bag} recovered' in out, out[-3000:]
    # what the recorder said it wrote is what the bag holds, and nothing else
    said = re.search(r'recorder failed: .*?: (\d+) of (\d+) messages written', out)
    assert said, out[-3000:]
    written = int(said.group(1))
    assert all(has_footer(f) for f in bag.glob('*.mcap'))
    messages = list(read_bag(bag))
    assert len(messages) == written > 0, (len(messages), written)
    data = [m.msg.data for m in messages if m.topic == '/durability/fill']
    assert data
    assert recover_bag(bag) == written
    first = int(data[0][:6])
    assert [int(d[:6]) for d in data] == list(range(first, first + len(data)))


def test_sigkill_at_random_moments_loses_at_most_chunk_max_s(ros_context, spin, tmp_path):
    node = Node('sequencer', context=ros_context)
    status = Collector(node, DiagnosticArray, '/teleop/status', RELIABLE_QOS)
    spin(node)
    # A topic (and publisher) per run: a SIGKILLed reader stays matched until its DDS
    # lease runs out, so a new topic is how the next recorder is seen to subscribe.
    current: dict = {'pub': None, 'sent': []}   # sent[i]: when sequence number i went out
    stop = threading.Event()

    def publish():
        msg = Header()
        period, next_t = 0.001, time.monotonic()
        while not stop.is_set():
            pub, sent = current['pub'], current['sent']
            if pub is not None:
                msg.stamp.sec, msg.stamp.nanosec = divmod(len(sent), 10**9)
                raw = serialize_message(msg)
                sent.append(time.monotonic())
                pub.publish(raw)
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    rng = random.Random(25)
    failures: list[str] = []
    kept: list[int] = []
    try:
        for run in range(RUNS):
            bag = tmp_path / f'bag{run}'
            topic = f'/durability/seq{run}'
            # A fresh participant per run too: a long-lived one kept sending to the shared
            # memory port of a SIGKILLed recorder that the next one reused (seen: 3 runs
            # of 20 received nothing).
            context = init_context()
            pub_node = Node('sequencer', context=context)
            pub = pub_node.create_publisher(Header, topic, QOS)
            sent: list[float] = []
            current.update(pub=pub, sent=sent)
            rec = subprocess.Popen(
                [str(Path(sys.executable).parent / 'recorder'), '--ros-args',
                 '-p', f'output:={bag}', '-p', f'topics:=[{topic}]'],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                # Running (its executor spins, so its status goes out) and subscribed. The
                # subscription is made before the spin starts: its queue keeps what comes
                # meanwhile, so the bag may start earlier than this.
                def running(bag=bag, pub=pub) -> bool:
                    return (status_of(status, 'recorder').get('bag') == str(bag)
                            and pub.get_subscription_count() >= 1)
                assert wait_until(running, 30.0)
                matched_at = time.monotonic()
                time.sleep(rng.uniform(0.3, 1.5))
            finally:
                rec.kill()
                killed_at = time.monotonic()
                rec.wait()
            current.update(pub=None, sent=[])
            time.sleep(0.01)
            pub_node.destroy_node()
            context.try_shutdown()
            recover_bag(bag)
            seqs = [m.msg.stamp.sec * 10**9 + m.msg.stamp.nanosec for m in read_bag(bag)]
            # Every message sent once the recorder was subscribed (+ a margin) and older
            # than chunk_max_s (+ slack) at the kill must be in the bag.
            due = [i for i, t in enumerate(list(sent))
                   if matched_at + 0.05 < t < killed_at - CHUNK_MAX_S - SLACK_S]
            if seqs and seqs != list(range(seqs[0], seqs[-1] + 1)):
                failures.append(f'run {run}: sequence gaps in {seqs[0]}..{seqs[-1]}')
            if due and not (seqs and seqs[0] <= due[0] and seqs[-1] >= due[-1]):
                failures.append(f'run {run}: killed {killed_at - matched_at:.2f} s after '
                                f'subscribing; the bag holds {seqs[:1]}..{seqs[-1:]}, not all '
                                f'of {due[0]}..{due[-1]} (older than '
                                f'{CHUNK_MAX_S + SLACK_S:g} s at the kill)')
            kept.append(len(seqs))
    finally:
        stop.set()
        thread.join(timeout=2.0)
        node.destroy_node()
    assert not failures, failures
    assert sum(k > 0 for k in kept) >= RUNS - 4, kept     # most runs recorded something
