"""Spin one node the way that holds 1 kHz and still stops cleanly.

docs/design.md, "Set-up and environment": the EventsExecutor is what makes 1 kHz possible on two
cores, and its ``spin()`` ignores SIGINT/SIGTERM in the Jazzy wheel, so we
spin it in slices (``spin_until_future_complete`` with a timeout) on a Future
that our SIGINT/SIGTERM handler completes, and look at our stop flag between
them.

Unlike rclpy's own signal handling (which shuts the context down first), our
SIGINT/SIGTERM handlers only ask the loop to stop: the context is still valid
when :meth:`TeleopNode.on_shutdown` runs, so a node can publish its last
words (hold the slave, zero the force) before it goes. Then it exits 0.

A node with a fixed-rate loop (``TeleopNode.create_loop_timer``) has it ticked
by this main thread between executor events, not by an rclpy timer's thread
(ros.loop_tick says why).

``kill -USR1 <pid>`` prints every thread's Python stack to stderr and the node
goes on: what a node that does not stop, or stalls, is doing.
"""
from __future__ import annotations

import faulthandler
import gc
import os
import signal
import time
from collections.abc import Callable

import rclpy
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.logging import get_logger
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from robo_teleop.config.paths import config_dir
from robo_teleop.ros.base_node import StartupError, TeleopNode
from robo_teleop.ros.fastdds_shm import clear_orphaned_shm_ports

SPIN_TIMEOUT_S = 0.05
EXIT_OK, EXIT_STARTUP_FAILED = 0, 1


FASTDDS_PROFILE_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def use_fastdds_profile(environ=os.environ) -> str:
    """Point Fast DDS at ``config/fastdds_profile.xml`` (why: that file) unless the user
    named a profile of their own; the profile in effect. Before the first participant."""
    return environ.setdefault(FASTDDS_PROFILE_ENV, str(config_dir() / 'fastdds_profile.xml'))


class _StopRequest:
    """SIGINT/SIGTERM handler: sets the flag and completes the Future the spin waits on.

    The Future is what ends a slice at once. The slice's own timeout does not: while the
    node is overloaded (its 1 kHz callbacks take over 1 ms, e.g. on a starved core) the
    EventsExecutor never runs out of ready work and never returns from
    ``spin_until_future_complete(timeout_sec=0.05)``, so a flag alone leaves Ctrl-C
    unheard. Completed from the handler, which Python runs between two callbacks, it
    ends the spin after the callback under way.
    """

    def __init__(self) -> None:
        self.requested = False
        self.future = Future()

    def __call__(self, signum, _frame) -> None:
        self.requested = True
        if not self.future.done():
            self.future.set_result(signum)


def run_node(make_node: Callable[[], TeleopNode], name: str, args=None) -> int:
    """Create the node, spin it until SIGINT/SIGTERM or shutdown, clean up; the exit code."""
    use_fastdds_profile()
    # A C-level handler: it prints even when a thread is stuck in C holding the GIL.
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # Before the participant: one a killed process left half-made would hang it (ros.fastdds_shm).
    for port in clear_orphaned_shm_ports():
        get_logger(name).warning(f'removed /dev/shm/{port}: a Fast DDS port a killed process '
                                 'left half-made (a participant given it would wait forever)')
    stop = _StopRequest()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = make_node()
        # Everything built so far lives as long as the node: keep it out of the
        # collector's full passes, which would otherwise stall a 1 kHz loop.
        gc.freeze()
        executor = EventsExecutor()
        executor.add_node(node)
        # Its DDS threads and the executor's run by now, so they get it too (ros.scheduling).
        node.take_process_scheduling()
        # Events are handled inside the executor (C++) for SPIN_TIMEOUT_S at a time: a
        # spin_once per event costs a third more CPU per message (a return to Python
        # and back for each one). SIGINT/SIGTERM complete stop.future,
        # which ends the slice (_StopRequest says why the timeout alone does not).
        tick = node.take_loop_tick()
        while not stop.requested and rclpy.ok():
            if tick is None:
                executor.spin_until_future_complete(stop.future, timeout_sec=SPIN_TIMEOUT_S)
            elif (wait := tick.due - time.monotonic()) > 0.0:
                # Served up to the loop's next tick: one event, or the wait (ros.loop_tick).
                executor.spin_once(timeout_sec=wait)
            else:
                tick.run()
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
            node.give_back_realtime()
            if rclpy.ok():
                node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return EXIT_OK
