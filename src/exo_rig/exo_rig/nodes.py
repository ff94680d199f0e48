"""Plumbing shared by the rig's nodes (plant, controller, reference, recorder, bridges). The
pure cores never import rclpy; this module and the node modules do."""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import gc
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException

from exo_rig.contract import DIAGNOSTICS, NS_PER_S
from exo_rig.qos import diagnostics_qos

# ----------------------------------------------------------------------------- config

def default_config_file() -> str:
    """share/exo_rig/config/default.yaml of the installed exo_rig (ament index), else the
    source tree's config/default.yaml."""
    with contextlib.suppress(ImportError, LookupError, ValueError):   # PackageNotFoundError: a KeyError
        from ament_index_python.packages import get_package_share_directory
        path = os.path.join(get_package_share_directory("exo_rig"), "config", "default.yaml")
        if os.path.isfile(path):
            return path
    from exo_rig.config import default_config_path
    return default_config_path("default.yaml")


def load_experiment_config(node, path: str):
    """exo_rig.config.load_config, logging which file."""
    from exo_rig.config import load_config
    path = os.path.expanduser(path)
    cfg = load_config(path)
    node.get_logger().info(f"experiment config: {path}")
    return cfg


# ----------------------------------------------------------------------------- time


# clock_nanosleep(TIMER_ABSTIME) from libc: Python 3.11 has no time.clock_nanosleep.
class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


_clock_nanosleep = _load_clock_nanosleep() if sys.platform.startswith("linux") else None
_TIMER_ABSTIME = 1


def sleep_until_ns(deadline_ns: int) -> None:
    """Sleep until ``time.monotonic_ns() >= deadline_ns`` (an absolute CLOCK_MONOTONIC time),
    by ``clock_nanosleep(TIMER_ABSTIME)`` (GIL released), so the loop's period does not drift
    with the work of each tick; ``time.sleep`` elsewhere than Linux."""
    if _clock_nanosleep is not None:
        ts = _Timespec(deadline_ns // NS_PER_S, deadline_ns % NS_PER_S)
        while _clock_nanosleep(time.CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) \
                == errno.EINTR:
            pass  # a signal: Python runs its handlers when we return; sleep on
        return
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining / NS_PER_S)


# ----------------------------------------------------------------------------- logging


class Throttled:
    """Log at most once per ``period_s`` per key, saying how many were suppressed; cheaply:
    rclpy's ``throttle_duration_sec`` inspects the caller's frame on every call (tens of µs),
    too slow for a condition that can hold on every 2 kHz tick."""

    def __init__(self, logger, period_s: float = 1.0) -> None:
        self.logger = logger
        self.period_ns = int(period_s * NS_PER_S)
        self._next: dict = {}
        self._suppressed: dict = {}

    def __call__(self, key: str, text, level: str = "warning") -> None:
        now = time.monotonic_ns()
        if now < self._next.get(key, 0):
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._next[key] = now + self.period_ns
        n = self._suppressed.pop(key, 0)
        message = text() if callable(text) else text
        if n:
            message += f" (and {n} more like it in the last {self.period_ns / NS_PER_S:g} s)"
        # One call site per severity: rclpy refuses a call site whose severity changes.
        if level == "info":
            self.logger.info(message)
        else:
            self.logger.warning(message)


class GcPauses:
    """Counts the garbage collector's runs and its longest pause [ns] (it stops every thread
    that needs the GIL while it runs)."""

    def __init__(self) -> None:
        self.collections = 0
        self.max_ns = 0
        self._start = 0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._start = time.monotonic_ns()
        else:
            self.collections += 1
            self.max_ns = max(self.max_ns, time.monotonic_ns() - self._start)


def start_loop_thread(period_ns: int) -> None:
    """Call in a node's own loop thread just before its first period: start-up objects go out
    of the collector's way (shorter pauses per tick), and the loop, which wakes every period
    and must get the GIL at once, gets it within a fifth of a period (by default a thread
    that holds it, a callback in the executor thread, keeps it up to 5 ms)."""
    gc.collect()
    gc.freeze()
    sys.setswitchinterval(min(sys.getswitchinterval(), period_ns / NS_PER_S / 5))


# ----------------------------------------------------------------------------- scheduling


_RECEPTION_THREAD = "dds.shm."       # Fast DDS names them dds.shm.<port>
_WATCHDOG_THREAD = "dds.shm.wdog"


def apply_realtime_priority(node, priority: int, reception_priority: int = 0,
                            applies: bool = True) -> int:
    """Real-time scheduling of a rig node (parameters REALTIME_PRIORITY, RECEPTION_PRIORITY,
    docs/REALTIME.md), once the node exists (its middleware threads start with it): every
    thread on SCHED_FIFO ``priority`` (later threads inherit it), the shared-memory reception
    threads on ``reception_priority``; 0 leaves them as they are; ``applies`` false
    (lockstep): nothing. Returns the ``priority`` granted (0 = none)."""
    if not applies:
        return 0
    log = node.get_logger()
    try:
        if priority > 0:
            for tid in os.listdir("/proc/self/task"):
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
            log.info(f"threads on SCHED_FIFO priority {priority}")
    except (OSError, AttributeError) as exc:
        log.warning(f"realtime_priority {priority} not granted ({exc}): normal scheduling")
        return 0
    if reception_priority > 0:
        try:
            raised = 0
            for tid in os.listdir("/proc/self/task"):
                try:
                    with open(f"/proc/self/task/{tid}/comm") as f:
                        name = f.read().strip()
                except OSError:
                    continue   # the thread ended meanwhile
                if name.startswith(_RECEPTION_THREAD) and name != _WATCHDOG_THREAD:
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO,
                                          os.sched_param(reception_priority))
                    raised += 1
            log.info(f"{raised} shared-memory reception threads on SCHED_FIFO priority "
                     f"{reception_priority}")
        except (OSError, AttributeError) as exc:
            log.warning(f"reception_priority {reception_priority} not granted ({exc})")
    return priority


# ----------------------------------------------------------------------------- diagnostics

OK, WARN = DiagnosticStatus.OK, DiagnosticStatus.WARN


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def diagnostic_status(name: str, hardware_id: str, level, message: str,
                      values: Mapping[str, Any]) -> DiagnosticStatus:
    """A DiagnosticStatus; ``values`` become KeyValue pairs (floats with 6 digits)."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=_fmt(v)) for k, v in values.items()])


def diagnostics_timer(node, period_s: float, statuses: Callable[[], list]) -> tuple:
    """/diagnostics of a rig node: every ``period_s`` of the steady clock (so on sim time
    too) the statuses ``statuses()`` returns. Returns (the publisher, the function that
    publishes one array, e.g. a run's final status)."""
    publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS, diagnostics_qos())

    def publish() -> None:
        array = DiagnosticArray()
        array.header.stamp = node.get_clock().now().to_msg()
        array.status = statuses()
        publisher.publish(array)

    node.create_timer(period_s, publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return publisher, publish


def command_diagnostics(gate, safe_state: bool, ok_text: str = "commands applied") -> tuple:
    """(level, message, key/values) of the valve commands through the CommandGate ``gate``,
    with the keys docs/BRIDGE_CONTRACT.md asks of a bridge's /diagnostics."""
    c = gate.counts
    values = {
        "safe_state": safe_state, "safe_state_entries": c["safe_state_entries"],
        "command_timeout_s": gate.command_timeout_s, "delta_p_limit_bar": list(gate.limits),
        "commands_received": c["received"], "commands_accepted": c["accepted"],
        "commands_rejected": c["rejected"],
        **{f"rejected_{k}": v for k, v in gate.rejected.items()},
        "commands_clipped": c["clipped"], "commands_late": c["late"],
        "commands_repeated": c["repeated"],
    }
    if safe_state:
        return WARN, "safe state: no recent valve command (delta_p = 0)", values
    if c["rejected"]:
        return WARN, f"{c['rejected']} commands rejected", values
    return OK, ok_text, values


def percentiles(values: Sequence[float], qs: Iterable[float]) -> list:
    """Nearest-rank percentiles of ``values`` (NaN for an empty sequence)."""
    data = sorted(values)
    n = len(data)
    return [data[min(n - 1, max(0, math.ceil(q / 100.0 * n) - 1))] if n else math.nan for q in qs]


# ----------------------------------------------------------------------------- batches


class DrainedGroup(CallbackGroup):
    """The callback group of :func:`drained_subscription`: never ready, so that rclpy's
    SingleThreadedExecutor leaves these subscriptions out of its wait set. The EventsExecutor
    does not honour callback groups: never add a node with such subscriptions to one."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def _never_called(_message) -> None:
    raise AssertionError("a drained subscription's message reached an executor")


def drained_subscription(node, msg_type, topic: str, qos, group: DrainedGroup):
    """A raw subscription that no executor delivers: its owner takes what has arrived, in
    batches, with ``sub.handle.take_message(msg_type, True)``, which returns (CDR bytes,
    info) or None when nothing is left; ``info["received_timestamp"]`` is the middleware's
    receive time [ns, system clock]. A callback per message wakes a process for every
    message; batches every 10 ms took the recorder's 4000 messages a second from 47 to 26 %
    of a core (docs/BAGS.md)."""
    return node.create_subscription(msg_type, topic, _never_called, qos, raw=True,
                                    callback_group=group)


# ----------------------------------------------------------------------------- main()


def make_executor(context=None):
    """The EventsExecutor: 2 kHz callbacks at a fraction of the CPU of the
    SingleThreadedExecutor (docs/TOPICS.md). Spin it with :func:`spin`."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin(executor, stop: threading.Event | None = None) -> None:
    """Spin until the context shuts down (or ``stop`` is set).

    A loop of ``spin_once(timeout)``: with the rclpy 7.1 wheels, ``EventsExecutor.spin()``
    (and ``spin_until_future_complete``) busy-loop at 65-100 % of a core, dispatch nothing
    when called from a second thread and ignore shut-down, while ``spin_once`` blocks
    properly, dispatches at 2 kHz (about 30 % of a core) and wakes up on shut-down.
    """
    context = executor.context
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        while context.ok() and not (stop is not None and stop.is_set()):
            executor.spin_once(timeout_sec=0.1)


def spin_in_thread(executor, stop: threading.Event | None = None,
                   name: str = "executor") -> threading.Thread:
    """:func:`spin` in a daemon thread (after setting ``stop``, ``executor.wake()`` ends it at
    once)."""
    thread = threading.Thread(target=spin, args=(executor, stop), name=name, daemon=True)
    thread.start()
    return thread


def close_executor(executor, thread: threading.Thread | None = None, *nodes) -> None:
    """Tear down what :func:`spin_in_thread` started (after the caller has set its stop event
    or shut its context down): join the thread, destroy ``nodes`` (None: no node), shut the
    executor down."""
    if thread is not None:
        executor.wake()
        thread.join(timeout=2.0)
    for node in nodes:
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
    executor.shutdown(timeout_sec=1.0)


def run_node(make_node: Callable[[], Any], args=None, own_loop: bool = False) -> int:
    """``main()`` of a rig node, with a clean shut-down on SIGINT/SIGTERM. With ``own_loop``
    the executor spins in a second thread and the main thread runs ``node.run()`` (the
    plant's and the bridge's loop). Returns the process exit code (1 if the node failed)."""
    rclpy.init(args=args)
    node = None
    executor = make_executor()
    stop = threading.Event()
    thread = None
    try:
        node = make_node()
        executor.add_node(node)
        # Start-up objects (modules, parameters, the model) out of the collector's way: a
        # full collection then walks only what the run itself allocates.
        gc.collect()
        gc.freeze()
        if own_loop:
            thread = spin_in_thread(executor, stop=stop)
            node.run()
        else:
            spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - report why the node died, then exit non-zero
        if not executor.context.ok():
            return 0  # shut down (SIGINT) while publishing: a normal stop
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger("exo")
        logger.fatal(f"{type(exc).__name__}: {exc}")
        if os.environ.get("EXO_TRACEBACK"):
            import traceback
            traceback.print_exc()
        return 1
    finally:
        stop.set()
        close_executor(executor, thread, node)
        rclpy.try_shutdown()
    return 0
