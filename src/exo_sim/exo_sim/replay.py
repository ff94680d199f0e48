"""Open-loop replay of a recorded ΔP command through the model (the paper's Fig. 8 check).

:func:`replay` drives a :class:`exo_sim.plant.Plant` with the samples held (ZOH), so that
feeding it the per-tick commands of a closed-loop run at the same step reproduces that run
bit for bit.  :func:`batch_replay` replays one input through many parameter sets at once
(numpy over the batch dimension, same generated arithmetic) for identification.
"""

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from exo_rig.config import Config, ConfigError, ModelConfig, model_with_overrides

from .plant import Plant, build_step_function, model_constants

__all__ = ["ReplayResult", "BatchReplayResult", "replay", "batch_replay", "zoh_indices"]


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


def _grid(t, t_end_s, step_s):
    t0 = float(t[0])
    t_end = float(t[-1]) if t_end_s is None else float(t_end_s)
    n = int(math.floor((t_end - t0) / step_s + 1e-9))
    if n < 0:
        raise ValueError(f"replay: t_end_s {t_end} before the first sample {t0}")
    return t0, n, t0 + np.arange(n + 1) * step_s


def replay(config: Config, t_s, delta_p_bar, q0_rad, dq0_rad_s=(0.0, 0.0),
           t_end_s: float | None = None, step_s: float | None = None,
           rig: bool = False) -> ReplayResult:
    """Integrate the plant open loop from state (q0, dq0) at ``t_s[0]`` to ``t_end_s``
    (default ``t_s[-1]``) with ΔP (N×2, hip/knee, bar) held between its samples.

    Step ``k`` (time t0 + k·step_s) uses the latest sample at or before its start time, the
    same as a plant that was commanded once per tick.  ``step_s`` defaults to
    ``config.integrator.step_s``; ``rig`` as in :class:`Plant` (default nominal model).
    Row 0 of the result is the initial state."""
    t, dp = _input(t_s, delta_p_bar)
    plant = Plant(config, rig=rig, step_s=step_s)
    h = plant.step_s
    t0, n, grid = _grid(t, t_end_s, h)
    idx = zoh_indices(t, grid[:-1], h)
    dph = dp[idx, 0].tolist()
    dpk = dp[idx, 1].tolist()
    plant.reset(q0_rad, dq0_rad_s, t_s=t0)
    states = [plant.state]
    step = plant.step
    for k in range(n):
        step(dph[k], dpk[k])
        states.append(plant.state)
    x = np.array(states, dtype=float)
    return ReplayResult(grid, x[:, :2], x[:, 2:])



def numeric_model_keys(m: ModelConfig, prefix: str = "") -> list:
    """Dotted keys of the float parameters of a model section (those that may vary over a
    batch or be fitted), each with ``prefix`` in front (e.g. ``"model."``)."""
    out = []

    def walk(obj, at):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                walk(v, f"{at}{f.name}.")
            elif isinstance(v, float):
                out.append(f"{at}{f.name}")
    walk(m, prefix)
    return out


def _members(config: Config, param_sets) -> list:
    """Normalise param_sets to a list of {dotted key below model: value} dicts."""
    if isinstance(param_sets, Mapping):
        cols = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in param_sets.items()}
        sizes = {c.size for c in cols.values()}
        if len(sizes) != 1:
            raise ValueError(f"batch_replay: parameter arrays differ in length: {sorted(sizes)}")
        b = sizes.pop()
        members = [{k: float(c[i]) for k, c in cols.items()} for i in range(b)]
    else:
        members = [dict(p) for p in param_sets]
    if not members:
        raise ValueError("batch_replay: empty batch")
    allowed = set(numeric_model_keys(config.model))
    out = []
    for p in members:
        d = {}
        for k, v in p.items():
            key = k if k.startswith("model.") else f"model.{k}"
            if key[len("model."):] not in allowed:
                raise ConfigError(f"batch_replay: {key}: only numeric model parameters can vary "
                                  f"over a batch (e.g. model.pma.f1_n_per_bar)")
            d[key[len("model."):]] = v
        out.append(d)
    return out


def batch_replay(config: Config, param_sets: Sequence[Mapping[str, Any]] | Mapping[str, Any],
                 t_s, delta_p_bar, q0_rad, dq0_rad_s=(0.0, 0.0), t_end_s: float | None = None,
                 step_s: float | None = None, output_stride: int = 1) -> BatchReplayResult:
    """Replay one input through B parameter sets of the nominal model at once.

    ``param_sets``: a list of B dicts of dotted-key overrides (``{"model.pma.f1_n_per_bar":
    540.0}``; the ``model.`` prefix may be left out), or one dict of arrays (B,) per key.
    Only numeric model parameters may vary; each member is validated like a config.
    ``q0_rad``/``dq0_rad_s``: (2,) for all members or (B, 2).  Output every
    ``output_stride`` steps (memory: B·K·2·2 floats).  Member i equals
    ``replay(with_overrides(config, param_sets[i]), ...)`` to round-off (~1e-12 rad)."""
    t, dp = _input(t_s, delta_p_bar)
    members = _members(config, param_sets)
    b = len(members)
    base_model = config.model
    per = [model_constants(model_with_overrides(base_model, m, f"{config.source} (batch member {i})"))
           for i, m in enumerate(members)]
    consts = {}
    for name in per[0]:
        col = np.array([c[name] for c in per], dtype=float)
        consts[name] = float(col[0]) if np.all(col == col[0]) else col  # scalars are faster
    h = float(config.integrator.step_s if step_s is None else step_s)
    method = config.integrator.method
    fn, _ = build_step_function(base_model, h, method, lag=False, vector=True, constants=consts)
    t0, n, grid = _grid(t, t_end_s, h)
    idx = zoh_indices(t, grid[:-1], h)
    dph = dp[idx, 0].tolist()
    dpk = dp[idx, 1].tolist()
    switch = base_model.damping == "switch"

    q0 = np.broadcast_to(np.asarray(q0_rad, dtype=float), (b, 2))
    dq0 = np.broadcast_to(np.asarray(dq0_rad_s, dtype=float), (b, 2))
    x = (q0[:, 0].copy(), q0[:, 1].copy(), dq0[:, 0].copy(), dq0[:, 1].copy())
    stride = max(1, int(output_stride))
    out_k = list(range(0, n + 1, stride))
    out = np.empty((len(out_k), 4, b))
    out[0] = x
    j = 1
    last, rise = (0.0, 0.0), [True, True]
    for k in range(n):
        if switch:  # same rule as Plant._update_rise
            if dph[k] != last[0]:
                rise[0] = dph[k] > last[0]
            if dpk[k] != last[1]:
                rise[1] = dpk[k] > last[1]
            last = (dph[k], dpk[k])
            x = fn(*x, dph[k], dpk[k], rise[0], rise[1])
        else:
            x = fn(*x, dph[k], dpk[k])
        if (k + 1) % stride == 0:
            out[j] = x
            j += 1
    res = out.transpose(2, 0, 1)  # (B, K, 4)
    return BatchReplayResult(grid[out_k], res[:, :, :2], res[:, :, 2:])
