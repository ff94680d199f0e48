"""The figures of `exo monitor`, computed from what it received (no rclpy).

The monitor node feeds this module three kinds of input:

* ``TopicWindow.take(recv_ns, stamp_ns)`` for every message of a stream (the middleware's
  receive time, of which only differences are used, and the header stamp read from the CDR
  bytes, both ns);
* ``Monitor.on_diagnostics(status_name, values)`` for each /diagnostics status (key/values
  as text, as published);
* ``Monitor.on_tracking_error(errors_rad)`` for the sampled /controller_state messages
  (reference − position per joint, rad).

``Monitor.snapshot(now_ns)`` turns the window since the previous snapshot into one dict
(JSON-ready; the `--json` line); ``format_view`` renders it for a terminal. The answered
share and the answer delay pair each sample of /joint_states with the /valve_command
carrying the same stamp (the monitor's view of the loop, beside the plant's own figures).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import Any

from exo_rig.contract import JOINT_NAMES, JOINT_STATES, NS_PER_S, STREAM_TOPICS, VALVE_COMMAND, absolute_name

SAMPLE_TOPIC, COMMAND_TOPIC = absolute_name(JOINT_STATES), absolute_name(VALVE_COMMAND)

# /diagnostics keys shown per node (when the node publishes them)
PLANT_KEYS = ("safe_state", "safe_state_entries", "rate_hz", "period_p99_ms",
              "ticks_fresh_command_pct", "round_trip_p50_ms", "round_trip_p99_ms",
              "commands_late", "overruns")
CONTROLLER_KEYS = ("lifecycle_state", "mode", "controller_type", "stale_feedback",
                   "stale_reference")


class TopicWindow:
    """Receive times and stamps of one stream since the last snapshot. ``take`` is the
    per-message path: two list appends."""

    __slots__ = ("recv_ns", "stamp_ns", "total")

    def __init__(self) -> None:
        self.recv_ns: list = []
        self.stamp_ns: list = []
        self.total = 0

    def take(self, recv_ns: int, stamp_ns: int) -> None:
        self.recv_ns.append(recv_ns)
        self.stamp_ns.append(stamp_ns)

    def swap(self) -> tuple:
        """(receive times, stamps) since the last call; a fresh window starts."""
        recv, stamps = self.recv_ns, self.stamp_ns
        self.recv_ns, self.stamp_ns = [], []
        self.total += len(recv)
        return recv, stamps


def nearest_rank(values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile ``q`` (0-100) of ``values`` (numpy's inverted CDF); NaN
    when empty."""
    if len(values) == 0:
        return math.nan
    import numpy as np
    return float(np.percentile(values, q, method="inverted_cdf"))


def stream_figures(recv_ns: Sequence[int], stamps: Sequence[int], window_s: float) -> dict:
    """Rate [Hz] over the window, and the largest stamp gap [ms] in it (a gap the sender
    made: lost or late samples), of one stream's window."""
    n = len(recv_ns)
    gap = max((b - a for a, b in pairwise(stamps)), default=None)
    return {"rate_hz": n / window_s if window_s > 0 else math.nan, "messages": n,
            "stamp_gap_max_ms": gap / 1e6 if gap is not None else None}


def answered(samples: tuple, commands: tuple, previous: dict) -> tuple:
    """Pair samples with the commands that carry their stamp.

    ``samples``, ``commands``: (receive times, stamps) of this window; ``previous``: stamp ->
    receive time of the samples of the last window not yet answered (a command may arrive
    after the window closed on its sample); updated in place. Returns (share of this
    window's samples answered, in %, or None without samples; answer delays [ms])."""
    sample_recv = dict(previous)
    sample_recv.update(zip(samples[1], samples[0]))
    delays, answered_stamps = [], set()
    for recv, stamp in zip(*commands):
        sent = sample_recv.get(stamp)
        if sent is not None:
            answered_stamps.add(stamp)
            delays.append((recv - sent) / 1e6)
    stamps = samples[1]
    share = 100.0 * sum(s in answered_stamps for s in stamps) / len(stamps) if stamps else None
    previous.clear()
    previous.update({s: r for r, s in zip(*samples) if s not in answered_stamps})
    return share, delays


def parse_value(text: str):
    """A /diagnostics value as a number where it is one (``True``/``False`` stay text)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    return value if math.isfinite(value) else None


class Monitor:
    """The state behind `exo monitor`: the stream windows, the last /diagnostics of each
    node, and the sampled tracking errors."""

    def __init__(self, topics: Sequence[str] = STREAM_TOPICS, start_ns: int = 0) -> None:
        self.windows = {t: TopicWindow() for t in topics}
        self.nodes: dict = {}          # node name -> merged key/values of its statuses
        self._status_levels: dict = {}   # status name -> its last level (0 OK, 1 WARN, 2 ERROR)
        self._errors: list = []
        self._unanswered: dict = {}
        self._last_ns = start_ns

    def on_diagnostics(self, status_name: str, values: Mapping[str, str], level: int = 0) -> None:
        node = status_name.split(":", 1)[0].strip() or status_name
        self.nodes.setdefault(node, {}).update({k: parse_value(v) for k, v in values.items()})
        self._status_levels[status_name] = level

    def on_tracking_error(self, errors_rad: Sequence[float]) -> None:
        self._errors.append(tuple(errors_rad))

    def found_anything(self) -> bool:
        return bool(self.nodes) or any(w.total or w.recv_ns for w in self.windows.values())

    def snapshot(self, now_ns: int) -> dict:
        window_s = (now_ns - self._last_ns) / NS_PER_S
        self._last_ns = now_ns
        swapped = {t: w.swap() for t, w in self.windows.items()}
        topics = {t: stream_figures(recv, stamps, window_s) for t, (recv, stamps) in swapped.items()}
        share, delays = None, []
        if SAMPLE_TOPIC in swapped and COMMAND_TOPIC in swapped:
            share, delays = answered(swapped[SAMPLE_TOPIC], swapped[COMMAND_TOPIC], self._unanswered)
        loop: dict[str, Any] = {"answered_pct": share}
        for q in (50, 99):
            loop[f"answer_delay_p{q}_ms"] = nearest_rank(delays, q) if delays else None
        errors, self._errors = self._errors, []
        tracking = None
        if errors:
            tracking = {}
            for j, name in enumerate(JOINT_NAMES):
                e = [math.degrees(x[j]) for x in errors if len(x) > j and math.isfinite(x[j])]
                tracking[name] = ({"rms_deg": math.sqrt(sum(v * v for v in e) / len(e)),
                                   "max_abs_deg": max(abs(v) for v in e), "samples": len(e)}
                                  if e else None)
        return {"window_s": window_s, "topics": topics, "loop": loop,
                "plant": self._node_with("commands_rejected", PLANT_KEYS),
                "controller": self._node_with("lifecycle_state", CONTROLLER_KEYS),
                "tracking_error": tracking, "rejected": self.rejections(),
                "levels": dict(self._status_levels)}

    def _node_with(self, marker: str, keys: Sequence[str]) -> dict | None:
        """The chosen keys of the first node whose diagnostics have ``marker``."""
        return next(({"node": node, **{k: values[k] for k in keys if k in values}}
                     for node, values in self.nodes.items() if marker in values), None)

    def rejections(self) -> dict:
        """Per node: every counter of rejected input it publishes (``*rejected*``)."""
        counts = {node: {k: v for k, v in values.items() if "rejected" in k and isinstance(v, int)}
                  for node, values in self.nodes.items()}
        return {node: c for node, c in counts.items() if c}


# ----------------------------------------------------------------------------- view


def _num(value, fmt: str = ".1f", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f"{value:{fmt}}{unit}"
    return str(value)


def format_view(snap: dict, domain: str = "") -> str:
    """A screen of the snapshot: streams, loop, plant, controller, tracking, rejections."""
    title = f"exo monitor{f'  (ROS domain {domain})' if domain else ''}"
    lines = [f"{title}  window {snap['window_s']:.2f} s"]
    lines.append(f"  {'topic':<20}{'rate Hz':>10}{'messages':>10}{'stamp gap max':>16}")
    for topic, f in snap["topics"].items():
        lines.append(f"  {topic:<20}{_num(f['rate_hz']):>10}{f['messages']:>10}"
                     f"{_num(f['stamp_gap_max_ms'], '.2f', ' ms'):>16}")
    loop = snap["loop"]
    lines.append(f"  loop (seen here): samples answered {_num(loop['answered_pct'], '.1f', ' %')}, "
                 f"answer delay p50 {_num(loop['answer_delay_p50_ms'], '.2f', ' ms')}, "
                 f"p99 {_num(loop['answer_delay_p99_ms'], '.2f', ' ms')}")
    plant = snap["plant"]
    if plant:
        lines.append(f"  plant {plant['node']}: safe state {plant.get('safe_state', '-')} "
                     f"(entries {_num(plant.get('safe_state_entries'), 'd')}), fresh commands "
                     f"{_num(plant.get('ticks_fresh_command_pct'), '.1f', ' %')}, round trip p50 "
                     f"{_num(plant.get('round_trip_p50_ms'), '.2f', ' ms')} p99 "
                     f"{_num(plant.get('round_trip_p99_ms'), '.2f', ' ms')}, loop "
                     f"{_num(plant.get('rate_hz'))} Hz")
    else:
        lines.append("  plant: no /diagnostics yet")
    ctrl = snap["controller"]
    if ctrl:
        lines.append(f"  controller {ctrl['node']}: {ctrl.get('lifecycle_state', '-')}, mode "
                     f"{ctrl.get('mode', '-')}, {ctrl.get('controller_type', '-')}")
    else:
        lines.append("  controller: no /diagnostics yet")
    tracking = snap["tracking_error"]
    if tracking:
        lines.append("  tracking error: " + ", ".join(
            f"{j} RMS {_num(t['rms_deg'], '.3f')} max {_num(t['max_abs_deg'], '.3f')} deg"
            if t else f"{j} -" for j, t in tracking.items()))
    else:
        lines.append("  tracking error: no /controller_state")
    rejected = snap["rejected"]
    lines.append("  rejected: " + ("; ".join(
        f"{node} " + ", ".join(f"{k} {v}" for k, v in counts.items())
        for node, counts in rejected.items()) if rejected else "-"))
    return "\n".join(lines)
