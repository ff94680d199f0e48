"""Model validation against a bag: the paper's Fig. 8 third row (pure, no rclpy).

:func:`load_run` reads and checks a bag's /joint_states and /valve_command (what a bag must
contain, the set-up of the replay and the answer to each bag problem: docs/VALIDATION.md
section 1), :func:`replay_run` replays the commands open loop through a config's model,
:func:`exo_tools.metrics.compare_trajectories` compares (error = simulated − measured;
phase_lag_s > 0: the simulation lags the measurement) and :func:`validate_bag` does all
three.  Times: ``t_s`` of a run is relative to its first JointState (the replay start);
``t_s + t_offset_s`` is the time from the bag's first JointState.  Every problem with the
bag raises :class:`ValidationError` with a message that names what is missing.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from exo_rig.command_gate import DEFAULT_COMMAND_TIMEOUT_S, CommandGate, default_delta_p_limits
from exo_rig.config import Config
from exo_rig.contract import JOINT_NAMES, JOINT_STATES, TOPICS, VALVE_COMMAND, absolute_name

from . import metrics

__all__ = ["ValidationError", "BagRun", "ReplayOutput", "DEFAULT_MAX_GAP_S", "load_run",
           "find_gaps", "initial_velocity", "replay_run", "validate_bag", "to_run_data"]

JOINT_TOPIC, COMMAND_TOPIC = absolute_name(JOINT_STATES), absolute_name(VALVE_COMMAND)
JOINT_TYPE, COMMAND_TYPE = TOPICS[JOINT_STATES].type_name, TOPICS[VALVE_COMMAND].type_name
#: longest interval without a JointState or a command that is accepted without --allow-gaps
DEFAULT_MAX_GAP_S = 0.05
#: window of the quadratic fit for the initial velocity when the bag has none [s]
VELOCITY_FIT_WINDOW_S = 0.02
#: clock difference tolerated between the bridge's and the controller's send times when a
#: command's stamp is judged against the samples sent before it (the contract: "well
#: under a millisecond")
SEND_CLOCK_TOLERANCE_NS = 1_000_000


class ValidationError(ValueError):
    """The bag cannot be validated; the message says what is missing or wrong."""


# ------------------------------------------------------------------------------------ gaps


def find_gaps(t_ns: np.ndarray, nominal_dt_ns: float | None = None) -> dict:
    """Intervals between consecutive stamps longer than 1.5 × the nominal period
    (default: the median interval).  Returns a JSON-ready dict: ``count``, ``longest_s``
    (longest interval without a sample), ``missing_samples`` (estimated, all gaps),
    ``missing_s`` (time without samples beyond the nominal period, all gaps),
    ``nominal_period_s`` and ``first`` (up to 5 gaps: ``at_s`` from the first stamp,
    ``length_s``, ``missing_samples``)."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 2:
        return {"count": 0, "longest_s": 0.0, "missing_samples": 0, "missing_s": 0.0,
                "nominal_period_s": None, "first": []}
    d = np.diff(t).astype(float)
    nom = float(np.median(d)) if nominal_dt_ns is None else float(nominal_dt_ns)
    if not nom > 0:
        nom = float(np.max(d)) if np.max(d) > 0 else 1.0
    idx = np.flatnonzero(d > 1.5 * nom)
    missing = np.maximum(np.rint(d[idx] / nom).astype(np.int64) - 1, 1)
    first = [{"at_s": float((t[i] - t[0]) / 1e9), "length_s": float(d[i] / 1e9),
              "missing_samples": int(m)} for i, m in zip(idx[:5], missing[:5])]
    return {"count": int(idx.size), "longest_s": float(d.max() / 1e9),
            "missing_samples": int(missing.sum()), "missing_s": float(np.sum(d[idx] - nom) / 1e9),
            "nominal_period_s": nom / 1e9, "first": first}


# ------------------------------------------------------------------------------------ loading


@dataclass(frozen=True)
class BagRun:
    """Commands and measured angles of (a window of) one bag, ready for a replay."""

    path: str
    t_s: np.ndarray            # (N,) JointState times from the first one in the window [s]
    q_rad: np.ndarray          # (N, 2) measured angles (hip, knee) [rad]
    cmd_t_s: np.ndarray        # (M,) command times on the same clock, cmd_t_s[0] = 0
    dp_bar: np.ndarray         # (M, 2) ΔP (hip, knee) [bar], held from each time to the next
    t_offset_s: float          # time of t_s = 0 from the bag's first JointState [s]
    q0_rad: tuple              # initial state of the replay
    dq0_rad_s: tuple
    velocity_source: str       # "bag" | "fit of the first positions"
    info: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if self.t_s.size else 0.0


def _check_topics(reader):
    have = reader.topics
    listing = ", ".join(f"{n} ({t.type_name}, {t.count})" for n, t in sorted(have.items())) or "none"
    needed = ((JOINT_TOPIC, JOINT_TYPE), (COMMAND_TOPIC, COMMAND_TYPE))
    missing = [(n, ty) for n, ty in needed if n not in have]
    if missing:
        what = " and ".join(f"{n} ({ty})" for n, ty in missing)
        raise ValidationError(
            f"bag {reader.path} has no {what}: a replay needs the measured angles on {JOINT_TOPIC} "
            f"({JOINT_TYPE}) and the commands on {COMMAND_TOPIC} ({COMMAND_TYPE}); the bag has: {listing}")
    for n, ty in needed:
        info = have[n]
        if info.type_name != ty:
            raise ValidationError(
                f"bag {reader.path}: topic {n} has the foreign type {info.type_name or '(no schema)'}, "
                f"expected {ty} (docs/TOPICS.md); a replay cannot read it")
        if info.count == 0:
            raise ValidationError(f"bag {reader.path}: topic {n} ({ty}) has no messages")


def initial_velocity(t_s: np.ndarray, q_rad: np.ndarray):
    """Velocity at t_s[0] from a least-squares quadratic through the positions of the first
    VELOCITY_FIT_WINDOW_S (at least 3 samples; a line through 2, 0 from 1): robust to
    encoder quantisation, unlike a two-point difference (0.088° over 0.5 ms would be ±3 rad/s)."""
    t = np.asarray(t_s, dtype=float)
    n = min(max(int(np.searchsorted(t, t[0] + VELOCITY_FIT_WINDOW_S, side="right")), 3), t.size)
    if n < 2:
        return (0.0, 0.0)
    c = np.polyfit(t[:n] - t[0], q_rad[:n, :2], 2 if n >= 3 else 1)   # both joints at once
    return (float(c[-2, 0]), float(c[-2, 1]))


def _newest_sample_before(js_t_ns, js_publish_ns, cmd_publish_ns):
    """Per command, the newest JointState stamp sent before the command was sent (send
    times: the bag's publish times, + SEND_CLOCK_TOLERANCE_NS); None when the bag has no
    send times (then no command is judged a future stamp). Where the bag lacks samples
    just after that one (a gap the recorder lost, not the plant), any stamp before the
    next recorded sample counts as sent."""
    if cmd_publish_ns.size == 0 or js_t_ns.size < 2 or not np.all(cmd_publish_ns > 0) \
            or not np.all(js_publish_ns > 0):
        return None
    order = np.argsort(js_publish_ns, kind="stable")
    sent = js_publish_ns[order]
    stamps = js_t_ns[order]
    newest = np.maximum.accumulate(stamps)
    period = float(np.median(np.diff(np.sort(js_t_ns))))
    idx = np.searchsorted(sent, cmd_publish_ns + SEND_CLOCK_TOLERANCE_NS, side="right") - 1
    before = np.where(idx >= 0, newest[np.maximum(idx, 0)], -1)
    after = np.where(idx + 1 < stamps.size, stamps[np.minimum(idx + 1, stamps.size - 1)], -1)
    in_gap = (after - before) > 1.5 * period
    return np.where(in_gap, after - 1, before)


def _rows(col, n: int) -> list:
    """A column of per-message float sequences as a list of tuples."""
    if isinstance(col, np.ndarray):
        return [tuple(r) for r in col.tolist()] if col.ndim == 2 else [()] * n
    return [tuple(np.asarray(r, dtype=float).tolist()) for r in col]


def gate_commands(cols: dict, js_t_ns: np.ndarray, js_publish_ns: np.ndarray, gate: CommandGate):
    """Pass a bag's ValveCommands (``BagReader.columns`` of the topic, in receive order)
    through the plant's command gate, and apply its timeout rule on the bag's samples.

    Each command is judged as the plant judged it live: against the newest sample sent
    before it (for the future-stamp rule) and the command held at the time (newest wins,
    stale stamps, repeats). Rejected commands are skipped, not fatal (the gate counts them).
    Where the held command expired before the next accepted one, the valves went to the
    safe state at the first sample past its expiry.

    Returns (t_ns, log_time_ns, dp_bar, safe_t_ns): the accepted commands' stamps (M,),
    increasing, their log (receive) times (M,), their ΔP (hip, knee) after clipping (M, 2)
    [bar], and the stamps of the samples where the timeout put the valves at P0."""
    n = len(cols["log_time_ns"])
    stamps = np.asarray(cols["stamp_ns"], dtype=np.int64)
    newest = _newest_sample_before(np.asarray(js_t_ns, dtype=np.int64),
                                   np.asarray(js_publish_ns, dtype=np.int64),
                                   np.asarray(cols["publish_time_ns"], dtype=np.int64))
    dp, pa, pb = (_rows(cols[k], n) for k in ("delta_p", "pressure_a", "pressure_b"))
    log = np.asarray(cols["log_time_ns"], dtype=np.int64)
    keep, values = [], []
    newest_list = newest.tolist() if newest is not None else [None] * n
    for i, offer in enumerate(zip(stamps.tolist(), cols["name"], dp, pa, pb, newest_list)):
        if gate.offer(*offer).accepted:
            keep.append(i)
            values.append(gate.held[1])
    keep = np.asarray(keep, dtype=np.int64)
    t_ok = stamps[keep]
    dp_ok = np.asarray(values, dtype=float).reshape(len(keep), len(gate.joint_names))
    # the timeout rule between accepted commands, on the bag's sample stamps
    samples = np.sort(np.asarray(js_t_ns, dtype=np.int64))
    safe = []
    for a, b in zip(t_ok[:-1].tolist(), t_ok[1:].tolist()):
        expiry = gate.expiry_ns(a)
        if b > expiry:
            j = int(np.searchsorted(samples, expiry, side="right"))
            if j < samples.size and samples[j] < b:
                safe.append(int(samples[j]))
    return t_ok, log[keep], dp_ok, np.asarray(safe, dtype=np.int64)


def load_run(path, *, start_s: float | None = None, end_s: float | None = None,
             max_gap_s: float | None = DEFAULT_MAX_GAP_S, allow_gaps: bool = False,
             command_time: str = "stamp", cfg: Config | None = None,
             command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> BagRun:
    """Read the commands and measured angles of a bag and check them (the options as
    `exo replay`'s: docs/VALIDATION.md section 1; ``start_s``/``end_s`` in s from the bag's
    first JointState, ``command_time`` "stamp" or "log").

    The commands go through the plant's command gate (:func:`gate_commands`): the ones the
    plant rejected are skipped and reported, |ΔP| is clipped to min(P0a, P0b) of ``cfg``'s
    model (default: the installed default config), and where the held command was older
    than ``command_timeout_s`` the replay holds ΔP = 0, as the plant did."""
    from . import bag

    if command_time not in ("stamp", "log"):
        raise ValidationError(f"command_time must be 'stamp' or 'log', got {command_time!r}")
    path = os.fspath(path)
    warnings = []
    try:
        with bag.BagReader(path) as reader:
            _check_topics(reader)
            js = bag.read_joint_states(reader, JOINT_TOPIC)
            reader.topic(COMMAND_TOPIC, COMMAND_TYPE)
            vc_cols = reader.columns(COMMAND_TOPIC)
            bag_info = {"path": path, "duration_s": reader.duration_ns / 1e9,
                        "message_count": reader.message_count,
                        "topics": {n: {"type": t.type_name, "count": t.count}
                                   for n, t in sorted(reader.topics.items())}}
    except bag.BagError as err:
        raise ValidationError(str(err)) from None

    # ---- joint states
    names = tuple(js.names)
    missing = [j for j in JOINT_NAMES if j not in names]
    if missing:
        raise ValidationError(f"{JOINT_TOPIC}: the JointStates name the joints {list(names)}; "
                              f"missing {', '.join(repr(m) for m in missing)} (expected hip and knee)")
    jcols = [names.index(j) for j in JOINT_NAMES]
    t_js = np.asarray(js.t_ns, dtype=np.int64)
    order = np.argsort(t_js, kind="stable")   # by stamp; a repeated stamp keeps its last message
    last = np.append(t_js[order][1:] != t_js[order][:-1], True)
    keep, dup_js = order[last], int(t_js.size - last.sum())
    if dup_js:
        warnings.append(f"{JOINT_TOPIC}: {dup_js} duplicate stamp(s) dropped")
    q_all = np.asarray(js.position, dtype=float)[keep][:, jcols]
    v_all = np.asarray(js.velocity, dtype=float)[keep][:, jcols]
    t_js = t_js[keep]
    good = np.all(np.isfinite(q_all), axis=1)
    if not np.all(good):
        warnings.append(f"{JOINT_TOPIC}: {int((~good).sum())} message(s) with a non-finite position dropped")
        q_all, v_all, t_js = q_all[good], v_all[good], t_js[good]
    if t_js.size < 3:
        raise ValidationError(f"{JOINT_TOPIC}: only {t_js.size} usable JointState message(s); need at least 3")

    # ---- commands: as the plant's command gate took them
    if cfg is None:
        from exo_rig.config import default_config_path, load_config
        cfg = load_config(default_config_path("default.yaml"))
    gate = CommandGate(JOINT_NAMES, default_delta_p_limits(cfg.model.nominal_pressure_bar,
                                                           JOINT_NAMES), command_timeout_s)
    t_ok, log_ok, dp_ok, safe_t = gate_commands(vc_cols, js.t_ns, js.publish_time_ns, gate)
    received = len(vc_cols["log_time_ns"])
    rejected = {k: v for k, v in gate.rejected.items() if v}
    dup_vc, clipped = gate.counts["repeated"], gate.counts["clipped"]
    if rejected:
        what = ", ".join(f"{k} {v}" for k, v in rejected.items())
        warnings.append(f"{COMMAND_TOPIC}: {sum(rejected.values())} command(s) the plant "
                        f"rejects skipped ({what}); the command held before is held on")
    if dup_vc:
        warnings.append(f"{COMMAND_TOPIC}: {dup_vc} repeat(s) of the held command's stamp ignored")
    if clipped:
        warnings.append(f"{COMMAND_TOPIC}: {clipped} command(s) clipped to ±min(P0a, P0b) "
                        f"= {list(gate.limits)} bar")
    # t_recv: the commands received and accepted (gaps are judged on them); t_vc, dp_all:
    # the series the plant applied (with the safe-state entries of the timeout rule)
    if command_time == "stamp":
        t_recv = t_ok
        t_vc = np.concatenate([t_ok, safe_t])
        dp_all = np.concatenate([dp_ok, np.zeros((safe_t.size, len(JOINT_NAMES)))])
        order = np.argsort(t_vc, kind="stable")
        t_vc, dp_all = t_vc[order], dp_all[order]
        if safe_t.size:
            warnings.append(f"{COMMAND_TOPIC}: {safe_t.size} time(s) the held command "
                            f"expired ({command_timeout_s * 1e3:g} ms timeout) before the next "
                            f"one: ΔP = 0 (the safe state) from the first sample past it")
    else:
        order = np.argsort(log_ok, kind="stable")
        t_vc, dp_all = log_ok[order], dp_ok[order]
        t_recv = t_vc
    if t_vc.size == 0:
        raise ValidationError(f"{COMMAND_TOPIC}: no usable ValveCommand message "
                              f"({received} received, all rejected by the plant's rules)")

    bag_t0 = int(t_js[0])
    matched = int(np.isin(t_vc, t_js).sum()) if command_time == "stamp" else None
    if command_time == "stamp" and matched == 0:
        warnings.append(f"no {COMMAND_TOPIC} stamp equals a {JOINT_TOPIC} stamp: the bag does not follow the "
                        f"topic contract (header.stamp = the JointState answered); the replay uses the "
                        f"command stamps as they are")

    # ---- gaps over the whole bag, with the nominal period of each topic
    gaps_js = find_gaps(t_js)
    gaps_vc = find_gaps(t_recv)
    per_js, per_vc = gaps_js["nominal_period_s"], gaps_vc["nominal_period_s"]   # [s] or None

    # ---- window: start at a JointState at or after the first command; end where commands end
    sel = np.ones(t_js.size, dtype=bool)
    if start_s is not None:
        sel &= t_js >= bag_t0 + int(round(start_s * 1e9)) - 1000
    if end_s is not None:
        sel &= t_js <= bag_t0 + int(round(end_s * 1e9)) + 1000
    lead = t_js < t_vc[0]
    if np.any(lead & sel):
        warnings.append(f"{int((lead & sel).sum())} JointState(s) before the first command "
                        f"skipped: the replay starts at the first JointState with a command")
        sel &= ~lead
    cmd_period = per_vc or per_js or 0.0
    tail = t_js > t_vc[-1] + int(round(1.5 * cmd_period * 1e9))
    if np.any(tail & sel):
        warnings.append(f"{int((tail & sel).sum())} JointState(s) after the last command dropped")
        sel &= ~tail
    if sel.sum() < 3:
        raise ValidationError(
            f"fewer than 3 JointStates with commands in the window "
            f"[{start_s if start_s is not None else 0}, {end_s if end_s is not None else 'end'}] s "
            f"(the bag's JointStates cover 0 ... {(t_js[-1] - bag_t0) / 1e9:.3f} s)")
    t_sel, q, v = t_js[sel], q_all[sel], v_all[sel]
    w0, w1 = int(t_sel[0]), int(t_sel[-1])
    # commands in the window: the one held at the start (latest <= start) and all after it
    i0 = max(int(np.searchsorted(t_vc, w0, side="right")) - 1, 0)
    i1 = int(np.searchsorted(t_vc, w1, side="right"))
    t_cmd, dp = t_vc[i0:i1].copy(), dp_all[i0:i1]
    t_cmd[0] = w0  # the held value from the start on

    # gaps inside the window decide acceptance
    wg_js = find_gaps(t_sel, per_js and per_js * 1e9)
    r0 = max(int(np.searchsorted(t_recv, w0, side="right")) - 1, 0)
    t_got = t_recv[r0:int(np.searchsorted(t_recv, w1, side="right"))].copy()
    t_got[0] = w0
    wg_vc = find_gaps(np.concatenate([t_got, [w1]]) if t_got[-1] < w1 else t_got,
                      per_vc and per_vc * 1e9)
    limit = math.inf if max_gap_s is None else float(max_gap_s)
    for topic, g, what in ((COMMAND_TOPIC, wg_vc, "commands (ΔP held over the gap)"),
                           (JOINT_TOPIC, wg_js, "JointStates")):
        if g["count"] == 0:
            continue
        msg = (f"{topic}: {g['count']} gap(s) in the {what}, {g['missing_samples']} sample(s) missing, "
               f"longest {g['longest_s'] * 1e3:.1f} ms (first at {g['first'][0]['at_s'] + (w0 - bag_t0) / 1e9:.3f} s)")
        if g["longest_s"] > limit:
            if not allow_gaps:
                raise ValidationError(
                    f"{msg}: longer than the limit of {limit * 1e3:.0f} ms, so the replay would not be "
                    f"trustworthy; use --start/--end to replay a window without it, or --allow-gaps "
                    f"(or a larger --max-gap) to replay anyway")
            warnings.append(msg + f" (over the {limit * 1e3:.0f} ms limit; replayed anyway)")
        else:
            warnings.append(msg)

    t_s = (t_sel - w0) / 1e9
    cmd_t_s = (t_cmd - w0) / 1e9
    q0 = (float(q[0, 0]), float(q[0, 1]))
    if np.all(np.isfinite(v[0])):
        dq0, vsrc = (float(v[0, 0]), float(v[0, 1])), "bag"
    else:
        dq0, vsrc = initial_velocity(t_s, q), "fit of the first positions"
        warnings.append(f"{JOINT_TOPIC} has no velocity at the start: initial velocity from a quadratic fit "
                        f"over the first {VELOCITY_FIT_WINDOW_S * 1e3:.0f} ms ({dq0[0]:+.4f}, {dq0[1]:+.4f} rad/s)")
    info = {
        **bag_info,
        "joint_states": int(js.t_ns.size),
        "valve_commands": received,
        "valve_commands_skipped": rejected,
        "valve_commands_clipped": clipped,
        "safe_state_entries": int(safe_t.size) if command_time == "stamp" else None,
        "joint_states_used": int(t_s.size),
        "valve_commands_used": int(cmd_t_s.size),
        "sample_rate_hz": 1.0 / per_js if per_js else None,
        "command_rate_hz": 1.0 / per_vc if per_vc else None,
        "command_time": command_time,
        "commands_matching_a_joint_state": matched,
        "window_s": [float((w0 - bag_t0) / 1e9), float((w1 - bag_t0) / 1e9)],
        "gaps": {"joint_states": gaps_js, "valve_commands": gaps_vc},
        "duplicates": {"joint_states": dup_js, "valve_commands": dup_vc},
        "velocity_source": vsrc,
        "initial_state": {"q_deg": [math.degrees(x) for x in q0], "dq_deg_s": [math.degrees(x) for x in dq0]},
    }
    return BagRun(path, t_s, q, cmd_t_s, dp, float((w0 - bag_t0) / 1e9), q0, dq0, vsrc, info, warnings)


def to_run_data(run: BagRun):
    """The :class:`exo_tools.identify.RunData` of a run (for identification)."""
    from .identify import RunData
    return RunData(run.t_s, run.q_rad, run.cmd_t_s, run.dp_bar, run.q0_rad, run.dq0_rad_s)


# ------------------------------------------------------------------------------------ replay


@dataclass(frozen=True)
class ReplayOutput:
    q_rad: np.ndarray        # (N, 2) simulated angles at the run's JointState times
    rig_active: bool
    wall_time_s: float


def replay_run(cfg: Config, run: BagRun, rig: bool | None = None) -> ReplayOutput:
    """Replay ``run``'s commands open loop from its first state through ``cfg``'s model, with
    the rig extensions when ``rig`` is True (or None and ``cfg.rig.enabled``), at the run's
    JointState times: the set-up of docs/VALIDATION.md section 1, "How the replay is set up"."""
    from exo_sim.plant import PlantDiverged
    from exo_sim.replay import at_positions, grid_positions, replay

    active = cfg.rig.enabled if rig is None else bool(rig)
    t0 = time.perf_counter()
    h = float(cfg.integrator.step_s)
    try:
        r = replay(cfg, run.cmd_t_s, run.dp_bar, run.q0_rad, run.dq0_rad_s,
                   t_end_s=float(run.t_s[-1]) + 0.5 * h, rig=active)
    except PlantDiverged as err:
        raise ValidationError(f"the model diverged during the replay: {err}") from None
    q_at = at_positions(r.q_rad, *grid_positions(run.t_s, h, r.q_rad.shape[0] - 1))
    return ReplayOutput(q_at, active, time.perf_counter() - t0)


# ------------------------------------------------------------------------------------ all together


@dataclass(frozen=True)
class Validation:
    run: BagRun
    replay: ReplayOutput
    summary: dict


def validate_bag(path, cfg: Config, *, rig: bool | None = None, max_lag_s: float = 1.0,
                 **load_options) -> Validation:
    """Load (:func:`load_run` with ``load_options`` and ``cfg``), replay and compare (see the
    module doc).  ``summary`` is JSON-ready:
    ``{"joints": {"hip": {...}, "knee": {...}}, "bag": {...}, "replay": {...}, "warnings": [...]}``."""
    t0 = time.perf_counter()
    run = load_run(path, cfg=cfg, **load_options)
    t_load = time.perf_counter() - t0
    rep = replay_run(cfg, run, rig=rig)
    joints = metrics.compare_trajectories(run.t_s, run.q_rad, rep.q_rad, max_lag_s=max_lag_s)
    summary = {
        "joints": joints,
        "bag": run.info,
        "replay": {
            "config": str(cfg.source),
            "model": "rig (valve dynamics + rig.model_overrides)" if rep.rig_active else "nominal",
            "step_s": float(cfg.integrator.step_s),
            "method": cfg.integrator.method,
            "duration_s": run.duration_s,
            "start_s": run.t_offset_s,
            "sign": "error = simulated - measured; phase_lag_s > 0: the simulation lags the measurement",
            "load_time_s": t_load,
            "replay_time_s": rep.wall_time_s,
        },
        "warnings": list(run.warnings),
    }
    return Validation(run, rep, summary)
