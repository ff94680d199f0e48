r"""Run the paper's Fig. 8 experiment offline (no ROS): plant + controller + reference in
one process, stepped exactly like the lockstep node graph (exo_tools.simulate).

Prints the tracking metrics per joint over the metric window (default from
experiment.metric_start_s): RMS and max error [deg], max |ΔP| [bar], saturated fraction.

Examples:
  exo simulate                                   # default config: PSMC, sinusoid, 30 s
  exo simulate --controller pid --json
  exo simulate --config config/variants/m2_23kg.yaml --plot m2.png
  exo simulate --reference step --set experiment.initial_position_deg.hip=10 \\
               --set experiment.initial_position_deg.knee=20 --duration 10
  exo simulate --set model.pma.f1_n_per_bar=540 --out runs/f1_540 --csv runs/f1_540.csv
  exo simulate --config config/rig.yaml --plot rig.png   # realistic rig: replay differs
"""
from __future__ import annotations

import argparse
import math
import os
import time

from exo_rig.config import CONTROLLER_TYPES as CONTROLLERS
from exo_rig.config import REFERENCE_TYPES

from .cli import CliError, add_config_options, add_output_option, load_cli_config, require_positive
from .metrics import RUN_SUMMARY_KEYS, result_metrics
from .simulate import model_replay, run_closed_loop, run_window, write_bag, write_csv

HELP = "run the Fig. 8 experiment offline (closed loop, no ROS); metrics, bag, CSV, plot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_options(parser, "force the simulated rig imperfections (valves, encoders, parameter "
                               "mismatch) on or off (default: rig.enabled of the config)")
    parser.add_argument("--controller", metavar="{" + ",".join(CONTROLLERS) + "}",
                        help="override controller.type")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated time [s] (default experiment.duration_s)")
    parser.add_argument("--reference", metavar="{" + ",".join(REFERENCE_TYPES) + "}",
                        help="override reference.type (its block comes from the config; csv needs "
                             "--set reference.csv.path=FILE)")
    parser.add_argument("--metric-start", type=float, metavar="S",
                        help="start of the metric window [s] (default experiment.metric_start_s)")
    parser.add_argument("--loop-delay-ticks", type=int, default=0, metavar="N",
                        help="apply each command N ticks late (computation/communication delay)")
    add_output_option(parser, "--out", directory=True, metavar="BAG_DIR",
                      help="write a rosbag2 (MCAP) bag with the live graph's topics")
    add_output_option(parser, "--csv", metavar="FILE",
                      help="write a per-tick CSV (header names carry the units)")
    add_output_option(parser, "--plot", suffixes=(".png",), metavar="FILE.png",
                      help="draw the Fig. 8 layout (ΔP | tracking | model replay vs measured)")


def run(args: argparse.Namespace, progress) -> dict:
    preset = {}   # --controller/--reference, applied before the --set overrides
    for what, value, allowed in (("controller", args.controller, CONTROLLERS),
                                 ("reference", args.reference, REFERENCE_TYPES)):
        if value is not None:
            if value not in allowed:
                raise CliError(f"unknown {what} {value!r}; expected one of {', '.join(allowed)}")
            preset[f"{what}.type"] = value

    def hint(err) -> str:
        csv = args.reference == "csv" and "reference.csv" in str(err)
        return " (give the file with --set reference.csv.path=FILE)" if csv else ""
    config_path, cfg, sets = load_cli_config(args, preset, hint)
    require_positive("--duration", args.duration)
    if args.loop_delay_ticks < 0:
        raise CliError(f"--loop-delay-ticks must be >= 0, got {args.loop_delay_ticks}")
    duration, metric_start = run_window(cfg, args.duration, args.metric_start)
    if args.metric_start is None and metric_start != cfg.experiment.metric_start_s:
        progress(f"note: experiment.metric_start_s = {cfg.experiment.metric_start_s:g} s is past the end "
                 f"of a {duration:g} s run; metrics over the whole run")
    elif args.metric_start is not None and not (math.isfinite(metric_start) and metric_start < duration):
        raise CliError(f"--metric-start {metric_start:g} s must lie inside the run (duration {duration:g} s)")

    progress(f"simulating {duration:g} s: {cfg.controller.type}, {cfg.reference.type} reference, "
             f"{os.path.basename(config_path)}")
    try:
        result = run_closed_loop(cfg, duration_s=duration, loop_delay_ticks=args.loop_delay_ticks,
                                 rig=args.rig)
    except ValueError as err:  # ConfigError is one; e.g. a trajectory file that does not parse
        raise CliError(str(err)) from None
    metrics = result_metrics(result, t_start_s=metric_start)
    joints = {j: {k: m[k] for k in RUN_SUMMARY_KEYS} for j, m in metrics.items()}
    settings = {
        "config": config_path, "controller": result.controller_type, "reference": result.reference_type,
        "duration_s": result.duration_s, "ticks": result.n_ticks, "step_s": result.step_s,
        "sample_time_s": result.sample_time_s, "metric_start_s": metric_start,
        "loop_delay_ticks": result.loop_delay_ticks, "rig": result.rig_active, "overrides": sets,
        **{key: round(getattr(result, key), digits) for key, digits in (
            ("wall_time_s", 4), ("real_time_factor", 2), ("cpu_time_s", 4), ("cpu_real_time_factor", 2))},
    }
    outputs = {"bag": None, "csv": None, "plot": None}
    if args.out is not None:
        from .bag import BagError

        t0 = time.perf_counter()
        progress(f"writing bag {args.out}")
        try:
            summary = write_bag(result, args.out, overwrite=args.overwrite)
        except BagError as err:
            raise CliError(f"--out: {err}") from None
        outputs["bag"] = {"path": os.path.abspath(args.out), "message_count": summary["message_count"],
                          "topics": summary["topics"], "write_time_s": round(time.perf_counter() - t0, 3)}
    if args.csv is not None:
        progress(f"writing CSV {args.csv}")
        info = write_csv(result, args.csv)
        outputs["csv"] = {**info, "path": os.path.abspath(info["path"])}
    if args.plot is not None:
        from .plots import fig8_figure, save_figure

        progress(f"replaying the applied ΔP through the model and drawing {args.plot}")
        rep = model_replay(result)
        save_figure(fig8_figure(result, rep.q_rad, metric_start_s=metric_start), args.plot)
        outputs["plot"] = {"path": os.path.abspath(args.plot)}
    return {"joints": joints, "settings": settings, "outputs": outputs}
