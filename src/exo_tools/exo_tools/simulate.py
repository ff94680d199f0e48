"""Offline closed loop of the rig: the paper's Fig. 8 experiment without ROS.

:func:`run_closed_loop` steps the same pieces as the live node graph in lockstep —
:class:`exo_sim.plant.Plant` (the leg), :class:`exo_control.control_loop.ControlLoop`
(the per-tick control rules and the PSMC/PID) and :func:`exo_tools.trajectories.make_reference`
(the reference) — in one process, so an offline run equals a lockstep ROS run.

Tick k (t_k = k·Ts, Ts = ``integrator.step_s``)::

    q_meas(k) = plant.measured_position()            encoder view at t_k
    q_ref(k)  = trajectory.sample(t_k)                clamped to the model's joint limits
                                                      (sampled for all ticks before the loop)
    dp(k)     = loop.compute(t_k, q_meas(k), q_ref(k))     every n-th tick if
                                                           controller.sample_time_s = n·Ts, held between
    applied(k) = dp(k − loop_delay_ticks)             0 bar before the first command
    plant.step(*applied(k))                           ZOH over [t_k, t_k+1)

Row k of the :class:`SimulationResult` arrays holds tick k (the sample at t_k and the command
applied from t_k on); N = round(duration/Ts) rows; the state at t_N is ``result.final_state``.

Plant diagnostics (muscle pressures and forces, actuator torque = JointState effort) cost a
plant step each, so they come from an exact re-run with the recorded applied ΔP
(:func:`recompute_diagnostics`), on first access.  Row k is what the live plant publishes with
the sample at t_k: ``delta_p_bar`` of row k = ``delta_p_applied_bar`` of row k − 1, 0 in row 0.

Outputs: :func:`write_bag`, :func:`write_csv`, :func:`model_replay` (Fig. 8 third row);
metrics in :mod:`exo_tools.metrics`, figures in :mod:`exo_tools.plots`.

By default the loop runs compiled (:mod:`exo_tools.closed_loop`, docs/ARCHITECTURE.md); a
non-finite reference runs on the objects, whose rules handle it.

Pure Python + numpy (no rclpy).  Units: rad, rad/s, bar, N, N·m, s.  Joint order (hip, knee).
"""
from __future__ import annotations

import bisect
import dataclasses
import functools
import gc
import itertools
import math
import os
import time
from typing import Any

import numpy as np

from exo_control.control_loop import Mode, control_loop_from_config
from exo_rig.config import CONTROLLER_TYPES as CONTROLLERS
from exo_rig.config import Config, load_config, with_overrides
from exo_rig.contract import JOINT_NAMES as JOINTS
from exo_rig.contract import STREAM_TOPICS as BAG_TOPICS
from exo_rig.contract import seconds_to_ns as _ns
from exo_sim import physics
from exo_sim.plant import Plant, diverged_error

from .closed_loop import RECORD, run_loop, sample_reference
from .trajectories import make_reference

__all__ = ["SimulationResult", "PlantDiagnosticsRecord", "run_closed_loop", "model_replay",
           "recompute_diagnostics", "write_bag", "write_csv", "BAG_TOPICS", "run_window"]


@dataclasses.dataclass(frozen=True)
class PlantDiagnosticsRecord:
    """:meth:`exo_sim.plant.Plant.diagnostics` at the ticks ``index`` (rows of the result).

    Each (hip, knee) quantity is an (M, 2) array; ``alpha`` is (M,).  ``delta_p_bar`` is the
    command the plant held over the step that ended at that sample (what
    PlantDiagnostics.delta_p_applied carries)."""

    index: np.ndarray            # (M,) int, row numbers of the result
    t_s: np.ndarray              # (M,)
    delta_p_bar: np.ndarray
    pressure_a_bar: np.ndarray
    pressure_b_bar: np.ndarray
    force_a_n: np.ndarray
    force_b_n: np.ndarray
    alpha: np.ndarray
    effort_n_m: np.ndarray       # actuator torque at the joint (τhip, α·τknee)
    stop_torque_n_m: np.ndarray


@dataclasses.dataclass
class SimulationResult:
    """Per-tick record of one closed-loop run (row k = tick k at t_s[k]); arrays are (N,)
    or (N, 2) with columns (hip, knee)."""

    config: Config                       # the config that ran (overrides applied)
    controller_type: str
    reference_type: str
    rig_active: bool
    loop_delay_ticks: int
    step_s: float                        # plant step Ts
    sample_time_s: float                 # controller sample time (n·Ts)
    t_s: np.ndarray                      # (N,) sample times k·Ts
    q_rad: np.ndarray                    # true joint angles at t_k
    dq_rad_s: np.ndarray                 # true joint velocities at t_k
    q_meas_rad: np.ndarray               # encoder view at t_k (what the controller saw)
    q_ref_rad: np.ndarray
    dq_ref_rad_s: np.ndarray
    ddq_ref_rad_s2: np.ndarray
    delta_p_applied_bar: np.ndarray      # command held over [t_k, t_k+1)
    delta_p_computed_bar: np.ndarray     # controller output of tick k (held between control ticks)
    control_tick: np.ndarray             # (N,) bool, the controller ran at this tick
    proxy_position_rad: np.ndarray       # PSMC proxy (PID: = measured position)
    sliding_variable_rad: np.ndarray     # σ = e + H·∇e
    saturated: np.ndarray                # (N, 2) bool, |u*| ≥ F
    mode: np.ndarray                     # (N,) uint8, exo_msgs/ControllerState MODE_*
    final_state: tuple                   # (q_hip, q_knee, dq_hip, dq_knee) at t_N
    wall_time_s: float                   # wall time of the run (reference sampling + loop)
    cpu_time_s: float                    # CPU time of the same (unaffected by other processes)
    fast_path: bool                      # the compiled loop ran (else the Plant/ControlLoop objects)

    # ------------------------------------------------------------------ derived
    @property
    def n_ticks(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_ticks * self.step_s

    @property
    def error_rad(self) -> np.ndarray:
        """Tracking error q_ref − q (true angle)."""
        return self.q_ref_rad - self.q_rad

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per second of ``wall_time_s`` (not the set-up, not the arrays)."""
        return self.duration_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    @property
    def cpu_real_time_factor(self) -> float:
        """Simulated seconds per CPU second of this process (what the loop costs on an
        otherwise idle core)."""
        return self.duration_s / self.cpu_time_s if self.cpu_time_s > 0 else math.inf

    @functools.cached_property
    def diagnostics(self) -> PlantDiagnosticsRecord:
        """Plant diagnostics of every row (computed on first access)."""
        return recompute_diagnostics(self)

    @property
    def effort_n_m(self) -> np.ndarray:
        """(N, 2) actuator torque at the joint per tick (the JointState effort)."""
        return self.diagnostics.effort_n_m


# ---------------------------------------------------------------------- the loop

def run_window(cfg: Config, duration_s: float | None = None, metric_start_s: float | None = None) -> tuple:
    """(duration, metric start) [s] of a run as `exo simulate` and `exo sweep` measure it: the
    config's experiment.duration_s / metric_start_s where not given; a configured metric
    start at or past the end of a short run measures the whole run (0)."""
    duration = cfg.experiment.duration_s if duration_s is None else duration_s
    if metric_start_s is None:
        start = cfg.experiment.metric_start_s
        return duration, (start if start < duration else 0.0)
    return duration, metric_start_s


def run_closed_loop(config: Config | str | os.PathLike, controller: str | None = None,
                    duration_s: float | None = None, reference: Any = None,
                    loop_delay_ticks: int = 0, rig: bool | None = None, *,
                    fast: bool = True) -> SimulationResult:
    """Run the closed loop offline from t = 0, the leg at rest in
    ``experiment.initial_position_deg``, and record every tick.

    ``config``: a :class:`Config` or a YAML path.  Overrides: ``controller`` (of
    ``controller.type``), ``reference`` (a type name for ``reference.type``, its block from the
    config, or a Trajectory), ``rig`` (None follows ``rig.enabled``).  ``duration_s`` (default
    ``experiment.duration_s``) gives N = round(duration/Ts) ticks.  With ``loop_delay_ticks`` =
    d the command of tick k is applied from tick k + d on (a computational/communication
    delay; 0 bar before).  ``fast=False`` steps the Plant and ControlLoop objects instead of
    the compiled loop: the same result bit for bit (``result.fast_path`` tells which ran).
    ValueError (ConfigError) for a bad override, duration or delay."""
    cfg = config if isinstance(config, Config) else load_config(config)
    if controller is not None and controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    over = {key: value for key, value in (("controller.type", controller),
                                          ("reference.type", reference)) if isinstance(value, str)}
    cfg = with_overrides(cfg, over) if over else cfg
    duration = cfg.experiment.duration_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be > 0 s, got {duration_s!r}")
    delay = int(loop_delay_ticks)
    if delay != loop_delay_ticks or delay < 0:
        raise ValueError(f"loop_delay_ticks must be a whole number >= 0, got {loop_delay_ticks!r}")

    plant = Plant(cfg, rig=rig)   # at rest in the initial posture, t = 0
    h = plant.step_s
    n = int(round(duration / h))
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one step ({h} s)")
    nc = int(round(cfg.controller.sample_time_s / h))
    if nc < 1 or abs(nc * h - cfg.controller.sample_time_s) > 1e-9 * h:
        raise ValueError(f"controller.sample_time_s {cfg.controller.sample_time_s} is not a multiple "
                         f"of the plant step {h}")
    traj = make_reference(cfg, None if isinstance(reference, str) else reference, plant.model_config)
    loop = control_loop_from_config(cfg.controller, cfg.experiment.control_start_s)

    # The loop creates ~10 small tuples a tick and keeps them: with the cyclic garbage
    # collector on, its periodic passes over the growing lists cost ~10 % of the run.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        ref = sample_reference(traj, n, h)   # (q, dq, ddq) of every tick, up front
        fast = fast and bool(np.all(np.isfinite(ref)))   # else ControlLoop's rules for bad inputs
        run = _compiled_loop if fast else _loop
        rec, mode, final_state = run(plant, loop, ref[:, 0:2], nc, delay)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    finally:
        if gc_was_enabled:
            gc.enable()

    pick = functools.partial(_pair_columns, rec, RECORD)   # (N, 2) record columns of a stem
    return SimulationResult(
        config=cfg, controller_type=cfg.controller.type, reference_type=getattr(traj, "type_name", "custom"),
        rig_active=plant.rig_active, loop_delay_ticks=delay, step_s=h, sample_time_s=nc * h,
        t_s=h * np.arange(n, dtype=float), q_ref_rad=ref[:, 0:2], dq_ref_rad_s=ref[:, 2:4],
        ddq_ref_rad_s2=ref[:, 4:6], control_tick=(np.arange(n) % nc) == 0, q_rad=pick("q"),
        dq_rad_s=pick("w"), q_meas_rad=pick("qm"), delta_p_applied_bar=pick("applied"),
        delta_p_computed_bar=pick("out"), proxy_position_rad=pick("proxy"),
        sliding_variable_rad=pick("sigma"), saturated=pick("saturated").astype(bool), mode=mode,
        final_state=final_state, wall_time_s=wall, cpu_time_s=cpu, fast_path=fast)


def _pair_columns(table: np.ndarray, names, stem: str) -> np.ndarray:
    """(N, 2) copy of the columns ``{stem}_hip``, ``{stem}_knee`` of a table of columns ``names``."""
    return table[:, [names.index(f"{stem}_{joint}") for joint in JOINTS]]


def _loop(plant, loop, q_ref, nc, delay) -> tuple:
    """The general path: the Plant and ControlLoop objects stepped tick by tick, as the ROS
    nodes do (and what the fast path, :func:`_compiled_loop`, equals).  ``q_ref`` (N, 2)
    [rad]; returns (record (N, len(RECORD)), mode (N,), final state)."""
    h = plant.step_s
    qref = q_ref.tolist()
    c_h, c_k = loop.controllers
    compute = loop.compute
    meas = plant.measured_position
    step = plant.step
    rows = []            # one per tick, the columns of closed_loop.RECORD
    modes = []
    append, m_append = rows.append, modes.append
    pending = [(0.0, 0.0)] * delay     # ring of the commands not yet applied
    for k in range(len(qref)):
        state = plant.state
        qm = meas()
        if k % nc == 0:   # else out, internals and mode hold from the last control tick
            dp = compute(k * h, qm, qref[k])   # t_k = k·Ts, as the compiled loop and the nodes
            out = (dp[0], dp[1])
            internals = (c_h.proxy_position_rad, c_k.proxy_position_rad, c_h.sliding_variable_rad,
                         c_k.sliding_variable_rad, c_h.saturated, c_k.saturated)
            mode = loop.mode
        if delay:
            i = k % delay
            applied = pending[i]
            pending[i] = out
        else:
            applied = out
        append((*state, *qm, *out, *applied, *internals))
        m_append(mode)
        step(*applied)
    rec = np.fromiter(itertools.chain.from_iterable(rows), dtype=float).reshape(-1, len(RECORD))
    return rec, np.array(modes, dtype=np.uint8), plant.state


def _compiled_loop(plant, loop, q_ref, nc, delay) -> tuple:
    """The fast path: the run as one compiled loop (:mod:`exo_tools.closed_loop`) over the
    same functions the nodes run, for a finite reference (the start posture is within the
    joint limits, so finite, by the config's rules); returns what :func:`_loop` returns."""
    n, h = q_ref.shape[0], plant.step_s
    noise = np.array([plant.noise_sample() for _ in range(n)]) if plant.noise_std_rad > 0.0 else np.zeros((n, 2))
    # the first control tick (a multiple of nc) that ControlLoop.compute does not hold before
    # the start: its own rule, bisected (the ticks before the start come first)
    on = bisect.bisect_left(range((n + nc - 1) // nc), True,
                            key=lambda m: not loop.before_start(m * nc * h))
    k_on = min(on * nc, n)
    c_h, c_k = loop.controllers
    st, line = plant.state_arrays()
    rec, done = run_loop(st, line, plant.prm, plant.opt, loop.kind, c_h.coefficients,
                         c_k.coefficients, q_ref, noise, k_on, nc, delay)
    if done < n:   # as Plant.step: the message shows the state the step started from
        raise diverged_error(done * h, tuple(rec[done, 0:4].tolist()), "non-finite state")
    mode = np.where(np.arange(n) >= k_on, Mode.TRACKING, Mode.WAITING).astype(np.uint8)
    return rec, mode, tuple(st[:4].tolist())


#: (stem, unit) of the per-joint fields of a PlantDiagnosticsRecord (and CSV columns), beside
#: delta_p_bar and alpha
_DIAGNOSTIC_PAIRS = (("effort", "n_m"), ("pressure_a", "bar"), ("pressure_b", "bar"),
                     ("force_a", "n"), ("force_b", "n"), ("stop_torque", "n_m"))


def recompute_diagnostics(result: SimulationResult, decimation: int = 1) -> PlantDiagnosticsRecord:
    """Plant diagnostics of a finished run, every ``decimation`` ticks: a fresh Plant of the
    run's config is driven with the recorded applied ΔP from the run's start (the same
    compiled step, so the same states bit for bit — checked) and
    :func:`exo_sim.physics.diagnostics` is evaluated before the step of each such tick."""
    dec = max(1, int(decimation))
    plant = Plant(result.config, rig=result.rig_active)   # at rest in the initial posture
    st, line = plant.state_arrays()
    applied = result.delta_p_applied_bar
    idx = np.arange(0, result.n_ticks, dec)
    out = np.empty((idx.size, physics.N_DIAGNOSTICS))
    final = physics.diagnostics_along(st, line, plant.prm, plant.opt, np.ascontiguousarray(applied[:, 0]),
                                      np.ascontiguousarray(applied[:, 1]), dec, out)
    if final != tuple(result.final_state):
        raise RuntimeError("recompute_diagnostics: the re-run did not reproduce the recorded run "
                           f"(final state {final} != {result.final_state})")
    # the command held over the step that ended at the sample (0 before the first step)
    held = np.vstack([np.zeros((1, 2)), applied[:-1]])[idx]
    pairs = {f"{stem}_{unit}": _pair_columns(out, physics.DIAGNOSTICS, stem)
             for stem, unit in _DIAGNOSTIC_PAIRS}
    return PlantDiagnosticsRecord(index=idx, t_s=result.t_s[idx], delta_p_bar=held,
                                  alpha=out[:, physics.DIAGNOSTICS.index("alpha")].copy(), **pairs)


def model_replay(result: SimulationResult, *, rig: bool = False, measured_start: bool = True):
    """The paper's model check (Fig. 8, third row): the run's applied ΔP replayed open loop
    through the model (:func:`exo_sim.replay.replay`, ZOH at the run's ticks).

    Starts at t_s[0] from the measured posture (or the true one with
    ``measured_start=False``) with the recorded initial velocity, through the run's config;
    ``rig=False`` replays through the nominal model (what the paper did).
    Returns the :class:`exo_sim.replay.ReplayResult` cut to the run's N rows, so that row k
    is the model's state at t_s[k].  Without rig effects this equals the run exactly."""
    from exo_sim.replay import ReplayResult, replay

    q0 = result.q_meas_rad[0] if measured_start else result.q_rad[0]
    r = replay(result.config, result.t_s, result.delta_p_applied_bar, tuple(q0.tolist()),
               tuple(result.dq_rad_s[0].tolist()), t_end_s=float(result.t_s[-1]) + result.step_s,
               rig=rig)
    n = result.n_ticks
    return ReplayResult(r.t_s[:n], r.q_rad[:n], r.dq_rad_s[:n])


# ---------------------------------------------------------------------- outputs

#: [s] the reference windows of a simulation bag: each this long, one starting every
#: REFERENCE_PERIOD_S (so they overlap), logged REFERENCE_LEAD_S before its start
REFERENCE_WINDOW_S, REFERENCE_PERIOD_S, REFERENCE_LEAD_S = 0.1, 0.08, 0.05


def write_bag(result: SimulationResult, path, *, overwrite: bool = False) -> dict:
    """Write a run as the live node graph records it, through :class:`exo_tools.bag.BagWriter`:
    the topics of :data:`BAG_TOPICS` with the fields of docs/TOPICS.md, "Messages".

    One sample per controller period (the live plant publishes one JointState per control
    period; with the default sample time that is every tick), stamps = sample times in
    integer ns (t = 0 at tick 0, as in lockstep sim time), ``log_time`` = stamp, except: with
    ``loop_delay_ticks`` = d a ValveCommand is logged d ticks later (when the plant applies
    it).  JointState position = measured angle, velocity = plant velocity, effort = actuator
    torque (plant diagnostics); ValveCommand pressures about the config's nominal P0;
    PlantDiagnostics with every sample, safe_state = False.
    ``/reference``: windows of REFERENCE_WINDOW_S starting every REFERENCE_PERIOD_S, points at the
    controller period holding exactly the samples the controller used; header stamp = window
    start, logged REFERENCE_LEAD_S before it (never before the first sample).

    Refuses to overwrite an existing bag unless ``overwrite``.  Returns the writer's
    summary ({"path", "message_count", "topics": {topic: count}, "duration_ns", ...}).
    Raises :class:`exo_tools.bag.BagError`."""
    from . import bag

    cfg = result.config
    names = list(JOINTS)
    p0 = cfg.model.nominal_pressure_bar
    p0a = (p0.hip.a, p0.knee.a)
    p0b = (p0.hip.b, p0.knee.b)
    rows = np.flatnonzero(result.control_tick)
    diag = result.diagnostics
    t_ns = [_ns(t) for t in result.t_s.tolist()]
    delay_ns = [_ns(t + result.loop_delay_ticks * result.step_s) for t in result.t_s.tolist()]
    # plain lists: the loop below indexes them per message
    qm, dq, ref, dref, ddref, dp, prox, sig, sat, mode = (a.tolist() for a in (
        result.q_meas_rad, result.dq_rad_s, result.q_ref_rad, result.dq_ref_rad_s, result.ddq_ref_rad_s2,
        result.delta_p_computed_bar, result.proxy_position_rad, result.sliding_variable_rad,
        result.saturated, result.mode))
    eff, d_dp, d_pa, d_pb, d_fa, d_fb, d_st = (a.tolist() for a in (
        diag.effort_n_m, diag.delta_p_bar, diag.pressure_a_bar, diag.pressure_b_bar, diag.force_a_n,
        diag.force_b_n, diag.stop_torque_n_m))
    ctype = result.controller_type
    # reference windows, in rows of the samples
    per = max(1, int(round(REFERENCE_PERIOD_S / result.sample_time_s)))
    win = max(per, int(round(REFERENCE_WINDOW_S / result.sample_time_s)))
    lead = _ns(REFERENCE_LEAD_S)
    windows = [(max(t_ns[rows[0]], t_ns[rows[w0]] - lead), w0, min(len(rows), w0 + win))
               for w0 in range(0, len(rows), per)]   # (log_ns, first sample index, last+1)
    writer = bag.BagWriter(path, overwrite=overwrite, custom_data={
        "exo.source": "exo simulate (offline closed loop)", "exo.config": str(cfg.source),
        "exo.controller": ctype, "exo.reference": result.reference_type,
        "exo.rig": str(result.rig_active).lower()})
    with writer:
        writer.add_standard_topics(BAG_TOPICS)
        wi = 0
        jsm, vcm, csm, pdm = (bag.joint_state_msg, bag.valve_command_msg, bag.controller_state_msg,
                              bag.plant_diagnostics_msg)
        write = writer.write
        for k in rows.tolist():
            ts = t_ns[k]
            while wi < len(windows) and windows[wi][0] <= ts:
                log, a, b = windows[wi]
                idx = rows[a:b].tolist()
                write("/reference", bag.joint_trajectory_msg(
                    t_ns[idx[0]], names, [ref[j] for j in idx], [dref[j] for j in idx],
                    [ddref[j] for j in idx], dt_s=result.sample_time_s), log)
                wi += 1
            q = qm[k]
            write("/joint_states", jsm(ts, names, q, dq[k], eff[k]), ts)
            u = dp[k]
            write("/valve_command", vcm(ts, names, u, (p0a[0] + u[0], p0a[1] + u[1]),
                                        (p0b[0] - u[0], p0b[1] - u[1])), delay_ns[k])
            r = ref[k]
            write("/controller_state", csm(ts, names, ctype, mode[k], r, q, (r[0] - q[0], r[1] - q[1]),
                                           prox[k], sig[k], sat[k], u), ts)
            write("/plant_diagnostics", pdm(ts, names, d_dp[k], d_pa[k], d_pb[k], d_fa[k], d_fb[k],
                                            eff[k], d_st[k], False), ts)
        return writer.close()


#: (stem, unit) of the per-joint CSV columns of the SimulationResult field ``{stem}_{unit}``
_CSV_PAIRS = (("q", "rad"), ("dq", "rad_s"), ("q_meas", "rad"), ("q_ref", "rad"),
              ("dq_ref", "rad_s"), ("ddq_ref", "rad_s2"), ("error", "rad"),
              ("delta_p_applied", "bar"), ("delta_p_computed", "bar"), ("proxy_position", "rad"),
              ("sliding_variable", "rad"))


def write_csv(result: SimulationResult, path) -> dict:
    """Per-tick CSV: one header line of column names whose last part is the unit
    (``t_s``, ``q_hip_rad``, ``delta_p_applied_knee_bar``, ``effort_hip_n_m``,
    ``saturated_hip_bool`` (0/1), ``mode_enum`` (ControllerState MODE_*), ...), then one
    row per tick, comma separated, 10 significant digits (``%.10g``).  Returns
    {"path", "rows", "columns"}."""
    cols = [("t_s", result.t_s)]

    def pairs(source, table):
        cols.extend((f"{stem}_{joint}_{unit}", getattr(source, f"{stem}_{unit}")[:, j])
                    for stem, unit in table for j, joint in enumerate(JOINTS))

    pairs(result, _CSV_PAIRS)
    cols += [(f"saturated_{joint}_bool", result.saturated[:, j].astype(float))
             for j, joint in enumerate(JOINTS)]
    cols += [("mode_enum", result.mode.astype(float)),
             ("control_tick_bool", result.control_tick.astype(float))]
    pairs(result.diagnostics, _DIAGNOSTIC_PAIRS)
    cols.append(("alpha_1", result.diagnostics.alpha))
    table = np.column_stack([c[1] for c in cols])
    header = ",".join(c[0] for c in cols)
    np.savetxt(os.fspath(path), table, fmt="%.10g", delimiter=",", header=header, comments="")
    return {"path": os.fspath(path), "rows": int(table.shape[0]), "columns": len(cols)}
