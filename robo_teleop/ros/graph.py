"""What a node that follows the whole graph needs: message classes by type name, hidden
topics, and the QoS that matches a topic's publishers.

Used by the recorder and ``scripts/ros_introspect.py``.
"""
from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['adapted_qos', 'is_hidden', 'message_class']


def adapted_qos(publisher_qos: list, depth: int) -> QoSProfile:
    """The subscription QoS that matches every publisher (rosbag2's adapt_request_to_offers)."""
    reliable = bool(publisher_qos) and all(
        q.reliability == ReliabilityPolicy.RELIABLE for q in publisher_qos)
    transient = bool(publisher_qos) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


def is_hidden(topic: str) -> bool:
    """A topic ROS tools hide: a name part starts with ``_``.

    >>> is_hidden('/_private/x'), is_hidden('/slave/joint_states')
    (True, False)
    """
    return any(part.startswith('_') for part in topic.split('/'))


def message_class(type_name: str):
    """The Python message class of 'pkg/msg/Type'; ValueError if it is not installed."""
    try:
        package, namespace, name = type_name.split('/')
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f'message type {type_name!r} is not installed') from None
