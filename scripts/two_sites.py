#!/usr/bin/env python3
"""Run the two sites on two network namespaces joined by a veth pair, with packet loss.

    sudo .venv/bin/python scripts/two_sites.py --loss 0.05 --duration 20
    sudo .venv/bin/python scripts/two_sites.py --loss 0.05 --out runs/two_sites

The master site (master_device and its scripted operator) runs in one namespace, the
slave site (recorder, slave_sim, kinematics, trajectory_generator, bilateral_controller,
under scripts/launch_teleop.py) in the other. DDS goes over UDP only
(config/fastdds_udp_two_sites.xml) and discovers across the veth alone (SUBNET plus the
other site as a static peer). nftables drops ``--loss`` of the packets each way as they
arrive (tc netem on the sender where nft is missing). Needs root; without it, or without
either loss tool, it says why and exits 2. Ctrl-C stops the master, then the slave site
(its recorder last), and the namespaces are deleted whatever happened. The bag and the
slave launch's report are in ``--out`` (bag/, report/), with two_sites.json: the loss
each way and the figures of the bag (docs/link.md, "Two hosts").
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'scripts'))
import launch_teleop  # noqa: E402  (its plan: the master's command, the machine's choices)

from robo_teleop.report import SETTLE_S  # noqa: E402  (start-up is not the session's)

PROFILE = ROOT / 'config' / 'fastdds_udp_two_sites.xml'
SLAVE_NODES = ('recorder', 'slave_sim', 'kinematics', 'trajectory_generator',
               'bilateral_controller')
# Who reads /master/pose on the slave site: the master's operator waits for both, across
# the veth, so that the whole session reaches the controller and the bag.
POSE_READERS = 2
# The slave site starts PyBullet and the recorder's schemas first; on a loaded 2-core
# machine that takes longer than master_device's default 30 s wait.
READERS_TIMEOUT_S = 90.0
OPERATOR_STARTS = 'subscribers on master/pose: the operator starts'
MASTER_ADDRESS, SLAVE_ADDRESS, PREFIX_LEN = '10.77.0.1', '10.77.0.2', 24
VETH = {'master': 'veth-master', 'slave': 'veth-slave'}
NFT_TABLE = 'robo_teleop_loss'
STOP_TIMEOUT_S = 15.0
# The slave launch writes the report after its nodes stopped: plots of the whole bag.
SLAVE_STOP_TIMEOUT_S = 120.0
LOSS_TOOLS = ('nft', 'netem')
RESULT_FILE = 'two_sites.json'
# slave_sim's contact force over this: the tool touches the wall
CONTACT_N = 1.0


class Unavailable(Exception):
    """This machine cannot run the two sites: the reason, one sentence."""


def _run(cmd: list[str], *, check: bool = True, input: str | None = None
         ) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, capture_output=True, text=True, input=input, timeout=30)
    if check and done.returncode != 0:
        raise Unavailable(f'{" ".join(cmd[:4])} ... failed: '
                          f'{(done.stderr or done.stdout).strip() or f"exit {done.returncode}"}')
    return done


# -- the network ---------------------------------------------------------------------------

def nft_rules(interface: str, loss: float) -> str:
    """The nftables table that drops ``loss`` of what arrives on ``interface``, counting
    what arrived and what it dropped (named counters: read back by :func:`loss_seen`).

    >>> 'numgen random mod 1000000 < 50000' in nft_rules('veth-slave', 0.05)
    True
    """
    threshold = round(loss * 1_000_000)
    return f"""table inet {NFT_TABLE} {{
    counter arrived {{ }}
    counter dropped {{ }}
    chain input {{
        type filter hook input priority filter; policy accept;
        iifname "{interface}" counter name arrived
        iifname "{interface}" numgen random mod 1000000 < {threshold} counter name dropped drop
    }}
}}
"""


class Network:
    """Two namespaces joined by a veth pair, loopback up in each, ``loss`` each way.

    The names carry the pid, so that runs side by side do not meet; the addresses are
    the namespaces' own and may repeat. Deleting a namespace deletes its end of the veth,
    and so the pair: :meth:`close` leaves nothing behind, and is safe to call twice.
    """

    def __init__(self, loss: float, tool: str = 'auto', tag: str | None = None) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f'loss must be 0 to under 1, got {loss}')
        if tool not in ('auto', *LOSS_TOOLS):
            raise ValueError(f'loss tool must be auto, {" or ".join(LOSS_TOOLS)}, got {tool!r}')
        tag = tag or str(os.getpid())
        self.ns = {'master': f'robo_teleop_{tag}_master', 'slave': f'robo_teleop_{tag}_slave'}
        self.address = {'master': MASTER_ADDRESS, 'slave': SLAVE_ADDRESS}
        self.loss, self.wanted_tool = loss, tool
        self.tool: str | None = None
        self._made: list[str] = []

    def __enter__(self) -> Network:
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        for site in ('master', 'slave'):
            _run(['ip', 'netns', 'add', self.ns[site]])
            self._made.append(self.ns[site])
        _run(['ip', 'link', 'add', VETH['master'], 'netns', self.ns['master'], 'type', 'veth',
              'peer', 'name', VETH['slave'], 'netns', self.ns['slave']])
        for site in ('master', 'slave'):
            ns = ['ip', '-n', self.ns[site]]
            _run([*ns, 'addr', 'add', f'{self.address[site]}/{PREFIX_LEN}', 'dev', VETH[site]])
            _run([*ns, 'link', 'set', VETH[site], 'up'])
            _run([*ns, 'link', 'set', 'lo', 'up'])
            # DDS discovery's multicast out of the veth, the namespace's only way out
            _run([*ns, 'route', 'add', '224.0.0.0/4', 'dev', VETH[site]])
        self.tool = self._add_loss()

    def _add_loss(self) -> str:
        tried = []
        for tool in (LOSS_TOOLS if self.wanted_tool == 'auto' else (self.wanted_tool,)):
            try:
                for site in ('master', 'slave'):
                    self._add_loss_with(tool, site)
                return tool
            except Unavailable as exc:
                tried.append(f'{tool}: {exc}')
                self._remove_loss(tool)
        raise Unavailable('no way to drop packets: ' + '; '.join(tried))

    def _add_loss_with(self, tool: str, site: str) -> None:
        if tool == 'nft':
            if shutil.which('nft') is None:
                raise Unavailable('nft is not installed (apt-get install nftables)')
            _run(['ip', 'netns', 'exec', self.ns[site], 'nft', '-f', '-'],
                 input=nft_rules(VETH[site], self.loss))
        else:
            if shutil.which('tc') is None:
                raise Unavailable('tc is not installed (iproute2)')
            _run(['tc', '-n', self.ns[site], 'qdisc', 'add', 'dev', VETH[site], 'root',
                  'netem', 'loss', f'{100.0 * self.loss:.4f}%'])

    def _remove_loss(self, tool: str) -> None:
        for site in ('master', 'slave'):
            if self.ns[site] not in self._made:
                continue
            if tool == 'nft' and shutil.which('nft'):
                _run(['ip', 'netns', 'exec', self.ns[site], 'nft', 'delete', 'table', 'inet',
                      NFT_TABLE], check=False)
            elif tool == 'netem' and shutil.which('tc'):
                _run(['tc', '-n', self.ns[site], 'qdisc', 'del', 'dev', VETH[site], 'root'],
                     check=False)

    def loss_seen(self) -> dict[str, dict[str, float]]:
        """Per direction (``forward``: master -> slave), the packets that went and those
        dropped, as the loss tool counted them."""
        seen = {}
        for direction, site in (('forward', 'slave'), ('backward', 'master')):
            if self.tool == 'nft':
                counts = self._nft_counts(site)
            else:    # netem drops on the sender's side
                counts = self._netem_counts('master' if site == 'slave' else 'slave')
            sent, dropped = counts
            seen[direction] = {'packets': sent, 'dropped': dropped,
                               'loss': dropped / sent if sent else 0.0}
        return seen

    def _nft_counts(self, site: str) -> tuple[int, int]:
        done = _run(['ip', 'netns', 'exec', self.ns[site], 'nft', '-j', 'list', 'counters',
                     'table', 'inet', NFT_TABLE])
        counters = {item['counter']['name']: item['counter']['packets']
                    for item in json.loads(done.stdout)['nftables'] if 'counter' in item}
        return counters['arrived'], counters['dropped']

    def _netem_counts(self, site: str) -> tuple[int, int]:
        done = _run(['tc', '-n', self.ns[site], '-s', 'qdisc', 'show', 'dev', VETH[site]])
        found = re.search(r'Sent \d+ bytes (\d+) pkt \(dropped (\d+)', done.stdout)
        if found is None:
            raise Unavailable(f'tc printed no netem counts: {done.stdout.strip()}')
        sent, dropped = int(found[1]), int(found[2])
        return sent + dropped, dropped

    def exec_prefix(self, site: str) -> list[str]:
        return ['ip', 'netns', 'exec', self.ns[site]]

    def close(self) -> None:
        for ns in reversed(self._made):
            _stop_leftovers(ns)
            _run(['ip', 'netns', 'delete', ns], check=False)
        self._made.clear()


def _stop_leftovers(ns: str) -> None:
    """Kill what still runs in ``ns`` (only this run's: the namespace is this run's own):
    a namespace outlives its deletion while a process holds it."""
    done = _run(['ip', 'netns', 'pids', ns], check=False)
    for pid in (int(p) for p in done.stdout.split()):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def netns_unavailable_reason(probe: bool = True) -> str | None:
    """Why the two sites cannot run here, in a sentence, or None when they can.

    Without ``probe`` only what is cheap to see (Linux, root, the tools); with it, a
    throw-away pair of namespaces is made and a loss rule tried, which finds a kernel
    without veth, nftables or netem too.
    """
    if not sys.platform.startswith('linux'):
        return f'network namespaces are Linux only, this is {sys.platform}'
    if os.geteuid() != 0:
        return ('making network namespaces needs root (CAP_NET_ADMIN): run as root, '
                'e.g. sudo .venv/bin/python scripts/two_sites.py')
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is not installed'
    if shutil.which('nft') is None and shutil.which('tc') is None:
        return ('neither nft (nftables) nor tc (iproute2) is installed: nothing can drop '
                'the packets (apt-get install nftables)')
    if not probe:
        return None
    try:
        with Network(0.05, tag=f'probe{os.getpid()}'):
            pass
    except Unavailable as exc:
        return str(exc)
    return None


# -- the sites -----------------------------------------------------------------------------

def site_env(network: Network, site: str, domain_id: int) -> dict[str, str]:
    """The environment of a site's processes: UDP only, discovery across the veth."""
    other = 'slave' if site == 'master' else 'master'
    env = dict(os.environ)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
        'ROS_STATIC_PEERS': network.address[other],
        'FASTRTPS_DEFAULT_PROFILES_FILE': str(PROFILE),
        'FASTDDS_DEFAULT_PROFILES_FILE': str(PROFILE),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
    })
    return env


def machine_options(realtime: str, exchange_rate_hz: float | None, aux_divisor: int | None
                    ) -> list[str]:
    """The launch options both sites get, chosen once for the machine they share: each
    site's own plan would measure the machine on its own and might choose another
    exchange rate than the other (a master at 1 kHz, a controller at 500 Hz)."""
    plan = launch_teleop.plan_for_machine(
        realtime, list(launch_teleop.NODES), os.cpu_count() or 1, aux_divisor=aux_divisor,
        exchange_rate_hz=exchange_rate_hz, fk_us=launch_teleop.machine_fk_us)
    options = ['--realtime', 'on' if plan.realtime else 'off']
    if plan.aux_divisor is not None:
        options += ['--aux-divisor', str(plan.aux_divisor)]
    small = (os.cpu_count() or 1) < launch_teleop.SMALL_MACHINE_CORES
    if plan.exchange_rate_hz is not None or small:
        options += ['--exchange-rate-hz', f'{plan.exchange_rate_hz or 1000.0:g}']
    for note in plan.notes:
        print(f'two_sites: {os.cpu_count()} cores: {note}', flush=True)
    return options


def master_command(options: list[str], session: str | None) -> list[str]:
    """master_device as the launch would start it, waiting for its readers across the veth.

    The launch itself cannot run the master site alone: with ``--nodes master_device`` it
    counts the pose's readers among the nodes it starts, none, and sets
    ``wait_for_subscribers`` 0, so the operator would start before the far site listens.
    """
    args = launch_teleop.parse_args(['--nodes', 'master_device', *options,
                                     *(['--session', session] if session else [])])
    [(_, cmd)] = launch_teleop.plan(args)
    # the last -p of a name wins: over the launch's 0
    return [*cmd, '-p', f'wait_for_subscribers:={POSE_READERS}',
            '-p', f'wait_timeout_s:={READERS_TIMEOUT_S}']


class Site:
    """A site's process, its output printed with the site's name and kept."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, cwd=ROOT, text=True,
                                     bufsize=1, start_new_session=True)
        self._pump = threading.Thread(target=self._read, daemon=True)
        self._pump.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            sys.stdout.write(f'[{self.name} site] {line}')
            sys.stdout.flush()

    def said(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def stop(self, timeout: float) -> int:
        """SIGINT, then SIGKILL after ``timeout``; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                print(f'two_sites: the {self.name} site did not stop in {timeout:g} s: '
                      'killing it', flush=True)
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._pump.join(timeout=2.0)
        return self.proc.returncode


def run_sites(network: Network, out: Path, *, duration: float | None, session: str | None,
              domain_id: int, options: list[str], status: bool,
              stop: threading.Event) -> dict:
    """Start the slave site, then the master; stop the master ``duration`` after its
    operator started, then the slave site. The exit codes and timings."""
    slave_cmd = [sys.executable, str(ROOT / 'scripts' / 'launch_teleop.py'),
                 '--nodes', ','.join(SLAVE_NODES), '--out', str(out), *options,
                 *([] if status else ['--no-status'])]
    master_cmd = master_command(options, session)
    if duration is None:
        duration = launch_teleop.default_duration(
            launch_teleop.parse_args(['--nodes', 'master_device',
                                      *(['--session', session] if session else [])]))
    slave = Site('slave', [*network.exec_prefix('slave'), *slave_cmd],
                 site_env(network, 'slave', domain_id))
    master = Site('master', [*network.exec_prefix('master'), *master_cmd],
                  site_env(network, 'master', domain_id))
    started = time.monotonic()
    operator_at = None
    died = None
    while not stop.is_set():
        now = time.monotonic()
        if operator_at is None and master.said(OPERATOR_STARTS):
            operator_at = now
            print(f'two_sites: the operator started {now - started:.1f} s after the sites; '
                  f'stopping {duration:g} s from now', flush=True)
        if operator_at is not None and now - operator_at >= duration:
            break
        if operator_at is None and now - started > READERS_TIMEOUT_S + 30.0:
            died = 'the master\'s operator never started'
            break
        if (gone := next((s for s in (master, slave) if s.proc.poll() is not None), None)):
            died = f'the {gone.name} site exited early with code {gone.proc.returncode}'
            break
        stop.wait(0.1)
    master_code = master.stop(STOP_TIMEOUT_S)
    slave_code = slave.stop(SLAVE_STOP_TIMEOUT_S)
    if died:
        print(f'two_sites: {died}', flush=True)
    return {'master_code': master_code, 'slave_code': slave_code, 'failed': died,
            'stopped_early': stop.is_set(), 'operator_started': operator_at is not None,
            'operator_after_s': None if operator_at is None else operator_at - started,
            'duration_s': duration, 'options': options,
            'master_said_operator_starts': master.said(OPERATOR_STARTS)}


# -- what the bag says ---------------------------------------------------------------------

def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _statuses(rows: list[tuple[int, object]], node: str) -> list[tuple[int, dict[str, str]]]:
    return [(t, {kv.key: kv.value for kv in st.values}) for t, msg in rows
            for st in msg.status if st.name.lstrip('/') == node]


def _floats(rows: list[tuple[int, dict[str, str]]], key: str) -> np.ndarray:
    """(time ns, value) of ``key`` where present, as an (n, 2) array."""
    return np.array([(t, float(v[key])) for t, v in rows if key in v]).reshape(-1, 2)


def bag_figures(bag: Path) -> dict:
    """What the slave site's bag says about the exchange across the veth.

    The poses' receive time minus their stamp is the delay across: both namespaces read
    one kernel's clock. Rates are over each stream's own span in the bag. The session is
    master_device's operator clock (``session_time_s`` in its status, which crossed the
    veth too); the wall contact is where slave_sim's status says the tool touches.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from robo_teleop.bag import bag_files, has_footer
    files = bag_files(bag)
    times: dict[str, list[int]] = {}
    pose_delay, pose, tool, status = [], [], [], []
    decoded = {'/master/pose', '/slave/ee_pose', '/teleop/status'}
    decoders = DecoderFactory()
    for file in files:
        with open(file, 'rb') as f:
            reader = make_reader(f, decoder_factories=[decoders])
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                topic, log_ns = channel.topic, message.log_time
                times.setdefault(topic, []).append(log_ns)
                if topic not in decoded:
                    continue
                msg = decoders.decoder_for(channel.message_encoding, schema)(message.data)
                if topic == '/master/pose':
                    pose_delay.append((log_ns - _stamp_ns(msg)) * 1e-6)
                    p = msg.pose.position
                    pose.append((log_ns, p.x, p.y, p.z))
                elif topic == '/slave/ee_pose':
                    p = msg.pose.position
                    tool.append((log_ns, p.x, p.y, p.z))
                else:
                    status.append((log_ns, msg))
    figures: dict = {'footers': all(has_footer(f) for f in files),
                     'metadata': (Path(bag) / 'metadata.yaml').is_file(),
                     'counts': {t: len(v) for t, v in times.items()},
                     'rates_hz': {t: (len(v) - 1) / ((v[-1] - v[0]) * 1e-9)
                                  for t, v in times.items() if len(v) > 1 and v[-1] > v[0]},
                     'max_gap_ms': {t: float(np.max(np.diff(times[t]))) * 1e-6
                                    for t in ('/master/pose', '/slave/joint_states',
                                              '/slave/joint_command')
                                    if len(times.get(t, ())) > 1}}
    if pose_delay:
        p50, p99 = np.percentile(pose_delay, (50, 99))
        figures['pose_delay_ms'] = {'p50': float(p50), 'p99': float(p99),
                                    'max': float(max(pose_delay))}
    recorder = _statuses(status, 'recorder')
    if recorder:
        last = recorder[-1][1]
        figures['recorder'] = {k: int(v) for k, v in last.items()
                               if k in ('received', 'written', 'dropped', 'missed')
                               or k.startswith('missed.') or k.startswith('received.')}
    master = _statuses(status, 'master_device')
    session = _floats(master, 'session_time_s')
    session = session[session[:, 1] > 0]
    if not len(session):
        return figures
    # the operator's clock on the bag's: its status comes late by the delay across, a
    # median over the run takes out the spread
    t0 = float(np.median(session[:, 0] - 1e9 * session[:, 1]))
    t1 = float(session[-1, 0])
    figures['session_s'] = (t1 - t0) * 1e-9
    figures['master_rate_hz'] = float(_floats(master, 'rate_hz')[-1, 1])

    def during(rows, lo=t0, hi=t1):
        rows = np.asarray(rows, dtype=float).reshape(len(rows), -1)
        return rows[(rows[:, 0] >= lo) & (rows[:, 0] <= hi)] if len(rows) else rows
    controller = _statuses(status, 'bilateral_controller')
    holds = [v['hold_reason'] for t, v in controller
             if t0 + 1e9 * SETTLE_S <= t <= t1 and 'hold_reason' in v]
    figures['controller_holds'] = sorted(set(holds))
    figures['controller_statuses'] = len(holds)
    rendered = during(_floats(master, 'force_rendered_n'))
    commanded = during(_floats(controller, 'force_n'))
    contact = during(_floats(_statuses(status, 'slave_sim'), 'contact_force_n'))
    if len(contact):
        touching = contact[contact[:, 1] > CONTACT_N]
        figures['contact_force_max_n'] = float(contact[:, 1].max())
        figures['contact_s'] = len(touching) / max(len(contact), 1) * figures['session_s']
        if len(touching) and len(rendered) and len(commanded):
            lo, hi = touching[0, 0], touching[-1, 0]
            figures['wall_force_n'] = {
                'master_rendered': float(np.median(during(rendered, lo, hi)[:, 1])),
                'controller': float(np.median(during(commanded, lo, hi)[:, 1])),
                'master_rendered_elsewhere_max': float(max(
                    (f for t, f in rendered if t < lo or t > hi), default=0.0))}
    for name, rows in (('pose_range_m', during(pose)), ('tool_range_m', during(tool))):
        if len(rows):
            figures[name] = (rows[:, 1:].max(axis=0) - rows[:, 1:].min(axis=0)).tolist()
    if len(tool):
        figures['tool_x_max_m'] = float(during(tool)[:, 1].max())
    return figures


# -- the command ---------------------------------------------------------------------------

def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--loss', type=float, default=0.05, metavar='FRACTION',
                   help='fraction of the packets dropped each way (0 to under 1; default 0.05)')
    p.add_argument('--loss-tool', choices=('auto', *LOSS_TOOLS), default='auto',
                   help='nft (nftables, on arrival) or netem (tc, on sending); auto: nft '
                        'where it works, else netem')
    p.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                   help='stop this long after the operator started (default: the session '
                        'and 3 s)')
    p.add_argument('--session', default=None, metavar='FILE',
                   help='the master\'s scripted session (default: its params file\'s)')
    p.add_argument('--out', type=Path, default=None, metavar='DIR',
                   help='the slave site\'s bag and report, and two_sites.json (default: a new '
                        'folder under /tmp)')
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help='ROS_DOMAIN_ID of both sites (default: the environment\'s, else 0)')
    p.add_argument('--realtime', choices=launch_teleop.REALTIME_CHOICES, default='auto',
                   help='as the launch\'s, for both sites')
    p.add_argument('--exchange-rate-hz', type=float, default=None, metavar='HZ',
                   help='as the launch\'s, for both sites')
    p.add_argument('--aux-divisor', type=int, default=None, metavar='N',
                   help='as the launch\'s, for both sites')
    p.add_argument('--no-status', action='store_true',
                   help='no live status line from the slave site')
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if not 0.0 <= args.loss < 1.0:
        print(f'two_sites: error: --loss must be 0 to under 1, got {args.loss}', file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print(f'two_sites: error: --duration must be > 0, got {args.duration}', file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    if not 0 <= domain <= 232:
        print(f'two_sites: error: the domain id must be 0 to 232, got {domain}', file=sys.stderr)
        return 2
    if reason := netns_unavailable_reason(probe=False):
        print(f'two_sites: cannot run here: {reason}', file=sys.stderr)
        return 2
    out = args.out or Path(tempfile.mkdtemp(prefix='two_sites_'))
    if (out / 'bag').exists():
        print(f'two_sites: error: {out / "bag"} exists: a bag is never overwritten',
              file=sys.stderr)
        return 2
    try:
        options = machine_options(args.realtime, args.exchange_rate_hz, args.aux_divisor)
        master_command(options, args.session)      # bad options fail here, before the net
    except launch_teleop.LaunchError as exc:
        print(f'two_sites: error: {exc}', file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        with Network(args.loss, args.loss_tool) as network:
            print(f'two_sites: {network.ns["master"]} ({MASTER_ADDRESS}) <-> '
                  f'{network.ns["slave"]} ({SLAVE_ADDRESS}), {100 * args.loss:g} % loss each '
                  f'way ({network.tool}), ROS_DOMAIN_ID={domain}', flush=True)
            result = run_sites(network, out, duration=args.duration, session=args.session,
                               domain_id=domain, options=options, status=not args.no_status,
                               stop=stop)
            result['loss_tool'] = network.tool
            # the rate both sites' loops exchange at (the machine's plan, or the user's)
            result['exchange_rate_hz'] = (
                float(options[options.index('--exchange-rate-hz') + 1])
                if '--exchange-rate-hz' in options else launch_teleop.DEVICE_RATE_HZ)
            result['loss_set'] = args.loss
            try:
                result['loss_seen'] = network.loss_seen()
            except Unavailable as exc:     # the run's figures stand without the counts
                result['loss_seen_error'] = str(exc)
    except Unavailable as exc:
        print(f'two_sites: cannot run here: {exc}', file=sys.stderr)
        return 2
    bag = out / 'bag'
    if bag.is_dir():
        try:
            result['bag'] = bag_figures(bag)
        except (OSError, ValueError) as exc:
            result['bag_error'] = str(exc)
    (out / RESULT_FILE).write_text(json.dumps(result, indent=1, default=float))
    print(summary(result), flush=True)
    print(f'two_sites: figures in {(out / RESULT_FILE).resolve()}', flush=True)
    ok = not result['failed'] and result['master_code'] == 0 and result['slave_code'] == 0
    return 0 if ok or (result['stopped_early'] and not result['failed']) else 1


def summary(result: dict) -> str:
    """The closing lines: the loss each way, and what the bag says."""
    lines = []
    for direction, seen in result.get('loss_seen', {}).items():
        lines.append(f'two_sites: {direction}: {seen["dropped"]} of {seen["packets"]} packets '
                     f'dropped ({100 * seen["loss"]:.2f} %, {result["loss_tool"]})')
    bag = result.get('bag')
    if not bag:
        return '\n'.join(lines + [f'two_sites: no figures from the bag: '
                                   f'{result.get("bag_error", "no bag")}'])
    pose, master = bag['rates_hz'].get('/master/pose'), bag.get('master_rate_hz')
    if pose and master:
        lines.append(f'two_sites: /master/pose arrived at {pose:.0f} Hz, the master\'s loop '
                     f'ran at {master:.0f} Hz ({100 * pose / master:.1f} %)')
    missed = bag.get('recorder', {})
    if 'received./master/pose' in missed:
        got, lost = missed['received./master/pose'], missed.get('missed./master/pose', 0)
        lines.append(f'two_sites: the recorder missed {lost} of {got + lost} poses '
                     f'({100 * lost / max(got + lost, 1):.2f} %, sequence gaps): '
                     f'{pose or 0:.0f} Hz arrived of {(pose or 0) * (got + lost) / max(got, 1):.0f}'
                     ' Hz published')
    if 'pose_delay_ms' in bag:
        d = bag['pose_delay_ms']
        lines.append(f'two_sites: /master/pose across the veth, receive minus stamp: p50 '
                     f'{d["p50"]:.2f} ms, p99 {d["p99"]:.2f} ms, max {d["max"]:.1f} ms')
    if 'wall_force_n' in bag:
        w = bag['wall_force_n']
        lines.append(f'two_sites: against the wall the master rendered {w["master_rendered"]:.2f} '
                     f'N of the controller\'s {w["controller"]:.2f} N')
    lines.append(f'two_sites: the controller held: {", ".join(bag.get("controller_holds", []))}; '
                 f'bag closed with footers: {bag["footers"]}')
    return '\n'.join(lines)


if __name__ == '__main__':
    raise SystemExit(main())
