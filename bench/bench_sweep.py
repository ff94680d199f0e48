"""`exo sweep` of N points of the 30 s experiment (default 1000), as a user runs it.

    python bench/bench_sweep.py [--points 1000] [--jobs N] [--keep DIR]

A random sample of every PMA parameter ±20 % around the nominal model (f1, k0, b0
inflation and deflation): the whole command's wall time in a fresh interpreter (imports,
the workers' start-up, the table and the plot included), the time per point and the share
of the points that failed.  Target: 1000 points in <= 3 minutes on the 2-core machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

KEYS = ("model.pma.f1_n_per_bar", "model.pma.k0_n_per_m", "model.pma.b0_inflation_n_s_per_m",
        "model.pma.b0_deflation_n_s_per_m")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--keep", metavar="DIR", help="output directory (default: a temporary one)")
    args = ap.parse_args(argv)
    base = args.keep or tempfile.mkdtemp(prefix="bench_sweep_")
    out = os.path.join(base, f"sweep{args.points}")
    cmd = [sys.executable, "-m", "exo_tools.cli", "sweep", "--json", "--out", out,
           "--random", str(args.points), "--seed", "1"]
    cmd += [a for k in KEYS for a in ("--vary", f"{k}=-20%:+20%")]
    if args.jobs:
        cmd += ["--jobs", str(args.jobs)]
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)   # the command and its workers
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"bench_sweep: exo sweep failed:\n{proc.stderr}")
    s = json.loads(proc.stdout)
    print(f"exo sweep, {s['points']} random points of the 30 s experiment (4 PMA parameters ±20 %), "
          f"{s['jobs']} processes:")
    print(f"  whole command {wall:.1f} s wall ({wall / max(1, s['ran']):.3f} s per point), {cpu:.1f} CPU s "
          f"over all processes ({cpu / s['jobs']:.1f} s per core); "
          f"inside the sweep {s['wall_time_s']:.1f} s; {s['ran']} ran, {s['failed']} failed")
    rms = [r["knee_rms_error_deg"] for r in s["table"] if r["status"] == "ok"]
    if rms:
        print(f"  knee RMS error over the points: {min(rms):.3f} ... {max(rms):.3f} deg")
    print("  target: 1000 points in <= 180 s")


if __name__ == "__main__":
    main()
