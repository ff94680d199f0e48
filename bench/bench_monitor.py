#!/usr/bin/env python3
"""Benchmark: does `exo monitor` keep up with the rig, and does it move the rig's figures?

One run, side by side: the rig as `make run` starts it (scripts/run_rig.sh, real time) is run
``--repeats`` times without and with `exo monitor --json` beside it, alternating (without,
with, without, with, ...), so that both see the same machine. Each rig run's figures come
from its summary.json: the loop's run-wide figures from its bag (rate, round trip: the
summary's ``loop`` block), the plant's /diagnostics counters at the end of the run, and the
tracking metrics from its bag; the monitor's from its JSON lines.

Printed per run and as medians per side (a figure a run could not give is "-" and stays out
of the median):
  rig:     fresh-command share [%], round trip p50/p99 [ms] (sample sent -> command received,
           as the recorder saw them), loop rate [Hz] (samples in the bag per wall-clock
           second), safe-state entries, hip/knee tracking RMS [deg]
  monitor: /joint_states and /valve_command rate [Hz] (median of its 1 s windows, the first
           and last dropped), samples answered [%], CPU [% of one core] over its lifetime

usage: python bench/bench_monitor.py [--duration 20] [--repeats 1] [--domain 37] [--json FILE]
Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), in a ROS domain of
the benchmark's own (default 37, never 0).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _procs import children_take_sigint, stop_group  # noqa: E402


def cpu_seconds(pid: int) -> float:
    """Utime + stime of a process (all its threads) [s]."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rig_run(out: Path, duration: float, env: dict, with_monitor: bool) -> dict:
    """One run of scripts/run_rig.sh (and the monitor beside it); its figures."""
    rig = subprocess.Popen(["bash", str(ROOT / "scripts" / "run_rig.sh"), "--duration", str(duration),
                            "--output", str(out)], cwd=ROOT, env=env, start_new_session=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    monitor = None
    lines = []
    cpu = None
    monitor_out = Path(f"{out}_monitor.jsonl")
    try:
        if with_monitor:
            # to a file, not a pipe: a pipe nobody reads until the end would fill and stall it
            with monitor_out.open("w") as sink:
                monitor = subprocess.Popen([sys.executable, "-m", "exo_tools.cli", "monitor", "--json",
                                            "--wait", "60"], env=env, stdout=sink,
                                           stderr=subprocess.DEVNULL, start_new_session=True)
            started = time.monotonic()
        _, err = rig.communicate(timeout=duration + 300)
        if monitor is not None:
            elapsed = time.monotonic() - started
            cpu = 100.0 * cpu_seconds(monitor.pid) / elapsed
            stop_group(monitor)
            lines = [json.loads(line) for line in monitor_out.read_text().splitlines()
                     if line.startswith("{")]
    finally:
        for proc in (monitor, rig):
            if proc is not None:
                stop_group(proc)
    summary_path = Path(f"{out}_logs") / "summary.json"
    if not summary_path.is_file():
        raise SystemExit(f"bench_monitor: the rig run left no summary ({rig.returncode}): {err[-800:]}")
    figures = {"monitor": with_monitor, "rig_exit": rig.returncode,
               **rig_figures(json.loads(summary_path.read_text()))}
    if with_monitor:
        figures.update(monitor_figures(lines, cpu))
    return figures


def number(value):
    """``value`` if it is a finite number, else None (text, booleans, NaN, missing)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return value if math.isfinite(value) else None


def rig_figures(summary: dict) -> dict:
    """A rig run's figures from its summary.json: the loop's run-wide figures from the bag
    (the summary's ``loop`` block), the plant's counters, the tracking metrics."""
    counters = summary.get("counters", {})
    plant = next((v for k, v in counters.items() if k.endswith("valve commands")), {})
    loop = summary.get("loop", {})
    round_trip = loop.get("round_trip") or {}
    joints = summary.get("tracking", {}).get("joints", {})
    return {
        "fresh_pct": number(plant.get("ticks_fresh_command_pct")),
        "round_trip_p50_ms": number(round_trip.get("p50_ms")),
        "round_trip_p99_ms": number(round_trip.get("p99_ms")),
        "loop_rate_hz": number(loop.get("rate_hz")),
        "safe_state_entries": number(plant.get("safe_state_entries")),
        "hip_rms_deg": number(joints.get("hip", {}).get("rms_error_deg")),
        "knee_rms_deg": number(joints.get("knee", {}).get("rms_error_deg")),
    }


def monitor_figures(lines: list, cpu: float | None) -> dict:
    """The monitor's figures from its --json lines: medians over its 1 s windows with
    samples (the first and last dropped) of the numbers it reported."""
    busy = [s for s in lines if s["topics"]["/joint_states"]["messages"] > 0][1:-1]

    def median_of(get):
        values = [v for v in (number(get(s)) for s in busy) if v is not None]
        return statistics.median(values) if values else None
    return {
        "monitor_windows": len(busy),
        "monitor_joint_states_hz": median_of(lambda s: s["topics"]["/joint_states"]["rate_hz"]),
        "monitor_valve_command_hz": median_of(lambda s: s["topics"]["/valve_command"]["rate_hz"]),
        "monitor_answered_pct": median_of(lambda s: s["loop"]["answered_pct"]),
        "monitor_cpu_pct": number(cpu),
    }


def side_medians(runs: list, keys: list) -> dict:
    """Per side (without / with the monitor), the median of each figure over the runs that
    have it as a number."""
    medians = {}
    for side in (False, True):
        rows = [r for r in runs if r["monitor"] == side]
        per_key = {}
        for k in keys:
            values = [v for v in (number(r.get(k)) for r in rows) if v is not None]
            per_key[k] = statistics.median(values) if values else None
        medians["with" if side else "without"] = per_key
    return medians


def _fmt(v) -> str:
    """4 significant digits, rates in whole Hz (not 2e+03)."""
    if not isinstance(v, float):
        return "-" if v is None else str(v)
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--domain", type=int, default=37)
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args()
    children_take_sigint()
    if not 1 <= args.domain <= 101:
        parser.error("--domain must be 1-101 (never 0)")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_monitor_") as tmp:
        for i in range(args.repeats):
            for with_monitor in (False, True):
                name = f"{'with' if with_monitor else 'without'}_{i}"
                print(f"[bench_monitor] run {name} ({args.duration:g} s)", file=sys.stderr, flush=True)
                runs.append(rig_run(Path(tmp) / name, args.duration, env, with_monitor))
    keys = ["fresh_pct", "round_trip_p50_ms", "round_trip_p99_ms", "loop_rate_hz",
            "safe_state_entries", "hip_rms_deg", "knee_rms_deg", "monitor_joint_states_hz",
            "monitor_valve_command_hz", "monitor_answered_pct", "monitor_cpu_pct"]
    print(f"{'run':<10}" + "".join(f"{k:>26}" for k in keys))
    for r in runs:
        print(f"{'with' if r['monitor'] else 'without':<10}" + "".join(f"{_fmt(r.get(k)):>26}" for k in keys))
    medians = side_medians(runs, keys)
    for side, m in medians.items():
        print(f"{'median ' + side:<10}" + "".join(f"{_fmt(m[k]):>26}" for k in keys))
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs, "medians": medians}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
