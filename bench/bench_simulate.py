"""Speed of the offline closed loop (`exo_tools.simulate.run_closed_loop`).

Prints simulated seconds per wall second of the default 30 s Fig. 8 run (median of
several runs; the target is >= 50x, i.e. 30 s in < 0.6 s), the same per CPU second of
this process (what it costs on an idle core: other processes on the machine change the
wall figure, not this one), the whole call including set-up and the conversion to numpy,
and where the time of one tick goes (µs per call of each piece, timed alone).

Run from the repository root (after `source scripts/env.sh`):
    python bench/bench_simulate.py [--runs 5] [--duration 30] [--config FILE]
"""
from __future__ import annotations

import argparse
import statistics
import time

from exo_control.control_loop import control_loop_from_config
from exo_sim.config import default_config_path, load_config
from exo_sim.plant import Plant
from exo_tools.simulate import make_reference, run_closed_loop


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=None, help="simulated s (default: the config's)")
    ap.add_argument("--config", default=None)
    args = ap.parse_args()
    cfg = load_config(args.config or default_config_path("default.yaml"))
    run_closed_loop(cfg, duration_s=1.0)   # warm-up (imports, code generation)
    wall, cpu, total = [], [], []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        r = run_closed_loop(cfg, duration_s=args.duration)
        total.append(time.perf_counter() - t0)
        wall.append(r.wall_time_s)
        cpu.append(r.cpu_time_s)
    sim = r.duration_s
    print(f"offline closed loop: {sim:g} s simulated ({r.n_ticks} ticks of {r.step_s * 1e3:g} ms), "
          f"{r.controller_type}, {r.reference_type}, median of {args.runs} runs")
    print(f"  simulated s per wall s  (reference + loop)      {sim / statistics.median(wall):7.1f} x"
          f"   ({statistics.median(wall):.3f} s)")
    print(f"  simulated s per CPU s   (reference + loop)      {sim / statistics.median(cpu):7.1f} x"
          f"   ({statistics.median(cpu):.3f} s)")
    print(f"  simulated s per wall s  (whole call, + arrays)  {sim / statistics.median(total):7.1f} x"
          f"   ({statistics.median(total):.3f} s)")
    print(f"  target: >= 50 x  ({sim / 50:.2f} s for {sim:g} s)")
    print("per tick, CPU µs per call (timed alone):")
    parts = pieces(cfg)
    for name, us in parts.items():
        print(f"  {name:34s} {us:6.2f}")
    per_tick = statistics.median(cpu) / r.n_ticks * 1e6
    known = sum(v for k, v in parts.items() if "diagnostics" not in k)
    print(f"  {'whole tick (from the run)':34s} {per_tick:6.2f}   (recording and loop overhead "
          f"{per_tick - known:.2f})")


if __name__ == "__main__":
    main()
