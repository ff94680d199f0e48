"""Fit model parameters to one or more bags by least squares on the replay residuals.

Each bag's ΔP commands are replayed open loop (as `exo replay` does) through the model with
candidate parameters; the residual is simulated − measured joint angle at every JointState
(hip and knee, all bags stacked, rad). scipy.optimize.least_squares (dogbox, bounds) with a
forward-difference Jacobian: one batch of replays per Jacobian, one member per parameter.
Progress (iteration, cost, RMS, parameters) goes to stderr.

Parameters (--params, comma separated): f1, k0, b0_sum, alpha0, alpha1, valve_tau, f0, k1,
b0_inflation/b0i, b0_deflation/b0d, b1i, b1d, b1_sum, r, m1, m2, l1, l2, I1, I2, g, or any
dotted numeric model.* key. Identifiability (docs/MODEL.md I-4, I-9, I-11; docs/VALIDATION.md):
b0_inflation and b0_deflation act only through their sum (asked for both, their sum is
fitted with the ratio fixed); f0 has no effect; k1 and b1 are negligible (warning); alpha
is weakly identifiable (warning). valve_tau (rig.valve.time_constant_s) fits a first-order
valve lag, which the nominal model lacks; the transport delay is held at the config value
(--set rig.valve.transport_delay_s=0.003).

Reported: estimates with standard errors (cov = s² (JᵀJ)⁻¹ at the solution, a lower bound:
the residuals are autocorrelated), parameter correlations, cond(JᵀJ), and the replay RMS
error per joint before and after, per bag and over all. --out-config writes the config with
the fitted values (full, or `base:` + overrides with --out-format base).

Examples:
  exo identify runs/rig_0001                                   # f1, k0, b0_sum, valve_tau
  exo identify runs/rig_0001 runs/rig_0002 --params f1,k0,b0_sum,valve_tau --out-config fitted.yaml
  exo identify runs/rig_0001 --params f1,k0,b0_inflation,b0_deflation,alpha0,alpha1 --json
  exo identify BAG --params f1,k0 --max-time 60 --out-config f.yaml --out-format base
"""
from __future__ import annotations

import argparse
import os

from exo_rig.config import ConfigError, dump_config, dump_overrides, effective_model, load_config, with_overrides

from .cli import CliError, add_output_option, require_positive
from .replay_cmd import add_bag_arguments, add_config_arguments, bag_options, load_cli_config

HELP = "fit model parameters to bags by least squares on the replay error; estimates, uncertainty, fitted config"

DEFAULT_PARAMS = "f1,k0,b0_sum,valve_tau"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", metavar="BAG", help="bag directories (or .mcap files)")
    add_config_arguments(parser)
    parser.add_argument("--params", default=DEFAULT_PARAMS, metavar="P1,P2,...",
                        help=f"parameters to fit (default {DEFAULT_PARAMS}); short names or dotted model.* keys")
    add_output_option(parser, "--out-config", suffixes=(".yaml", ".yml"), metavar="FILE.yaml",
                      help="write the config with the fitted values")
    parser.add_argument("--out-format", choices=("full", "base"), default="full",
                        help="full config (default) or `base: <config>` + the fitted overrides")
    parser.add_argument("--max-time", type=float, metavar="S",
                        help="stop after S seconds with the best estimate so far")
    parser.add_argument("--max-iterations", type=int, default=30, metavar="N",
                        help="most residual evaluations of the optimiser (default 30)")
    parser.add_argument("--valve", action="store_true",
                        help="replay with the config's valve dynamics even if valve_tau is not fitted")
    add_bag_arguments(parser)


def write_fitted_config(path: str, base_path: str, base_cfg, fitted_cfg, overrides: dict, fmt: str,
                        header: str, rig_active: bool) -> str:
    """Write the fitted config; returns the format actually written ("full" or "base").

    ``base`` writes ``base: <relative path>`` and the fitted values as nested keys; it is
    checked by loading it back (same replay model and valve as the fitted config) and falls
    back to ``full`` when the base's own rig overrides would shadow the fitted values."""
    if fmt == "base":
        # the keys of rig.model_overrides after the others, with any fitted model key that the
        # base's active rig overrides would shadow
        rig_key = "rig.model_overrides."
        shadowed = base_cfg.rig.model_overrides if rig_active else {}
        ordered = dict(sorted(overrides.items(), key=lambda kv: kv[0].startswith(rig_key)))
        ordered.update({rig_key + k.removeprefix("model."): v for k, v in overrides.items()
                        if k.startswith("model.") and k.removeprefix("model.") in shadowed})
        rel = os.path.relpath(os.path.abspath(base_path), os.path.dirname(os.path.abspath(path)))
        if rel.startswith(".."):  # not below the output's directory: an absolute path is clearer
            rel = os.path.abspath(base_path)
        dump_overrides(rel, ordered, path, header)
        try:
            back = load_config(path)
            if (effective_model(back, back.rig.enabled) == effective_model(fitted_cfg, fitted_cfg.rig.enabled)
                    and back.rig.enabled == fitted_cfg.rig.enabled and back.rig.valve == fitted_cfg.rig.valve):
                return "base"
        except ConfigError:
            pass
    dump_config(fitted_cfg, path, header=header)
    return "full"


def run(args: argparse.Namespace, progress) -> dict:
    from . import identify as ident
    from .validate import ValidationError, load_run, to_run_data

    config_path, cfg, sets = load_cli_config(args)
    opts = bag_options(args)
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    require_positive("--max-time", args.max_time)
    if args.max_iterations < 1:
        raise CliError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    rig_active = cfg.rig.enabled if args.rig is None else bool(args.rig)
    try:  # parameter errors before the (slow) loading
        ident.resolve_params(names, ident.flatten_config(cfg, rig_active))
    except (ident.IdentifyError, ConfigError) as err:
        raise CliError(f"--params: {err}") from None
    runs, bag_rows = [], []
    for path in args.bags:
        if not os.path.exists(path):
            raise CliError(f"no such bag: {path}")
        try:
            r = load_run(path, **opts)
        except ValidationError as err:
            raise CliError(str(err)) from None
        for w in r.warnings:
            progress(f"warning: {path}: {w}")
        progress(f"loaded {path}: {r.duration_s:.3f} s, {r.t_s.size} JointStates, {r.cmd_t_s.size} commands")
        runs.append(to_run_data(r))
        bag_rows.append({"bag": os.path.abspath(path), "duration_s": r.duration_s,
                         "joint_states": int(r.t_s.size), "window_s": r.info["window_s"]})
    try:
        res = ident.identify(cfg, runs, names, max_time_s=args.max_time, max_iterations=args.max_iterations,
                             valve=args.valve, progress=progress, rig=args.rig)
    except (ident.IdentifyError, ConfigError) as err:
        raise CliError(str(err)) from None
    out = res.as_dict()
    for i, row in enumerate(bag_rows):
        row["rms_error_deg"] = ident.rms_deg(res.rms_before_rad[i], res.rms_after_rad[i])
    out.update(bags=bag_rows, config=config_path, overrides=sets, fitted_values=dict(res.overrides),
               out_config=None)
    for name, p in out["parameters"].items():
        se = p["std_error"]
        progress(f"  {name:>12s} = {p['estimate']:.6g} ± {se:.3g}  (start {p['start']:.6g})"
                 if se is not None else f"  {name:>12s} = {p['estimate']:.6g}")
    rb, ra = out["rms_error_deg"]["before"], out["rms_error_deg"]["after"]
    progress(f"replay RMS error hip {rb['hip']:.3f}° -> {ra['hip']:.3f}°, knee {rb['knee']:.3f}° -> "
             f"{ra['knee']:.3f}° ({out['status']}, {out['iterations']} iterations, {out['wall_time_s']:.1f} s)")
    if args.out_config is not None:
        # the fitted values; the rig section on if the valve dynamics were part of the fit (the
        # valve is then part of the identified model), else off (the nominal model is fitted)
        fit = dict(res.overrides)
        if res.valve != cfg.rig.enabled:
            fit["rig.enabled"] = res.valve
        fitted = with_overrides(ident.flatten_config(cfg, args.rig), fit)
        header = (f"exo identify: {', '.join(s.name for s in res.specs)} fitted to "
                  f"{', '.join(os.path.basename(os.path.normpath(b)) for b in args.bags)}\n"
                  f"start config: {config_path}\n"
                  + "".join(f"{k}: {v!r}\n" for k, v in res.overrides.items())
                  + f"replay RMS error after: hip {ra['hip']:.4f} deg, knee {ra['knee']:.4f} deg")
        fmt = write_fitted_config(args.out_config, config_path, cfg, fitted, {**sets, **fit}, args.out_format,
                                  header, rig_active)
        if fmt != args.out_format:
            progress(f"warning: --out-format base cannot express the fit over {config_path} "
                     f"(its rig.model_overrides shadow it); wrote a full config")
        out["out_config"] = {"path": os.path.abspath(args.out_config), "format": fmt}
        progress(f"fitted config written to {args.out_config}")
    return out
