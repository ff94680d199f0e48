"""What scripts/run_rig.sh asks of Python: its usage checks before anything starts, and the
report of a finished run. No rclpy.

    python -m exo_tools.rig_report preflight [--config FILE] [--duration S]
                                              [--controller TYPE] [--reference TYPE]
        checks the options; prints "CONFIG<TAB>DURATION_S" (absolute path, seconds), or one
        line on stderr and exit status 2
    python -m exo_tools.rig_report summary BAG CONFIG LOG_DIR [--check NAME=ok|REASON ...]
        reads the run's bag, prints the summary for a person, writes LOG_DIR/summary.json
        and exits 1 when a check failed (each failed check is named on stderr), else 0

The summary holds the run's checks (the script's own: nodes alive, clean shut-down, a
finished bag; and the replay of the bag through the model), the tracking metrics from the
bag's /controller_state with the time spent in each controller mode by name, the loop's
run-wide figures from the bag (sample rate, sample period, round trip: ``loop_figures``),
the model replay's metrics (as `exo replay`), and the last counters each node published on
/diagnostics.

The nodes' per-second figures (rate_hz, period_*, round_trip_*, publish_delay_*) describe
the last window of /diagnostics only, which is empty once the run has ended; they are not
counters and are left out of the counters (the run-wide figures come from the bag). A
figure that is not available is left out, never shown as 0 or NaN.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

SUMMARY_FILE = "summary.json"


class UsageError(Exception):
    """A bad option of the rig script: one line, exit status 2."""


def preflight(config: str | None, duration: str | None, controller: str | None = None,
              reference: str | None = None) -> tuple[str, float]:
    """(absolute config path, duration [s]) of a run, or UsageError saying what is wrong."""
    from exo_rig.config import ConfigError, default_config_path, load_config, with_overrides

    if duration is not None:
        try:
            seconds = float(duration)
        except ValueError:
            raise UsageError(f"--duration {duration!r}: expected seconds, a number > 0") from None
        if not (math.isfinite(seconds) and seconds > 0):
            raise UsageError(f"--duration {duration}: must be a finite number of seconds > 0")
    path = config if config is not None else default_config_path("default.yaml")
    if not os.path.isfile(path):
        raise UsageError(f"--config {path}: no such file")
    try:
        cfg = load_config(path)
    except ConfigError as err:
        raise UsageError(f"--config: {err}") from None
    for option, key, value in (("--controller", "controller.type", controller),
                               ("--reference", "reference.type", reference)):
        if value is not None:   # the config's own rules say what is valid
            try:
                with_overrides(cfg, {key: value})
            except ConfigError as err:
                raise UsageError(f"{option} {value}: {err}") from None
    return os.path.abspath(path), (cfg.experiment.duration_s if duration is None else seconds)


# ----------------------------------------------------------------------------- summary


# /diagnostics keys that are figures of the last window of a status (about a second), not
# counters of the run: empty (0 Hz, NaN) in the status a node publishes after its last sample
WINDOW_KEYS = frozenset({
    "rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms",
    "publish_delay_p50_ms", "publish_delay_p99_ms", "publish_delay_max_ms",
    "round_trip_p50_ms", "round_trip_p99_ms",
})


def node_counters(reader) -> dict:
    """The last key/values of each /diagnostics status in the bag, by status name, with
    numbers as numbers; without the per-window figures (WINDOW_KEYS) and without values
    that were not available (NaN, empty)."""
    from exo_tools.monitor import parse_value

    if "/diagnostics" not in reader.topics:
        return {}
    last = {}
    for m in reader.messages(["/diagnostics"]):
        for status in m.message.status:
            values = ((kv.key, parse_value(kv.value)) for kv in status.values
                      if kv.key not in WINDOW_KEYS)
            last[status.name] = {key: v for key, v in values   # v None: NaN or inf
                                 if v is not None and not (isinstance(v, str) and not v.strip())}
    return last


def tracking(reader, cfg) -> dict:
    """Tracking metrics from /controller_state (from experiment.metric_start_s, or from the
    control start in a run too short for it) and the share of ticks in each mode."""
    import numpy as np

    from exo_control.control_loop import Mode
    from exo_tools import bag
    from exo_tools.metrics import tracking_metrics

    js = bag.read_joint_states(reader)
    cs = bag.read_controller_state(reader)
    if js.t_ns.size == 0 or cs.t_ns.size == 0:
        raise ValueError("the bag has no joint states or no controller states")
    t0 = js.t_ns[0]
    t = (cs.t_ns - t0) / 1e9
    # a run too short for the metric window: from the control start, or all of it
    start = next((s for s in (cfg.experiment.metric_start_s, cfg.experiment.control_start_s)
                  if t[-1] > s), 0.0)
    names = {int(m): m.name for m in Mode}
    modes, counts = np.unique(cs.mode, return_counts=True)
    period_ms = np.diff(js.t_ns) / 1e6
    # A tick answered without a reference (SAFE_STALE_REFERENCE) has none to be compared
    # with: the errors are over the ticks that had one, and the others are counted.
    with_ref = np.isfinite(cs.reference).all(axis=1)
    return {
        "joint_states": int(js.t_ns.size),
        "controller_states": int(cs.t_ns.size),
        "duration_s": float((js.t_ns[-1] - t0) / 1e9),
        "sample_period_max_ms": float(period_ms.max()) if period_ms.size else None,
        "controller_modes": {names.get(int(m), f"mode {int(m)}"): int(n)
                             for m, n in zip(modes, counts)},
        "metric_start_s": float(start),
        "without_reference": int(np.count_nonzero(~with_ref & (t >= start))),
        "joints": tracking_metrics(t[with_ref], cs.reference[with_ref], cs.position[with_ref],
                                   cs.delta_p[with_ref], cs.saturated[with_ref],
                                   t_start_s=start),
    }


def _percentiles_ms(values_ns) -> dict:
    from exo_tools.monitor import nearest_rank

    return {f"{name}_ms": nearest_rank(values_ns, q) / 1e6 for name, q in (("p50", 50), ("p99", 99), ("max", 100))}


def loop_figures(reader) -> dict:
    """Run-wide figures of the plant's loop, from the samples and commands in the bag
    (/joint_states, /valve_command); a figure the bag cannot give is left out.

    * ``samples``, ``duration_s``, ``sample_rate_hz``: from the JointState stamps (samples
      in the bag per second of sample time); ``missing_samples``: periods of the stamp grid
      (its median step) without a sample in the bag (unpublished by the plant or lost by
      the recorder).
    * ``rate_hz`` and ``period``: samples in the bag per wall-clock second, and the time
      between samples one period apart by stamp (the loop's jitter, not the holes), from
      the bag's send times (the publisher's source timestamps), else from its receive times
      (``clock`` says which); left out when the bag has neither (an offline bag logs each
      message at its stamp).
    * ``round_trip`` and ``answered_pct``: each command is matched to the sample with its
      stamp (the topic contract); the round trip is the first command's receive time minus
      its sample's send time (else its sample's receive time), as the recorder saw them.
      Left out without receive times or without /valve_command.
    """
    import numpy as np

    from exo_tools import bag

    js = bag.read_joint_states(reader)
    if js.t_ns.size == 0:
        raise ValueError("the bag has no joint states")
    # one row per stamp (a republished sample counts once: its first reception), by stamp
    received = np.argsort(js.log_time_ns, kind="stable")
    stamps, first = np.unique(np.asarray(js.t_ns, dtype=np.int64)[received], return_index=True)
    log = np.asarray(js.log_time_ns, dtype=np.int64)[received][first]
    sent = np.asarray(js.publish_time_ns, dtype=np.int64)[received][first]
    span_ns = int(stamps[-1] - stamps[0])
    out: dict[str, Any] = {"samples": int(stamps.size), "duration_s": span_ns / 1e9}
    steps = np.diff(stamps)
    step_ns = int(np.median(steps)) if steps.size else 0
    if span_ns > 0 and step_ns > 0:
        out["sample_rate_hz"] = (stamps.size - 1) / (span_ns / 1e9)
        out["missing_samples"] = max(0, int(round(span_ns / step_ns)) + 1 - int(stamps.size))
    has_receive = bool(np.any(log != stamps))          # else logged at the stamps (offline)
    has_send = has_receive and bool(np.all(sent > 0)) and bool(np.any(sent != log))
    wall = sent if has_send else log if has_receive else None
    if wall is not None and wall.size > 1:
        out["clock"] = "send times" if has_send else "receive times"
        wall_span = int(wall.max() - wall.min())
        if wall_span > 0:
            out["rate_hz"] = (wall.size - 1) / (wall_span / 1e9)
        adjacent = steps == step_ns
        if np.any(adjacent):
            out["period"] = _percentiles_ms(np.diff(wall)[adjacent])
    if has_receive and "/valve_command" in reader.topics:
        vc = bag.read_valve_commands(reader)
        if vc.t_ns.size:
            order = np.argsort(vc.log_time_ns, kind="stable")
            v_stamp = np.asarray(vc.t_ns, dtype=np.int64)[order]
            v_recv = np.asarray(vc.log_time_ns, dtype=np.int64)[order]
            cmd_stamp, cmd_first = np.unique(v_stamp, return_index=True)   # first command per stamp
            idx = np.clip(np.searchsorted(stamps, cmd_stamp), 0, stamps.size - 1)
            hit = stamps[idx] == cmd_stamp
            if np.any(hit):
                out["round_trip_from"] = ("sample sent -> command received" if has_send
                                          else "sample received -> command received")
                out["round_trip"] = _percentiles_ms(v_recv[cmd_first[hit]] - wall[idx[hit]])
                out["answered_pct"] = 100.0 * int(np.count_nonzero(hit)) / stamps.size
    return out


def one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def build_summary(bag_path: str, config: str, checks: dict) -> dict:
    """The run's summary; every part that cannot be computed becomes a failed check with its
    reason instead of an exception."""
    from exo_rig.config import load_config
    from exo_tools.bag import BagError, BagReader
    from exo_tools.validate import ValidationError, validate_bag

    summary: dict[str, Any] = {"bag": os.path.abspath(bag_path), "config": config,
                               "checks": dict(checks)}
    if summary["checks"].get("bag") is not None:
        summary["recover"] = (f"exo bag recover {bag_path} {bag_path.rstrip('/')}_recovered")
        return summary
    cfg = load_config(config)
    try:
        with BagReader(bag_path) as reader:
            summary["counters"] = node_counters(reader)
            try:
                summary["loop"] = loop_figures(reader)
            except (BagError, ValueError, KeyError):
                pass    # no joint states: the tracking check says so
            try:
                summary["tracking"] = tracking(reader, cfg)
                summary["checks"]["tracking"] = None
            except (BagError, ValueError, KeyError) as err:
                summary["checks"]["tracking"] = one_line(err)
    except BagError as err:
        summary["checks"]["bag"] = one_line(err)
        return summary
    try:   # `exo replay`'s figures for the bag
        s = validate_bag(bag_path, cfg).summary
        summary["replay"] = {"joints": s["joints"], "model": s["replay"]["model"],
                             "duration_s": s["replay"]["duration_s"], "warnings": s["warnings"]}
        summary["checks"]["replay"] = None
    except (ValidationError, BagError, ValueError) as err:
        summary["checks"]["replay"] = one_line(err)
    return summary


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _fixed(value) -> str:
    return "-" if value is None else f"{value:.3f}"


def _spread(p: dict | None) -> str:
    return f"p50 {p['p50_ms']:.3f} / p99 {p['p99_ms']:.3f} / max {p['max_ms']:.3f} ms" if p else "n/a"


def _opt(value, fmt: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{fmt}}{unit}"


def format_summary(summary: dict) -> str:
    """The summary as a person reads it: checks first, then figures, a few per line."""
    lines = ["checks:"]
    for name, why in summary["checks"].items():
        lines.append(f"  {name:<10} {'ok' if why is None else 'FAILED: ' + why}")
    if "recover" in summary:
        lines.append(f"the bag was not finished; recover what was recorded with: {summary['recover']}")
    tr = summary.get("tracking")
    if tr:
        lines.append(f"tracking (from the bag, t >= {tr['metric_start_s']:g} s): "
                     f"{tr['joint_states']} joint states over {_fixed(tr['duration_s'])} s, "
                     f"longest sample period {_fmt(tr['sample_period_max_ms'])} ms"
                     + (f"; {tr['without_reference']} controller states without a reference "
                        "left out" if tr.get("without_reference") else ""))
        for joint, m in tr["joints"].items():
            sat = m.get("saturated_fraction")
            lines.append(f"  {joint:<5} RMS error {_fixed(m.get('rms_error_deg'))} deg, max "
                         f"{_fixed(m.get('max_error_deg'))} deg, max |dP| "
                         f"{_fmt(m.get('max_abs_delta_p_bar'))} bar, saturated "
                         f"{'-' if sat is None else f'{100 * sat:.1f} %'}")
        total = sum(tr["controller_modes"].values()) or 1
        lines.append("  controller modes: " + ", ".join(
            f"{name} {n} ({100 * n / total:.1f} %)" for name, n in tr["controller_modes"].items()))
    lp = summary.get("loop")
    if lp:
        clock = f" ({lp['clock']})" if "clock" in lp else ""
        lines.append(f"loop (from the bag, the whole run): {lp['samples']} samples over "
                     f"{_fixed(lp['duration_s'])} s of stamps "
                     f"({_opt(lp.get('sample_rate_hz'), '.1f', ' per s')}, "
                     f"{_opt(lp.get('missing_samples'), 'd')} missing); rate "
                     f"{_opt(lp.get('rate_hz'), '.1f', ' Hz')}{clock}, sample period "
                     f"{_spread(lp.get('period'))}")
        lines.append(f"  round trip ({lp.get('round_trip_from', 'no receive times in the bag')}): "
                     f"{_spread(lp.get('round_trip'))}, samples answered "
                     f"{_opt(lp.get('answered_pct'), '.2f', ' %')}")
    rp = summary.get("replay")
    if rp:
        lines.append(f"model replay ({rp['model']} model, {_fixed(rp['duration_s'])} s):")
        for joint, m in rp["joints"].items():
            lines.append(f"  {joint:<5} " + ", ".join(
                f"{k} {_fmt(v)}" for k, v in m.items() if isinstance(v, (int, float))))
        for w in rp["warnings"]:
            lines.append(f"  warning: {w}")
    for node, values in summary.get("counters", {}).items():
        lines.append(f"counters of {node}:")
        items = [f"{k} {_fmt(v)}" for k, v in values.items()]
        for i in range(0, len(items), 4):
            lines.append("  " + ", ".join(items[i:i + 4]))
    return "\n".join(lines)


# ----------------------------------------------------------------------------- command


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m exo_tools.rig_report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    pre = sub.add_parser("preflight")
    for option in ("--config", "--duration", "--controller", "--reference"):
        pre.add_argument(option)
    summ = sub.add_parser("summary")
    for name in ("bag", "config", "log_dir"):
        summ.add_argument(name)
    summ.add_argument("--check", action="append", default=[], metavar="NAME=ok|REASON")
    args = parser.parse_args(argv)
    if args.action == "preflight":
        try:
            config, duration = preflight(args.config, args.duration, args.controller, args.reference)
        except UsageError as err:
            print(f"run_rig: {err}", file=sys.stderr)
            return 2
        print(f"{config}\t{duration!r}")
        return 0
    # "nodes=ok" -> nodes: None (passed), "bag=REASON" -> bag: REASON ("bag=": "failed")
    checks = {name: None if verdict == "ok" else (verdict or "failed")
              for name, _, verdict in (text.partition("=") for text in args.check)}
    # as JSON has it: NaN and inf (written NaN, Infinity) read back as None
    summary = json.loads(json.dumps(build_summary(args.bag, args.config, checks), default=str),
                         parse_constant=lambda _: None)
    try:
        print(format_summary(summary), flush=True)
    except BrokenPipeError:
        from exo_tools.cli import quiet_broken_pipe
        quiet_broken_pipe()
    path = os.path.join(args.log_dir, SUMMARY_FILE)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    print(f"summary: {path}", file=sys.stderr)
    failed = [name for name, why in summary["checks"].items() if why is not None]
    if failed:
        print(f"run_rig: FAILED checks: {', '.join(failed)} (reasons above and in {path})",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
