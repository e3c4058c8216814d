"""What every robo_teleop node shares: declared parameters, status, rejections.

A node subclasses :class:`TeleopNode`, lists its :class:`Param` rows in
``PARAMETERS``, overrides :meth:`status_values` (key -> value shown on
``/teleop/status``) and calls :meth:`reject` for every bad input it refuses
(docs/design.md, "Bad input and faults": a clear error, logged once per burst, counted on the
status topic, nothing changed).
"""
from __future__ import annotations

import functools
import threading
import time
from collections import Counter
from collections.abc import Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from std_srvs.srv import Trigger

from robo_teleop.ros.cdr import (
    encode_diagnostic_status,
)
from robo_teleop.ros.loop_tick import LoopTick
from robo_teleop.ros.params import (
    Param,
    check_parameter,
    declare_parameters,
    unknown_overrides,
)
from robo_teleop.ros.polled import PolledSubscription
from robo_teleop.ros.qos import RELIABLE_QOS
from robo_teleop.ros.scheduling import (
    DEADLINE_PERIOD_NS,
    MACHINE_IDLE_FLOOR,
    MAX_BUDGET,
    MAX_PRIORITY,
    REALTIME_GRACE_S,
    REALTIME_WINDOW_S,
    CpuShareWatch,
    adopt_new_threads,
    check_budget,
    machine_cpu_times,
    process_scheduling,
    set_realtime_priority,
)

STATUS_TOPIC = 'teleop/status'
STATUS_PERIOD_S = 0.1   # 10 Hz, docs/design.md, "Interfaces"
BURST_S = 1.0           # a rejection burst is logged once per this interval

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

# Every node's: the scheduling of its process when run by its executable (ros.scheduling).
REALTIME_PRIORITY = Param(
    'realtime_priority', 0, 'SCHED_FIFO priority of the node\'s process when run by its '
    'executable (0: the normal scheduler); needs root or an rtprio limit, else a warning',
    range=(0, MAX_PRIORITY))
REALTIME_BUDGET = Param(
    'realtime_budget', 0.0, 'with a realtime_priority, the main thread\'s share of every '
    f'{DEADLINE_PERIOD_NS // 1000} us under SCHED_DEADLINE (0.05-0.9; 0: SCHED_FIFO like '
    'the other threads)', unit='CPU', range=(0.0, MAX_BUDGET))


class StartupError(RuntimeError):
    """A node cannot start (bad config, bad parameter): the message says why."""


class TeleopNode(Node):
    """Base of every node in the graph (not a node of its own)."""

    PARAMETERS: Sequence[Param] = ()

    def __init_subclass__(cls, **kwargs) -> None:
        # A node that refuses to start (StartupError, a bad parameter) has a live rcl node,
        # publishers and timers by then: in a process of its own that ends with it, but
        # in-process (tests, several nodes in one process) it would linger in the graph and
        # be destroyed by the collector whenever, maybe after its context is shut down.
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get('__init__')
        if init is None:
            return

        @functools.wraps(init)
        def destroyed_on_failure(self, *args, **kw) -> None:
            try:
                init(self, *args, **kw)
            except BaseException:
                self._destroy_after_failed_start()
                raise

        cls.__init__ = destroyed_on_failure

    def _destroy_after_failed_start(self) -> None:
        # Once, from the innermost constructor that failed; nothing to destroy if the
        # rcl node itself was never made.
        if self.__dict__.get('_start_failed') or not self.__dict__.get('_rcl_node_made'):
            return
        self._start_failed = True
        try:
            self.destroy_node()
        except Exception:   # noqa: BLE001 - the start's own error is the one to report
            pass

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._rcl_node_made = True
        params = (REALTIME_PRIORITY, REALTIME_BUDGET, *self.PARAMETERS)
        self._param_specs = {p.name: p for p in params}
        self._pending: dict[str, object] = {}          # the set being checked (pending_value)
        self.rejections: Counter[str] = Counter()
        self._last_logged: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._last_reason = ''
        # reject() may be called from a worker thread (trajectory_generator's planner).
        self._reject_lock = threading.Lock()
        self._polled: list[PolledSubscription] = []
        self._fixed_rate_timer: Timer | None = None   # create_loop_timer's, till run_node takes it
        # Only a node that is its process's (run_node says so) sets the process's scheduling.
        self._owns_process = False
        self._scheduling_note = ''     # why it is not what realtime_priority asks, if so
        self._cpu_watch: CpuShareWatch | None = None   # while under SCHED_FIFO
        self._budget = 0.0             # the main thread's SCHED_DEADLINE budget, if any
        self._budget_refused = 0.0     # the budget the kernel had no room for, asked again
        # Registered before declaring, so --params-file values are checked too.
        self.add_on_set_parameters_callback(self._on_set_parameters)
        declare_parameters(self, params)
        unknown = unknown_overrides(self)
        if unknown:
            # rclpy would ignore them: a misspelt key must not silently mean the default.
            raise StartupError(f'{node_name}: unknown parameter(s) {", ".join(unknown)} '
                               f'(not declared by this node; see docs/configuration.md)')
        self._status_pub = self.create_publisher(DiagnosticArray, STATUS_TOPIC, RELIABLE_QOS)
        self._status_timer = self.create_timer(STATUS_PERIOD_S, self._publish_status)
        if type(self).reset_statistics is not TeleopNode.reset_statistics:
            self.create_service(Trigger, '~/reset_statistics', self._srv_reset_statistics)

    # -- parameters ---------------------------------------------------------
    def param(self, name: str):
        """The current value of a declared parameter."""
        return self.get_parameter(name).value

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        self._pending = {p.name: p.value for p in params}
        try:
            return self._check_and_set(params)
        finally:
            self._pending = {}

    def _check_and_set(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = self._param_specs.get(p.name)
            reason = check_parameter(spec, p) if spec else None
            if reason is None and p.name == REALTIME_BUDGET.name:
                reason = check_budget(p.value)
            if reason is None and spec is not None:
                reason = self.validate_parameter(p.name, p.value)
            if reason:
                self.reject('parameter', reason)
                return SetParametersResult(successful=False, reason=reason)
        new = {p.name: p.value for p in params
               if p.name in (REALTIME_PRIORITY.name, REALTIME_BUDGET.name)}
        if new and self._owns_process:
            # Applied here, once every value passed: a refusal must refuse the set.
            priority = new.get(REALTIME_PRIORITY.name, self.param(REALTIME_PRIORITY.name))
            budget = new.get(REALTIME_BUDGET.name, self.param(REALTIME_BUDGET.name))
            try:
                self._apply_realtime_priority(priority, budget)
            except OSError as exc:
                reason = f'{self._scheduling_asked(priority, budget)} refused by the OS: ' \
                    f'{exc.strerror or exc}'
                self.reject('parameter', reason)
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def validate_parameter(self, name: str, value) -> str | None:
        """Node-specific check of a new parameter value; the reason it is refused, or None."""
        return None

    def pending_value(self, name: str):
        """For ``validate_parameter``: the value ``name`` has if the set being checked
        succeeds (the set's own, else the current one; None while not declared), so
        parameters that must agree are checked together, whichever the set changes."""
        if name in self._pending:
            return self._pending[name]
        return self.param(name) if self.has_parameter(name) else None

    # -- inputs -------------------------------------------------------------
    def create_polled_subscription(self, msg_type, topic: str, qos, **kwargs
                                   ) -> PolledSubscription:
        """A subscription this node takes from itself (ros.polled), raw by default."""
        polled = PolledSubscription(self, msg_type, topic, qos, **kwargs)
        self._polled.append(polled)
        return polled

    def destroy_polled_subscription(self, polled: PolledSubscription) -> None:
        self._polled.remove(polled)
        polled.destroy()

    # -- the loop -----------------------------------------------------------
    def create_loop_timer(self, period_s: float, callback, *, steady: bool = False):
        """The node's fixed-rate loop: an rclpy timer (on the node's clock, or the
        steady clock with ``steady``), which :func:`ros.runner.run_node` replaces with
        a :class:`ros.loop_tick.LoopTick` on the main thread (why: that module)."""
        clock = Clock(clock_type=ClockType.STEADY_TIME) if steady else None
        timer = self.create_timer(period_s, callback, clock=clock)
        # On sim time the loop follows /clock: only the rclpy timer does.
        follows_sim_time = not steady and self.get_parameter('use_sim_time').value
        self._fixed_rate_timer = None if follows_sim_time else timer
        return timer

    def take_loop_tick(self) -> LoopTick | None:
        """For the runner: the loop as a LoopTick, its rclpy timer destroyed; None for a
        node without one (or whose loop follows sim time)."""
        timer, self._fixed_rate_timer = self._fixed_rate_timer, None
        if timer is None:
            return None
        tick = LoopTick(timer.timer_period_ns * 1e-9, timer.callback)   # before destroy
        self.destroy_timer(timer)
        return tick

    def take_process_scheduling(self) -> None:
        """For the runner, once the node's threads run: the process is this node's, so
        apply ``realtime_priority`` and ``realtime_budget`` (now and on every set).
        Refused, the node warns and runs under the normal scheduler, as ros2_control's
        controller manager does; a budget the machine has no room for, under SCHED_FIFO."""
        self._owns_process = True
        priority = self.param(REALTIME_PRIORITY.name)
        budget = self.param(REALTIME_BUDGET.name)
        try:
            self._apply_realtime_priority(priority, budget)
        except PermissionError as exc:
            self._refused_realtime(priority, budget, exc)
        except OSError as exc:
            # The machine's deadline bandwidth is full (EBUSY): the process still gets
            # what realtime_priority alone asks for.
            if not (priority and budget) or not self._fifo_instead(priority, budget, exc):
                self._refused_realtime(priority, budget, exc)

    def _fifo_instead(self, priority: int, budget: float, exc: OSError) -> bool:
        try:
            self._apply_realtime_priority(priority)
        except OSError:
            return False
        self._scheduling_note = f'realtime_budget {budget:g} refused: {exc.strerror}'
        self._budget_refused = budget
        self.get_logger().warning(
            f'{self._scheduling_note}; the main thread runs under SCHED_FIFO {priority} '
            'like the others until there is room (asked again every '
            f'{REALTIME_WINDOW_S:g} s; lower realtime_budget, or set it 0 for FIFO)')
        return True

    def _ask_budget_again(self) -> None:
        # The bandwidth another graph (or one just stopped) held may have come free.
        budget, priority = self._budget_refused, self.param(REALTIME_PRIORITY.name)
        try:
            self._apply_realtime_priority(priority, budget)
        except OSError:
            return
        self.get_logger().info(f'realtime_budget {budget:g} granted now: the main thread '
                               'runs under SCHED_DEADLINE')

    def _refused_realtime(self, priority: int, budget: float, exc: OSError) -> None:
        self._scheduling_note = f'{self._scheduling_asked(priority, budget)} refused: ' \
            f'{exc.strerror or exc}'
        self.get_logger().warning(
            f'{self._scheduling_note}; running under the normal scheduler, where '
            '1 kHz on a small machine is out of reach. Allow it (root, CAP_SYS_NICE, '
            f'or an rtprio limit: ulimit -r {priority}) or set realtime_priority 0.')

    @staticmethod
    def _scheduling_asked(priority: int, budget: float) -> str:
        asked = f'realtime_priority {priority}'
        return asked + (f' with realtime_budget {budget:g}' if priority and budget else '')

    def _apply_realtime_priority(self, priority: int, budget: float = 0.0) -> None:
        # Raises OSError with nothing changed; under SCHED_FIFO, the CPU watch starts. A
        # deadline main thread gets no more than its budget, and the kernel admits budgets
        # only while they leave the machine its share: the machine's idle time then tells
        # nothing of this process (normal processes that spin take it), its own share does.
        set_realtime_priority(priority, budget=budget)
        self._budget = budget if priority else 0.0
        self._budget_refused = 0.0
        self._scheduling_note = ''
        self._cpu_watch = (CpuShareWatch(
            idle_floor=0.0 if budget else MACHINE_IDLE_FLOOR, grace_s=REALTIME_GRACE_S,
            start=(time.monotonic(), time.process_time(), machine_cpu_times()))
            if priority else None)

    def _check_cpu_share(self) -> None:
        # The real-time process that takes more than its share gives the priority back
        # rather than starve the machine (ros.scheduling says why). Judged once a window,
        # not at every status: reading /proc/stat is a syscall the 1 kHz thread pays for.
        watch, now = self._cpu_watch, time.monotonic()
        if watch is None or now < watch.due:
            return
        if self._budget:
            adopt_new_threads(self.param(REALTIME_PRIORITY.name))
        elif self._budget_refused:
            self._ask_budget_again()
            if self._budget:
                return                 # a new watch, from its grace
        if not watch.over(now, time.process_time(), machine_cpu_times()):
            return
        self._cpu_watch = None
        set_realtime_priority(0)
        priority = self.param(REALTIME_PRIORITY.name)
        self._scheduling_note = f'realtime_priority {priority} given back: {watch.reason}'
        self.get_logger().warning(
            f'{self._scheduling_note} (over {watch.limit * 100:.0f} % of a core or under '
            f'{watch.idle_floor * 100:.0f} % idle, {watch.windows * watch.window_s:g} s in '
            'a row): under SCHED_FIFO that starves the normal processes; running under the '
            'normal scheduler (set realtime_priority again to retry)')

    def give_back_realtime(self) -> None:
        """For the runner, at the stop: shut down under the normal scheduler."""
        if self._owns_process and self._cpu_watch is not None:
            self._cpu_watch = None
            set_realtime_priority(0)

    def destroy_node(self) -> None:
        # Not on the node's own list, so not destroyed by it (none yet if the start failed).
        for polled in getattr(self, '_polled', ()):
            polled.destroy()
        self._polled = []
        super().destroy_node()

    # -- run-long statistics ------------------------------------------------
    def reset_statistics(self) -> None:
        """Restart the node's run-long timing figures. A node that keeps such figures
        overrides it, and then offers ``~/reset_statistics`` (std_srvs/Trigger)."""

    def _srv_reset_statistics(self, request: Trigger.Request, response: Trigger.Response
                              ) -> Trigger.Response:
        self.reset_statistics()
        response.success, response.message = True, 'timing statistics restarted'
        return response

    # -- bad input ----------------------------------------------------------
    def reject(self, source: str, reason: str) -> None:
        """Count and report one refused input; log the first of each burst."""
        with self._reject_lock:
            self.rejections[source] += 1
            self._last_reason = f'{source}: {reason}'
            now = time.monotonic()
            if now - self._last_logged.get(source, -1e9) >= BURST_S:
                more = self._suppressed.pop(source, 0)
                tail = f' ({more} more since the last report)' if more else ''
                self.get_logger().warning(f'rejected {source}: {reason}{tail}')
                self._last_logged[source] = now
            else:
                self._suppressed[source] += 1

    # -- status -------------------------------------------------------------
    def status_values(self) -> dict[str, object]:
        """Key/values for /teleop/status; nodes extend this."""
        return {}

    def status_level(self) -> tuple[int, str]:
        """(level, message) for /teleop/status; nodes override when they hold or fault."""
        return OK, 'running'

    def _publish_status(self) -> None:
        self._check_cpu_share()
        level, message = self.status_level()
        with self._reject_lock:
            rejections = dict(self.rejections)
        scheduling = process_scheduling()
        if self._scheduling_note:
            scheduling += f' ({self._scheduling_note})'
        values = {**self.status_values(), 'scheduling': scheduling,
                  'rejected_total': sum(rejections.values())}
        values.update({f'rejected.{k}': v for k, v in rejections.items()})
        if self._last_reason:
            values['last_rejection'] = self._last_reason
        # As CDR bytes: message objects would cost the 1 kHz thread this runs on a cycle.
        self._status_pub.publish(encode_diagnostic_status(
            self.get_clock().now().nanoseconds, level, self.get_fully_qualified_name(), message,
            'robo_teleop', [(k, _fmt(v)) for k, v in values.items()]))

    def on_shutdown(self) -> None:
        """Called once before destroy_node: hold, zero forces, close files."""


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
