r"""Closed-loop runs of the experiment over a grid or a random sample of config values, in
parallel, with the Fig. 8 tracking metrics of every point (exo_tools.simulate, as
`exo simulate` runs it: a point's metrics equal `exo simulate --set KEY=VALUE ...` of its
values).

Each --vary KEY=SPEC names a config key (dotted, as for --set) and its values:

  KEY=LO:HI:N        N values evenly spaced from LO to HI (both included)
  KEY=-20%:+20%:5    the same relative to the key's value in the config (x (1 + p/100))
  KEY=V1,V2,...      a list of values (numbers, percentages or words, e.g. pid,psmc)
  KEY=LO:HI          a range without a count: only with --random

Without --random the points are every combination of the --vary values (a grid); with
--random N they are N points drawn uniformly (ranges: uniform in [LO, HI]; lists: one of
the values) with --seed.  Points run on --jobs worker processes (default: every core).

The output directory (--out, required; never replaced, whatever --overwrite says) holds
sweep.json (what the sweep is), points.jsonl
(one line per finished point, written as points finish), table.csv and plot.png (with
matplotlib: a heat map of the RMS errors for two grid keys, the RMS errors against the value
for one, otherwise the sensitivity of the RMS errors to each key: standardised regression
coefficients).  Running the same sweep again into the same directory resumes it: finished
points are skipped.  A directory that holds anything else, or another sweep, is refused.

Examples:
  exo sweep --out runs/pma20 --vary model.pma.f1_n_per_bar=-20%:+20%:5 \
            --vary model.pma.k0_n_per_m=-20%:+20%:5
  exo sweep --out runs/gains --vary controller.joints.hip.K_bar_per_rad=20,40,60,100 \
            --vary controller.joints.hip.B_bar_s_per_rad=0.5,1,2
  exo sweep --out runs/robust --random 1000 --seed 1 --vary model.pma.f1_n_per_bar=-20%:+20% \
            --vary model.pma.k0_n_per_m=-20%:+20% --vary model.links.m2_kg=-20%:+20% --json
"""
from __future__ import annotations

import argparse
import csv
import itertools
import json
import multiprocessing
import os
import time
from dataclasses import dataclass
from pathlib import Path

from exo_rig.contract import JOINT_NAMES as JOINTS

from .cli import CliError, add_config_options, add_output_option, load_cli_config, require_positive
from .metrics import RUN_SUMMARY_KEYS as METRICS

HELP = "closed-loop runs over a grid or random sample of config values, in parallel; metrics table, plot"

FORMAT = "exo-sweep-1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="output directory (created; a re-run of the same sweep resumes it)")
    parser.add_argument("--vary", action="append", default=[], metavar="KEY=SPEC",
                        help="a swept config key and its values: LO:HI:N, -20%%:+20%%:N, V1,V2,... "
                             "or LO:HI (with --random); repeat for more keys")
    parser.add_argument("--random", type=int, metavar="N",
                        help="N random points instead of the full grid")
    parser.add_argument("--seed", type=int, default=0, help="seed of --random (default 0)")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="worker processes (default: the number of cores)")
    add_config_options(parser, "force the rig extensions on/off (default: rig.enabled)")
    parser.add_argument("--duration", type=float, metavar="S", help="run length (default: experiment.duration_s)")
    parser.add_argument("--metric-start", type=float, metavar="S",
                        help="metric window start (default: experiment.metric_start_s)")
    add_output_option(parser, "--csv", metavar="FILE", help="also write the table to FILE")
    add_output_option(parser, "--plot", suffixes=(".png",), metavar="FILE.png",
                      help="also draw the plot to FILE.png")


# ---------------------------------------------------------------------- the swept values

@dataclass(frozen=True)
class Axis:
    """One swept key: ``values`` (grid), or a range ``low``..``high`` (random) when values is None."""

    key: str
    spec: str
    values: tuple = None
    low: float = None
    high: float = None


def _number(text: str, nominal, key: str) -> float:
    """A number, or a percentage of the config's value of ``key``."""
    t = text.strip()
    try:
        if t.endswith("%"):
            if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
                raise CliError(f"--vary {key}: a percentage needs a numeric config value (it is {nominal!r})")
            return nominal * (1.0 + float(t[:-1]) / 100.0)
        return float(t)
    except ValueError:
        raise CliError(f"--vary {key}: {text!r} is not a number or a percentage") from None


def _typed(value, nominal):
    """Whole numbers for integer keys."""
    if isinstance(nominal, int) and not isinstance(nominal, bool):
        return int(round(value))
    return float(value)


def parse_axis(text: str, cfg, random: bool) -> Axis:
    """One --vary KEY=SPEC (module docstring) against the base config."""
    from exo_rig.config import ConfigError, parse_override

    key, sep, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    if not sep or not key or not spec:
        raise CliError(f"--vary {text!r}: expected KEY=SPEC (e.g. model.pma.f1_n_per_bar=-20%:+20%:5)")
    nominal = cfg
    for part in key.split("."):
        if not hasattr(nominal, part):
            raise CliError(f"--vary {key}: not a key of the config")
        nominal = getattr(nominal, part)
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            raise CliError(f"--vary {key}: a range is LO:HI:N (or LO:HI with --random), got {spec!r}")
        lo, hi = _number(parts[0], nominal, key), _number(parts[1], nominal, key)
        if len(parts) == 2:
            if not random:
                raise CliError(f"--vary {key}: give the number of values, LO:HI:N (a bare range needs --random)")
            return Axis(key, spec, low=lo, high=hi)
        try:
            n = int(parts[2])
        except ValueError:
            n = 0
        if n < 1:
            raise CliError(f"--vary {key}: the number of values must be a whole number >= 1, got {parts[2]!r}")
        values = [lo + (hi - lo) * i / (n - 1) for i in range(n)] if n > 1 else [lo]
        return Axis(key, spec, values=tuple(_typed(v, nominal) for v in values))
    values = []
    for item in spec.split(","):
        item = item.strip()
        if not item:
            raise CliError(f"--vary {key}: empty value in {spec!r}")
        if item.endswith("%"):
            values.append(_typed(_number(item, nominal, key), nominal))
            continue
        try:
            values.append(parse_override(f"{key}={item}")[1])
        except ConfigError as err:
            raise CliError(f"--vary {key}: {err}") from None
    return Axis(key, spec, values=tuple(values))


def make_points(axes: list, random_n, seed: int) -> list:
    """The sweep's points: dicts {key: value}, the grid in --vary order or random draws."""
    if random_n is None:
        return [dict(zip((a.key for a in axes), combo)) for combo in itertools.product(*(a.values for a in axes))]
    import numpy as np

    rng = np.random.default_rng(seed)
    return [{a.key: float(rng.uniform(a.low, a.high)) if a.values is None
             else a.values[int(rng.integers(len(a.values)))] for a in axes}
            for _ in range(random_n)]


# ---------------------------------------------------------------------- one point (worker)

_BASE = {}


def _init_worker(config_path: str, sets: dict, settings: dict) -> None:
    from exo_rig.config import load_config

    _BASE.update(cfg=load_config(config_path), sets=sets, settings=settings)


def _worker(task) -> dict:
    """The metrics of one point ``(index, values)``: the worker's config with the sweep's
    ``--set`` overrides and the point's values applied together, run as `exo simulate` runs it."""
    from exo_rig.config import ConfigError, with_overrides
    from exo_sim.plant import PlantDiverged

    from .metrics import result_metrics
    from .simulate import run_closed_loop, run_window

    index, values = task
    settings = _BASE["settings"]
    try:
        point_cfg = with_overrides(_BASE["cfg"], {**_BASE["sets"], **values})
        duration, start = run_window(point_cfg, settings["duration_s"], settings["metric_start_s"])
        result = run_closed_loop(point_cfg, duration_s=duration, rig=settings["rig"])
        m = result_metrics(result, t_start_s=start)
    except (ConfigError, PlantDiverged, ValueError) as err:
        out = {"status": "failed", "error": str(err).splitlines()[0]}
    else:
        out = {"status": "ok", "joints": {j: {k: m[j][k] for k in METRICS} for j in JOINTS},
               "cpu_time_s": result.cpu_time_s}
    return {**out, "index": index, "values": values}


# ---------------------------------------------------------------------- output directory

def _open_out(out: Path, definition: dict) -> dict:
    """Create the output directory or check that it holds this sweep; the finished points
    by index."""
    meta = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not meta.is_file():
            raise CliError(f"--out {out}: holds files that are not a sweep's; refusing to overwrite "
                           f"(choose another directory)")
        try:
            old = json.loads(meta.read_text())
        except (OSError, ValueError) as err:
            raise CliError(f"--out {out}: unreadable sweep.json ({err}); refusing to overwrite") from None
        if old != json.loads(json.dumps(definition)):
            raise CliError(f"--out {out}: holds another sweep (different config, values or settings); "
                           f"refusing to overwrite (choose another directory)")
    else:
        out.mkdir(parents=True, exist_ok=True)
        tmp = meta.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(definition, indent=1) + "\n")
        os.replace(tmp, meta)
    done = {}
    lines = out / "points.jsonl"
    if lines.is_file():
        for line in lines.read_text().splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue   # a line cut short by an interrupted run: that point runs again
            done[int(rec["index"])] = rec
    return done


def _write_csv(path: Path, header, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([f"{v:.10g}" if isinstance(v, float) else v for v in row] for row in rows)


def draw_plot(path: Path, axes, records, grid: bool) -> str:
    """The sweep's figure (module docstring); returns what it shows."""
    import numpy as np
    from matplotlib.figure import Figure  # no pyplot: no global backend, nothing to close

    ok = [r for r in records if r["status"] == "ok"]
    numeric = [a for a in axes if all(isinstance(r["values"][a.key], (int, float))
                                      and not isinstance(r["values"][a.key], bool) for r in ok)]
    fig = Figure(figsize=(11, 4.5))
    panels = fig.subplots(1, 2)
    rms = {j: np.array([r["joints"][j]["rms_error_deg"] for r in ok]) for j in JOINTS}
    if grid and len(axes) == 2 and len(numeric) == 2 and ok:
        kind = "heat map"
        xs, ys = sorted(set(axes[0].values)), sorted(set(axes[1].values))
        for ax, j in zip(panels, JOINTS):
            z = np.full((len(ys), len(xs)), np.nan)
            for r, v in zip(ok, rms[j]):
                z[ys.index(r["values"][axes[1].key]), xs.index(r["values"][axes[0].key])] = v
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:.4g}" for x in xs], rotation=45)
            ax.set_yticks(range(len(ys)), [f"{y:.4g}" for y in ys])
            ax.set(xlabel=axes[0].key, ylabel=axes[1].key, title=f"{j} RMS error [deg]")
            fig.colorbar(im, ax=ax)
    elif len(axes) == 1 and numeric and ok:
        kind = "RMS error against the value"
        x = np.array([r["values"][axes[0].key] for r in ok], dtype=float)
        order = np.argsort(x)
        for ax, j in zip(panels, JOINTS):
            ax.plot(x[order], rms[j][order], "o-")
            ax.set(xlabel=axes[0].key, ylabel="RMS error [deg]", title=j)
            ax.grid(True, alpha=0.3)
    else:
        kind = "sensitivity bars"
        keys = [a.key for a in numeric]
        for ax, j in zip(panels, JOINTS):
            coef = np.zeros(len(keys))
            if len(ok) > len(keys) + 1 and keys:
                x = np.array([[r["values"][k] for k in keys] for r in ok], dtype=float)
                sd = x.std(axis=0)
                z = np.where(sd > 0, (x - x.mean(axis=0)) / np.where(sd > 0, sd, 1.0), 0.0)
                a = np.column_stack([np.ones(len(ok)), z])
                coef = np.linalg.lstsq(a, rms[j], rcond=None)[0][1:]
            ax.barh(range(len(keys)), coef)
            ax.set_yticks(range(len(keys)), keys)
            ax.set(xlabel="change of the RMS error [deg] per standard deviation of the value",
                   title=f"{j}: sensitivity ({len(ok)} points)")
            ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return kind


# ---------------------------------------------------------------------- the command

def run(args: argparse.Namespace, progress) -> dict:
    config_path, cfg, sets = load_cli_config(args)
    if not args.vary:
        raise CliError("nothing to sweep: give at least one --vary KEY=SPEC")
    for option, value in (("--random", args.random), ("--jobs", args.jobs)):
        if value is not None and value < 1:
            raise CliError(f"{option} must be >= 1, got {value}")
    require_positive("--duration", args.duration)
    axes = [parse_axis(text, cfg, args.random is not None) for text in args.vary]
    keys = [a.key for a in axes]
    if len(set(keys)) != len(keys):
        raise CliError("--vary: a key is given twice")
    points = make_points(axes, args.random, args.seed)
    settings = {"duration_s": args.duration, "metric_start_s": args.metric_start, "rig": args.rig}
    out = Path(args.out)
    definition = {"format": FORMAT, "config": config_path, "overrides": sets,
                  "vary": [{"key": a.key, "spec": a.spec} for a in axes],
                  "random": args.random, "seed": args.seed if args.random is not None else None,
                  **settings, "points": points}
    done = _open_out(out, definition)
    todo = [(i, p) for i, p in enumerate(points) if i not in done]
    jobs = min(args.jobs or os.cpu_count() or 1, max(1, len(todo)))
    progress(f"sweep: {len(points)} points ({'random' if args.random else 'grid'} over {', '.join(keys)}), "
             f"{len(done)} already done, {len(todo)} to run on {jobs} process(es)")
    t0 = time.perf_counter()
    if todo:
        from .simulate import run_closed_loop
        # compile (or load) the loop once here, so the workers find it cached
        run_closed_loop(cfg, duration_s=2 * cfg.integrator.step_s, rig=args.rig)
        report = max(1, len(todo) // 50)
        with open(out / "points.jsonl", "a") as sink:
            def keep(rec, k):
                sink.write(json.dumps(rec, default=str) + "\n")
                sink.flush()
                done[rec["index"]] = rec
                if k % report == 0 or k == len(todo):
                    el = time.perf_counter() - t0
                    progress(f"sweep: {len(done)}/{len(points)} points, {el:.1f} s, "
                             f"about {el / k * (len(todo) - k):.0f} s left")
            if jobs == 1:
                _init_worker(config_path, sets, settings)
                for k, task in enumerate(todo, 1):
                    keep(_worker(task), k)
            else:
                ctx = multiprocessing.get_context("spawn")   # no fork: parents may hold threads
                with ctx.Pool(jobs, initializer=_init_worker,
                              initargs=(config_path, sets, settings)) as pool:
                    chunk = max(1, min(16, len(todo) // (4 * jobs)))
                    for k, rec in enumerate(pool.imap_unordered(_worker, todo, chunksize=chunk), 1):
                        keep(rec, k)
    wall = time.perf_counter() - t0
    records = [done[i] for i in range(len(points))]
    header = ["index", *keys, "status", *(f"{j}_{m}" for j in JOINTS for m in METRICS), "error"]
    rows = [[rec["index"], *(rec["values"][k] for k in keys), rec["status"],
             *(rec["joints"][j][m] if rec["status"] == "ok" else ""
               for j in JOINTS for m in METRICS),
             rec.get("error", "")] for rec in records]
    _write_csv(out / "table.csv", header, rows)
    if args.csv:
        _write_csv(Path(args.csv), header, rows)
    plot = None
    try:
        plot = draw_plot(out / "plot.png", axes, records, args.random is None)
        if args.plot:
            draw_plot(Path(args.plot), axes, records, args.random is None)
    except ImportError:
        progress("sweep: matplotlib is not installed: no plot")
    ok = [r for r in records if r["status"] == "ok"]
    extremes = {}
    for j in JOINTS if ok else ():
        lo, hi = (pick(ok, key=lambda r: r["joints"][j]["rms_error_deg"]) for pick in (min, max))
        extremes[j] = {"lowest_rms_error_deg": lo["joints"][j]["rms_error_deg"], "at": lo["values"],
                       "highest_rms_error_deg": hi["joints"][j]["rms_error_deg"], "at_highest": hi["values"]}
    summary = {
        "points": len(points), "ran": len(todo), "resumed": len(points) - len(todo),
        "failed": len(records) - len(ok),
        "wall_time_s": round(wall, 3), "jobs": jobs,
        "outputs": {"dir": os.path.abspath(out), "table": os.path.abspath(out / "table.csv"),
                    "csv": os.path.abspath(args.csv) if args.csv else None,
                    "plot": os.path.abspath(args.plot) if args.plot else (
                        os.path.abspath(out / "plot.png") if plot else None),
                    "plot_kind": plot},
        "rms_error_range": extremes,
    }
    if getattr(args, "json", False):   # the whole table is for programs; people read table.csv
        summary["table"] = [dict(zip(header, row)) for row in rows]
    return summary
