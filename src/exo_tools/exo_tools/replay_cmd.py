"""Replay a bag's ΔP commands open loop through the model and compare the simulated joint
angles with the measured ones: the paper's model check (Cao et al. 2018, Fig. 8, third row).

The bag needs /joint_states (sensor_msgs/JointState, joints hip and knee) and
/valve_command (exo_msgs/ValveCommand, header.stamp = the JointState it answers), as the
recorder node and `exo simulate --out` write them (docs/TOPICS.md). The commands are held
(ZOH) from their own stamps, whatever the rate; the replay starts from the first JointState
(its position and velocity; without a velocity, a fit of the first 20 ms of positions).

Per joint: rms_error_deg, max_error_deg, mean_error_deg (error = simulated - measured),
correlation, amplitude_ratio (std simulated / std measured) and phase_lag_s
(positive = the simulation lags the measurement). docs/VALIDATION.md explains them.

Examples:
  exo replay runs/sim_0001                         # through the default (nominal) model
  exo replay runs/rig_0001 --plot rig_replay.png   # rig bag vs nominal model: Fig. 8 row 3
  exo replay runs/rig_0001 --config fitted.yaml --json
  exo replay runs/rig_0001 --config config/rig.yaml          # through the rig's own model
  exo replay BAG --set model.pma.f1_n_per_bar=540 --start 5 --end 25
"""
from __future__ import annotations

import argparse
import math
import os

from exo_rig.contract import JOINT_NAMES

from .cli import CliError, add_config_options, add_output_option, load_cli_config, require_positive

HELP = "replay a bag's ΔP through the model; RMS/max error, correlation, phase lag per joint (Fig. 8 row 3)"


# ----------------------------------------------------------------------- shared with identify


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_options(parser, "replay with the config's rig extensions (valve dynamics, rig.model_overrides) "
                               "on or off (default: rig.enabled of the config)")


def add_bag_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--start", type=float, metavar="S",
                        help="start of the replayed window [s from the bag's first JointState]")
    parser.add_argument("--end", type=float, metavar="S",
                        help="end of the replayed window [s from the bag's first JointState]")
    parser.add_argument("--max-gap", type=float, default=None, metavar="S",
                        help="longest accepted interval without JointStates or commands [s] "
                             "(default 0.05; longer: refused unless --allow-gaps)")
    parser.add_argument("--allow-gaps", action="store_true",
                        help="replay bags with gaps longer than --max-gap anyway (a warning)")
    parser.add_argument("--command-time", choices=("stamp", "log"), default="stamp",
                        help="time of each command: its header.stamp (the JointState it answers; "
                             "default) or its log (receive) time")


def bag_options(args) -> dict:
    from .validate import DEFAULT_MAX_GAP_S

    for opt, v in (("--start", args.start), ("--end", args.end), ("--max-gap", args.max_gap)):
        if v is not None and not math.isfinite(v):
            raise CliError(f"{opt} must be a finite number, got {v}")
    if args.start is not None and args.start < 0:
        raise CliError(f"--start must be >= 0 s, got {args.start:g}")
    if args.start is not None and args.end is not None and not args.end > args.start:
        raise CliError(f"--end ({args.end:g} s) must be after --start ({args.start:g} s)")
    if args.max_gap is not None and not args.max_gap > 0:
        raise CliError(f"--max-gap must be > 0 s, got {args.max_gap:g}")
    return {"start_s": args.start, "end_s": args.end,
            "max_gap_s": DEFAULT_MAX_GAP_S if args.max_gap is None else args.max_gap,
            "allow_gaps": args.allow_gaps, "command_time": args.command_time}


# ----------------------------------------------------------------------- plot


def save_replay_plot(path, validation) -> str:
    """The paper's Fig. 8 third row for a validation: measured vs simulated angle, hip | knee
    (:func:`exo_tools.plots.plot_replay`), with the replay's RMS error and phase lag per panel."""
    import numpy as np

    from .plots import plot_replay, save_figure

    run, rep, s = validation.run, validation.replay, validation.summary
    t = run.t_s + run.t_offset_s
    nz = np.flatnonzero(np.any(run.dp_bar != 0.0, axis=1))   # "control on": the first ΔP ≠ 0
    on = float(run.cmd_t_s[nz[0]]) + run.t_offset_s if nz.size else -math.inf
    model = "with valve dynamics" if rep.rig_active else "nominal"
    title = (f"Same control signals, simulated vs real angles (Fig. 8, row 3): "
             f"{os.path.basename(os.path.normpath(run.path))} through "
             f"{os.path.basename(s['replay']['config'])} ({model})")
    fig = plot_replay(t, run.q_rad, rep.q_rad, labels=("real", "simulated"),
                      control_start_s=on if on > run.t_offset_s + 1e-9 else None, title=title)
    # the paper's wording per panel: "Real hip angle" / "Simulated hip angle", time 0-30 s
    period = run.info.get("gaps", {}).get("joint_states", {}).get("nominal_period_s") or 0.0
    for ax, joint in zip(fig.axes, JOINT_NAMES):
        m = s["joints"][joint]
        ax.set_xlim(float(t[0]), float(t[-1]) + period)
        ax.set_title(f"{joint.capitalize()} joint: simulated vs real angle", fontsize=9.5)
        ax.set_ylabel(f"{joint.capitalize()} angle [°]")
        ax.set_xlabel("Time [s]")
        for text, what in zip(ax.get_legend().get_texts(), ("Real", "Simulated")):
            text.set_text(f"{what} {joint} angle")
        lag = m["phase_lag_s"]
        if lag is None:
            lag_text = "phase lag n/a"
        elif abs(lag) < 5e-5:
            lag_text = "phase lag 0 ms"
        else:
            lag_text = f"simulated {'lags' if lag > 0 else 'leads'} by {abs(lag) * 1e3:.1f} ms"
        ax.text(0.99, 0.97, f"RMS error {m['rms_error_deg']:.2f}°, max {m['max_error_deg']:.2f}°\n"
                f"correlation {m['correlation']:.4f}, {lag_text}"
                if m["correlation"] is not None else f"RMS error {m['rms_error_deg']:.2f}°",
                transform=ax.transAxes, ha="right", va="top", fontsize=7.5,
                bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.8", "alpha": 0.9})
    return save_figure(fig, path)


# ----------------------------------------------------------------------- command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", help="bag directory (or .mcap file)")
    add_config_arguments(parser)
    add_bag_arguments(parser)
    parser.add_argument("--max-lag", type=float, default=1.0, metavar="S",
                        help="phase lag search range ±S [s] (default 1)")
    add_output_option(parser, "--plot", suffixes=(".png",), metavar="FILE.png",
                      help="draw measured vs simulated angles, hip | knee (the paper's Fig. 8, third row)")


def run(args: argparse.Namespace, progress) -> dict:
    from .validate import ValidationError, validate_bag

    config_path, cfg, sets = load_cli_config(args)
    opts = bag_options(args)
    require_positive("--max-lag", args.max_lag)
    if not os.path.exists(args.bag):
        raise CliError(f"no such bag: {args.bag}")
    try:
        v = validate_bag(args.bag, cfg, rig=args.rig, max_lag_s=args.max_lag, **opts)
    except ValidationError as err:
        raise CliError(str(err)) from None
    s = v.summary
    for w in s["warnings"]:
        progress(f"warning: {w}")
    progress(f"replayed {s['replay']['duration_s']:.3f} s of {args.bag} through {os.path.basename(config_path)} "
             f"({s['replay']['model']}) in {s['replay']['load_time_s'] + s['replay']['replay_time_s']:.3f} s "
             f"(load {s['replay']['load_time_s']:.3f} s, replay {s['replay']['replay_time_s']:.3f} s)")
    s["replay"].update(config=config_path, overrides=sets)
    if args.plot is not None:
        path = save_replay_plot(args.plot, v)
        s["plot"] = os.path.abspath(path)
        progress(f"plot written to {args.plot}")
    return s
