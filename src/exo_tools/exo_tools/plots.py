"""Figures in the layout of the paper's Fig. 8 (Cao et al., Humanoids 2018), matplotlib.

Fig. 8 has three rows of two panels (hip | knee), one function each, drawing into a pair of
axes: the control signals ΔP (:func:`plot_control_signals`), tracking
(:func:`plot_tracking`) and the model check, the recorded ΔP replayed open loop against the
measured angle (:func:`plot_replay`, also a figure of its own for ``exo replay --plot``).
:func:`fig8_figure` puts the three together for a SimulationResult, :func:`save_figure`
writes a figure to a PNG.

No pyplot: figures are :class:`matplotlib.figure.Figure` objects rendered by the Agg
canvas, so nothing here touches the global backend or opens a window.  Angles are given
in rad and drawn in degrees; ΔP in bar; time in s.
"""
from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from exo_rig.contract import JOINT_NAMES as JOINTS

from .metrics import columns, compare_trajectories, tracking_metrics

__all__ = ["plot_control_signals", "plot_tracking", "plot_replay", "fig8_figure", "save_figure",
           "FIG8_DELTA_P_LIMITS_BAR"]

#: ΔP axis range of Fig. 8 per joint [bar]
FIG8_DELTA_P_LIMITS_BAR = {"hip": 3.0, "knee": 4.0}

_C_REF = "#444444"
_C_MEAS = "#1f77b4"
_C_MODEL = "#d62728"
_C_DP = "#2ca02c"


def _mark_start(ax, t_start: float | None, label: bool):
    if t_start is None:
        return
    ax.axvline(t_start, color="0.6", lw=0.8, ls=":", zorder=0)
    if label:
        ax.annotate("control on", xy=(t_start, 0.0), xycoords=("data", "axes fraction"),
                    xytext=(-3, 3), textcoords="offset points", va="bottom", ha="right",
                    fontsize=7, color="0.4")


def _decimate(t, y, max_buckets: int = 3000):
    """Min/max decimation for drawing: the samples are split into at most ``max_buckets``
    runs and each run is drawn by its minimum and maximum (in time order), so a line keeps
    its extremes and a chattering signal keeps its band, with ~6000 points instead of
    60 000 (which a PNG cannot show and only slow the rendering).  ``t``, ``y``: float arrays."""
    n = len(t)
    k = int(np.ceil(n / max_buckets))
    if k <= 2:
        return t, y
    m = n // k
    tb = t[:m * k].reshape(m, k)
    yb = y[:m * k].reshape(m, k)
    pick = np.sort(np.column_stack((np.argmin(yb, axis=1), np.argmax(yb, axis=1))), axis=1)
    # then the remainder as it is
    tt = np.concatenate((np.take_along_axis(tb, pick, axis=1).ravel(), t[m * k:]))
    yy = np.concatenate((np.take_along_axis(yb, pick, axis=1).ravel(), y[m * k:]))
    return tt, yy


def _angle_panel(ax, title: str, control_start_s, t, *curves, top: float = 0.30, bottom: float = 0.06):
    """An angle panel: each curve (angle [deg], label, line style) drawn over ``t``, y limits
    leaving room above the curves for the legend, the control start, title, grid, legend."""
    for y, label, style in curves:
        ax.plot(*_decimate(t, y), label=label, **style)
    lo = min(float(np.nanmin(c[0])) for c in curves)
    hi = max(float(np.nanmax(c[0])) for c in curves)
    span = (hi - lo) or 1.0
    ax.set_ylim(lo - bottom * span, hi + top * span)
    _mark_start(ax, control_start_s, label=False)
    _titled(ax, title, "angle [deg]")
    ax.legend(loc="upper left", fontsize=7.5, framealpha=0.9)


def _titled(ax, title: str, ylabel: str):
    ax.set_title(title, fontsize=9.5)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3, alpha=0.5)


def plot_control_signals(axes, t_s, delta_p_bar, *, limits_bar: dict | None = None,
                         bounds_bar: dict | None = None, control_start_s: float | None = None):
    """Row 1: ΔP per joint into the axes (hip, knee).  ``limits_bar`` = y axis half-range per
    joint (default Fig. 8: ±3 hip, ±4 knee); ``bounds_bar`` = the controller bound F per joint,
    drawn dashed."""
    t = np.asarray(t_s, dtype=float)
    dp = columns(delta_p_bar, "delta_p_bar", len(t))
    lim = dict(FIG8_DELTA_P_LIMITS_BAR, **(limits_bar or {}))
    for j, (ax, name) in enumerate(zip(axes, JOINTS)):
        ax.plot(*_decimate(t, dp[:, j]), color=_C_DP, lw=0.9, label="ΔP command")
        L = lim[name]
        ax.set_ylim(-1.08 * L, 1.08 * L)
        ax.set_yticks(np.arange(-np.floor(L), np.floor(L) + 0.5, 1.0))
        if bounds_bar:
            for s in (-1, 1):
                ax.axhline(s * bounds_bar[name], color="0.5", lw=0.7, ls="--", zorder=0)
        ax.axhline(0.0, color="0.85", lw=0.6, zorder=0)
        _mark_start(ax, control_start_s, label=(j == 0))
        _titled(ax, f"{name.capitalize()}: control signal ΔP", "ΔP [bar]")


def plot_tracking(axes, t_s, q_ref_rad, q_rad, *, metric_start_s: float | None = None,
                  control_start_s: float | None = None):
    """Row 2: reference (dashed) and measured angle per joint [deg] into the axes (hip,
    knee); with ``metric_start_s`` the RMS error from then on is written in the panel."""
    t = np.asarray(t_s, dtype=float)
    ref = columns(q_ref_rad, "q_ref_rad", len(t))
    q = columns(q_rad, "q_rad", len(t))
    m = None
    if metric_start_s is not None and np.any(t >= metric_start_s):
        m = tracking_metrics(t, ref, q, t_start_s=metric_start_s)
    for j, (ax, name) in enumerate(zip(axes, JOINTS)):
        text = f"{name.capitalize()}: tracking"
        if m is not None:
            text += (f" — RMS error {m[name]['rms_error_deg']:.2f}°, max {m[name]['max_error_deg']:.2f}°"
                     f" (t ≥ {metric_start_s:g} s)")
        _angle_panel(ax, text, control_start_s, t,
                     (np.degrees(ref[:, j]), "reference", {"color": _C_REF, "lw": 1.1, "ls": "--"}),
                     (np.degrees(q[:, j]), "measured", {"color": _C_MEAS, "lw": 0.9}))


def plot_replay(t_s, q_measured_rad, q_model_rad, *, axes=None,
                labels: Sequence[str] = ("measured", "model (replayed ΔP)"),
                metric_start_s: float | None = None, control_start_s: float | None = None,
                title: str | None = None):
    """Row 3 (the paper's model check): measured angle against the model's response to the
    recorded ΔP, per joint [deg], from the times (N,) and both angles (N, 2) [rad].  Draws into
    the two ``axes`` (hip, knee), or into a figure of its own (titled ``title``) that it returns
    when ``axes`` is None.  With ``metric_start_s`` the RMS difference and phase lag (model
    behind measured) from then on are written in each panel."""
    fig = None
    if axes is None:
        fig = Figure(figsize=(11, 3.4), layout="constrained")
        axes = fig.subplots(1, len(JOINTS), sharex=True)
        if title:
            fig.suptitle(title, fontsize=11)
    t = np.asarray(t_s, dtype=float)
    qm = columns(q_measured_rad, "q_measured_rad", len(t))
    qs = columns(q_model_rad, "q_model_rad", len(t))
    cmp = None
    if metric_start_s is not None and np.any(t >= metric_start_s):
        cmp = compare_trajectories(t, qm, qs, t_start_s=metric_start_s)
    for j, (ax, name) in enumerate(zip(axes, JOINTS)):
        text = f"{name.capitalize()}: model vs measured"
        if cmp is not None:
            c = cmp[name]
            lag = c["phase_lag_s"]
            text += f" — RMS diff. {c['rms_error_deg']:.2f}°"
            if lag is not None:
                lag_ms = 0.0 if abs(lag) < 5e-5 else lag * 1e3    # no "-0.0 ms"
                text += f", model lag {lag_ms:+.1f} ms"
            text += f" (t ≥ {metric_start_s:g} s)"
        _angle_panel(ax, text, control_start_s, t,
                     (np.degrees(qm[:, j]), labels[0], {"color": _C_MEAS, "lw": 1.4}),
                     (np.degrees(qs[:, j]), labels[1], {"color": _C_MODEL, "lw": 0.9, "ls": "--"}))
        ax.set_xlabel("time [s]")
    return fig


def fig8_figure(result, replay_q_rad=None, *, metric_start_s: float | None = None) -> Figure:
    """The Fig. 8 layout for a SimulationResult: ΔP applied | tracking (reference vs
    measured) | model replay of the applied ΔP vs measured.  ``replay_q_rad`` (N, 2) is the
    model response (see :func:`exo_tools.simulate.model_replay`); None leaves row 3 out."""
    rows = 3 if replay_q_rad is not None else 2
    fig = Figure(figsize=(11, 2.9 * rows + 0.5), layout="constrained")
    axes = fig.subplots(rows, 2, sharex=True)
    cfg = result.config
    start = cfg.experiment.control_start_s
    mstart = cfg.experiment.metric_start_s if metric_start_s is None else metric_start_s
    F = {j: getattr(cfg.controller.joints, j).F_bar for j in JOINTS}
    limits = {j: max(FIG8_DELTA_P_LIMITS_BAR[j], F[j]) for j in JOINTS}
    plot_control_signals(axes[0], result.t_s, result.delta_p_applied_bar, limits_bar=limits,
                         bounds_bar=F if any(F[j] != limits[j] for j in JOINTS) else None,
                         control_start_s=start)
    plot_tracking(axes[1], result.t_s, result.q_ref_rad, result.q_meas_rad,
                  metric_start_s=mstart, control_start_s=start)
    if rows == 3:
        plot_replay(result.t_s, result.q_meas_rad, replay_q_rad, axes=axes[2],
                    metric_start_s=mstart, control_start_s=start)
    for i, ax in enumerate(np.ravel(axes)):
        ax.set_title(f"({'abcdef'[i]}) {ax.get_title()}", fontsize=9.5)
        ax.set_xlim(float(result.t_s[0]), float(result.t_s[-1] + result.step_s))
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    rig = ", simulated rig" if result.rig_active else ""
    fig.suptitle(f"Offline Fig. 8 experiment: {result.controller_type.upper()}, "
                 f"{result.reference_type} reference{rig} ({os.path.basename(cfg.source)})", fontsize=11)
    return fig


def save_figure(fig: Figure, path, dpi: int = 130) -> str:
    """Write a Figure to ``path`` (format from the suffix, e.g. .png); returns the path."""
    path = os.fspath(path)
    fig.savefig(path, dpi=dpi)
    return path
