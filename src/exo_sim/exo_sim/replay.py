"""Open-loop replay of a recorded ΔP command through the model (the paper's Fig. 8 check).

:func:`replay` runs the plant step of :mod:`exo_sim.physics` (the one the plant node calls
per tick) in a compiled loop with the samples held (ZOH), so that the per-tick commands of a
closed-loop run at the same step reproduce that run bit for bit; :func:`batch_replay` runs
one input through many parameter sets.
"""

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from exo_rig.config import Config, ConfigError, ModelConfig, model_with_overrides

from . import physics as ph
from .plant import Plant, diverged_error, plant_parameters, settled_state

__all__ = ["ReplayResult", "BatchReplayResult", "replay", "batch_replay", "zoh_indices", "grid_positions",
           "at_positions", "run_steps"]


class ReplayResult(NamedTuple):
    t_s: np.ndarray        # (K,) integration times [s], t_s[0] = start
    q_rad: np.ndarray      # (K, 2) joint angles (hip, knee) [rad]
    dq_rad_s: np.ndarray   # (K, 2) joint velocities [rad/s]


class BatchReplayResult(NamedTuple):
    t_s: np.ndarray        # (K,) output times [s]
    q_rad: np.ndarray      # (B, K, 2)
    dq_rad_s: np.ndarray   # (B, K, 2)


def _input(t_s, delta_p_bar):
    t = np.asarray(t_s, dtype=float).reshape(-1)
    dp = np.asarray(delta_p_bar, dtype=float)
    if dp.ndim != 2 or dp.shape[1] != 2 or dp.shape[0] != t.shape[0] or t.size == 0:
        raise ValueError(f"replay: need t_s (N,) and delta_p_bar (N, 2), got {t.shape} and {dp.shape}")
    if np.any(np.diff(t) < 0.0) or not np.all(np.isfinite(t)) or not np.all(np.isfinite(dp)):
        raise ValueError("replay: t_s must be non-decreasing and all samples finite")
    return t, dp


def zoh_indices(t_samples: np.ndarray, t_grid: np.ndarray, step_s: float) -> np.ndarray:
    """Index of the sample held at each grid time: the latest sample with t <= t_grid
    (a tolerance of 1e-6 step absorbs round-off in recorded time stamps)."""
    idx = np.searchsorted(t_samples, t_grid + 1e-6 * step_s, side="right") - 1
    return np.maximum(idx, 0)


def grid_positions(t_s, step_s: float, n_steps: int) -> tuple:
    """Where the times ``t_s`` [s from the grid's start] fall on an integration grid of
    ``n_steps`` steps: (grid index, None) when every time is on the grid (to 1e-6 step), else
    (index of the grid time before, weight 0…1 of the next) for a linear interpolation."""
    pos = np.asarray(t_s, dtype=float) / step_s
    k = np.rint(pos)
    if np.all(np.abs(pos - k) < 1e-6):
        return np.minimum(k.astype(np.int64), n_steps), None
    k0 = np.minimum(np.floor(pos).astype(np.int64), max(n_steps - 1, 0))
    return k0, np.clip(pos - k0, 0.0, 1.0)


def at_positions(x: np.ndarray, index: np.ndarray, weight: np.ndarray | None) -> np.ndarray:
    """The rows of ``x`` (one per grid time) at the positions of :func:`grid_positions`."""
    if weight is None:
        return x[index]
    w = weight[:, None]
    return x[index] * (1.0 - w) + x[np.minimum(index + 1, x.shape[0] - 1)] * w


def _grid(t, t_end_s, step_s):
    """(t0, steps n, the n + 1 grid times, index of the sample held over each step)."""
    t0 = float(t[0])
    t_end = float(t[-1]) if t_end_s is None else float(t_end_s)
    n = int(math.floor((t_end - t0) / step_s + 1e-9))
    if n < 0:
        raise ValueError(f"replay: t_end_s {t_end} before the first sample {t0}")
    grid = t0 + np.arange(n + 1) * step_s
    return t0, n, grid, zoh_indices(t, grid[:-1], step_s)


def replay(config: Config, t_s, delta_p_bar, q0_rad, dq0_rad_s=(0.0, 0.0),
           t_end_s: float | None = None, step_s: float | None = None,
           rig: bool = False) -> ReplayResult:
    """Integrate the plant open loop from (q0, dq0) at ``t_s[0]`` to ``t_end_s`` (default
    ``t_s[-1]``) with ΔP (N×2, hip/knee, bar) held (ZOH) between its samples: step k uses the
    latest sample at or before its start, as a plant commanded once per tick would
    (docs/API_exo_sim.md). Row 0 of the result is the initial state."""
    t, dp = _input(t_s, delta_p_bar)
    plant = Plant(config, rig=rig, step_s=step_s)
    h = plant.step_s
    t0, n, grid, idx = _grid(t, t_end_s, h)
    st, line = settled_state(plant.prm, plant.opt, q0_rad, dq0_rad_s)
    x = run_steps(st, line, plant.prm, plant.opt, dp[idx, 0], dp[idx, 1], t0, h)
    return ReplayResult(grid, x[:, :2], x[:, 2:])


def run_steps(st, line, prm, opt, dp_hip: np.ndarray, dp_knee: np.ndarray, t0: float = 0.0,
              h: float = 0.0) -> np.ndarray:
    """States (n + 1, 4) of the compiled open-loop run from (st, line) with ``dp_hip`` and
    ``dp_knee`` (n,) [bar] held over the steps (of ``h`` s from ``t0``, for the message);
    PlantDiverged (as from :meth:`Plant.step`) if the state becomes non-finite."""
    out = np.empty((dp_hip.shape[0] + 1, 4))
    done = ph.replay_steps(st, line, prm, opt, dp_hip, dp_knee, out)
    if done < dp_hip.shape[0]:
        raise diverged_error(t0 + done * h, tuple(out[done].tolist()), "non-finite state")
    return out


def numeric_model_keys(m: ModelConfig, prefix: str = "") -> list:
    """Dotted keys of the float parameters of a model section (those that may vary over a
    batch or be fitted), each with ``prefix`` in front (e.g. ``"model."``)."""
    out = []
    for f in dataclasses.fields(m):
        v = getattr(m, f.name)
        if dataclasses.is_dataclass(v):
            out += numeric_model_keys(v, f"{prefix}{f.name}.")
        elif isinstance(v, float):
            out.append(f"{prefix}{f.name}")
    return out


def batch_replay(config: Config, param_sets: Sequence[Mapping[str, Any]] | Mapping[str, Any],
                 t_s, delta_p_bar, q0_rad, dq0_rad_s=(0.0, 0.0), t_end_s: float | None = None,
                 step_s: float | None = None, output_stride: int = 1) -> BatchReplayResult:
    """Replay one input through B parameter sets of the nominal model (docs/API_exo_sim.md):
    ``param_sets`` a list of B dicts of dotted numeric ``model.`` keys (the prefix optional)
    or one dict of arrays (B,) per key, each member validated like a config; q0/dq0 (2,) or
    (B, 2); output every ``output_stride`` steps. Member i equals :func:`replay` of its
    overrides exactly (the same compiled loop)."""
    t, dp = _input(t_s, delta_p_bar)
    if isinstance(param_sets, Mapping):   # one array per key: member i takes element i of each
        cols = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in param_sets.items()}
        sizes = {c.size for c in cols.values()}
        if len(sizes) != 1:
            raise ValueError(f"batch_replay: parameter arrays differ in length: {sorted(sizes)}")
        members = [dict(zip(cols, map(float, row))) for row in zip(*cols.values())]
    else:
        members = [dict(p) for p in param_sets]
    if not members:
        raise ValueError("batch_replay: empty batch")
    allowed = set(numeric_model_keys(config.model))
    for k in (k for p in members for k in p):   # in order: the first bad key is named
        if k.removeprefix("model.") not in allowed:
            raise ConfigError(f"batch_replay: model.{k.removeprefix('model.')}: only numeric model "
                              f"parameters can vary over a batch (e.g. model.pma.f1_n_per_bar)")
    models = [model_with_overrides(config.model,
                                   {k.removeprefix("model."): v for k, v in m.items()},
                                   f"{config.source} (batch member {i})")
              for i, m in enumerate(members)]
    b = len(models)
    h = float(config.integrator.step_s if step_s is None else step_s)
    t0, n, grid, idx = _grid(t, t_end_s, h)
    dp_hip, dp_knee = dp[idx, 0], dp[idx, 1]   # (n,) each, contiguous
    q0 = np.broadcast_to(np.asarray(q0_rad, dtype=float), (b, 2))
    dq0 = np.broadcast_to(np.asarray(dq0_rad_s, dtype=float), (b, 2))
    out_k = np.arange(0, n + 1, max(1, int(output_stride)))
    res = np.empty((b, out_k.size, 4))
    for i, mc in enumerate(models):
        prm, opt = plant_parameters(mc, h, config.integrator.method)
        st, line = settled_state(prm, opt, q0[i], dq0[i])
        res[i] = run_steps(st, line, prm, opt, dp_hip, dp_knee, t0, h)[out_k]
    return BatchReplayResult(grid[out_k], res[:, :, :2], res[:, :, 2:])
