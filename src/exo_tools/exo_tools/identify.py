"""Least-squares identification of model parameters from recorded runs (pure, no rclpy).

The residual is the Fig. 8 (third row) comparison turned into a cost: simulated − measured
joint angle [rad] at every JointState of every run, the recorded ΔP replayed open loop with
candidate parameters.  The method (dogbox, the Jacobian's batch of :func:`replay_members`),
the uncertainty and what the angles can identify (and why): docs/VALIDATION.md, sections 4, 5.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exo_rig.config import Config, ConfigError, effective_model, model_with_overrides, with_overrides
from exo_rig.contract import JOINT_NAMES
from exo_sim.plant import PlantDiverged, plant_parameters, settled_state
from exo_sim.replay import at_positions, grid_positions, numeric_model_keys, run_steps, zoh_indices

__all__ = [
    "IdentifyError", "ParamSpec", "RunData", "ALIASES", "resolve_params", "replay_members",
    "flatten_config", "identify", "IdentifyResult", "numeric_model_keys",
]


class IdentifyError(ValueError):
    """A user error in an identification request (unknown parameter, nothing to fit, ...)."""


# -------------------------------------------------------------------------------- data


@dataclass(frozen=True)
class RunData:
    """One recorded run, as needed for a replay: times relative to ``t[0]`` of the run.

    ``t_s`` (N,) JointState times [s] (t_s[0] = 0 = replay start), ``q_rad`` (N, 2) measured
    angles; ``cmd_t_s`` (M,) command times [s] and ``dp_bar`` (M, 2) ΔP (hip, knee), held
    (ZOH) from each command time to the next; ``q0_rad``/``dq0_rad_s`` the initial state."""

    t_s: np.ndarray
    q_rad: np.ndarray
    cmd_t_s: np.ndarray
    dp_bar: np.ndarray
    q0_rad: tuple
    dq0_rad_s: tuple


# -------------------------------------------------------------------------------- parameters

#: Short parameter names -> dotted config keys.  ``b0_sum``/``b1_sum`` are combinations.
ALIASES = {
    "f0": "model.pma.f0_n",
    "f1": "model.pma.f1_n_per_bar",
    "k0": "model.pma.k0_n_per_m",
    "k1": "model.pma.k1_n_per_m_bar",
    **dict.fromkeys(("b0i", "b0_inflation"), "model.pma.b0_inflation_n_s_per_m"),
    **dict.fromkeys(("b0d", "b0_deflation"), "model.pma.b0_deflation_n_s_per_m"),
    **dict.fromkeys(("b1i", "b1_inflation"), "model.pma.b1_inflation_n_s_per_m_bar"),
    **dict.fromkeys(("b1d", "b1_deflation"), "model.pma.b1_deflation_n_s_per_m_bar"),
    "r": "model.pma.pulley_radius_m",
    "alpha0": "model.alpha.alpha0",
    "alpha1": "model.alpha.alpha1",
    "m1": "model.links.m1_kg",
    "m2": "model.links.m2_kg",
    "l1": "model.links.l1_m",
    "l2": "model.links.l2_m",
    "I1": "model.links.I1_kg_m2",
    "I2": "model.links.I2_kg_m2",
    "g": "model.gravity_m_per_s2",
    "valve_tau": "rig.valve.time_constant_s",
}
_SUMS = {
    "b0_sum": ("model.pma.b0_inflation_n_s_per_m", "model.pma.b0_deflation_n_s_per_m"),
    "b1_sum": ("model.pma.b1_inflation_n_s_per_m_bar", "model.pma.b1_deflation_n_s_per_m_bar"),
}
_NEGLIGIBLE = {"model.pma.k1_n_per_m_bar", "model.pma.b1_inflation_n_s_per_m_bar",
               "model.pma.b1_deflation_n_s_per_m_bar"}
_NO_EFFECT = {"model.pma.f0_n": "f0 cancels between the two muscles of a pair (τ = (Fa − Fb)·arm)"}
_VALVE_KEYS = {"rig.valve.time_constant_s"}
_DISCRETE = {"rig.valve.transport_delay_s": "the transport delay is a whole number of integration "
             "steps (not differentiable); hold it with --set rig.valve.transport_delay_s=VALUE"}
#: additive scale of parameters whose start value is 0 (normalised unknown = value / scale)
_TAU_GUESS = 0.01
_ZERO_SCALE = {"model.alpha.alpha0": 0.1, "rig.valve.time_constant_s": 0.02}
_REL_STEP = 1e-6   # forward-difference step of the Jacobian, relative to max(1, |unknown|)


def _section(cfg: Config, dotted: str) -> tuple:
    """(the config object holding the key ``dotted``, the key's last name)."""
    *path, name = dotted.split(".")
    obj: Any = cfg
    for part in path:
        obj = getattr(obj, part)
    return obj, name


def _lower_bound(cfg: Config, dotted: str) -> tuple:
    """(lower bound, strict) of a numeric key from the config schema (``gt``/``ge`` of the
    field); alpha0 >= 0 in the cosine modes (exo_rig.config._check_model)."""
    if dotted == "model.alpha.alpha0":
        return 0.0, cfg.model.alpha.mode == "const"
    obj, name = _section(cfg, dotted)
    meta = {f.name: f.metadata for f in dataclasses.fields(obj)}.get(name, {})
    for bound, strict in (("gt", True), ("ge", False)):
        if meta.get(bound) is not None:
            return float(meta[bound]), strict
    return -math.inf, False


def _get(cfg: Config, dotted: str) -> float:
    return float(getattr(*_section(cfg, dotted)))


@dataclass(frozen=True)
class ParamSpec:
    """One unknown: ``name`` as reported, the dotted ``keys`` it sets (value·weight each)."""

    name: str
    keys: tuple
    weights: tuple
    start: float
    scale: float
    lower: float
    note: str = ""
    strict: bool = False   # the value must stay > lower (config "gt"), else >= lower

    def assign(self, value: float) -> dict:
        return {k: value * w for k, w in zip(self.keys, self.weights)}


def _assign_all(specs: Sequence[ParamSpec], values) -> dict:
    return {k: v for s, value in zip(specs, values) for k, v in s.assign(float(value)).items()}


def _stacked(angles) -> np.ndarray:
    """(N, 2) angle arrays, one per run, as one flat vector (the residual layout)."""
    return np.concatenate([np.asarray(q, dtype=float).reshape(-1) for q in angles])


def resolve_params(names: Sequence[str], cfg: Config) -> tuple:
    """Turn ``--params`` names into :class:`ParamSpec` s for config ``cfg`` (already flattened,
    see :func:`flatten_config`).  Returns ``(specs, warnings)``; raises :class:`IdentifyError`."""
    names = [n.strip() for n in names if n and n.strip()]
    if not names:
        raise IdentifyError("no parameters to fit (e.g. --params f1,k0,b0_sum)")
    allowed = set(numeric_model_keys(cfg.model, "model.")) | _VALVE_KEYS
    warnings = []
    keys = []   # (reported name, dotted key or sum name)
    for n in names:
        if n in _SUMS:
            keys.append((n, n))
            continue
        key = ALIASES.get(n, n)
        if not key.startswith(("model.", "rig.")) and f"model.{key}" in allowed:
            key = f"model.{key}"
        if key in _DISCRETE:
            raise IdentifyError(f"{n}: {_DISCRETE[key]}")
        if key not in allowed:
            raise IdentifyError(
                f"unknown parameter {n!r}: use a short name ({', '.join(sorted(set(ALIASES) | set(_SUMS)))}) "
                f"or a dotted numeric model key such as model.pma.f1_n_per_bar")
        if key in _NO_EFFECT:
            raise IdentifyError(f"{n}: not identifiable from joint angles: {_NO_EFFECT[key]}")
        keys.append((n, key))
    # the damping pair: only the sum is identifiable (MODEL.md I-11)
    for sname, (ka, kb) in _SUMS.items():
        have = [k for _, k in keys]
        a, b = ka.split(".")[-1], kb.split(".")[-1]
        if ka in have and kb in have:
            warnings.append(f"{a} and {b} requested together: the joint damping depends only on their sum "
                            f"(MODEL.md I-11, damping: {cfg.model.damping}); fitting {sname} with their ratio fixed")
            keys[min(have.index(ka), have.index(kb))] = (sname, sname)
            keys = [x for x in keys if x[1] not in (ka, kb)]
        elif ka in have or kb in have:
            one, other = (a, b) if ka in have else (b, a)
            warnings.append(f"{one}: the angles determine only the sum with {other} (MODEL.md I-11); "
                            f"fitting it with {other} fixed")
    first = {}   # a key asked for twice is fitted once, under its first name
    for name, key in keys:
        first.setdefault(key, name)
    specs = []
    for key, name in first.items():
        if key in _SUMS:
            ka, kb = _SUMS[key]
            va, vb = _get(cfg, ka), _get(cfg, kb)
            total = va + vb
            if total <= 0.0:
                raise IdentifyError(f"{key}: the starting sum is {total}; set a positive start value")
            specs.append(ParamSpec(key, (ka, kb), (va / total, vb / total), total, abs(total),
                                   max(_lower_bound(cfg, ka)[0], 0.0),
                                   note=f"{ka.split('.')[-1]} : {kb.split('.')[-1]} = {va:g} : {vb:g} fixed"))
            if key == "b1_sum":
                warnings.append("b1_sum: the pressure dependence of the damping is negligible with Table I "
                                "(MODEL.md I-4); expect a huge uncertainty")
            continue
        v = _get(cfg, key)
        note = ""
        if key == "rig.valve.time_constant_s" and v == 0.0:
            v = _TAU_GUESS  # from 0 (the bound, no lag) the lag has no first-order effect
            note = f"started at {v} s (the config has no valve lag)"
        lower, strict = _lower_bound(cfg, key)
        scale = abs(v) if v != 0.0 else _ZERO_SCALE.get(key, 1.0)
        specs.append(ParamSpec(name, (key,), (1.0,), v, scale, lower, note=note, strict=strict))
        if key in _NEGLIGIBLE:
            warnings.append(f"{name}: negligible in this model (MODEL.md I-4: k1, b1 of Table I are tiny); "
                            f"expect a huge uncertainty or a singular fit")
    owner = {}
    for s in specs:
        for k in s.keys:
            if k in owner:
                raise IdentifyError(f"{owner[k]} and {s.name} both set {k}; ask for one of them")
            owner[k] = s.name
    if any(s.keys[0].startswith("model.alpha.") for s in specs):
        warnings.append("alpha is weakly identifiable (MODEL.md I-9): it scales only the knee's gravity "
                        "compensation and gain, and cos θ1 spans only ~0.7...1 over the hip range")
    return specs, warnings


# -------------------------------------------------------------------------------- replay engine


def flatten_config(cfg: Config, rig: bool | None = None) -> Config:
    """The config whose ``model`` is the model a replay of ``cfg`` simulates: with the rig
    active (``rig`` True, or None and ``cfg.rig.enabled``) ``rig.model_overrides`` are folded
    into ``model`` and cleared, so that ``model.*`` keys can be varied directly."""
    active = cfg.rig.enabled if rig is None else bool(rig)
    if not active or not cfg.rig.model_overrides:
        return cfg
    mdl = effective_model(cfg, True)
    flat = dataclasses.replace(cfg, model=mdl, rig=dataclasses.replace(cfg.rig, model_overrides={}))
    return with_overrides(flat, {})  # re-validated, same source


@dataclass
class _Prepared:
    """A run on the integration grid of step h."""

    dp_hip: np.ndarray      # (number of steps,) ΔP held over each step [bar]
    dp_knee: np.ndarray
    meas_idx: np.ndarray    # (N,) grid index of each JointState (or fractional)
    meas_w: np.ndarray | None  # None if every JointState is on the grid, else interpolation weights
    run: RunData


def _prepare(run: RunData, h: float) -> _Prepared:
    t = np.asarray(run.t_s, dtype=float)
    n = int(math.floor(t[-1] / h + 1e-9))
    idx = zoh_indices(np.asarray(run.cmd_t_s, dtype=float), np.arange(n) * h, h)
    dp = np.asarray(run.dp_bar, dtype=float)
    return _Prepared(dp[idx, 0], dp[idx, 1], *grid_positions(t, h, n), run)


def replay_members(cfg: Config, members: Sequence[Mapping[str, float]], runs: Sequence,
                   valve: bool = False, prepared: list | None = None) -> list:
    """Replay every run through every member (a dict of dotted overrides: ``model.*`` keys
    and ``rig.valve.time_constant_s``) of config ``cfg`` (flattened, see :func:`flatten_config`).

    ``valve``: simulate the valve dynamics of ``cfg.rig.valve`` (as ``Plant(rig=True)``),
    with the member's time constant if it sets one.  Returns, per member, a list (per run)
    of simulated angles (N, 2) at the run's JointState times; a member whose parameters are
    invalid or whose replay diverges gives None."""
    h = float(cfg.integrator.step_s)
    if prepared is None:
        prepared = [_prepare(r, h) for r in runs]
    out = []
    for mem in members:
        model_over = {k[len("model."):]: v for k, v in mem.items() if k.startswith("model.")}
        tau = float(mem.get("rig.valve.time_constant_s", cfg.rig.valve.time_constant_s))
        try:
            mc = (model_with_overrides(cfg.model, model_over, f"{cfg.source} (identification)")
                  if model_over else cfg.model)
            if not tau >= 0.0:
                raise ConfigError(f"rig.valve.time_constant_s: must be >= 0, got {tau}")
        except ConfigError:
            out.append(None)
            continue
        prm, opt = plant_parameters(mc, h, cfg.integrator.method, valve=dataclasses.replace(
            cfg.rig.valve, time_constant_s=tau) if valve else None)
        try:
            out.append([at_positions(run_steps(*settled_state(prm, opt, p.run.q0_rad, p.run.dq0_rad_s), prm, opt,
                                               p.dp_hip, p.dp_knee)[:, :2], p.meas_idx, p.meas_w)
                        for p in prepared])
        except PlantDiverged:
            out.append(None)
    return out


# -------------------------------------------------------------------------------- identification


@dataclass
class IdentifyResult:
    specs: list
    start: np.ndarray
    estimate: np.ndarray
    std_error: np.ndarray
    correlation: np.ndarray
    cond_jtj: float
    rms_before_rad: np.ndarray     # (runs, 2)
    rms_after_rad: np.ndarray      # (runs, 2)
    rms_before_all_rad: np.ndarray  # (2,) over all runs
    rms_after_all_rad: np.ndarray
    cost_before: float
    cost_after: float
    n_residuals: int
    iterations: int
    evaluations: int
    status: str
    wall_time_s: float
    warnings: list = field(default_factory=list)
    overrides: dict = field(default_factory=dict)   # dotted key -> fitted value
    valve: bool = False
    residual_autocorr: float = float("nan")
    ar1_factor: float = 1.0    # std error inflation for AR(1) residuals, sqrt((1+ρ)/(1−ρ))

    def as_dict(self) -> dict:
        """JSON-ready summary (no NaN: None instead)."""
        def f(x):
            x = float(x)
            return x if math.isfinite(x) else None
        names = [s.name for s in self.specs]
        return {
            "parameters": {s.name: {
                "keys": list(s.keys),
                "start": f(x0),
                "estimate": f(est),
                "std_error": f(se),
                "std_error_ar1": f(se * self.ar1_factor),
                "rel_std_error": f(se / abs(est)) if est else None,
                "change_percent": f(100.0 * (est / x0 - 1.0)) if x0 else None,
                **({"note": s.note} if s.note else {}),
            } for s, x0, est, se in zip(self.specs, self.start, self.estimate, self.std_error)},
            "correlation": {a: {b: f(self.correlation[i, j]) for j, b in enumerate(names)}
                            for i, a in enumerate(names)},
            "cond_jtj": f(self.cond_jtj),
            "rms_error_deg": rms_deg(self.rms_before_all_rad, self.rms_after_all_rad),
            "cost_before": f(self.cost_before),
            "cost_after": f(self.cost_after),
            "n_residuals": int(self.n_residuals),
            "residual_lag1_autocorrelation": f(self.residual_autocorr),
            "std_error_ar1_factor": f(self.ar1_factor),
            "iterations": int(self.iterations),
            "replays": int(self.evaluations),
            "status": self.status,
            "wall_time_s": f(self.wall_time_s),
            "valve_dynamics": bool(self.valve),
            "warnings": list(self.warnings),
        }


def rms_deg(before_rad, after_rad) -> dict:
    """{"before": {"hip": deg, "knee": deg}, "after": {...}} of (2,) RMS errors [rad]; None
    where not finite."""
    return {when: {j: (float(np.degrees(x)) if math.isfinite(x) else None) for j, x in zip(JOINT_NAMES, v)}
            for when, v in (("before", before_rad), ("after", after_rad))}


def identify(cfg: Config, runs: Sequence[RunData], names: Sequence[str], *,
             max_time_s: float | None = None, max_iterations: int = 30, valve: bool | None = None,
             progress: Callable[[str], None] | None = None, rig: bool | None = None) -> IdentifyResult:
    """Fit the parameters ``names`` (short names or dotted keys, see :data:`ALIASES`) to
    ``runs`` by least squares on the replay residuals (rad, hip and knee, all runs stacked).

    ``cfg`` is the starting point; with its rig active (``rig`` None: ``cfg.rig.enabled``)
    the replay uses its valve dynamics and parameter overrides.  ``valve``: force the valve
    dynamics on (implied by fitting ``valve_tau``).  ``max_time_s``: stop with the best
    estimate so far when exceeded.  The uncertainty (lower bounds: the residuals are model
    error, not white noise): docs/VALIDATION.md section 4."""
    from scipy.optimize import least_squares

    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    rig_active = cfg.rig.enabled if rig is None else bool(rig)
    flat = flatten_config(cfg, rig_active)
    specs, warnings = resolve_params(names, flat)
    use_valve = bool(rig_active or valve or any(k in _VALVE_KEYS for s in specs for k in s.keys))
    if not runs:
        raise IdentifyError("no runs to fit")
    prepared = [_prepare(r, float(flat.integrator.step_s)) for r in runs]
    y = _stacked(r.q_rad for r in runs)
    p = len(specs)
    n_res = y.size
    if n_res <= p:
        raise IdentifyError(f"{n_res} residuals for {p} parameters: the runs are too short")
    x_start = np.zeros(p)
    start = np.array([s.start for s in specs])
    scale = np.array([s.scale for s in specs])
    # lower bounds only, kept strictly inside the ranges the config requires open (masses > 0)
    lower = np.array([(s.lower - s.start) / s.scale + (1e-6 if s.strict and math.isfinite(s.lower) else 0.0)
                      for s in specs])
    counters = {"replays": 0, "iter": 0}
    best = {"cost": math.inf, "x": x_start.copy()}
    cache = {}
    last_jac = [None, None]
    penalty = 10.0  # rad: residual of a member that is invalid or diverges

    def residuals_of(xs):
        if time_limit_s is not None and time.perf_counter() - t_start > time_limit_s:
            raise TimeoutError
        members = [_assign_all(specs, start + scale * x) for x in xs]
        sims = replay_members(flat, members, runs, valve=use_valve, prepared=prepared)
        counters["replays"] += len(xs)
        return [np.full(n_res, penalty) if sim is None else _stacked(sim) - y for sim in sims]

    def fun(x):
        key = x.tobytes()
        if key in cache:
            return cache[key]
        r = residuals_of([x])[0]
        if len(cache) >= 4:
            cache.pop(next(iter(cache)))
        cache[key] = r
        c = 0.5 * float(r @ r)
        if c < best["cost"]:
            best.update(cost=c, x=x.copy())
        return r

    def jac(x):
        r0 = fun(x)
        xs = x + np.diag(_REL_STEP * np.maximum(1.0, np.abs(x)))   # row i: x with x[i] stepped
        rs = residuals_of(xs)
        J = np.column_stack([(rs[i] - r0) / (xs[i, i] - x[i]) for i in range(p)])
        counters["iter"] += 1
        vals = ", ".join(f"{s.name}={v:.6g}" for s, v in zip(specs, start + scale * x))
        say(f"identify: iteration {counters['iter']:2d}  cost {0.5 * float(r0 @ r0):.6e}  "
            f"rms {math.degrees(math.sqrt(float(r0 @ r0) / n_res)):.4f} deg  {vals}  "
            f"({time.perf_counter() - t_start:.1f} s)")
        last_jac[:] = [x.tobytes(), J]
        return J

    say(f"identify: {len(runs)} run(s), {n_res} residuals, {p} parameter(s): "
        f"{', '.join(s.name for s in specs)}; valve dynamics {'on' if use_valve else 'off'}")
    for w in warnings:
        say(f"identify: warning: {w}")
    # The time limit applies to the search alone: the start and the final estimate are always
    # evaluated, so a limit reached early still returns the best estimate so far.
    time_limit_s = None
    r_start = fun(x_start)
    if 0.5 * float(r_start @ r_start) >= 0.5 * n_res * penalty ** 2 * 0.999:
        raise IdentifyError("the starting model cannot replay these runs (invalid or diverging)")
    # "before" = the config as given (a valve_tau started at a guess is 0 there)
    r_before = r_start
    if any(s.note.startswith("started at") for s in specs):
        orig = {k: _get(flat, k) for s in specs for k in s.keys}
        sim = replay_members(flat, [orig], runs, valve=use_valve, prepared=prepared)[0]
        r_before = r_start if sim is None else _stacked(sim) - y
        counters["replays"] += 1
    cost_before = 0.5 * float(r_before @ r_before)
    time_limit_s = max_time_s
    try:
        sol = least_squares(fun, x_start, jac=jac, bounds=(lower, np.inf), method="dogbox",
                            x_scale=1.0, max_nfev=max_iterations, xtol=1e-8, ftol=1e-8, gtol=1e-8)
        x_hat = sol.x
        status = "converged" if sol.status > 0 else "iteration limit" if sol.status == 0 else str(sol.status)
    except TimeoutError:   # raised by residuals_of at the time limit
        x_hat = best["x"]
        status = f"time limit ({max_time_s} s): best estimate so far"
        warnings.append(f"stopped at the time limit of {max_time_s} s before convergence")
        say(f"identify: warning: {warnings[-1]}")
    time_limit_s = None
    if best["cost"] < 0.5 * float(fun(x_hat) @ fun(x_hat)):
        x_hat = best["x"]
    r_hat = fun(x_hat)
    # Jacobian at the solution (reuse the last one if it was taken there)
    J = last_jac[1] if last_jac[0] == x_hat.tobytes() else jac(x_hat)
    cost_after = 0.5 * float(r_hat @ r_hat)
    n_warn_before = len(warnings)
    s2 = 2.0 * cost_after / max(n_res - p, 1)   # residual variance, n_res - p degrees of freedom
    col = np.linalg.norm(J, axis=0)
    dead = [specs[i].name for i in range(p) if not col[i] > 1e-12 * max(1.0, col.max(initial=0.0))]
    if dead:
        warnings.append(f"no measurable effect on the joint angles: {', '.join(dead)} (not identifiable)")
    Js = J / np.where(col > 0, col, 1.0)
    sv = np.linalg.svd(Js, compute_uv=False)
    cond_jtj = float((sv[0] / sv[-1]) ** 2) if sv[-1] > 0 else math.inf
    jtj = Js.T @ Js
    # inv cannot meet a singular matrix below cond 1e15 (no zero singular value)
    cov_s = np.linalg.inv(jtj) if cond_jtj < 1e15 else np.linalg.pinv(jtj)
    cov_x = s2 * cov_s / np.outer(np.where(col > 0, col, np.inf), np.where(col > 0, col, np.inf))
    se_x = np.sqrt(np.clip(np.diag(cov_x), 0.0, None))
    se = se_x * scale
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_x / np.outer(se_x, se_x)
    if cond_jtj > 1e8:
        warnings.append(f"JᵀJ is poorly conditioned (cond = {cond_jtj:.3g} after column scaling): "
                        f"some parameters cannot be told apart by these runs")
    for i in range(p):
        for j in range(i + 1, p):
            if abs(corr[i, j]) > 0.95:
                warnings.append(f"{specs[i].name} and {specs[j].name} are strongly correlated "
                                f"(ρ = {corr[i, j]:+.3f}): the runs determine mainly a combination of them")
    estimate = start + scale * x_hat
    for i, est in enumerate(estimate):
        ref = abs(est) if est != 0 else abs(specs[i].start)
        if ref > 0 and se[i] > 0.5 * ref:
            warnings.append(f"{specs[i].name}: standard error {se[i]:.3g} is over 50 % of "
                            f"{'the estimate' if est != 0 else 'the start value'} {ref:.3g}: poorly identified")
        if math.isfinite(specs[i].lower) and x_hat[i] <= lower[i] + 1e-9 and est != specs[i].start:
            warnings.append(f"{specs[i].name} ended at its lower bound {specs[i].lower:g}: the data would "
                            f"push it further; the model may lack something (e.g. valve lag) that it stands in for")
    # residual autocorrelation at lag 1 per joint (pooled over runs), the larger one
    rr = r_hat.reshape(-1, 2)
    den = np.sum(rr * rr, axis=0)
    acs = np.where(den > 0, np.sum(rr[1:] * rr[:-1], axis=0) / np.where(den > 0, den, 1.0), 0.0)
    ac = float(np.max(acs))
    rho = min(max(ac, 0.0), 0.999)
    ar1_factor = math.sqrt((1.0 + rho) / (1.0 - rho))
    # RMS per joint before / after: per run (rows (N, 2) of each run in turn), and over all
    bounds = np.cumsum([len(r.q_rad) for r in runs])[:-1]
    rb, ra = (np.array([np.sqrt(np.mean(e * e, axis=0)) for e in np.split(r.reshape(-1, 2), bounds)])
              for r in (r_before, r_hat))
    all_b, all_a = (np.sqrt(np.mean(r.reshape(-1, 2) ** 2, axis=0)) for r in (r_before, r_hat))
    overrides = _assign_all(specs, estimate)
    for w in warnings[n_warn_before:]:
        say(f"identify: warning: {w}")
    return IdentifyResult(specs, start, estimate, se, corr, cond_jtj, rb, ra, all_b, all_a,
                          cost_before, cost_after, n_res, counters["iter"], counters["replays"], status,
                          time.perf_counter() - t_start, warnings, overrides, use_valve, ac, ar1_factor)

