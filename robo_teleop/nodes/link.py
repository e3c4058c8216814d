"""The link between the sites, emulated: delay, jitter, loss and loss bursts, each way.

The master site's topics live under ``site_prefix`` (``/master_site``); the slave site
keeps the graph's names. Forward (master -> slave), for each of ``forward_topics`` the
node reads ``<site_prefix><topic>`` and writes ``<topic>``: it reads
``/master_site/master/pose`` and writes ``/master/pose``. Backward (slave -> master), for
each of ``backward_topics`` it reads ``<topic>`` and writes ``<site_prefix><topic>``:
``/master/force_feedback`` -> ``/master_site/master/force_feedback``. The launch remaps
master_device's carried topics onto the prefixed names (docs/link.md).

Each direction is one :class:`~robo_teleop.core.teleop.link_model.LinkModel` (the
parameters apply to each direction alone: ``delay_ms`` is one way, the round trip is
twice it); a direction's topics share its delay and its loss bursts and keep their
order among themselves unless ``reorder``. Messages go through as raw CDR, never
decoded. A topic is carried once it has a publisher: its type is the publisher's, its
subscription's QoS the one that matches every publisher (best effort for the 1 kHz
streams, reliable for the buttons: ``ros.graph.adapted_qos``), and its publisher offers
the same reliability and durability.

Timing: a 1 kHz loop (``create_loop_timer``) takes what the polled subscriptions hold,
admits each message at the time the middleware received it, and publishes every
message whose due time is within half a period (so a message leaves within +-0.5 ms
of its due time, not 0 to 1 ms late). A message that arrives with its topic's queue
full (``queue_depth``, 0.1 s at 1 kHz) before the loop takes it is lost on the way in,
not by the model: counted as ``<direction>.overflowed``.

Status per direction: delivered, dropped (by the model), bursts, queued, and the delay
applied (receive to publish, ms): mean, p50, p99 over the run (``~/reset_statistics``
restarts them). A direction's target topic with a publisher other than the link is
named under ``bypassed``: something writes the slave site's name directly, around the
link (master_device not remapped).
"""
from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass, field
from operator import itemgetter

from rclpy.clock import Clock, ClockType
from rclpy.expand_topic_name import expand_topic_name
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from robo_teleop.core.math.timing import LatencyHistogram
from robo_teleop.core.teleop.link_model import LinkModel
from robo_teleop.ros.base_node import OK, WARN, StartupError, TeleopNode
from robo_teleop.ros.graph import adapted_qos, message_class
from robo_teleop.ros.params import Param
from robo_teleop.ros.polled import PolledSubscription
from robo_teleop.ros.runner import run_node

NODE_NAME = 'link'
FORWARD, BACKWARD = 'forward', 'backward'
LOOP_PERIOD_S = 0.001
RELEASE_EARLY_S = LOOP_PERIOD_S / 2     # due within half a tick: released at this one
PUBLISH_DEPTH = 10
DISCOVERY_PERIOD_S = 0.5
MAX_DELAY_MS, MAX_JITTER_MS = 2000.0, 500.0
# The delay figures, run-long: 0.1 ms bins up to the longest delay the ranges allow.
HISTOGRAM = {'resolution_s': 1e-4, 'max_s': (MAX_DELAY_MS + MAX_JITTER_MS) * 1e-3 + 0.1}
MODEL_PARAMETERS = ('delay_ms', 'jitter_ms', 'loss', 'burst_ms', 'seed', 'reorder')
# The backward direction's streams: apart from the forward ones, from the same seed.
BACKWARD_SEED_OFFSET = 1 << 32
STALE_RECEIPT_NS = 1_000_000_000        # a receive stamp further back than this is not trusted


@dataclass
class Carried:
    """One topic the link carries one way."""

    direction: str
    topic: str                   # the graph's name, as the parameter gives it
    source: str                  # subscribed
    target: str                  # published
    msg_type: object = None
    subscription: PolledSubscription | None = None
    publisher: object = None
    reliable: bool = False
    publishers: int = 0          # of the source, when last looked
    delivered: int = 0
    bypassed: bool = False       # the target has a publisher other than the link


@dataclass
class Direction:
    """One direction: its model, its delay line and its figures."""

    name: str
    model: LinkModel
    carried: list[Carried] = field(default_factory=list)
    queue: list = field(default_factory=list)      # heap of (due, n, entered, topic, data)
    last_due: float = float('-inf')
    delivered: int = 0
    dropped: int = 0
    bursts: int = 0
    overflowed: int = 0
    last_lost: bool = False
    delay_sum: float = 0.0
    delays: LatencyHistogram = field(default_factory=lambda: LatencyHistogram(**HISTOGRAM))


class Link(TeleopNode):
    """Carries the master site's topics to the slave site and back, through the model."""

    PARAMETERS = (
        Param('delay_ms', 0.0, 'one-way delay of each direction', 'ms',
              range=(0.0, MAX_DELAY_MS)),
        Param('jitter_ms', 0.0, 'half-width of the uniform spread about delay_ms (at most '
              'delay_ms)', 'ms', range=(0.0, MAX_JITTER_MS)),
        Param('loss', 0.0, 'fraction of the messages lost, each direction', '',
              range=(0.0, 1.0)),
        Param('burst_ms', 0.0, 'mean length of a loss burst (Gilbert-Elliott; 0: each '
              'message lost independently)', 'ms', range=(0.0, 10000.0)),
        Param('seed', 0, 'seed of the loss and the jitter: the same seed, the same link',
              range=(0, 2**31 - 1)),
        Param('reorder', False, 'let jitter reorder messages (each its own delay); false: '
              'the delay varies slowly enough that order is kept'),
        Param('forward_topics', ['/master/pose', '/master/buttons', '/master/port_energy'],
              'carried master -> slave: <site_prefix><topic> -> <topic>', read_only=True),
        Param('backward_topics', ['/master/force_feedback', '/slave/port_energy'],
              'carried slave -> master: <topic> -> <site_prefix><topic>', read_only=True),
        Param('site_prefix', '/master_site', "the master site's namespace for the carried "
              'topics', read_only=True),
        Param('queue_depth', 100, 'subscription queue per topic (keep last)', 'messages',
              range=(1, 10000), read_only=True),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        prefix = self._prefix(self.param('site_prefix'))
        forward = self._topics('forward_topics')
        backward = self._topics('backward_topics')
        both = sorted(set(forward) & set(backward))
        if both:
            raise StartupError(f'topics carried both ways: {both}')
        try:
            models = self._models()
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.directions = {FORWARD: Direction(FORWARD, models[0]),
                           BACKWARD: Direction(BACKWARD, models[1])}
        for topic in forward:
            self.directions[FORWARD].carried.append(
                Carried(FORWARD, topic, source=prefix + topic, target=topic))
        for topic in backward:
            self.directions[BACKWARD].carried.append(
                Carried(BACKWARD, topic, source=topic, target=prefix + topic))
        self._depth = self.param('queue_depth')
        self._reorder = self.param('reorder')
        self._order = itertools.count()
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._discovery_timer = self.create_timer(
            DISCOVERY_PERIOD_S, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_loop_timer(LOOP_PERIOD_S, self._tick, steady=True)
        self._discover()

    # -- configuration -------------------------------------------------------------------
    @staticmethod
    def _prefix(prefix: str) -> str:
        prefix = prefix.rstrip('/')
        try:
            ok = prefix.startswith('/') and expand_topic_name(prefix, NODE_NAME, '/') == prefix
        except Exception:   # rclpy raises its own validation errors
            ok = False
        if not ok:
            raise StartupError(f"site_prefix must be an absolute namespace other than '/', "
                               f'such as /master_site, got {prefix!r}')
        return prefix

    def _topics(self, name: str) -> list[str]:
        topics = self.param(name)
        if not isinstance(topics, list) or not all(isinstance(t, str) and t for t in topics):
            raise StartupError(f'{name} must be a list of topic names, got {topics!r}')
        try:
            expanded = [expand_topic_name(t, self.get_name(), self.get_namespace())
                        for t in topics]
        except Exception as exc:   # rclpy raises its own validation errors
            raise StartupError(f'{name}: {exc}') from None
        if len(set(expanded)) != len(expanded):
            raise StartupError(f'{name} names a topic twice: {topics}')
        return expanded

    def _models(self, values: dict | None = None) -> tuple[LinkModel, LinkModel]:
        """The two directions' models from the parameters (or ``values`` of them)."""
        v = values or {name: self.param(name) for name in MODEL_PARAMETERS}
        if v['jitter_ms'] > v['delay_ms']:
            raise ValueError(f"jitter_ms ({v['jitter_ms']:g}) must not exceed delay_ms "
                             f"({v['delay_ms']:g}): a delay cannot be negative")
        kwargs = dict(delay_s=v['delay_ms'] * 1e-3, jitter_s=v['jitter_ms'] * 1e-3,
                      loss=v['loss'], burst_s=v['burst_ms'] * 1e-3, reorder=v['reorder'])
        return (LinkModel(seed=v['seed'], **kwargs),
                LinkModel(seed=v['seed'] + BACKWARD_SEED_OFFSET, **kwargs))

    def validate_parameter(self, name: str, value) -> str | None:
        if name not in MODEL_PARAMETERS:
            return None
        values = {n: self.pending_value(n) for n in MODEL_PARAMETERS}
        if any(v is None for v in values.values()):
            return None                   # still declaring: judged once all are
        try:
            self._models(values)
        except ValueError as exc:
            return str(exc)
        return None

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        if not {p.name for p in params} & set(MODEL_PARAMETERS):
            return
        # A new link from now on; what is on the way keeps its due time, and without
        # reorder nothing leaves before what entered earlier (Direction.last_due).
        forward, backward = self._models()
        self.directions[FORWARD].model = forward
        self.directions[BACKWARD].model = backward
        self._reorder = self.param('reorder')

    # -- discovery -----------------------------------------------------------------------
    def _discover(self) -> None:
        for direction in self.directions.values():
            for carried in direction.carried:
                if carried.subscription is None:
                    self._start(carried)
                else:
                    self._follow_publishers(carried)
                if carried.publisher is not None:
                    carried.bypassed = self.count_publishers(carried.target) > 1

    def _start(self, carried: Carried) -> None:
        infos = self.get_publishers_info_by_topic(carried.source)
        if not infos:
            return                 # no publisher yet: no type, no QoS to match
        types = {i.topic_type for i in infos}
        if len(types) != 1:
            self.reject('topic', f'{carried.source} not carried: it has several types '
                                 f'{sorted(types)}')
            return
        try:
            msg_type = message_class(types.pop())
        except ValueError as exc:
            self.reject('topic', f'{carried.source} not carried: {exc}')
            return
        qos = adapted_qos([i.qos_profile for i in infos], self._depth)
        carried.msg_type = msg_type
        carried.reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        carried.publishers = len(infos)
        carried.publisher = self.create_publisher(msg_type, carried.target, QoSProfile(
            depth=PUBLISH_DEPTH, reliability=qos.reliability, durability=qos.durability))
        carried.subscription = self.create_polled_subscription(
            msg_type, carried.source, qos, raw=True)
        self.get_logger().info(
            f'{carried.direction}: {carried.source} -> {carried.target} '
            f"({'reliable' if carried.reliable else 'best effort'})")

    def _follow_publishers(self, carried: Carried) -> None:
        """Subscribe best effort once a best-effort publisher joins a reliable topic."""
        count = self.count_publishers(carried.source)
        joined, carried.publishers = count > carried.publishers, count
        if not (joined and carried.reliable):
            return
        infos = self.get_publishers_info_by_topic(carried.source)
        qos = adapted_qos([i.qos_profile for i in infos], self._depth)
        if qos.reliability == ReliabilityPolicy.RELIABLE:
            return
        self._take(self.directions[carried.direction], time.monotonic(), time.time_ns())
        self.destroy_polled_subscription(carried.subscription)
        carried.reliable = False
        carried.subscription = self.create_polled_subscription(
            carried.msg_type, carried.source, qos, raw=True)

    # -- the hot path --------------------------------------------------------------------
    def _tick(self) -> None:
        now, now_ns = time.monotonic(), time.time_ns()
        for direction in self.directions.values():
            self._take(direction, now, now_ns)
            self._release(direction, now)

    def _take(self, direction: Direction, now: float, now_ns: int) -> None:
        batch = []
        for carried in direction.carried:
            if carried.subscription is None:
                continue
            taken = carried.subscription.take_all()
            if not taken:
                continue
            if len(taken) >= self._depth:
                direction.overflowed += 1
            for data, info in taken:
                # Entered at the middleware's receive time, on the monotonic clock.
                age_ns = now_ns - (info.get('received_timestamp') or now_ns)
                entered = now - age_ns * 1e-9 if 0 < age_ns < STALE_RECEIPT_NS else now
                batch.append((entered, carried, data))
        if not batch:
            return
        if len(batch) > 1:
            batch.sort(key=itemgetter(0))
        model, queue = direction.model, direction.queue
        for entered, carried, data in batch:
            due = model.admit(entered)
            if due is None:
                direction.dropped += 1
                if not direction.last_lost:
                    direction.bursts += 1
                direction.last_lost = True
                continue
            direction.last_lost = False
            if not self._reorder:
                due = max(due, direction.last_due)     # across a change of parameters too
                direction.last_due = due
            heapq.heappush(queue, (due, next(self._order), entered, carried, data))

    def _release(self, direction: Direction, now: float) -> None:
        queue = direction.queue
        if not queue or queue[0][0] > now + RELEASE_EARLY_S:
            return
        delays = direction.delays
        while queue and queue[0][0] <= now + RELEASE_EARLY_S:
            _, _, entered, carried, data = heapq.heappop(queue)
            carried.publisher.publish(data)
            carried.delivered += 1
            delay = now - entered
            delays.add(delay)
            direction.delay_sum += delay
            direction.delivered += 1

    # -- status --------------------------------------------------------------------------
    def reset_statistics(self) -> None:
        for direction in self.directions.values():
            direction.delays = LatencyHistogram(**HISTOGRAM)
            direction.delay_sum = 0.0
            direction.delivered = direction.dropped = direction.bursts = 0
            direction.overflowed = 0

    def _waiting(self) -> list[str]:
        return [c.source for d in self.directions.values() for c in d.carried
                if c.subscription is None]

    def _bypassed(self) -> list[str]:
        return [c.target for d in self.directions.values() for c in d.carried if c.bypassed]

    def status_values(self) -> dict[str, object]:
        values: dict[str, object] = {
            'delay_ms': self.param('delay_ms'), 'jitter_ms': self.param('jitter_ms'),
            'loss': self.param('loss'), 'burst_ms': self.param('burst_ms'),
            'seed': self.param('seed'), 'reorder': self._reorder,
        }
        for name, d in self.directions.items():
            p50, p99 = d.delays.percentiles((50, 99))
            seen = d.delivered + d.dropped + len(d.queue)
            values.update({
                f'{name}.delivered': d.delivered, f'{name}.dropped': d.dropped,
                f'{name}.loss_measured': d.dropped / seen if seen else 0.0,
                f'{name}.bursts': d.bursts, f'{name}.queued': len(d.queue),
                f'{name}.overflowed': d.overflowed,
                f'{name}.delay_ms_mean': d.delay_sum / d.delivered * 1e3 if d.delivered
                else float('nan'),
                f'{name}.delay_ms_p50': p50 * 1e3, f'{name}.delay_ms_p99': p99 * 1e3,
            })
            for c in d.carried:
                values[f'delivered.{c.target}'] = c.delivered
        values['waiting_for'] = ','.join(self._waiting()) or 'none'
        values['bypassed'] = ','.join(self._bypassed()) or 'none'
        return values

    def status_level(self) -> tuple[int, str]:
        if bypassed := self._bypassed():
            return WARN, f'bypassed: another publisher on {", ".join(bypassed)}'
        if waiting := self._waiting():
            return WARN, f'waiting for publishers of {", ".join(waiting)}'
        return OK, (f"delay {self.param('delay_ms'):g} +- {self.param('jitter_ms'):g} ms, "
                    f"loss {self.param('loss'):g} (bursts {self.param('burst_ms'):g} ms)")


def main(args=None) -> int:
    return run_node(Link, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
