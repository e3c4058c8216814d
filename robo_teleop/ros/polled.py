"""Subscriptions a node reads when it wants to, not through a callback per message.

A 1 kHz input that a node only samples (the latest slave joint state at the
controller's cycle, the latest force at the device's tick) or drains in bulk
(the recorder, every few milliseconds) does not need the executor to wake the
node's thread and call Python for every message: that dispatch is most of what
a message costs a receiver in rclpy. A :class:`PolledSubscription` is an ordinary
subscription of the node (it is in the ROS graph, with its QoS, and DDS queues
its messages as for any other), but no executor dispatches it; the node calls
:meth:`~PolledSubscription.take` / :meth:`~PolledSubscription.take_latest` /
:meth:`~PolledSubscription.take_all` itself.

Each taken message comes with DDS's own timestamps (``source_timestamp``, when
the publisher wrote it, and ``received_timestamp``, when this process's
middleware received it; ns, system clock), which an executor callback in this
rclpy cannot get.
"""
from __future__ import annotations

from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile

Taken = tuple[Any, dict]    # (message, or its CDR bytes when raw; the DDS message info)


def _never_called(_msg) -> None:   # pragma: no cover - no executor dispatches it
    raise AssertionError('a polled subscription is not dispatched by an executor')


class PolledSubscription:
    """A subscription of ``node`` taken from on demand; see the module docstring."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile | int, *,
                 raw: bool = True, event_callbacks=None) -> None:
        entities = getattr(node, '_subscriptions', None)
        if not isinstance(entities, list):
            raise RuntimeError('this rclpy keeps no Node._subscriptions list: '
                               'cannot keep a subscription from the executor')
        self.node = node
        self.msg_type, self.raw = msg_type, raw
        self.subscription = node.create_subscription(
            msg_type, topic, _never_called, qos, raw=raw, event_callbacks=event_callbacks)
        # Taken out of the node's entity list in the same breath: executors collect a
        # node's subscriptions from that list when they next run, so none ever sees this
        # one. Its event handlers (message lost, ...) stay on the node as waitables.
        entities.remove(self.subscription)
        self._handle = self.subscription.handle
        self.topic = self.subscription.topic_name

    def take(self) -> Taken | None:
        """The oldest queued message and its info, or None if there is none."""
        with self._handle:
            return self._handle.take_message(self.msg_type, self.raw)

    def take_latest(self) -> Taken | None:
        """The newest queued message (older ones are discarded), or None."""
        taken = self.take_all()
        return taken[-1] if taken else None

    def take_all(self) -> list[Taken]:
        """Every queued message, oldest first."""
        out = []
        with self._handle:
            while (taken := self._handle.take_message(self.msg_type, self.raw)) is not None:
                out.append(taken)
        return out

    def get_publisher_count(self) -> int:
        """How many publishers this subscription is matched with."""
        return self.subscription.get_publisher_count()

    def destroy(self) -> None:
        """Remove the subscription from the graph (the node's destroy_node does not)."""
        for handler in self.subscription.event_handlers:
            self.node.remove_waitable(handler)
        self.subscription.destroy()
