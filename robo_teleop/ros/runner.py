"""Spin one node the way that holds 1 kHz here and still stops cleanly.

DESIGN.md section 5: the EventsExecutor is what makes 1 kHz possible on two
cores, and its ``spin()`` ignores SIGINT/SIGTERM in the Jazzy wheel, so we
spin it in a ``spin_once`` loop: SIGINT then raises KeyboardInterrupt and
SIGTERM ExternalShutdownException, and the process exits 0.
"""
from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.logging import get_logger

from robo_teleop.ros.base_node import StartupError, TeleopNode

SPIN_TIMEOUT_S = 0.1
EXIT_OK, EXIT_STARTUP_FAILED = 0, 1


def run_node(make_node: Callable[[], TeleopNode], name: str, args=None) -> int:
    """Create the node, spin it until shutdown, clean up; return the exit code."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, ParameterException, InvalidParameterValueException,
            ValueError) as exc:
        if node is not None:
            raise
        # Bad configuration: one clear line, no traceback, non-zero exit.
        get_logger(name).fatal(f'cannot start: {exc}')
        return EXIT_STARTUP_FAILED
    finally:
        if node is not None:
            node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return EXIT_OK
