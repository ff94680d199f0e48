"""Watch the running rig: a view refreshed about once a second of the rates of its streams,
the loop as seen here (samples answered by a command, answer delay), the plant's safe state,
fresh-command share and round trip, the controller's mode, the tracking error and the
rejected inputs of each node.

The streams (/joint_states, /valve_command, /controller_state, /plant_diagnostics,
/reference) are taken with raw, best-effort subscriptions: each message is counted and its
stamp read from the CDR bytes, nothing more (every 20th /controller_state is decoded for
the tracking error), so that the monitor keeps up with 2 kHz at a small share of a core and
never holds the rig's publishers back. No executor wakes it per message: every 10 ms it
takes what has arrived in one batch (half a second of each stream fits in the
subscriptions, so a monitor starved for a moment loses nothing), and the middleware's
receive times pair samples with commands. Rates are what reached the monitor. Node figures
come from /diagnostics. The ROS domain is ROS_DOMAIN_ID; discovery stays on this machine.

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
DRAIN_PERIOD_S = 0.01      # [s] how often the arrived messages are taken
STREAM_DEPTH = 1000        # messages kept per stream between batches (0.5 s at 2 kHz)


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
    """The thin ROS side: subscriptions taken in batches (:meth:`drain`) into a :class:`Monitor`."""

    def __init__(self, context, monitor: Monitor, topics) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        from exo_msgs.msg import ControllerState
        from exo_rig.codec import cdr_stamp_ns
        from exo_rig.contract import LOOP_INPUT_QOS
        from exo_rig.nodes import DrainedGroup, drained_subscription
        from exo_rig.qos import diagnostics_qos, profile

        from .bag import standard_topics
        from .gateway import import_interface

        self.node = rclpy.create_node("exo_monitor", context=context)
        self.monitor = monitor
        self._stamp_of, self._decode = cdr_stamp_ns, deserialize_message
        self._tracking_type, self._diagnostics_type = ControllerState, DiagnosticArray
        group = DrainedGroup()
        # best effort (keep last STREAM_DEPTH, volatile): matches every publisher and adds no
        # acknowledgements to their work
        qos = profile(LOOP_INPUT_QOS, STREAM_DEPTH)
        specs = standard_topics()
        self.subscriptions = []
        self._streams = []   # (subscription handle, type, window, decode for tracking)
        for topic in topics:
            spec = specs.get(topic)
            if spec is None:
                raise CliError(f"--topics: {topic} is not a topic of the rig "
                               f"(known: {', '.join(sorted(specs))})")
            msg_type = import_interface(spec.type_name)
            sub = drained_subscription(self.node, msg_type, topic, qos, group)
            self.subscriptions.append(sub)
            self._streams.append((sub.handle, msg_type, monitor.windows[topic],
                                  topic == "/controller_state"))
        self._diagnostics = drained_subscription(self.node, DiagnosticArray, "/diagnostics",
                                                 diagnostics_qos(), group)
        self.subscriptions.append(self._diagnostics)
        self._states_seen = 0

    def drain(self) -> None:
        """Take every message that has arrived since the last call."""
        stamp_of, now = self._stamp_of, time.time_ns
        for handle, msg_type, window, tracking in self._streams:
            take = window.take
            while (item := handle.take_message(msg_type, True)) is not None:
                data, info = item
                take(info.get("received_timestamp") or now(), stamp_of(data))
                if tracking:   # every TRACKING_DECIMATION-th /controller_state decoded
                    self._states_seen += 1
                    if self._states_seen % TRACKING_DECIMATION == 0:
                        msg = self._decode(data, self._tracking_type)
                        if msg.mode == msg.MODE_TRACKING:
                            self.monitor.on_tracking_error(tuple(msg.error))
        handle = self._diagnostics.handle
        while (item := handle.take_message(self._diagnostics_type, True)) is not None:
            for status in self._decode(item[0], self._diagnostics_type).status:
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                self.monitor.on_diagnostics(status.name, {kv.key: kv.value for kv in status.values},
                                            level)


def run(args: argparse.Namespace, progress) -> None:
    """Runs until Ctrl-C (or --duration) and prints as it goes; returns None (nothing more
    to print)."""
    for opt, value, low in (("--period", args.period, 0.05), ("--wait", args.wait, 0.0)):
        if not (math.isfinite(value) and value >= low):
            raise CliError(f"{opt} must be >= {low:g} s, got {value:g}")
    require_positive("--duration", args.duration)
    import rclpy
    from rclpy.context import Context

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    context = Context()
    rclpy.init(context=context)
    monitor = Monitor(args.topics, start_ns=time.monotonic_ns())
    node = None
    terminal = not args.json and sys.stdout.isatty()
    try:
        node = MonitorNode(context, monitor, args.topics)
        started = time.monotonic()
        next_refresh = started + args.period
        # one thread: a batch every DRAIN_PERIOD_S, a view every period (no executor)
        while context.ok():
            node.drain()
            left = next_refresh - time.monotonic()
            if left > 0:
                time.sleep(min(DRAIN_PERIOD_S, left))
                continue
            next_refresh += args.period
            snap = monitor.snapshot(time.monotonic_ns())   # also while waiting: short windows
            # nothing received yet, and no publisher of a watched topic (a rig that is starting)
            if not (monitor.found_anything()
                    or any(sub.get_publisher_count() > 0 for sub in node.subscriptions)):
                if time.monotonic() - started >= args.wait:
                    raise NothingFound(
                        f"nothing of the rig found in ROS domain {domain} within {args.wait:g} s "
                        f"(no {', '.join(args.topics)}, no /diagnostics): is it running, and in "
                        f"this ROS_DOMAIN_ID?")
                continue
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
        if node is not None:
            node.node.destroy_node()
        context.try_shutdown()
