#!/usr/bin/env python3
"""Look at a running graph where ros2cli is not installed (rclpy's graph API only).

    .venv/bin/python scripts/ros_introspect.py list                  # nodes, topics, types
    .venv/bin/python scripts/ros_introspect.py info /slave/wrench     # endpoints and QoS
    .venv/bin/python scripts/ros_introspect.py hz /slave/joint_states --window 5
    .venv/bin/python scripts/ros_introspect.py echo /teleop/status --count 1

Like ``ros2 topic``: ``hz`` and ``echo`` subscribe with the QoS the publishers
offer (best effort if any publisher is), ``hz`` with ``raw=True`` so the rate is
not limited by deserialization. DDS stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the environment says otherwise.
Exit 0 on success or Ctrl-C, 1 if the topic does not show up.
"""
from __future__ import annotations

import argparse
import array
import json
import math
import os
import re
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from robo_teleop.ros.fastdds_shm import clear_orphaned_shm_ports
from robo_teleop.ros.graph import adapted_qos, message_class
from robo_teleop.ros.runner import use_fastdds_profile

# On localhost a publisher is found within a fraction of a second, or after the next announcement
# when the first ones are lost (every 1 s in config/fastdds_profile.xml, 3 s by Fast DDS default).
LIST_WAIT_S = 3.0             # list/info: listen this long, then print the graph
# Node names come later, on ros_discovery_info (reliable, transient local): a lost first delivery
# (the endpoints printed but no node) is resent on the writer's next heartbeat, 3 s on.
# list/info wait for the names of every endpoint seen, this much longer at most.
NAMES_WAIT_S = 10.0
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'    # rmw_dds_common's name for a node not yet announced
TOPIC_WAIT_S = 10.0           # hz/echo: give up if the topic has no publisher by then
QUEUE_DEPTH = 100
TRUNCATE = 128                # like ros2 topic echo: longer strings and arrays are cut
REPORT_PERIOD_S = 1.0
_PLAIN = re.compile(r'[A-Za-z_/][A-Za-z0-9_./-]*')
_YAML_WORDS = {'true', 'false', 'yes', 'no', 'on', 'off', 'null', '~'}


# -- echo's formatter ------------------------------------------------------------------------

def _scalar(value, truncate: int | None) -> str:
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, bytes):                 # a `byte` field
        return str(value[0]) if len(value) == 1 else str(list(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isfinite(value):
            text = repr(value)     # YAML 1.1 wants a dot in '1.0e-09'
            return text.replace('e', '.0e') if 'e' in text and '.' not in text else text
        return '.nan' if math.isnan(value) else ('.inf' if value > 0 else '-.inf')
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    text = str(value)
    if truncate is not None and len(text) > truncate:
        text = text[:truncate] + '...'
    if _PLAIN.fullmatch(text) and text.lower() not in _YAML_WORDS:
        return text
    return json.dumps(text) if text else "''"


def _is_message(value) -> bool:
    return hasattr(value, 'get_fields_and_field_types')


def _is_sequence(value) -> bool:
    return isinstance(value, (list, tuple, array.array, np.ndarray)) or (
        isinstance(value, bytes) and len(value) != 1)


def message_to_yaml(msg, *, truncate: int | None = TRUNCATE) -> str:
    """A message as ``ros2 topic echo`` prints it: nested keys, ``- `` list items.

    Sequences longer than ``truncate`` show their first ``truncate`` items and
    ``'...'``; ``truncate=None`` prints everything.
    """
    return '\n'.join(_lines(msg, 0, truncate))


def _lines(msg, indent: int, truncate: int | None) -> list[str]:
    pad = ' ' * indent
    out: list[str] = []
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if _is_message(value):
            out.append(f'{pad}{field}:')
            out.extend(_lines(value, indent + 2, truncate))
        elif _is_sequence(value):
            items = list(value)
            if not items:
                out.append(f'{pad}{field}: []')
                continue
            out.append(f'{pad}{field}:')
            shown = items if truncate is None else items[:truncate]
            for item in shown:
                if _is_message(item):
                    sub = _lines(item, indent + 2, truncate)
                    out.append(f'{pad}- {sub[0].lstrip()}' if sub else f'{pad}- {{}}')
                    out.extend(sub[1:])
                else:
                    out.append(f'{pad}- {_scalar(item, truncate)}')
            if len(shown) < len(items):
                out.append(f"{pad}- '...'")
        else:
            out.append(f'{pad}{field}: {_scalar(value, truncate)}')
    return out


# -- rates -------------------------------------------------------------------------------------

def rate_stats(times: np.ndarray) -> dict[str, float] | None:
    """Mean rate [Hz] and min/max/std of the periods [s] of receive ``times`` [s]."""
    if len(times) < 2:
        return None
    periods = np.diff(times)
    return {'rate': (len(times) - 1) / (times[-1] - times[0]), 'min': float(periods.min()),
            'max': float(periods.max()), 'std': float(periods.std()), 'n': len(times)}


def format_rate(topic: str, stats: dict[str, float] | None, window: float) -> str:
    if stats is None:
        return f'{topic}: no messages in the last {window:g} s'
    return (f"{topic}: average rate {stats['rate']:.1f} Hz  min {stats['min']:.4f} s  "
            f"max {stats['max']:.4f} s  std dev {stats['std']:.5f} s  "
            f"window {window:g} s ({stats['n']} messages)")


# -- graph ---------------------------------------------------------------------------------

class Introspector:
    """One hidden-from-listing node and its executor."""

    def __init__(self) -> None:
        rclpy.init()
        self.node = Node(f'ros_introspect_{os.getpid()}', enable_rosout=False,
                         start_parameter_services=False)
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while rclpy.ok() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))

    def unnamed_endpoints(self) -> int:
        """How many endpoints of the graph belong to a node whose name has not arrived."""
        return sum(info.node_name == UNKNOWN_NODE
                   for topic, _ in self.node.get_topic_names_and_types()
                   for info in (*self.node.get_publishers_info_by_topic(topic),
                                *self.node.get_subscriptions_info_by_topic(topic)))

    def listen(self, wait: float, names_wait: float = NAMES_WAIT_S) -> None:
        """Spin ``wait`` s, then up to ``names_wait`` s more till every endpoint's node is named."""
        self.spin_for(wait)
        deadline = time.monotonic() + names_wait
        while self.unnamed_endpoints() and time.monotonic() < deadline:
            self.spin_for(0.1)

    def topic_type(self, topic: str, wait: float) -> str:
        """The topic's type, waiting up to ``wait`` s for it; SystemExit(1) if absent."""
        deadline = time.monotonic() + wait
        while True:
            types = dict(self.node.get_topic_names_and_types()).get(topic)
            if types and self.node.get_publishers_info_by_topic(topic):
                break
            if time.monotonic() >= deadline:
                raise SystemExit(f'ros_introspect: topic {topic} has no publisher '
                                 f'(waited {wait:g} s)')
            self.spin_for(0.1)
        if len(types) != 1:
            raise SystemExit(f'ros_introspect: topic {topic} has several types {types}')
        return types[0]

    def qos(self, topic: str):
        return adapted_qos([i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)],
                           QUEUE_DEPTH)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def cmd_list(tool: Introspector, args) -> None:
    tool.listen(args.wait)
    me = tool.node.get_fully_qualified_name()
    nodes = sorted(ns.rstrip('/') + '/' + name
                   for name, ns in tool.node.get_node_names_and_namespaces())
    print('nodes:')
    for name in nodes:
        if name != me:
            print(f'  {name}')
    print('topics:')
    for topic, types in sorted(tool.node.get_topic_names_and_types()):
        pubs = [i for i in tool.node.get_publishers_info_by_topic(topic)
                if f'{i.node_namespace.rstrip("/")}/{i.node_name}' != me]
        subs = tool.node.count_subscribers(topic)
        print(f'  {topic}  {", ".join(types)}  publishers: {len(pubs)}  subscribers: {subs}')


def _endpoint(info) -> str:
    q = info.qos_profile
    return (f'{info.node_namespace.rstrip("/")}/{info.node_name}  '
            f'{q.reliability.name.lower()} {q.durability.name.lower()}')


def cmd_info(tool: Introspector, args) -> None:
    type_name = tool.topic_type(args.topic, args.wait)
    tool.listen(args.wait)
    pubs = tool.node.get_publishers_info_by_topic(args.topic)
    subs = tool.node.get_subscriptions_info_by_topic(args.topic)
    print(f'topic: {args.topic}\ntype: {type_name}\npublishers: {len(pubs)}')
    for info in pubs:
        print(f'  {_endpoint(info)}')
    print(f'subscribers: {len(subs)}')
    for info in subs:
        print(f'  {_endpoint(info)}')


def cmd_hz(tool: Introspector, args) -> None:
    type_name = tool.topic_type(args.topic, args.wait)
    times: deque[float] = deque()

    def on_message(_data: bytes) -> None:
        times.append(time.monotonic())

    tool.node.create_subscription(message_class(type_name), args.topic, on_message,
                                  tool.qos(args.topic), raw=True)
    end = time.monotonic() + args.duration if args.duration else float('inf')
    while rclpy.ok() and time.monotonic() < end:
        tool.spin_for(min(REPORT_PERIOD_S, end - time.monotonic()))
        now = time.monotonic()
        while times and times[0] < now - args.window:
            times.popleft()
        print(format_rate(args.topic, rate_stats(np.array(times)), args.window), flush=True)


def cmd_echo(tool: Introspector, args) -> None:
    type_name = tool.topic_type(args.topic, args.wait)
    printed, closed = [0], [False]
    truncate = None if args.full else TRUNCATE

    def on_message(msg) -> None:
        if args.count and printed[0] >= args.count or closed[0]:
            return
        try:
            print(message_to_yaml(msg, truncate=truncate) + '\n---', flush=True)
        except BrokenPipeError:
            closed[0] = True    # raised after spin_once, not from inside the executor
            return
        printed[0] += 1

    tool.node.create_subscription(message_class(type_name), args.topic, on_message,
                                  tool.qos(args.topic))
    end = time.monotonic() + args.duration if args.duration else float('inf')
    while rclpy.ok() and time.monotonic() < end and not (
            args.count and printed[0] >= args.count):
        tool.spin_for(0.1)
        if closed[0]:
            raise BrokenPipeError


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f'must be > 0, got {text}')
    return value


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {text}')
    return value


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    listing, subscribing = (argparse.ArgumentParser(add_help=False) for _ in range(2))
    listing.add_argument('--wait', type=_positive, default=LIST_WAIT_S, metavar='S',
                         help=f'seconds to listen for the graph (default {LIST_WAIT_S:g}), '
                              f'then up to {NAMES_WAIT_S:g} s more for node names not yet '
                              'announced')
    subscribing.add_argument('--wait', type=_positive, default=TOPIC_WAIT_S, metavar='S',
                             help='seconds to wait for a publisher of the topic '
                                  f'(default {TOPIC_WAIT_S:g})')
    sub = p.add_subparsers(dest='command', required=True)
    sub.add_parser('list', parents=[listing],
                   help='nodes; topics with types and publisher/subscriber counts')
    info = sub.add_parser('info', parents=[listing],
                          help="a topic's type, publishers and subscribers with QoS")
    info.add_argument('topic')
    hz = sub.add_parser('hz', parents=[subscribing],
                        help="a topic's receive rate, printed every second")
    hz.add_argument('topic')
    hz.add_argument('--window', type=_positive, default=5.0, metavar='S',
                    help='statistics over the last S seconds (default 5)')
    hz.add_argument('--duration', type=_positive, default=None, metavar='S',
                    help='stop after S seconds (default: until Ctrl-C)')
    echo = sub.add_parser('echo', parents=[subscribing], help="print a topic's messages")
    echo.add_argument('topic')
    echo.add_argument('--count', type=_count, default=None, metavar='N',
                      help='stop after N messages')
    echo.add_argument('--duration', type=_positive, default=None, metavar='S',
                      help='stop after S seconds')
    echo.add_argument('--full', action='store_true',
                      help=f'do not cut strings and arrays at {TRUNCATE} items')
    args = p.parse_args(argv)
    if getattr(args, 'topic', '/').startswith('/') is False:
        args.topic = '/' + args.topic
    return args


COMMANDS = {'list': cmd_list, 'info': cmd_info, 'hz': cmd_hz, 'echo': cmd_echo}


def main(argv=None) -> int:
    args = parse_args(argv)
    # Read by rcl at init, so this is early enough.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    use_fastdds_profile()       # the nodes' profile: its 1-s announcements shorten discovery
    clear_orphaned_shm_ports()  # one a killed node left half-made would hang Introspector()
    tool = Introspector()
    try:
        COMMANDS[args.command](tool, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BrokenPipeError:     # piped into `head`: stop quietly, as a CLI tool should
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    finally:
        tool.close()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
