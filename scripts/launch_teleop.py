#!/usr/bin/env python3
"""Start the robo_teleop graph: each node its own process (ROS 2 launch stands in).

    .venv/bin/python scripts/launch_teleop.py                      # default session
    .venv/bin/python scripts/launch_teleop.py --duration 30 --out runs/demo
    .venv/bin/python scripts/launch_teleop.py --operator keyboard --mode rate
    .venv/bin/python scripts/launch_teleop.py --nodes slave_sim,kinematics
    .venv/bin/python scripts/launch_teleop.py --loop-rate-hz 250 --aux-divisor 10   # slow machine
    .venv/bin/python scripts/launch_teleop.py --realtime off     # no SCHED_FIFO for the loop
    .venv/bin/python scripts/launch_teleop.py --respawn          # restart a node that dies
    .venv/bin/python scripts/launch_teleop.py --link-delay-ms 25 --link-loss 0.05   # the link
    .venv/bin/python scripts/launch_teleop.py --live             # live_view (Foxglove)

Every node gets ``--ros-args --params-file config/nodes/<node>.yaml`` (plus the
overrides the options imply); its output is printed with the node's name in
front. master_device starts last, once every other node has published its
status, and its operator's clock starts when /master/pose has its readers (the
controller, the recorder): a slow machine's start-up delays the session, it
does not cut it. A status line about twice a second shows loop rates, mode, clutch and
tracking error. Ctrl-C or SIGTERM stops all nodes in reverse start order (the
recorder, started first, stops last, so the bag is complete) and waits for
them. A node that dies on its own is named and the run exits non-zero (with
``--respawn`` it is restarted instead, a few times a minute at most); if one
died of a signal, Fast DDS's ``fastdds shm clean`` then removes the shared
memory it could not (2.4 MB a node, kept until reboot otherwise). With
``--out DIR`` the run is recorded to DIR/bag/ and DIR/report/ gets the plots
and metrics.json.
"""
from __future__ import annotations

import argparse
import ctypes
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))      # the project's modules, run from a checkout too
from robo_teleop.core.params import params_of  # noqa: E402
from robo_teleop.core.teleop.drive import DriveSettings  # noqa: E402
from robo_teleop.report import RUN_LONG_NODES, SETTLE_S  # noqa: E402  (the report's)
from robo_teleop.ros.scheduling import steal_ms_since, steal_s_per_cpu  # noqa: E402

PARAMS_DIR = ROOT / 'config' / 'nodes'
# Start order; shutdown is the reverse, so the recorder sees everything.
NODES = ('recorder', 'slave_sim', 'kinematics', 'trajectory_generator',
         'bilateral_controller', 'master_device')
# Started only by their options (--link-*, --live), in this start order among NODES.
OPTIONAL_NODES = ('link', 'live_view')
START_ORDER = ('recorder', 'live_view', 'link', 'slave_sim', 'kinematics',
               'trajectory_generator', 'bilateral_controller', 'master_device')
# --respawn: a node is restarted at most RESPAWN_LIMIT times in RESPAWN_WINDOW_S; one more
# death in that window stops the run (a node that dies at once would only spin).
RESPAWN_LIMIT = 3
RESPAWN_WINDOW_S = 60.0
# --link-*: the link's parameters (docs/link.md): name -> (option, low, high).
LINK_PARAMETERS = {'delay_ms': ('--link-delay-ms', 0.0, 2000.0),
                   'jitter_ms': ('--link-jitter-ms', 0.0, 500.0),
                   'loss': ('--link-loss', 0.0, 1.0),
                   'burst_ms': ('--link-burst-ms', 0.0, 10000.0)}
LINK_SEED_RANGE = (0, 2**31 - 1)
# master_device's topics the link carries, each way: onto the master site's names.
LINK_SITE_PREFIX = '/master_site'
LINK_CARRIED = ('master/pose', 'master/buttons', 'master/port_energy',
                'master/force_feedback', 'slave/port_energy')
OPERATORS = ('scripted', 'replay', 'keyboard', 'joy')
MODES = ('position', 'rate', 'trajectory', 'hold')
STOP_TIMEOUT_S = 10.0
STACKS_WAIT_S = 1.0         # for a node that did not stop to print its stacks
SESSION_MARGIN_S = 3.0      # a scripted run lasts the session plus this
STARTUP_TIMEOUT_S = 60.0    # the nodes before master_device have this long to say they are up
POSE_READERS = ('recorder', 'bilateral_controller')   # who subscribes /master/pose
ENVIRONMENTS = ('remote', 'virtual')
#: The nodes of --environment virtual (of those --nodes names): the master site alone.
VIRTUAL_NODES = ('recorder', 'master_device')
VIRTUAL_FIXTURES = 'fixtures/virtual_wall.yaml'
# --loop-rate-hz: no faster than the design's 1 kHz; no slower than 50 Hz, where a pose
# comes every 20 ms, inside the controller's 50 ms stale-master timeout.
LOOP_RATE_RANGE_HZ = (50.0, 1000.0)
SHORT_OF_RATE = 0.9          # a loop below this fraction of its set rate: say what to try
PR_SET_PDEATHSIG = 1
FAILED_MARK = 'recorder failed: '      # the recorder's last words after a write error
RECORDER_WRITE_FAILED = 3              # its exit code then (nodes/recorder.py)
REALTIME_CHOICES = ('auto', 'on', 'off')
SMALL_MACHINE_CORES = 4                # fewer: a small machine (machine_plan says why)
SMALL_MACHINE_AUX_DIVISOR = 10         # the streams no node of the loop reads: 100 Hz there
SMALL_MACHINE_EXCHANGE_HZ = 500.0      # the exchange there when 1 kHz does not fit
#: One forward kinematics (``SerialChain.fk_fast``, the fastest of a few batches) at or
#: under which the whole graph at a 1 kHz exchange fits in 110 % of two cores
#: (docs/performance.md, "Headroom"); on a slower machine the exchange is 500 Hz.
FK_US_1KHZ_FITS = 1.75
REALTIME_PARAMS = ROOT / 'config' / 'realtime.yaml'
DEVICE_RATE_HZ = 1000.0                # the device's servo and the slave's physics, local
EXCHANGE_RATES_HZ = (1000.0, 500.0, 250.0, 200.0, 125.0, 100.0)   # whole divisors of it


class LaunchError(Exception):
    """Bad options: said before anything starts."""


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--nodes', default=','.join(NODES),
                   help=f'comma-separated nodes to start (default: all: {",".join(NODES)})')
    p.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                   help='stop by itself this long after the operator started (after the '
                        'graph did, without master_device; exit 0 if all went well)')
    p.add_argument('--out', type=Path, default=None, metavar='DIR',
                   help='record to DIR/bag/ and write the report to DIR/report/')
    p.add_argument('--params', action='append', default=[], metavar='NODE=FILE',
                   help='use FILE instead of config/nodes/NODE.yaml (repeatable)')
    p.add_argument('--operator', choices=OPERATORS, default=None,
                   help='operator input of master_device (default: its params file: scripted)')
    p.add_argument('--session', default=None, metavar='FILE',
                   help='scripted session (config/sessions/...); default: the params file')
    p.add_argument('--replay-bag', type=Path, default=None, metavar='DIR',
                   help='bag whose /master/pose the replay operator plays back')
    p.add_argument('--scene', default=None, metavar='FILE',
                   help='scene file (slave_sim, trajectory_generator, bilateral_controller)')
    p.add_argument('--mode', choices=MODES, default=None, help='bilateral_controller mode')
    p.add_argument('--gui', action='store_true', help='open the PyBullet GUI (needs a display)')
    p.add_argument('--sim-time', action='store_true',
                   help='slave_sim publishes /clock and every node uses it')
    p.add_argument('--aux-divisor', type=int, default=None, metavar='N',
                   help='publish the 1 kHz streams the loop does not read (master twist and '
                        'joint states, slave wrench, ee pose) every Nth cycle; for small '
                        'machines (default: every cycle, the design\'s rates, except as '
                        '--realtime auto says). The controller reads /slave/wrench only '
                        'with feedback force_reflection')
    p.add_argument('--loop-rate-hz', type=float, default=None, metavar='HZ',
                   help=f'run the teleop loop (master_device and bilateral_controller) at HZ, '
                        f'{LOOP_RATE_RANGE_HZ[0]:g} to {LOOP_RATE_RANGE_HZ[1]:g}, for a machine '
                        'too slow for 1 kHz; the physics keeps its own rate, and the report '
                        'then judges tracking only (the timing targets are for 1 kHz)')
    p.add_argument('--exchange-rate-hz', type=float, default=None, metavar='HZ',
                   help='rate of the loop\'s exchange between the nodes (master pose, slave '
                        'command and joint states, force feedback), one of '
                        f'{", ".join(f"{r:g}" for r in EXCHANGE_RATES_HZ)}; the device\'s '
                        f'servo and force rendering and the slave\'s physics and servo stay '
                        f'at {DEVICE_RATE_HZ:g} Hz, local, the servo interpolating the '
                        'commands (default: 1000)')
    p.add_argument('--realtime', choices=REALTIME_CHOICES, default='auto',
                   help=f'on: the loop and the recorder ask for real-time scheduling '
                        f'({REALTIME_PARAMS.relative_to(ROOT)}: SCHED_FIFO priorities and '
                        'SCHED_DEADLINE budgets, where the OS grants them: '
                        'robo_teleop/ros/scheduling.py); off: every node under the normal '
                        f'scheduler; auto (default): on from {SMALL_MACHINE_CORES} cores, off '
                        'below, where the budgets would leave the user less than a core')
    p.add_argument('--no-status', action='store_true',
                   help='no live status line (the summary at the end stays)')
    p.add_argument('--no-report', action='store_true',
                   help='write the bag but not the report (its figures and plots take '
                        'a couple of seconds after the run)')
    p.add_argument('--respawn', action='store_true',
                   help=f'restart a node that dies with the same command (at most '
                        f'{RESPAWN_LIMIT} times in {RESPAWN_WINDOW_S:g} s, then the run stops); '
                        'a restarted recorder writes DIR/bag_1/, bag_2/, ... next to DIR/bag/. '
                        'Without it a node that dies ends the run')
    link = p.add_argument_group('link', 'any of these starts the link node between the sites '
                                '(docs/link.md); the figures are one way, the round trip '
                                'twice them')
    link.add_argument('--link-delay-ms', type=float, default=None, metavar='MS',
                      help='one-way delay, each direction (0 to 2000)')
    link.add_argument('--link-jitter-ms', type=float, default=None, metavar='MS',
                      help='half-width of the uniform spread about the delay (0 to 500, at '
                           'most the delay)')
    link.add_argument('--link-loss', type=float, default=None, metavar='FRACTION',
                      help='fraction of the messages lost, each direction (0 to 1)')
    link.add_argument('--link-burst-ms', type=float, default=None, metavar='MS',
                      help='mean length of a loss burst (0: independent losses; to 10000)')
    link.add_argument('--link-seed', type=int, default=None, metavar='N',
                      help='seed of the loss and the jitter (0 to 2^31-1): the same seed, '
                           'the same link')
    p.add_argument('--passivity', choices=('on', 'off'), default=None,
                   help='time-domain passivity of the channel between the sites, on '
                        'master_device and bilateral_controller (default: their params '
                        'files: on; docs/passivity.md)')
    p.add_argument('--fixtures', default=None, metavar='FILE',
                   help='virtual fixtures (config/fixtures/...): rendered by master_device, '
                        'enforced on the slave by bilateral_controller, drawn by live_view '
                        '(docs/virtual_fixtures.md)')
    p.add_argument('--environment', choices=ENVIRONMENTS, default='remote',
                   help='remote (default): the operator teleoperates the slave; virtual: '
                        'master_device alone (with the recorder, and live_view with --live) '
                        f'renders the fixtures, {VIRTUAL_FIXTURES} unless --fixtures says')
    p.add_argument('--live', action='store_true',
                   help='start live_view: the graph over the Foxglove WebSocket protocol '
                        '(config/nodes/live_view.yaml: ws://127.0.0.1:8765)')
    return p.parse_args(argv)


def plan(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """Check every option and return (node, command) in start order; raise LaunchError."""
    wanted = [n.strip() for n in args.nodes.split(',') if n.strip()]
    unknown = [n for n in wanted if n not in NODES]
    if unknown:
        raise LaunchError(f'unknown node(s) {", ".join(unknown)}; known: {", ".join(NODES)}')
    if args.environment == 'virtual':
        if link_values(args):
            raise LaunchError('--environment virtual has no slave site: no --link-* options')
        wanted = [n for n in wanted if n in VIRTUAL_NODES]
        if 'master_device' not in wanted:
            raise LaunchError('--environment virtual needs master_device (in --nodes)')
    if not wanted:
        raise LaunchError('--nodes names no node')
    if link_values(args):
        wanted.append('link')
    if args.live:
        wanted.append('live_view')
    params = {n: PARAMS_DIR / f'{n}.yaml' for n in wanted}
    for item in args.params:
        node, sep, file = item.partition('=')
        if not sep or node not in START_ORDER:
            raise LaunchError(f'--params {item!r}: expected NODE=FILE with NODE one of '
                              f'{", ".join(START_ORDER)}')
        params[node] = Path(file)
    if args.live and not params['live_view'].is_file():
        raise LaunchError(f'--live: live_view\'s params file not found: {params["live_view"]}')
    if args.live and not executable_exists('live_view'):
        raise LaunchError('--live: the live_view node is not installed (no live_view '
                          f'executable next to {sys.executable}, no robo_teleop.nodes.live_view)')
    for node in wanted:
        if not params[node].is_file():
            raise LaunchError(f'params file for {node} not found: {params[node]}')
    if args.duration is not None and not args.duration > 0:
        raise LaunchError(f'--duration must be > 0 seconds, got {args.duration}')
    extra = overrides(args, wanted)
    realtime = ['--params-file', str(REALTIME_PARAMS)] if args.machine.realtime else []
    if args.out is not None:
        prepare_out(args.out)
        if 'recorder' in extra:
            extra['recorder'] += ['-p', f'output:={(args.out / "bag").resolve()}']
    commands = []
    for node in (n for n in START_ORDER if n in wanted):
        commands.append((node, [*executable(node), '--ros-args',
                                '--params-file', str(params[node]), *realtime, *extra[node]]))
    return commands


def overrides(args: argparse.Namespace, wanted: list[str]) -> dict[str, list[str]]:
    """``-p name:=value`` arguments per node for the options given."""
    extra: dict[str, list[str]] = {n: [] for n in wanted}

    def put(node: str, name: str, value) -> None:
        if node in extra:
            extra[node] += ['-p', f'{name}:={value}']

    if args.operator is not None:
        put('master_device', 'operator', args.operator)
    if args.session is not None:
        put('master_device', 'session', args.session)
    if args.replay_bag is not None:
        if not args.replay_bag.is_dir():
            raise LaunchError(f'--replay-bag folder not found: {args.replay_bag}')
        put('master_device', 'replay_bag', args.replay_bag.resolve())
        if args.operator is None:
            put('master_device', 'operator', 'replay')
    if args.scene is not None:   # the same obstacles for the physics and both checks
        for node in ('slave_sim', 'trajectory_generator', 'bilateral_controller'):
            put(node, 'scene', args.scene)
    if args.passivity is not None:
        for node in ('master_device', 'bilateral_controller'):
            put(node, 'passivity', 'true' if args.passivity == 'on' else 'false')
    fixtures = args.fixtures
    if fixtures is None and args.environment == 'virtual':
        fixtures = VIRTUAL_FIXTURES
    if fixtures is not None:
        from robo_teleop.config.fixtures import load_fixtures
        try:        # checked here: a bad file stops the launch before any node starts
            load_fixtures(fixtures)
        except (OSError, ValueError) as exc:
            raise LaunchError(f'--fixtures: {exc}') from None
        for node in ('master_device', 'bilateral_controller', 'live_view'):
            put(node, 'fixtures', fixtures)
    if args.mode is not None:
        put('bilateral_controller', 'mode', args.mode)
    if args.gui:
        put('slave_sim', 'gui', 'true')
    if args.aux_divisor is not None and not 1 <= args.aux_divisor <= 1000:
        raise LaunchError(f'--aux-divisor must be 1 to 1000, got {args.aux_divisor}')
    if args.exchange_rate_hz is not None:
        if args.exchange_rate_hz not in EXCHANGE_RATES_HZ:
            raise LaunchError('--exchange-rate-hz must be one of '
                              f'{", ".join(f"{r:g}" for r in EXCHANGE_RATES_HZ)}, got '
                              f'{args.exchange_rate_hz:g}')
        if args.loop_rate_hz is not None:
            raise LaunchError('--exchange-rate-hz and --loop-rate-hz exclude each other')
    machine = args.machine = machine_plan(args, wanted)
    if machine.aux_divisor is not None:
        put('master_device', 'aux_divisor', machine.aux_divisor)
        put('bilateral_controller', 'energy_divisor', machine.aux_divisor)
        put('slave_sim', 'wrench_divisor', machine.aux_divisor)
        put('kinematics', 'ee_pose_divisor', machine.aux_divisor)
    if machine.exchange_rate_hz is not None:
        for node, name, value in exchange_parameters(machine.exchange_rate_hz,
                                                     machine.aux_divisor):
            put(node, name, value)
    if args.loop_rate_hz is not None:
        lo, hi = LOOP_RATE_RANGE_HZ
        if not lo <= args.loop_rate_hz <= hi:
            raise LaunchError(f'--loop-rate-hz must be {lo:g} to {hi:g}, got {args.loop_rate_hz:g}')
        put('master_device', 'rate_hz', args.loop_rate_hz)
        put('bilateral_controller', 'rate_hz', args.loop_rate_hz)
    link = link_values(args)
    own = own_params(args)
    for name, value in link.items():
        put('link', name, value)
    if link and (float(link['loss']) > 0.0 or float(link['jitter_ms']) > 0.0):
        # The watchdogs on what crosses the link outlast its outages (a node's own params
        # file aside): at the local graph's 50 ms, every loss burst would zero the force
        # for its length, a step no passivity law smooths; a held packet is conservative.
        for node, name in LINK_WATCHDOGS:
            if node not in own:
                put(node, name, LINK_WATCHDOG_S)
    if link and float(link['delay_ms']) > 0.0 and 'slave_sim' not in own:
        # Each command carries the stamp of the master pose it answers, which crossed the
        # link: the drive's freshness check allows for the delay (else it refuses the
        # commands and the arm holds between the few the controller's own timer sends).
        age = link_command_age_s(float(link['delay_ms']), float(link['jitter_ms']))
        if age > MAX_COMMAND_AGE_S:
            raise LaunchError(f'a link of {float(link["delay_ms"]):g} ms +- '
                              f'{float(link["jitter_ms"]):g} ms '
                              f'brings commands {age:g} s old: over the drive\'s most '
                              f'command_max_age_s ({MAX_COMMAND_AGE_S:g} s)')
        put('slave_sim', 'command_max_age_s', round(age, 6))
    if link and 'master_device' in extra:
        # master_device on the master site's names of the topics the link carries; the
        # link writes the graph's names on the slave side (docs/link.md).
        for topic in LINK_CARRIED:
            extra['master_device'] += ['-r', f'{topic}:={LINK_SITE_PREFIX}/{topic}']
    # The operator's clock starts when the pose has its readers: the whole session in the
    # bag and in front of the controller, however slowly the nodes came up. With the link
    # the master's pose is the master site's: the link reads it (and the recorder), and
    # the controller reads the link's.
    readers = ('recorder', 'link') if link else POSE_READERS
    put('master_device', 'wait_for_subscribers', sum(n in wanted for n in readers))
    if args.sim_time:
        # slave_sim then publishes /clock from its physics, and everybody follows it.
        for node in wanted:
            put(node, 'use_sim_time', 'true')
    return extra


#: The watchdogs on the streams the link carries, and their timeout (s) over a link with
#: loss or jitter: the issue's 50 ms bursts with +-20 ms jitter left gaps of 100-230 ms
#: at the far side (docs/passivity.md); 0.2 s is the controller's most.
LINK_WATCHDOGS = (('master_device', 'force_timeout_s'),
                  ('bilateral_controller', 'master_timeout_s'))
LINK_WATCHDOG_S = 0.2
#: The drive's allowance for a command's age on its own site (its default), and its most.
(_COMMAND_AGE,) = params_of(DriveSettings, names=['command_max_age_s'])
LOCAL_COMMAND_AGE_S, MAX_COMMAND_AGE_S = _COMMAND_AGE.default, _COMMAND_AGE.range[1]


def own_params(args: argparse.Namespace) -> set[str]:
    """The nodes given their own params file (``--params node=file``)."""
    return {item.split('=', 1)[0] for item in args.params}


def link_command_age_s(delay_ms: float, jitter_ms: float) -> float:
    """slave_sim's ``command_max_age_s`` (s) behind a link of ``delay_ms`` +- ``jitter_ms``
    one way: the oldest a master stamp arrives, plus the drive's local allowance.

    >>> round(link_command_age_s(125.0, 20.0), 3)
    0.195
    """
    return (delay_ms + jitter_ms) * 1e-3 + LOCAL_COMMAND_AGE_S


def link_values(args: argparse.Namespace) -> dict[str, object]:
    """The link's ``-p`` values when any ``--link-*`` option is given (empty: no link),
    all five, an option not given at the link's default (0); the figures as doubles
    (``50.0``: rclpy refuses an integer for a double parameter), the seed an integer.
    Raises LaunchError for one out of the link's range."""
    options = [*(o for o, _, _ in LINK_PARAMETERS.values()), '--link-seed']
    if all(getattr(args, o[2:].replace('-', '_')) is None for o in options):
        return {}
    values: dict[str, object] = {}
    for name, (option, lo, hi) in LINK_PARAMETERS.items():
        value = getattr(args, option[2:].replace('-', '_'))
        value = 0.0 if value is None else value
        if not lo <= value <= hi:        # NaN too
            raise LaunchError(f'{option} must be {lo:g} to {hi:g}, got {value:g}')
        values[name] = repr(float(value))
    seed = 0 if args.link_seed is None else args.link_seed
    lo, hi = LINK_SEED_RANGE
    if not lo <= seed <= hi:
        raise LaunchError(f'--link-seed must be {lo} to {hi}, got {seed}')
    values['seed'] = int(seed)
    jitter, delay = float(values['jitter_ms']), float(values['delay_ms'])
    if jitter > delay:
        raise LaunchError(f'--link-jitter-ms ({jitter:g}) must be at most the delay '
                          f'--link-delay-ms ({delay:g}): a delay is never negative')
    return values


def exchange_parameters(rate_hz: float, aux_divisor: int | None
                        ) -> list[tuple[str, str, object]]:
    """(node, parameter, value) for an exchange at ``rate_hz`` between device-rate local
    loops: master_device publishes its pose every Nth device cycle, the controller runs at
    the exchange rate, slave_sim publishes its joint states every Nth physics step and its
    servo interpolates each command over one exchange period; the streams the loop does not
    read keep ``aux_divisor`` (every cycle when None) of the device rate, and no faster
    than the exchange.

    >>> exchange_parameters(500.0, 10)[:3]
    [('master_device', 'publish_divisor', 2), ('bilateral_controller', 'rate_hz', 500.0), \
('slave_sim', 'state_divisor', 2)]
    """
    n = round(DEVICE_RATE_HZ / rate_hz)
    aux = max(aux_divisor or 1, n)
    return [('master_device', 'publish_divisor', n),
            ('bilateral_controller', 'rate_hz', rate_hz),
            ('slave_sim', 'state_divisor', n),
            ('slave_sim', 'command_interpolation_s', 1.0 / rate_hz),
            ('master_device', 'aux_divisor', aux),
            ('slave_sim', 'wrench_divisor', aux),
            # kinematics counts the joint states it receives, which come every n steps, and
            # the controller its cycles, at the exchange rate
            ('kinematics', 'ee_pose_divisor', max(1, round(aux / n))),
            ('bilateral_controller', 'energy_divisor', max(1, round(aux / n)))]


class MachinePlan(NamedTuple):
    """What the launch fits to the machine: real-time or not, the rate of the streams the
    loop does not read (``aux_divisor``, None: every cycle), the loop's exchange rate
    (None: the nodes' own, 1 kHz), and why, in a line for each choice it made."""

    realtime: bool
    aux_divisor: int | None
    exchange_rate_hz: float | None
    notes: tuple[str, ...] = ()


def plan_for_machine(realtime: str, wanted: list[str], cores: int, *,
                     aux_divisor: int | None = None, exchange_rate_hz: float | None = None,
                     loop_rate_hz: float | None = None,
                     fk_us: Callable[[], float] = lambda: 0.0) -> MachinePlan:
    """The :class:`MachinePlan` for ``--realtime realtime`` and the user's own
    ``--aux-divisor``, ``--exchange-rate-hz`` and ``--loop-rate-hz`` (None: not given) on
    ``cores`` cores (a loop rate of the user's own leaves the exchange alone).

    On a small machine (fewer than :data:`SMALL_MACHINE_CORES`) the graph must leave
    the user a core: the loop's real-time budgets would not (auto leaves them off), the
    streams no node of the loop reads go at 100 Hz, and the exchange is 1 kHz only where
    this machine's speed (``fk_us()``, one forward kinematics in us, asked only then)
    says the graph fits in 110 % of two cores at it, else 500 Hz; the device's servo and
    the slave's physics stay at 1 kHz either way.

    >>> graph = ['recorder', 'master_device', 'bilateral_controller', 'slave_sim']
    >>> plan_for_machine('auto', graph, 2, fk_us=lambda: 3.0)[:3]
    (False, 10, 500.0)
    >>> plan_for_machine('auto', graph, 2, fk_us=lambda: 1.5)[:3]
    (False, 10, None)
    >>> plan_for_machine('auto', graph, 8)[:3], plan_for_machine('on', graph, 2, \
exchange_rate_hz=1000.0, aux_divisor=1)[:3]
    ((True, None, None), (True, 1, 1000.0))
    """
    small = cores < SMALL_MACHINE_CORES
    notes = []
    on = realtime == 'on' or (realtime == 'auto' and not small)
    if realtime == 'auto' and small:
        notes.append(f'real-time off on {cores} cores (--realtime on asks for it: its '
                     'budgets would leave the user less than a core)')
    if aux_divisor is None and small:
        aux_divisor = SMALL_MACHINE_AUX_DIVISOR
        notes.append(f'the streams the loop does not read at '
                     f'{DEVICE_RATE_HZ / aux_divisor:g} Hz (--aux-divisor {aux_divisor}; '
                     '1 for the design\'s rates)')
    loop = {'master_device', 'bilateral_controller', 'slave_sim'} & set(wanted)
    if exchange_rate_hz is None and loop_rate_hz is None and small and loop:
        speed = fk_us()
        fits = speed <= FK_US_1KHZ_FITS
        if not fits:
            exchange_rate_hz = SMALL_MACHINE_EXCHANGE_HZ
        notes.append(f'the loop exchanges at {exchange_rate_hz or DEVICE_RATE_HZ:g} Hz: one FK '
                     f'takes {speed:.2f} us here, and the graph fits in 110 % of two cores at '
                     f'1 kHz up to {FK_US_1KHZ_FITS:g} us (--exchange-rate-hz sets it; the '
                     f'device and the physics stay at {DEVICE_RATE_HZ:g} Hz)')
    return MachinePlan(on, aux_divisor, exchange_rate_hz, tuple(notes))


def machine_fk_us(batches: int = 7, calls: int = 2000) -> float:
    """This machine's speed now: one PUMA forward kinematics (us), the fastest batch."""
    from robo_teleop.config.robot import load_chain
    fk, q = load_chain('puma560').fk_fast, [0.1, -0.5, 0.3, 0.2, 0.7, -0.4]
    best = math.inf
    for _ in range(batches):
        t = time.perf_counter()
        for _ in range(calls):
            fk(q)
        best = min(best, (time.perf_counter() - t) / calls)
    return best * 1e6


def machine_plan(args: argparse.Namespace, wanted: list[str]) -> MachinePlan:
    """:func:`plan_for_machine` for these options on this machine."""
    return plan_for_machine(args.realtime, wanted, os.cpu_count() or 1,
                            aux_divisor=args.aux_divisor,
                            exchange_rate_hz=args.exchange_rate_hz,
                            loop_rate_hz=args.loop_rate_hz, fk_us=machine_fk_us)


def default_duration(args: argparse.Namespace) -> float | None:
    """A scripted run ends with its session; live operators run until Ctrl-C."""
    if args.duration is not None:
        return args.duration
    if args.operator not in (None, 'scripted') or 'master_device' not in args.nodes:
        return None
    try:
        from robo_teleop.config.session import load_session
        return load_session(args.session or 'sessions/default.yaml').duration + SESSION_MARGIN_S
    except (ImportError, OSError, ValueError) as exc:
        raise LaunchError(f'session: {exc}') from None




def prepare_out(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / '.write-test'
        probe.write_text('')
        probe.unlink()
    except OSError as exc:
        raise LaunchError(f'--out folder {out} is not writable: {exc.strerror}') from None


def executable_exists(node: str) -> bool:
    """Is the node installed: its console script next to this Python, or its module?"""
    import importlib.util
    return ((Path(sys.executable).parent / node).exists()
            or importlib.util.find_spec(f'robo_teleop.nodes.{node}') is not None)


def executable(node: str) -> list[str]:
    """The node's console script next to this Python, or the module as a fallback."""
    exe = Path(sys.executable).parent / node
    return [str(exe)] if exe.exists() else [sys.executable, '-m', f'robo_teleop.nodes.{node}']


def clean_shared_memory() -> str:
    """Run ``fastdds shm clean`` (it removes only files no live process holds a lock on):
    a node killed by a signal leaves its Fast DDS segments and ports in /dev/shm. What it
    said, or why it did not run."""
    tool = Path(sys.executable).parent / 'fastdds'
    if not tool.exists():
        tool = shutil.which('fastdds')
        if tool is None:
            return 'fastdds not found'
    try:
        done = subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f'fastdds shm clean failed: {exc}'
    return ', '.join(line.strip() for line in done.stdout.splitlines()
                     if 'zombie' in line) or done.stdout.strip() or done.stderr.strip()


def _die_with_parent() -> None:
    # A child must not outlive a launcher that was killed with SIGKILL.
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


class Graph:
    """The running node processes and their prefixed output."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, tuple[list[str], dict[str, str]]] = {}
        self._pumps: list[threading.Thread] = []
        self.stopping = False
        self.failures: dict[str, str] = {}    # node -> the reason it gave ('... failed: why')
        self.restarts: dict[str, list[float]] = {}   # node -> when it was restarted

    def start(self, node: str, cmd: list[str], env: dict[str, str]) -> None:
        self.commands[node] = (cmd, env)
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env=env, cwd=ROOT, start_new_session=True, preexec_fn=_die_with_parent,
            text=True, bufsize=1)
        self.procs[node] = proc
        pump = threading.Thread(target=self._pump, args=(node, proc, self.failures),
                                daemon=True)
        pump.start()
        self._pumps.append(pump)

    @staticmethod
    def _pump(node: str, proc: subprocess.Popen, failures: dict[str, str]) -> None:
        width = max(len(n) for n in START_ORDER)
        for line in proc.stdout:
            sys.stdout.write(f'[{node:<{width}}] {line}')
            sys.stdout.flush()
            if FAILED_MARK in line:
                failures[node] = line.split(FAILED_MARK, 1)[1].strip()

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def may_restart(self, node: str, now: float) -> bool:
        """Whether ``node`` has been restarted fewer than RESPAWN_LIMIT times in the last
        RESPAWN_WINDOW_S (--respawn's budget)."""
        recent = [t for t in self.restarts.get(node, []) if now - t < RESPAWN_WINDOW_S]
        return len(recent) < RESPAWN_LIMIT

    def restart(self, node: str, now: float, cmd: list[str] | None = None) -> None:
        """Start ``node`` again, with its last command or ``cmd`` (its start order kept:
        ``procs`` keeps the node's place, so the stop order stays the reverse)."""
        old_cmd, env = self.commands[node]
        self.restarts.setdefault(node, []).append(now)
        self.failures.pop(node, None)
        self.start(node, cmd if cmd is not None else old_cmd, env)

    def stop(self) -> dict[str, int]:
        """SIGINT each node in reverse start order, waiting for each; the exit codes."""
        self.stopping = True
        codes = {}
        for node, proc in reversed(list(self.procs.items())):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    print(f'launch: {node} did not stop in {STOP_TIMEOUT_S} s; its threads\' '
                          'stacks, then killing it', flush=True)
                    # ros.runner prints every thread's stack on SIGUSR1: where it hangs.
                    proc.send_signal(signal.SIGUSR1)
                    time.sleep(STACKS_WAIT_S)
                    proc.kill()
                    proc.wait()
            codes[node] = proc.returncode
        for pump in self._pumps:
            pump.join(timeout=1.0)
        return codes


class CpuShare:
    """The graph's share of the machine between two readings: each node's CPU (% of one
    core, of ``100 * cores``) and the machine's idle time (% of one core, likewise)."""

    def __init__(self, procs: dict[str, subprocess.Popen]) -> None:
        import psutil
        self._psutil = psutil
        self._procs = {n: psutil.Process(p.pid) for n, p in procs.items() if p.poll() is None}
        self._start = self._read()

    def _read(self) -> tuple[float, dict[str, float], float]:
        used = {}
        for node, proc in self._procs.items():
            try:
                t = proc.cpu_times()
                used[node] = t.user + t.system
            except self._psutil.Error:       # a node that died meanwhile
                pass
        return time.monotonic(), used, self._psutil.cpu_times().idle

    def line(self) -> str:
        (t0, used0, idle0), (t1, used1, idle1) = self._start, self._read()
        wall = max(t1 - t0, 1e-9)
        share = {n: 100.0 * (used1[n] - used0[n]) / wall for n in used1 if n in used0}
        cores = os.cpu_count() or 1
        nodes = ', '.join(f'{n} {v:.0f} %' for n, v in sorted(share.items(), key=lambda x: -x[1]))
        return (f'the graph used {sum(share.values()):.0f} % of the {100 * cores} % CPU '
                f'({cores} cores) over {wall:.0f} s of the session, leaving '
                f'{100.0 * (idle1 - idle0) / wall:.0f} % idle ({nodes})')


def status_line(latest: dict[str, dict[str, str]], elapsed: float) -> str:
    """The live line from each node's latest status values ('-' for one not heard yet)."""
    def g(node: str, key: str, fmt: str = '{}') -> str:
        value = latest.get(node, {}).get(key)
        if value is None:
            return '-'
        try:
            return fmt.format(float(value))
        except ValueError:
            return value

    def ctrl(key: str, fmt: str = '{}') -> str:
        return g('bilateral_controller', key, fmt)

    parts = [f'{elapsed:6.1f} s',
             f'ctrl {ctrl("loop_rate_hz", "{:.0f}")} Hz '
             f'p99 {ctrl("period_p99_ms", "{:.2f}")} ms',
             f'{ctrl("mode")} clutch={ctrl("clutch")}',
             f'err {ctrl("tracking_error_mm", "{:.2f}")} mm',
             f'F {ctrl("force_n", "{:.2f}")} N',
             f'slave x{g("slave_sim", "real_time_factor", "{:.2f}")} real time',
             f'master {g("master_device", "rate_hz", "{:.0f}")} Hz',
             f'rec {g("recorder", "written", "{:.0f}")}']
    hold = ctrl('hold_reason')
    if hold not in ('-', 'none'):
        parts.append(f'HOLD: {hold}')
    elif 'following' in ctrl('limited'):
        parts.append(f'WAITING for the slave: {ctrl("following_error_rad", "{:.3f}")} rad behind')
    return ' | '.join(parts)


class StatusMonitor:
    """Reads /teleop/status in this process and prints one line about twice a second."""

    PERIOD_S = 0.5

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from robo_teleop.ros.runner import use_fastdds_profile

        # This participant too, as every node's: with Fast DDS's defaults its
        # shared-memory listener would wait 333 ms on a missed wake-up (the profile says why).
        use_fastdds_profile()
        self.latest: dict[str, dict[str, str]] = {}
        self.messages: dict[str, str] = {}
        self._context = Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node('launch_teleop_monitor', context=self._context)
        self._node.create_subscription(
            DiagnosticArray, '/teleop/status', self._on_status,
            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self._executor = EventsExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_status(self, msg) -> None:
        for st in msg.status:
            name = st.name.lstrip('/')
            self.latest[name] = {kv.key: kv.value for kv in st.values}
            self.messages[name] = st.message

    def _spin(self) -> None:
        while not self._stop.is_set() and self._context.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def reset_statistics(self, nodes: tuple[str, ...]) -> list[str]:
        """Call ``/<node>/reset_statistics`` on each (std_srvs/Trigger, 2 s each): their
        run-long figures then cover the session, not the start-up. The nodes that did."""
        from std_srvs.srv import Trigger
        done = []
        for node in nodes:
            client = self._node.create_client(Trigger, f'/{node}/reset_statistics')
            if client.wait_for_service(timeout_sec=2.0):
                future = client.call_async(Trigger.Request())
                deadline = time.monotonic() + 2.0
                while not future.done() and time.monotonic() < deadline:
                    time.sleep(0.01)          # the monitor's thread spins the reply in
                if future.done() and future.result().success:
                    done.append(node)
            self._node.destroy_client(client)
        return done

    def operator_started(self) -> bool:
        """Has master_device's operator clock started (its status says so)?"""
        try:
            return float(self.latest.get('master_device', {}).get('session_time_s', 0)) > 0.0
        except ValueError:
            return False

    def line(self, elapsed: float) -> str:
        return status_line(self.latest, elapsed)

    def summary(self) -> str:
        lines = ['launch: last status of each node:']
        for node in sorted(self.latest):
            values = ', '.join(f'{k}={v}' for k, v in sorted(self.latest[node].items())
                               if not k.startswith('rejected.'))
            lines.append(f'  {node}: {self.messages.get(node, "")}; {values}')
        return '\n'.join(lines)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self._node.destroy_node()
        self._context.try_shutdown()


def wait_until_up(graph: Graph, monitor: StatusMonitor | None,
                  stop_requested: threading.Event) -> None:
    """Until every node started so far has published its status (or one died, or a stop).

    The master comes last: its operator then plays to a graph that is running,
    not to nodes still loading (PyBullet, the recorder's schemas) on a slow machine.
    """
    if monitor is None:
        return
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not stop_requested.is_set() and not graph.dead():
        missing = [n for n in graph.procs if n not in monitor.latest]
        if not missing:
            return
        if time.monotonic() > deadline:
            print(f'launch: no status from {", ".join(missing)} after {STARTUP_TIMEOUT_S:.0f} s; '
                  'starting master_device anyway', flush=True)
            return
        stop_requested.wait(0.05)


def recover(bag: Path, killed: bool = True) -> str:
    """Complete the bag of a recorder that was killed (no summary, no metadata.yaml), as
    ``ros2 bag reindex`` would, or that failed to write (a full disk: ended in place if
    a copy does not fit); what was done, in a line."""
    from robo_teleop.bag import recover_bag
    what = 'was killed' if killed else 'failed'
    try:
        kept = recover_bag(bag)
    except (OSError, ValueError) as exc:
        return f'the recorder {what} and its bag {bag} could not be recovered: {exc}'
    return (f'the recorder {what}: its bag {bag} recovered, {kept} messages kept '
            '(those of the chunk it was writing are lost)')


def slow_machine_hint(metrics: dict, *, aux_divisor: int | None = None) -> str | None:
    """What to try when the loop fell well short of its set rate (a machine short of CPU)."""
    rate, set_hz = metrics.get('controller_rate_hz'), metrics.get('loop_rate_set_hz')
    if rate is None or set_hz is None or rate >= SHORT_OF_RATE * set_hz:
        return None
    said = f'the loop ran at {rate:.0f} Hz of the {set_hz:g} Hz it was set to'
    lo = LOOP_RATE_RANGE_HZ[0]
    if set_hz <= lo:
        return said
    # a round rate with a fifth in hand below what this machine reached
    step = 50.0 if 0.8 * rate >= 200.0 else 10.0
    suggest = max(lo, math.floor(0.8 * rate / step) * step)
    thin = (', and --aux-divisor 10 thins the streams the loop does not read'
            if (aux_divisor or 1) < 10 else '')
    return f'{said}: this machine is short of CPU for it; --loop-rate-hz {suggest:g} runs it ' \
           f'slower{thin}'


def write_report(out: Path, *, aux_divisor: int | None = None) -> None:
    bag = out / 'bag'
    if not bag.is_dir():
        print(f'launch: no bag in {bag}: no report', flush=True)
        return
    from robo_teleop.report import write_report as report
    (out / 'report').mkdir(exist_ok=True)
    metrics = report(bag, out / 'report')
    print('launch: report:', flush=True)
    for key in ('duration_s', 'loop_rate_hz', 'loop_period_p99_ms', 'loop_period_max_ms',
                'controller_rate_hz', 'controller_period_p99_ms', 'controller_period_max_ms',
                'controller_periods_over_5ms_per_minute',
                'latency_p50_ms', 'latency_p99_ms', 'controller_latency_p99_ms',
                'slave_command_latency_p99_ms', 'slave_state_latency_p50_ms',
                'slave_state_latency_p99_ms', 'tracking_rms_mm', 'tracking_max_mm',
                'slave_dropped_steps', 'controller_following_cycles',
                'force_feedback_max_n', 'rendered_force_max_n', 'fixture_penetration_max_mm',
                'fixture_slave_clearance_min_mm', 'delay_master_to_slave_ms_p50',
                'delay_slave_to_master_ms_p50', 'free_space_force_n_mean',
                'free_space_hand_speed_mm_s', 'transmitted_stiffness_n_per_m',
                'environment_stiffness_scaled_n_per_m', 'position_drift_mm',
                'energy_observed_min_j_master', 'energy_observed_min_j_slave'):
        if key in metrics:
            print(f'  {key:30s} {metrics[key]:10.3f}', flush=True)
    for key, check in metrics.get('targets', {}).items():
        print(f'  target {key:24s} {"ok" if check["ok"] else "MISSED"} '
              f'({check["value"]:.3f} vs {check["bound"]})', flush=True)
    by_reason: dict[str, list[str]] = {}
    for key, why in metrics.get('targets_not_judged', {}).items():
        by_reason.setdefault(why, []).append(key)
    for why, keys in by_reason.items():
        print(f'  targets not judged, {why}: {", ".join(keys)}', flush=True)
    if hint := slow_machine_hint(metrics, aux_divisor=aux_divisor):
        print(f'launch: {hint}', flush=True)
    print(f'launch: bag in {bag.resolve()}, report in {(out / "report").resolve()}', flush=True)


def respawn(graph: Graph, dead: list[tuple[str, int]], bags: list[Path],
            now: float) -> list[tuple[str, int]]:
    """--respawn: restart each dead node with its command; the nodes that died once too
    often (RESPAWN_LIMIT restarts in RESPAWN_WINDOW_S), which end the run.

    A restarted recorder records to a new folder next to the first (``bag_1``, ``bag_2``,
    ...: a bag is never overwritten), once the one it left is complete (recovered when it
    was killed or failed)."""
    for node, code in dead:
        if not graph.may_restart(node, now):
            print(f'launch: {node} died (code {code}) after {RESPAWN_LIMIT} restarts in '
                  f'{RESPAWN_WINDOW_S:g} s: not restarting it again (--respawn); stopping '
                  'the run', flush=True)
            return [(node, code)]
    for node, code in dead:
        print(f'launch: {node} died (code {code}): restarting it (--respawn)', flush=True)
        if code < 0:
            print(f'launch: shared memory: {clean_shared_memory()}', flush=True)
        cmd = None
        if node == 'recorder' and bags:
            if code == RECORDER_WRITE_FAILED or node in graph.failures:
                print(f'launch: the recorder failed: '
                      f'{graph.failures.get(node, f"exit code {code}")}', flush=True)
            if code < 0 or code == RECORDER_WRITE_FAILED:
                print(f'launch: {recover(bags[-1], killed=code < 0)}', flush=True)
            k = len(bags)
            while (bag := bags[0].with_name(f'{bags[0].name}_{k}')).exists():
                k += 1                    # left by an earlier run in the same --out
            bags.append(bag)
            cmd = [f'output:={bag.resolve()}' if arg.startswith('output:=') else arg
                   for arg in graph.commands[node][0]]
            print(f'launch: the recorder records to {bag} from here', flush=True)
        graph.restart(node, now, cmd)
    return []


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        commands = plan(args)
        duration = default_duration(args)
    except LaunchError as exc:
        print(f'launch_teleop: error: {exc}', file=sys.stderr)
        return 2
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'

    aux_divisor = args.machine.aux_divisor
    for note in args.machine.notes:
        print(f'launch: {os.cpu_count()} cores: {note}', flush=True)
    stop_requested = threading.Event()

    def on_signal(signum, _frame):
        stop_requested.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    monitor = None
    try:
        monitor = StatusMonitor()
    except ImportError as exc:
        print(f'launch: no live status ({exc})', flush=True)
    graph = Graph()
    for node, cmd in commands:
        if node == 'master_device':
            wait_until_up(graph, monitor, stop_requested)
        graph.start(node, cmd, env)
    print(f'launch: started {", ".join(graph.procs)} '
          f'(ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")})', flush=True)

    start = time.monotonic()
    steal_from = steal_s_per_cpu()
    # The run's clock starts with the operator's (the master says so on its status), not
    # with the master's process: on a slow machine its start-up would eat the session.
    waiting = 'master_device' in graph.procs and monitor is not None
    deadline = None if duration is None or waiting else start + duration
    next_line = start + StatusMonitor.PERIOD_S
    reset_at = None
    cpu: CpuShare | None = None
    failed: list[tuple[str, int]] = []
    bags = [args.out / 'bag'] if args.out is not None else []   # the recorder's, in turn
    while not stop_requested.is_set():
        now = time.monotonic()
        if waiting and (monitor.operator_started() or now - start > STARTUP_TIMEOUT_S):
            if not monitor.operator_started():
                print(f'launch: master_device\'s operator has not started after '
                      f'{STARTUP_TIMEOUT_S:.0f} s; the run\'s clock starts anyway', flush=True)
            waiting = False
            deadline = None if duration is None else now + duration
            reset_at = now + SETTLE_S
        if reset_at is not None and now >= reset_at:
            # The controller's and slave_sim's run-long figures (the report's) from here:
            # start-up's stalls (participants joining, the first poses) are not the loop's.
            reset_at = None
            restarted = monitor.reset_statistics(RUN_LONG_NODES)
            try:
                cpu = CpuShare(graph.procs)
            except ImportError:
                cpu = None
            print(f'launch: run-long figures restarted {SETTLE_S:g} s into the session: '
                  f'{", ".join(restarted) or "none answered"}', flush=True)
        if deadline is not None and now >= deadline:
            break
        failed = graph.dead()
        if failed and args.respawn and not stop_requested.is_set():
            failed = respawn(graph, failed, bags, now)
        if failed:
            break
        if monitor is not None and not args.no_status and now >= next_line:
            print(f'status: {monitor.line(now - start)}', flush=True)
            next_line += StatusMonitor.PERIOD_S
        stop_requested.wait(0.1)

    steal_ms = steal_ms_since(steal_from)
    cpu_line = cpu.line() if cpu is not None else None
    codes = graph.stop()
    if any(code < 0 for code in codes.values()):
        print(f'launch: a node was killed; shared memory: {clean_shared_memory()}', flush=True)
    recorder_code = codes.get('recorder', 0)
    if recorder_code == RECORDER_WRITE_FAILED or 'recorder' in graph.failures:
        print(f'launch: the recorder failed: '
              f'{graph.failures.get("recorder", f"exit code {recorder_code}")}', flush=True)
    if bags and (recorder_code < 0 or recorder_code == RECORDER_WRITE_FAILED):
        print(f'launch: {recover(bags[-1], killed=recorder_code < 0)}', flush=True)
    if monitor is not None:
        print(monitor.summary(), flush=True)
        monitor.close()
    if cpu_line is not None:
        print(f'launch: {cpu_line}', flush=True)
    if any(steal_ms):
        # A vCPU the host takes stands still with the loop on it: stalls no node causes.
        print(f'launch: the VM\'s host took {sum(steal_ms):.0f} ms of CPU during the run '
              f'(steal: {", ".join(f"cpu{i} {v:.0f}" for i, v in enumerate(steal_ms))})',
              flush=True)
    if args.out is not None and not args.no_report:
        try:
            write_report(args.out, aux_divisor=aux_divisor)
        except Exception as exc:   # a report failure must not hide the run's outcome
            print(f'launch: report failed: {exc!r}', flush=True)
    elif args.out is not None:
        print(f'launch: bag in {(args.out / "bag").resolve()} (no report: --no-report)',
              flush=True)
    for node, code in failed:
        print(f'launch: {node} died unexpectedly with exit code {code}', flush=True)
    if graph.restarts:
        print('launch: restarted under --respawn: ' + ', '.join(
            f'{node} {len(times)} time{"s" if len(times) > 1 else ""}'
            for node, times in graph.restarts.items()), flush=True)
        if len(bags) > 1:
            print(f'launch: the recorder\'s bags, in turn: {", ".join(map(str, bags))} '
                  f'(the report is of the first)', flush=True)
    bad = {n: c for n, c in codes.items() if c != 0}
    if failed or bad:
        for node, code in bad.items():
            if (node, code) not in failed:
                print(f'launch: {node} exited with code {code}', flush=True)
        return 1
    print('launch: all nodes stopped cleanly', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
