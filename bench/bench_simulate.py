"""Speed of the offline closed loop (`exo_tools.simulate.run_closed_loop`).

Runs the default 30 s Fig. 8 experiment on both paths of run_closed_loop, alternating them
in one process so that both see the same machine: the compiled loop (the fast path,
exo_tools.closed_loop) and the general path (the Plant and ControlLoop objects tick by tick,
what the ROS nodes run).  For each it prints simulated seconds per wall second (median of
several runs; the target is >= 300x, i.e. 30 s in < 0.1 s), the same
per CPU second of this process (what it costs on an idle core: other processes on the
machine change the wall figure, not this one), the whole call including set-up and the
conversion to numpy, and µs per tick.  It checks that both paths give the same record, and
shows where the time of one general-path tick goes (µs per call of each piece, timed alone).

Run from the repository root (after `source scripts/env.sh`):
    python bench/bench_simulate.py [--runs 5] [--duration 30] [--config FILE]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from exo_control.control_loop import control_loop_from_config
from exo_rig.config import default_config_path, load_config
from exo_sim.plant import Plant
from exo_tools.simulate import run_closed_loop
from exo_tools.trajectories import make_reference


def per_call_us(fn, n: int) -> float:
    t0 = time.process_time()
    fn(n)
    return (time.process_time() - t0) / n * 1e6


def pieces(cfg, n: int = 20000) -> dict:
    """CPU µs per call of what one tick does."""
    plant = Plant(cfg)
    loop = control_loop_from_config(cfg.controller, 0.0)
    traj = make_reference(cfg)
    h = plant.step_s

    def empty(k):
        for _ in range(k):
            pass

    def step(k):
        s = plant.step
        for _ in range(k):
            s(0.1, 0.2)

    def compute(k):
        c = loop.compute
        for i in range(k):
            c(i * h, (0.1, 0.2), (0.11, 0.21))

    def sample(k):
        s = traj.sample
        for i in range(k):
            s(5.0 + i * h)

    def measure(k):
        m = plant.measured_position
        for _ in range(k):
            m()

    def diagnostics(k):
        d = plant.diagnostics
        for _ in range(k):
            d()

    base = per_call_us(empty, n)
    return {name: per_call_us(fn, n) - base for name, fn in (
        ("Plant.step", step), ("ControlLoop.compute (2 joints)", compute),
        ("Trajectory.sample", sample), ("Plant.measured_position", measure),
        ("Plant.diagnostics (not per tick)", diagnostics))}


def same_record(a, b) -> bool:
    """Every recorded array of two runs equal bit for bit (and the final state)."""
    fields = [f.name for f in dataclasses.fields(a) if isinstance(getattr(a, f.name), np.ndarray)]
    return a.final_state == b.final_state and all(
        getattr(a, f).dtype == getattr(b, f).dtype and getattr(a, f).tobytes() == getattr(b, f).tobytes()
        for f in fields)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=None, help="simulated s (default: the config's)")
    ap.add_argument("--config", default=None)
    args = ap.parse_args()
    cfg = load_config(args.config or default_config_path("default.yaml"))
    for fast in (True, False):   # warm-up (imports, compilation or the cache)
        run_closed_loop(cfg, duration_s=1.0, fast=fast)
    times = {True: ([], [], []), False: ([], [], [])}   # wall, cpu, whole call
    last = {}
    for _ in range(args.runs):
        for fast in (True, False):   # alternating: both paths see the same load
            t0 = time.perf_counter()
            r = run_closed_loop(cfg, duration_s=args.duration, fast=fast)
            wall, cpu, total = times[fast]
            total.append(time.perf_counter() - t0)
            wall.append(r.wall_time_s)
            cpu.append(r.cpu_time_s)
            last[fast] = r
    r = last[True]
    if not r.fast_path:
        raise SystemExit("the fast path did not run for this config (see simulate._compiled_loop)")
    sim = r.duration_s
    med = {fast: [statistics.median(v) for v in times[fast]] for fast in times}
    print(f"offline closed loop: {sim:g} s simulated ({r.n_ticks} ticks of {r.step_s * 1e3:g} ms), "
          f"{r.controller_type}, {r.reference_type}, rig {'on' if r.rig_active else 'off'}, "
          f"median of {args.runs} runs per path (alternating)")
    paths = (True, False)
    print(f"  {'':46s} {'fast (compiled)':>17s}  {'general':>17s}")
    rows = (("simulated s per wall s  (reference + loop)", 0),
            ("simulated s per CPU s   (reference + loop)", 1),
            ("simulated s per wall s  (whole call, + arrays)", 2))
    for label, i in rows:
        print(f"  {label:46s} " + "  ".join(f"{sim / med[f][i]:6.1f} x ({med[f][i]:5.3f} s)" for f in paths))
    print(f"  {'CPU µs per tick':46s} " + "  ".join(f"{med[f][1] / r.n_ticks * 1e6:17.2f}" for f in paths))
    print(f"  fast path {med[False][0] / med[True][0]:.2f}x (wall), {med[False][1] / med[True][1]:.2f}x (CPU) "
          f"faster; records bit-identical: {same_record(last[True], last[False])}")
    print(f"  target: >= 300 x  ({sim / 300:.2f} s for {sim:g} s)")
    print("general path, per tick, CPU µs per call (timed alone):")
    parts = pieces(cfg)
    for name, us in parts.items():
        print(f"  {name:34s} {us:6.2f}")
    per_tick = med[False][1] / r.n_ticks * 1e6
    known = sum(v for k, v in parts.items() if "diagnostics" not in k)
    print(f"  {'whole tick (from the run)':34s} {per_tick:6.2f}   (recording and loop overhead "
          f"{per_tick - known:.2f})")


if __name__ == "__main__":
    main()
