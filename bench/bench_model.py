"""Benchmark of the exoskeleton model: per-tick plant step, replay, batch replay.

    python bench/bench_model.py [--quick]

Prints medians over several repeats (the machines have two noisy cores, so single runs
scatter by tens of percent); the plant step also shows the best run.  Figures:
- µs per plant step (RK4, SIE, RK4 with the rig's valve dynamics) and the simulated seconds
  per wall second of the plant alone;
- replay(): steps per second of a single open-loop replay;
- batch_replay() for 1000 parameter sets: joint-steps per second (members x steps x 2 joints),
  with and without the one-off set-up (validating the 1000 parameter sets).
"""

import argparse
import math
import os
import statistics
import sys
import time

try:
    import exo_sim  # noqa: F401  (installed package or PYTHONPATH)
except ImportError:  # plain source checkout before packaging
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src", "exo_sim"))

import numpy as np

from exo_rig.config import default_config_path, load_config, with_overrides
from exo_sim.plant import Plant
from exo_sim.replay import batch_replay, replay


def timings(fn, repeats):
    """(median wall, median CPU) time of ``fn`` over ``repeats`` runs [s].  CPU time (this
    process) is robust to other load on the machine; wall time is what a loop sees."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def plant_step_us(cfg, rig, n, repeats):
    plant = Plant(cfg, rig=rig)
    step = plant.step
    cmd = [(2.5 * math.sin(k * 0.003), 3.5 * math.sin(k * 0.002)) for k in range(n)]

    def run():
        plant.reset()
        for dph, dpk in cmd:
            step(dph, dpk)
    wall, cpu = timings(run, repeats)
    return wall / n * 1e6, cpu / n * 1e6


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats (smoke test)")
    args = ap.parse_args()
    n, repeats = (2000, 3) if args.quick else (20000, 7)
    cfg = load_config(default_config_path("default.yaml"))
    rig_cfg = load_config(default_config_path("rig.yaml"))
    h = cfg.integrator.step_s

    print(f"plant step (median of {repeats} x {n} steps, step_s = {h * 1e3:g} ms):")
    for name, c, rig in (("RK4", cfg, False),
                         ("SIE", with_overrides(cfg, {"integrator.method": "sie"}), False),
                         ("RK4 + rig (valve lag/delay)", rig_cfg, True)):
        us, cpu = plant_step_us(c, rig, n, repeats)
        print(f"  {name:28s} {us:6.2f} us/step wall ({cpu:5.2f} CPU)   "
              f"{h / (us * 1e-6):6.1f} simulated s per wall s ({h / (cpu * 1e-6):5.1f} per CPU s)")

    t = np.arange(n) * h
    dp = np.column_stack([2.5 * np.sin(t), 3.5 * np.sin(1.3 * t)])
    sec, cpu = timings(lambda: replay(cfg, t, dp, (0.1, 0.2)), repeats)
    print(f"replay(): {n / sec:,.0f} steps/s wall, {n / cpu:,.0f} per CPU s (incl. output arrays)")

    b = 1000
    n_b = 500 if args.quick else 2000
    rng = np.random.default_rng(0)
    sets = {"model.pma.f1_n_per_bar": rng.uniform(500, 620, b),
            "model.pma.k0_n_per_m": rng.uniform(21000, 24000, b),
            "model.alpha.alpha0": rng.uniform(0.0, 0.2, b)}
    tb, dpb = t[:n_b], dp[:n_b]
    r_b = 1 if args.quick else 3
    total, total_cpu = timings(lambda: batch_replay(cfg, sets, tb, dpb, (0.1, 0.2)), r_b)
    setup, setup_cpu = timings(lambda: batch_replay(cfg, sets, tb[:1], dpb[:1], (0.1, 0.2)), r_b)
    js = b * n_b * 2
    print(f"batch_replay(), {b} parameter sets x {n_b} steps, 2 joints (median of {r_b}):")
    print(f"  {js / total:,.0f} joint-steps/s overall ({total:.2f} s wall, of which set-up {setup:.2f} s; "
          f"CPU: {js / total_cpu:,.0f}/s)")
    print(f"  {js / (total - setup):,.0f} joint-steps/s integration only "
          f"({(total - setup) / n_b * 1e6:.0f} us per batch step; CPU: {js / (total_cpu - setup_cpu):,.0f}/s)")


if __name__ == "__main__":
    main()
