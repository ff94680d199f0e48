"""The compiled physics against another checkout, measured side by side in one run.

    python bench/bench_physics.py [--baseline SRC] [--repeats 5] [--skip-identify] [--json]

Figures (medians over ``--repeats``; the machine has two shared cores, so single runs
scatter):

- plant step called from Python (``Plant.step``), RK4, rig extensions off and on [µs/call];
- the offline 30 s experiment (``run_closed_loop`` of config/default.yaml): real-time factor
  of the loop as the result reports it (wall), and the wall time of a whole ``exo simulate``
  command in a fresh interpreter (imports and set-up included);
- ``identify`` on a 12 s rig bag (config/rig.yaml, control from 1 s) with four parameters
  (f1, k0, b0_sum, valve_tau): wall time and the estimates with their standard errors.

``--baseline SRC``: a source tree of another commit (for instance ``git archive <commit> |
tar -x -C SRC``); the same measurements then run in a child interpreter whose PYTHONPATH
points at SRC's packages, alternating with this checkout, and the table shows both.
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

HERE = os.path.dirname(os.path.abspath(__file__))
SHORT = {"experiment.control_start_s": 1.0, "reference.sinusoid.start_s": 1.0,
         "experiment.metric_start_s": 5.0}
PARAMS = ["f1", "k0", "b0_sum", "valve_tau"]


def _median_us_per_call(fn, n, repeats):
    """(median wall, median CPU) µs per call of ``fn(n)`` making n calls.  CPU time (this
    process) is what the code costs on an idle core; wall time also shows the other load."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn(n)
        wall.append((time.perf_counter() - t0) / n * 1e6)
        cpu.append((time.process_time() - c0) / n * 1e6)
    return [statistics.median(wall), statistics.median(cpu)]


def measure(part: str, repeats: int, bag_dir: str) -> dict:
    """One part of the measurements in this interpreter (whatever exo_* it imports)."""
    try:   # a checkout from before the exo_rig package has its own loader in exo_sim
        from exo_sim.config import default_config_path, load_config, with_overrides
    except ImportError:
        from exo_rig.config import default_config_path, load_config, with_overrides
    from exo_sim.plant import Plant

    dflt = load_config(default_config_path("default.yaml"))
    rig = load_config(default_config_path("rig.yaml"))
    if part == "plant":
        out = {}
        for name, cfg, active in (("rk4", dflt, False), ("rk4_rig", rig, True)):
            plant = Plant(cfg, rig=active)
            cmd = [(2.5 * math.sin(k * 0.003), 3.5 * math.sin(k * 0.002)) for k in range(20000)]
            step = plant.step

            def run(n, step=step, plant=plant, cmd=cmd):
                plant.reset()
                for dph, dpk in cmd[:n]:
                    step(dph, dpk)
            run(2000)   # warm-up (compilation or code generation)
            out[name] = _median_us_per_call(run, 20000, repeats)
        return out
    if part == "simulate":
        from exo_tools.simulate import run_closed_loop
        run_closed_loop(dflt, duration_s=1.0)   # warm-up
        runs = [run_closed_loop(dflt) for _ in range(repeats)]
        rtf = [statistics.median(r.real_time_factor for r in runs),
               statistics.median(r.cpu_real_time_factor for r in runs)]
        cmd = []
        for _ in range(max(1, repeats // 2)):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "exo_tools.cli", "simulate", "--json"],
                           check=True, capture_output=True)
            cmd.append(time.perf_counter() - t0)
        return {"real_time_factor": rtf, "command_wall_s": statistics.median(cmd)}
    if part == "identify":
        from exo_tools.identify import identify
        from exo_tools.simulate import run_closed_loop, write_bag
        from exo_tools.validate import load_run, to_run_data
        path = os.path.join(bag_dir, "rig12_sin")
        if not os.path.isdir(path):
            write_bag(run_closed_loop(with_overrides(rig, SHORT), duration_s=12.0), path)
        runs = [to_run_data(load_run(path))]
        walls, cpus, res = [], [], None
        for _ in range(max(1, repeats // 2)):
            t0, c0 = time.perf_counter(), time.process_time()
            res = identify(dflt, runs, PARAMS)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        d = res.as_dict()
        return {"wall_s": [statistics.median(walls), statistics.median(cpus)], "iterations": d["iterations"],
                "estimates": {n: [p["estimate"], p["std_error"]] for n, p in d["parameters"].items()}}
    raise ValueError(part)


def _child(src: str, part: str, repeats: int, bag_dir: str) -> dict:
    env = dict(os.environ)
    if src:
        env["PYTHONPATH"] = os.pathsep.join(
            [os.path.join(src, "src", p) for p in ("exo_sim", "exo_control", "exo_tools")]
            + [env.get("PYTHONPATH", "")])
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--part", part,
                        "--repeats", str(repeats), "--bags", bag_dir],
                       env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"bench_physics: the {part} part failed in {src or 'this checkout'}:\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="SRC", help="source tree of the commit to compare with")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip-identify", action="store_true")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--part", help=argparse.SUPPRESS)
    ap.add_argument("--bags", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.part:   # child: one part, JSON on stdout
        print(json.dumps(measure(args.part, args.repeats, args.bags)))
        return
    trees = [("this checkout", "")] + ([("baseline", os.path.abspath(args.baseline))] if args.baseline else [])
    parts = ["plant", "simulate"] + ([] if args.skip_identify else ["identify"])
    results = {label: {} for label, _ in trees}
    with tempfile.TemporaryDirectory(prefix="bench_physics_") as tmp:
        for part in parts:
            for label, src in trees:   # alternating: both see the same load
                # each tree writes its own bag (the bag is part of what it produces)
                bag_dir = os.path.join(tmp, label.replace(" ", "_"))
                os.makedirs(bag_dir, exist_ok=True)
                results[label][part] = _child(src, part, args.repeats, bag_dir)
    if args.json:
        print(json.dumps(results))
        return
    labels = [label for label, _ in trees]
    print(f"{'':44s}" + "".join(f"{lab:>22s}" for lab in labels))

    def row(name, fmt, get):
        cells = []
        for lab in labels:
            try:
                cells.append(fmt.format(get(results[lab])))
            except KeyError:
                cells.append("-")
        print(f"{name:44s}" + "".join(f"{c:>22s}" for c in cells))
    pair = "{0[0]:.2f} ({0[1]:.2f} CPU)"
    row("plant step from Python, RK4 [us/call]", pair, lambda r: r["plant"]["rk4"])
    row("plant step, RK4 + rig extensions [us/call]", pair, lambda r: r["plant"]["rk4_rig"])
    row("30 s experiment, real-time factor", "{0[0]:.0f}x ({0[1]:.0f}x CPU)",
        lambda r: r["simulate"]["real_time_factor"])
    row("`exo simulate --json` command [s]", "{:.2f}", lambda r: r["simulate"]["command_wall_s"])
    if "identify" in parts:
        row("identify, 12 s rig bag, 4 parameters [s]", pair, lambda r: r["identify"]["wall_s"])
        for n in PARAMS:
            row(f"  {n} (estimate +- std error)", "{}",
                lambda r, n=n: "{:.6g} +- {:.2g}".format(*r["identify"]["estimates"][n]))
    print(f"(medians of {args.repeats} runs; targets: plant step <= 3 us, >= 300x real time, "
          "identify >= 3x faster than the baseline with the same estimates within their std errors)")


if __name__ == "__main__":
    main()
