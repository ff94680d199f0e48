"""rclpy helpers shared by the rig's nodes (plant, controller, reference, recorder, bridges).

The pure cores (``exo_rig.config``, ``exo_sim.plant``, ``exo_control.*``,
``exo_tools.trajectories``) never import rclpy; this module and the node modules do.
What lives here:

- the QoS of every topic of docs/TOPICS.md (one place, so nodes and tests agree),
- integer-nanosecond time stamps (stamps are matched exactly, never as floats),
- a sleep until an absolute CLOCK_MONOTONIC deadline (``clock_nanosleep`` with
  ``TIMER_ABSTIME``; Python 3.11 has no ``time.clock_nanosleep``, so it is called from libc),
- parameter declaration with descriptors (description with units, range, read-only),
- the experiment config file: the ``config_file`` parameter and its default,
- DiagnosticStatus construction, ``main()`` plumbing around the EventsExecutor.

The CDR codec of the messages the nodes publish and take raw is ``exo_rig.codec``
(pure Python, shared with the bags).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import math
import os
import sys
import threading
import time
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from exo_rig.codec import NS_PER_S

# ----------------------------------------------------------------------------- QoS
# docs/TOPICS.md. Every stream is reliable: a lost JointState or ValveCommand is a lost tick.


# What a run of the rig records (the recorder's default topics; the plant waits for a recorder
# to subscribe to each of them before its first sample).
RIG_TOPICS = ("/joint_states", "/valve_command", "/controller_state", "/reference",
              "/plant_diagnostics", "/diagnostics")


def stream_qos(depth: int = 100) -> QoSProfile:
    """joint_states, valve_command, controller_state, plant_diagnostics, clock."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def reference_qos(depth: int = 10) -> QoSProfile:
    """reference: transient local, so a late (or restarted) controller gets the windows."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def diagnostics_qos() -> QoSProfile:
    """/diagnostics (1 Hz)."""
    return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


# ----------------------------------------------------------------------------- time


def stamp_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(t_ns, NS_PER_S)


def seconds_to_ns(t_s: float) -> int:
    """Seconds (a config or parameter value) to integer nanoseconds, rounded."""
    return int(round(t_s * NS_PER_S))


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
    """Sleep until ``time.monotonic_ns() >= deadline_ns`` (an absolute CLOCK_MONOTONIC time).

    Uses ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (the GIL is released while it
    sleeps), so the loop's period does not drift with the work done in each tick. Returns at
    once if the deadline has passed. Elsewhere than Linux it falls back to ``time.sleep``.
    """
    if _clock_nanosleep is not None:
        ts = _Timespec(deadline_ns // NS_PER_S, deadline_ns % NS_PER_S)
        while _clock_nanosleep(time.CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) \
                == errno.EINTR:
            pass  # a signal: Python runs its handlers when we return; sleep on
        return
    remaining = deadline_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(remaining / NS_PER_S)


# ----------------------------------------------------------------------------- parameters


def declare(node, name: str, default: Any, description: str, *,
            read_only: bool = False, range_: Optional[Sequence[float]] = None,
            constraints: str = "") -> Any:
    """Declare a parameter with a descriptor and return its value (override or default).

    ``range_`` = (lo, hi) becomes a floating-point or integer range (inclusive) that rclpy
    enforces on every later set; ``constraints`` is free text shown by
    ``ros2 param describe``.
    """
    desc = ParameterDescriptor(name=name, description=description, read_only=read_only,
                               additional_constraints=constraints)
    if range_ is not None:
        lo, hi = range_
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    if isinstance(default, (list, tuple)) and not default:
        raise ValueError(f"parameter {name}: an empty default has no type")
    # `-p duration_s:=30` arrives as an integer: accept it for a float parameter.
    overrides = getattr(node, "_parameter_overrides", {})
    given = overrides.get(name)
    if given is not None and isinstance(default, float) and not isinstance(default, bool):
        from rclpy.parameter import Parameter
        if given.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
    elif given is not None and isinstance(default, (list, tuple)) and default \
            and isinstance(default[0], float):
        from rclpy.parameter import Parameter
        if given.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                        [float(v) for v in given.value])
    return node.declare_parameter(name, default, desc).value


def declare_config_file(node) -> str:
    """The ``config_file`` parameter of every rig node (read-only): the experiment config
    (model, controller, reference, experiment), loaded with ``exo_rig.config.load_config``."""
    path = declare(node, "config_file", default_config_file(),
                   "experiment configuration file (YAML, exo_rig.config layout): model, "
                   "controller gains, reference, experiment timing; default: the installed "
                   "share/exo_rig/config/default.yaml", read_only=True)
    return os.path.expanduser(path)


def default_config_file() -> str:
    """share/exo_rig/config/default.yaml of the installed exo_rig (ament index), else the
    source tree's config/default.yaml."""
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
        try:
            path = os.path.join(get_package_share_directory("exo_rig"), "config", "default.yaml")
            if os.path.isfile(path):
                return path
        except (PackageNotFoundError, ValueError, KeyError, LookupError):
            pass
    except ImportError:
        pass
    from exo_rig.config import default_config_path
    return default_config_path("default.yaml")


def load_experiment_config(node, path: str):
    """Load the experiment config (exo_rig.config.load_config), logging which file."""
    from exo_rig.config import load_config
    cfg = load_config(path)
    node.get_logger().info(f"experiment config: {path}")
    return cfg


# ----------------------------------------------------------------------------- logging


class Throttled:
    """Log at most once per ``period_s`` per key, cheaply.

    rclpy's ``throttle_duration_sec`` inspects the caller's frame on every call (tens of
    microseconds or more), too slow for a condition that can hold on every 2 kHz tick. This
    checks a monotonic clock first and only then calls the logger; the message says how
    many were suppressed.
    """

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
        elif level == "error":
            self.logger.error(message)
        else:
            self.logger.warning(message)


class GcPauses:
    """Counts the garbage collector's runs and its longest pause [ns] in this process (the
    collector stops every thread that needs the GIL while it runs)."""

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


# ----------------------------------------------------------------------------- scheduling


def declare_writer_depth(node) -> int:
    """Parameter ``writer_depth`` (read-only) of the nodes that publish the 2 kHz streams."""
    return declare(node, "writer_depth", 2000,
                   "history kept by the node's stream publishers: how many samples a reliable "
                   "subscriber that fell behind (a busy recorder) can still have repeated "
                   "(2000 = 1 s at 2 kHz); subscriptions keep qos_depth",
                   range_=(1, 1_000_000), read_only=True)


def declare_realtime_priority(node, applies: bool = True) -> int:
    """Parameter ``realtime_priority`` (read-only): > 0 puts every thread of the process
    under SCHED_FIFO with that priority, as a rig computer would run its control loop, so
    that other processes do not delay the 2 kHz path. It needs the right to (root or
    CAP_SYS_NICE); without it the node warns and runs on normal scheduling. With
    ``applies`` false (lockstep: timing does not matter there) it is declared but ignored."""
    priority = declare(node, "realtime_priority", 0,
                       "SCHED_FIFO priority of the node's threads (1-98; 0 = normal "
                       "scheduling; ignored in lockstep)", range_=(0, 98), read_only=True)
    if priority > 0 and not applies:
        return 0
    if priority > 0:
        try:
            for tid in os.listdir("/proc/self/task"):
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            node.get_logger().warning(f"realtime_priority {priority} not granted ({exc}): "
                                      "normal scheduling")
            return 0
        node.get_logger().info(f"threads on SCHED_FIFO priority {priority}")
    return priority


# ----------------------------------------------------------------------------- diagnostics

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN,
                          DiagnosticStatus.ERROR, DiagnosticStatus.STALE)


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def diagnostic_status(name: str, hardware_id: str, level, message: str,
                      values: Mapping[str, Any]) -> DiagnosticStatus:
    """A DiagnosticStatus; ``values`` become KeyValue pairs (floats with 6 digits)."""
    if isinstance(level, int):
        level = bytes([level])
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=_fmt(v)) for k, v in values.items()])


def percentiles(values: Sequence[float], qs: Iterable[float]) -> list:
    """Nearest-rank percentiles of ``values`` (NaN for an empty sequence)."""
    data = sorted(values)
    n = len(data)
    out = []
    for q in qs:
        if n == 0:
            out.append(math.nan)
        else:
            out.append(data[min(n - 1, max(0, int(math.ceil(q / 100.0 * n)) - 1))])
    return out


# ----------------------------------------------------------------------------- main()


def make_executor(context=None):
    """The EventsExecutor (rclpy.experimental): 2 kHz callbacks at a fraction of the CPU of
    the SingleThreadedExecutor (measured on the project's machines: docs/TOPICS.md). Spin it
    with :func:`spin`."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin(executor, context=None, stop: Optional[threading.Event] = None,
         period_s: float = 0.1) -> None:
    """Spin until the context shuts down (or ``stop`` is set).

    A loop of ``spin_once(timeout)``: with the rclpy 7.1 wheels, ``EventsExecutor.spin()``
    (and ``spin_until_future_complete``) busy-loop at 65-100 % of a core, dispatch nothing
    when called from a second thread and ignore shut-down, while ``spin_once`` blocks
    properly, dispatches at 2 kHz (about 30 % of a core) and wakes up on shut-down.
    """
    context = context or executor.context
    try:
        while context.ok() and not (stop is not None and stop.is_set()):
            executor.spin_once(timeout_sec=period_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def spin_in_thread(executor, context=None, stop: Optional[threading.Event] = None,
                   name: str = "executor") -> threading.Thread:
    """:func:`spin` in a daemon thread; it ends when the context shuts down or ``stop`` is
    set (then call ``executor.wake()`` to end it at once)."""
    thread = threading.Thread(target=spin, args=(executor, context, stop), name=name,
                              daemon=True)
    thread.start()
    return thread


def run_node(make_node: Callable[[], Any], args=None,
             body: Optional[Callable[[Any, Any], None]] = None) -> int:
    """``main()`` of a rig node: init, build the node, spin it with the EventsExecutor,
    clean shut-down on SIGINT/SIGTERM. With ``body(node, executor)`` the executor spins in a
    second thread and ``body`` runs in the main thread (the plant's own loop); otherwise
    the main thread spins. Returns the process exit code (1 if the node failed)."""
    rclpy.init(args=args)
    node = None
    code = 0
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
        if body is None:
            spin(executor)
        else:
            thread = spin_in_thread(executor, stop=stop)
            body(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - report why the node died, then exit non-zero
        if not executor.context.ok():
            return code  # shut down (SIGINT) while publishing: a normal stop
        code = 1
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger("exo")
        logger.fatal(f"{type(exc).__name__}: {exc}")
        if os.environ.get("EXO_TRACEBACK"):
            import traceback
            traceback.print_exc()
    finally:
        stop.set()
        if thread is not None:
            executor.wake()
            thread.join(timeout=2.0)
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return code
