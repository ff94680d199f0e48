"""Per-tick cost of the controllers and of the reference trajectories.

Prints µs per call (median over repeats of a timed loop) for
ProxySlidingModeController.update, PIDController.update (both kinds) and
Trajectory.sample of every trajectory type.
The control period is 500 µs (2 kHz), two joints per tick.

Run from the repository root:
    PYTHONPATH=src/exo_sim:src/exo_control:src/exo_tools python bench/bench_controller.py
Options: --calls N (calls per repeat, default 20000), --repeats R (default 7).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time

from exo_control.factory import make_controller
from exo_rig.config import default_config_path, load_config, with_overrides
from exo_tools.trajectories import CsvTrajectory, GaitTrajectory, make_trajectory, write_trajectory_csv

T = 0.0005
GAINS = dict(K=60.0, B=2.0, L=300.0, H=0.2, F=3.0)


def median_us(fn, calls: int, repeats: int) -> float:
    """Median over repeats of the mean time per call of fn(i), in µs."""
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(calls)
        per_call.append((time.perf_counter_ns() - t0) / calls / 1000.0)
    return statistics.median(per_call)


def controller_loop(kind: str, saturating: bool):
    ctrl = make_controller(kind, **GAINS, T=T)
    ctrl.reset(0.0)
    amp = 1.0 if saturating else 0.01
    # precomputed inputs so that only update() is timed (besides the loop)
    qr = [amp * math.sin(7.0 * i * T) for i in range(4096)]
    qm = [0.9 * amp * math.sin(7.0 * i * T - 0.1) for i in range(4096)]
    update = ctrl.update

    def run(calls: int) -> None:
        for i in range(calls):
            j = i & 4095
            update(qr[j], qm[j])
    return run


def empty_loop():
    qr = [0.0] * 4096

    def run(calls: int) -> None:
        for i in range(calls):
            j = i & 4095
            _ = qr[j]
    return run


def trajectory_loop(traj):
    sample = traj.sample

    def run(calls: int) -> None:
        for i in range(calls):
            sample(4.0 + (i % 40000) * T)
    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    n, r = args.calls, args.repeats

    print(f"python {sys.version.split()[0]}, {n} calls x {r} repeats, median µs/call")
    base = median_us(empty_loop(), n, r)
    print(f"  {'empty loop (subtracted below)':44s} {base:7.3f}")
    print("controllers (one joint, one update):")
    for kind in ("psmc", "pid", "pid_antiwindup"):
        for sat in (False, True):
            us = median_us(controller_loop(kind, sat), n, r) - base
            label = f"{kind}.update ({'saturating' if sat else 'unsaturated'})"
            print(f"  {label:44s} {us:7.3f}")

    print("trajectories (both joints, one sample):")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "ref.csv")
        cfg = load_config(default_config_path())
        kinds = {k: make_trajectory(with_overrides(cfg, {"reference.type": k}).reference)
                 for k in ("sinusoid", "step", "ramp", "gait")}   # config/default.yaml's blocks
        src = kinds["sinusoid"]
        times = [i * 0.001 for i in range(30001)]  # 30 s at 1 kHz
        write_trajectory_csv(path, times, [src.sample(t).q_rad[0] for t in times],
                             [src.sample(t).q_rad[1] for t in times])
        trajs = {
            **kinds,
            "gait (inside the blend)": GaitTrajectory("Free", 4.0, 4.0, blend_time_s=30.0),
            "csv linear (30001 rows)": CsvTrajectory(path, "linear"),
            "csv cubic (30001 rows)": CsvTrajectory(path, "cubic"),
        }
        for name, tr in trajs.items():
            us = median_us(trajectory_loop(tr), n, r) - base
            print(f"  {name + '.sample':44s} {us:7.3f}")
    print(f"budget: control period {T * 1e6:.0f} µs; per tick the node calls "
          "2 updates + 1 sample")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
