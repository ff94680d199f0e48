"""Cost of `exo replay` and `exo identify` (docs/VALIDATION.md).

1. Load + replay of a 30 s bag (60 000 JointStates and commands at 2 kHz), in process:
   median over repeats of load_run (fast numpy loaders of exo_tools.bag) and replay_run
   (exo_sim.replay.replay, RK4 at 0.5 ms), for a default-config bag and a rig bag
   replayed through the nominal model and through the rig model (valve dynamics on).
   Target: load + replay < 1 s.  Also the wall time of the whole `exo replay` command
   (a fresh interpreter, imports included) once.
2. Identification wall time on rig bags (config/rig.yaml, control from 1 s): one 12 s bag,
   a 12 s sinusoid + 12 s step bag pair, and the 30 s bag; f1, k0, b0_sum, valve_tau from
   the default config (plus f1, k0, b0_sum without the valve, to show the bias).

Run from the repository root (after `source scripts/env.sh`):
    python bench/bench_replay.py [--repeats 5] [--keep DIR] [--skip-identify] [--json]
Bags are written to a temporary directory (or --keep DIR, reused if present).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from exo_rig.config import default_config_path, effective_model, load_config, with_overrides
from exo_tools.identify import identify
from exo_tools.metrics import compare_trajectories
from exo_tools.simulate import run_closed_loop, write_bag
from exo_tools.validate import load_run, replay_run, to_run_data

SHORT = {"experiment.control_start_s": 1.0, "reference.sinusoid.start_s": 1.0,
         "reference.step.time_s": 1.0, "experiment.metric_start_s": 5.0}


def make_bag(path, cfg, duration):
    if os.path.isdir(path):
        return path
    write_bag(run_closed_loop(cfg, duration_s=duration), path)
    return path


def bench_replay(path, cfg, repeats, rig=None):
    loads, reps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run = load_run(path)
        t1 = time.perf_counter()
        rep = replay_run(cfg, run, rig=rig)
        t2 = time.perf_counter()
        loads.append(t1 - t0)
        reps.append(t2 - t1)
    m = compare_trajectories(run.t_s, run.q_rad, rep.q_rad)
    tot = [a + b for a, b in zip(loads, reps)]
    return {"bag": os.path.basename(path), "duration_s": run.duration_s, "samples": int(run.t_s.size),
            "model": "rig" if rep.rig_active else "nominal",
            "load_s": statistics.median(loads), "replay_s": statistics.median(reps),
            "total_s": statistics.median(tot), "total_max_s": max(tot),
            "rms_error_deg": {j: m[j]["rms_error_deg"] for j in m},
            "phase_lag_ms": {j: None if m[j]["phase_lag_s"] is None else 1e3 * m[j]["phase_lag_s"] for j in m}}


def bench_cli(path):
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "exo_tools.cli", "replay", path, "--json"],
                       capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    s = json.loads(p.stdout)
    return {"bag": os.path.basename(path), "command_wall_s": wall,
            "in_command_load_plus_replay_s": s["replay"]["load_time_s"] + s["replay"]["replay_time_s"]}


def bench_identify(label, paths, start_cfg, names, truth):
    runs = [to_run_data(load_run(p)) for p in paths]
    t0 = time.perf_counter()
    res = identify(start_cfg, runs, names)
    wall = time.perf_counter() - t0
    d = res.as_dict()
    out = {"case": label, "bags": [os.path.basename(p) for p in paths], "params": names,
           "wall_s": wall, "iterations": d["iterations"], "replays": d["replays"],
           "rms_before_deg": d["rms_error_deg"]["before"], "rms_after_deg": d["rms_error_deg"]["after"],
           "estimates": {}}
    for n, p in d["parameters"].items():
        t = truth.get(n)
        out["estimates"][n] = {"estimate": p["estimate"], "std_error": p["std_error"],
                               "std_error_ar1": p["std_error_ar1"], "truth": t,
                               "error_percent": None if t is None else 100.0 * (p["estimate"] / t - 1.0)}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--keep", metavar="DIR", help="write/reuse the bags in DIR")
    ap.add_argument("--skip-identify", action="store_true")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    base = args.keep or tempfile.mkdtemp(prefix="bench_replay_")
    os.makedirs(base, exist_ok=True)
    dflt = load_config(default_config_path("default.yaml"))
    rig = load_config(default_config_path("rig.yaml"))
    say = (lambda s: print(s, file=sys.stderr)) if args.json else print

    say(f"bags in {base}")
    b_def = make_bag(os.path.join(base, "default30"), dflt, 30.0)
    b_rig = make_bag(os.path.join(base, "rig30"), rig, 30.0)
    out = {"replay": [], "cli": [], "identify": []}
    for path, cfg, r in ((b_def, dflt, None), (b_rig, dflt, None), (b_rig, rig, None)):
        row = bench_replay(path, cfg, args.repeats, rig=r)
        out["replay"].append(row)
        say(f"replay {row['bag']:10s} through {row['model']:7s}: load {row['load_s']:.3f} s + replay "
            f"{row['replay_s']:.3f} s = {row['total_s']:.3f} s (median of {args.repeats}, worst "
            f"{row['total_max_s']:.3f} s); RMS hip {row['rms_error_deg']['hip']:.4f} deg, knee "
            f"{row['rms_error_deg']['knee']:.4f} deg; lag {row['phase_lag_ms']['hip']:+.1f} / "
            f"{row['phase_lag_ms']['knee']:+.1f} ms")
    row = bench_cli(b_rig)
    out["cli"].append(row)
    say(f"`exo replay rig30 --json`: {row['command_wall_s']:.2f} s wall (fresh interpreter; load + replay "
        f"inside {row['in_command_load_plus_replay_s']:.3f} s)")

    if not args.skip_identify:
        mdl = effective_model(rig, True).pma
        v = rig.rig.valve
        truth = {"f1": mdl.f1_n_per_bar, "k0": mdl.k0_n_per_m,
                 "b0_sum": mdl.b0_inflation_n_s_per_m + mdl.b0_deflation_n_s_per_m,
                 "valve_tau": v.time_constant_s}
        short = with_overrides(rig, SHORT)
        b_s12 = make_bag(os.path.join(base, "rig12_sin"), short, 12.0)
        b_st12 = make_bag(os.path.join(base, "rig12_step"), with_overrides(short, {"reference.type": "step"}), 12.0)
        cases = [
            ("12 s sinusoid", [b_s12], dflt, ["f1", "k0", "b0_sum", "valve_tau"]),
            ("12 s sinusoid, no valve model", [b_s12], dflt, ["f1", "k0", "b0_sum"]),
            ("12 s sinusoid, delay held at 3 ms", [b_s12],
             with_overrides(dflt, {"rig.valve.transport_delay_s": v.transport_delay_s}),
             ["f1", "k0", "b0_sum", "valve_tau"]),
            ("12 s sinusoid + 12 s step", [b_s12, b_st12], dflt, ["f1", "k0", "b0_sum", "valve_tau"]),
            ("30 s sinusoid (Fig. 8 run)", [b_rig], dflt, ["f1", "k0", "b0_sum", "valve_tau"]),
            ("12 s sinusoid, + alpha0, alpha1, delay 3 ms", [b_s12],
             with_overrides(dflt, {"rig.valve.transport_delay_s": v.transport_delay_s}),
             ["f1", "k0", "b0_sum", "alpha0", "alpha1", "valve_tau"]),
        ]
        truth_alpha = {**truth, "alpha0": effective_model(rig, True).alpha.alpha0,
                       "alpha1": effective_model(rig, True).alpha.alpha1}
        for label, paths, start, names in cases:
            row = bench_identify(label, paths, start, names, truth_alpha)
            out["identify"].append(row)
            est = ", ".join(f"{n} {e['estimate']:.5g} ± {e['std_error']:.2g} ({e['error_percent']:+.2f} %)"
                            if e["truth"] else f"{n} {e['estimate']:.5g}" for n, e in row["estimates"].items())
            say(f"identify {label}: {row['wall_s']:.1f} s, {row['iterations']} iterations, {row['replays']} replays; "
                f"RMS hip {row['rms_before_deg']['hip']:.3f} -> {row['rms_after_deg']['hip']:.3f} deg, knee "
                f"{row['rms_before_deg']['knee']:.3f} -> {row['rms_after_deg']['knee']:.3f} deg\n    {est}")
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
