"""Watch the running rig: a view refreshed about once a second of the rates of its streams,
the loop as seen here (samples answered by a command, answer delay), the plant's safe state,
fresh-command share and round trip, the controller's mode, the tracking error and the
rejected inputs of each node.

The streams (/joint_states, /valve_command, /controller_state, /plant_diagnostics,
/reference) are taken with raw, best-effort subscriptions: each message is counted and its
stamp read from the CDR bytes, nothing more (every 20th /controller_state is decoded for
the tracking error), so that the monitor keeps up with 2 kHz at a small share of a core and
never holds the rig's publishers back. Rates are what reached the monitor. Node figures come
from /diagnostics. The ROS domain is ROS_DOMAIN_ID; discovery stays on this machine.

Examples:
  exo monitor                      # the view, until Ctrl-C
  exo monitor --json               # one JSON object per refresh, one line each
  exo monitor --json --duration 10 --period 2
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from .cli import CliError, quiet_broken_pipe, require_positive
from .monitor import STREAM_TOPICS, Monitor, format_view

HELP = "live view of the running rig (rates, loop, safe state, mode, tracking, rejections)"
TRACKING_DECIMATION = 20   # decode every 20th /controller_state (100 Hz at 2 kHz)


class NothingFound(CliError):
    """No rig in this ROS domain: one line, exit status 1."""

    exit_code = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--period", type=float, default=1.0, metavar="S",
                        help="refresh period [s] (default 1)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("--wait", type=float, default=10.0, metavar="S",
                        help="give up when nothing of the rig is found within S seconds (default 10)")
    parser.add_argument("--topics", nargs="+", default=list(STREAM_TOPICS), metavar="TOPIC",
                        help="streams to count (default: %(default)s)")


class MonitorNode:
    """The thin ROS side: raw subscriptions feeding a :class:`Monitor`."""

    def __init__(self, context, monitor: Monitor, topics) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from exo_rig.codec import cdr_stamp_ns
        from exo_rig.contract import LOOP_INPUT_QOS
        from exo_rig.qos import diagnostics_qos, profile

        from .bag import standard_topics
        from .gateway import import_interface

        self.node = rclpy.create_node("exo_monitor", context=context)
        self.monitor = monitor
        # best effort (keep last 100, volatile): matches every publisher and adds no
        # acknowledgements to their work
        qos = profile(LOOP_INPUT_QOS, 100)
        specs = standard_topics()
        self.subscriptions = []
        now = time.monotonic_ns
        for topic in topics:
            spec = specs.get(topic)
            if spec is None:
                raise CliError(f"--topics: {topic} is not a topic of the rig "
                               f"(known: {', '.join(sorted(specs))})")
            take = monitor.windows[topic].take
            if topic == "/controller_state":
                callback = self._controller_state(take, now, cdr_stamp_ns)
            else:
                def callback(data, take=take):
                    take(now(), cdr_stamp_ns(data))
            self.subscriptions.append(self.node.create_subscription(
                import_interface(spec.type_name), topic, callback, qos, raw=True))
        self.subscriptions.append(self.node.create_subscription(
            DiagnosticArray, "/diagnostics", self._diagnostics, diagnostics_qos()))

    def _controller_state(self, take, now, stamp_of):
        from rclpy.serialization import deserialize_message

        from exo_msgs.msg import ControllerState

        counter = [0]
        on_error = self.monitor.on_tracking_error

        def callback(data):
            take(now(), stamp_of(data))
            counter[0] += 1
            if counter[0] % TRACKING_DECIMATION == 0:
                msg = deserialize_message(data, ControllerState)
                if msg.mode == ControllerState.MODE_TRACKING:
                    on_error(tuple(msg.error))
        return callback

    def publishers_seen(self) -> bool:
        """Whether the graph has a publisher of any watched topic (a rig that is starting)."""
        return any(sub.get_publisher_count() > 0 for sub in self.subscriptions)

    def _diagnostics(self, array) -> None:
        for status in array.status:
            level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
            self.monitor.on_diagnostics(status.name, {kv.key: kv.value for kv in status.values}, level)


def _check(args) -> None:
    for opt, value, low in (("--period", args.period, 0.05), ("--wait", args.wait, 0.0)):
        if not (math.isfinite(value) and value >= low):
            raise CliError(f"{opt} must be >= {low:g} s, got {value:g}")
    require_positive("--duration", args.duration)


def run(args: argparse.Namespace, progress) -> None:
    """Runs until Ctrl-C (or --duration) and prints as it goes; returns None (nothing more
    to print)."""
    _check(args)
    import rclpy
    from rclpy.context import Context

    from exo_rig.nodes import close_executor, make_executor, spin_in_thread

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    context = Context()
    rclpy.init(context=context)
    executor = make_executor(context=context)
    monitor = Monitor(args.topics, start_ns=time.monotonic_ns())
    node = None
    thread = None
    terminal = not args.json and sys.stdout.isatty()
    try:
        node = MonitorNode(context, monitor, args.topics)
        executor.add_node(node.node)
        thread = spin_in_thread(executor, context=context, name="monitor")
        started = time.monotonic()
        next_refresh = started + args.period
        while context.ok():
            time.sleep(max(0.0, next_refresh - time.monotonic()))
            next_refresh += args.period
            if not (monitor.found_anything() or node.publishers_seen()):
                if time.monotonic() - started >= args.wait:
                    raise NothingFound(
                        f"nothing of the rig found in ROS domain {domain} within {args.wait:g} s "
                        f"(no {', '.join(args.topics)}, no /diagnostics): is it running, and in "
                        f"this ROS_DOMAIN_ID?")
                monitor.snapshot(time.monotonic_ns())   # keep the windows short meanwhile
                continue
            snap = monitor.snapshot(time.monotonic_ns())
            if args.json:
                text = json.dumps(snap, allow_nan=False, default=str)
            else:
                text = ("\033[H\033[J" if terminal else "") + format_view(snap, domain) + \
                    ("" if terminal else "\n")
            try:
                print(text, flush=True)
            except BrokenPipeError:
                quiet_broken_pipe()
                return
            if args.duration is not None and time.monotonic() - started >= args.duration:
                break
    except KeyboardInterrupt:
        pass
    finally:
        context.try_shutdown()
        close_executor(executor, thread, node.node if node is not None else None)
    return
