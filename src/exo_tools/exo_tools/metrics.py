"""Tracking and comparison metrics (numpy; no rclpy), per joint over a time window
``t_start_s ≤ t < t_end_s``: :func:`tracking_metrics` (how a run tracked its reference,
e = q_ref − q) and :func:`compare_trajectories` (how two trajectories differ, e = b − a,
with :func:`phase_lag`; the keys are explained in docs/VALIDATION.md section 2).

Arrays: times (N,), signals (N,) or (N, J) with one column per joint (joint order
``("hip", "knee")`` unless ``joints`` says otherwise).  Angles in rad in, degrees out
(keys say ``_deg``); ΔP in bar; times in s.  Every function returns plain Python floats
in nested dicts, ready for JSON.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from exo_rig.contract import JOINT_NAMES as JOINTS

__all__ = ["JOINTS", "window_mask", "tracking_metrics", "result_metrics", "compare_trajectories",
           "phase_lag", "RUN_SUMMARY_KEYS"]

#: the tracking figures per joint that `exo simulate` prints and `exo sweep` tabulates
RUN_SUMMARY_KEYS = ("rms_error_deg", "max_error_deg", "max_abs_delta_p_bar", "saturated_fraction")


def columns(x, name: str, n: int) -> np.ndarray:
    """``x`` as an (n, J) float array (a 1-D series as one column); ValueError naming it."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n:
        raise ValueError(f"{name}: expected shape ({n},) or ({n}, J), got {np.shape(x)}")
    return a


def window_mask(t_s, t_start_s: float | None = None, t_end_s: float | None = None) -> np.ndarray:
    """Boolean mask of t_start ≤ t < t_end (None = open).  A tolerance of 1e-9 s absorbs
    round-off in tick times (t_k = k·Ts)."""
    t = np.asarray(t_s, dtype=float)
    mask = np.ones(t.shape, dtype=bool)
    if t_start_s is not None:
        mask &= t >= t_start_s - 1e-9
    if t_end_s is not None:
        mask &= t < t_end_s - 1e-9
    return mask


def _in_window(t_s, a, b, names, t_start_s, t_end_s, joints):
    """(t, a, b, mask) of two per-joint series over the window [t_start_s, t_end_s);
    ValueError for mismatched shapes or an empty window."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    n = t.shape[0]
    a = columns(a, names[0], n)
    b = columns(b, names[1], n)
    if a.shape != b.shape or a.shape[1] != len(joints):
        raise ValueError(f"{names[0]} {a.shape} and {names[1]} {b.shape} must have one column per "
                         f"joint {tuple(joints)}")
    mask = window_mask(t, t_start_s, t_end_s)
    if not mask.any():
        raise ValueError(f"no samples in the window [{t_start_s}, {t_end_s}) s "
                         f"(data covers {t[0] if n else 'nothing'} … {t[-1] if n else ''} s)")
    return t[mask], a[mask], b[mask], mask


def _error_stats(e_deg: np.ndarray) -> dict:
    """RMS, max |e| and signed mean of one joint's error [deg]."""
    return {"rms_error_deg": float(np.sqrt(np.mean(e_deg * e_deg))),
            "max_error_deg": float(np.max(np.abs(e_deg))),
            "mean_error_deg": float(np.mean(e_deg))}


def tracking_metrics(t_s, q_ref_rad, q_rad, delta_p_bar=None, saturated=None, *,
                     t_start_s: float | None = None, t_end_s: float | None = None,
                     joints: Sequence[str] = JOINTS) -> dict:
    """Per joint over the window: ``rms_error_deg``, ``max_error_deg`` (max |e|),
    ``mean_error_deg`` (signed), ``max_abs_delta_p_bar`` (None without ΔP),
    ``saturated_fraction`` (0…1, None without ``saturated``), ``samples``.

    e = q_ref − q.  Raises ValueError for mismatched shapes or an empty window."""
    t, ref, q, mask = _in_window(t_s, q_ref_rad, q_rad, ("q_ref_rad", "q_rad"), t_start_s, t_end_s,
                                 joints)
    n, m = mask.shape[0], t.shape[0]
    e = np.degrees(ref - q)
    dp = None if delta_p_bar is None else columns(delta_p_bar, "delta_p_bar", n)[mask]
    sat = None if saturated is None else np.asarray(saturated, dtype=bool).reshape(n, -1)[mask]
    return {name: {
        **_error_stats(e[:, j]),
        "max_abs_delta_p_bar": None if dp is None else float(np.max(np.abs(dp[:, j]))),
        "saturated_fraction": None if sat is None else float(np.mean(sat[:, j])),
        "samples": m,
    } for j, name in enumerate(joints)}


def result_metrics(result, t_start_s: float | None = None, t_end_s: float | None = None) -> dict:
    """:func:`tracking_metrics` of a SimulationResult: error of the true angle, ΔP as applied
    to the plant, the controller's saturation flags.  Window default:
    ``experiment.metric_start_s`` to the end."""
    start = result.config.experiment.metric_start_s if t_start_s is None else t_start_s
    return tracking_metrics(result.t_s, result.q_ref_rad, result.q_rad, result.delta_p_applied_bar,
                            result.saturated, t_start_s=start, t_end_s=t_end_s)


def phase_lag(t_s, a, b, max_lag_s: float | None = None) -> float:
    """Time by which ``b`` lags ``a`` [s]: b(t) ≈ g·a(t − lag) + c (negative = b leads).

    1. Whole samples: normalised cross-correlation — a fixed central window of ``a`` (the
       record less ``max_lag`` at each end) is correlated (Pearson) with the same-length
       window of ``b`` shifted by every lag within ±max_lag.  A fixed window keeps the
       estimate unbiased for a pure delay whatever the record length (a plain
       cross-correlation of a low-frequency sinusoid is biased unless the record holds
       whole periods).  A periodic signal has a peak every period: the one nearest zero
       lag among those within 0.01 of the best wins.
    2. Between samples: a least-squares fit a ≈ α·b(· + m + δ) + γ, linearised in δ with
       b's slope (Gauss–Newton, a few iterations on the linearly interpolated b).  Exact
       for identical signals (0) and for a pure delay up to the interpolation error.

    ``t_s`` must be (close to) uniformly spaced.  ``max_lag_s`` bounds the search (default
    and at most: a quarter of the record).  NaN for a constant signal or a too short record."""
    t, x, y = (np.asarray(v, dtype=float).reshape(-1) for v in (t_s, a, b))
    n = t.shape[0]
    if x.shape[0] != n or y.shape[0] != n:
        raise ValueError("phase_lag: t_s, a and b must have the same length")
    if n < 8:
        return math.nan
    dt = (t[-1] - t[0]) / (n - 1)
    if not dt > 0.0 or np.max(np.abs(np.diff(t) - dt)) > 1e-3 * dt:
        raise ValueError("phase_lag: t_s must be uniformly spaced")
    lag_n = n // 4 if max_lag_s is None else int(math.ceil(abs(max_lag_s) / dt))
    lag_n = max(1, min(lag_n, n // 4))
    xw = x[lag_n:n - lag_n]
    xw = xw - xw.mean()
    w = xw.shape[0]
    sxx = float(np.dot(xw, xw))
    if not sxx > 0.0:
        return math.nan
    size = 1 << int(math.ceil(math.log2(n + w)))
    # num[s] = Σ_j xw[j] · y[j + s],  s = lag + lag_n = 0 … 2·lag_n
    num = np.fft.irfft(np.fft.rfft(y, size) * np.conj(np.fft.rfft(xw, size)), size)[:2 * lag_n + 1]
    c1 = np.concatenate(([0.0], np.cumsum(y)))
    c2 = np.concatenate(([0.0], np.cumsum(y * y)))
    s = np.arange(2 * lag_n + 1)
    sum_y = c1[s + w] - c1[s]
    syy = (c2[s + w] - c2[s]) - sum_y * sum_y / w
    scale = max(float(np.max(c2[1:] / np.arange(1, n + 1))), 1e-300)
    with np.errstate(invalid="ignore", divide="ignore"):
        ncc = np.where(syy > 1e-24 * w * scale, num / np.sqrt(sxx * np.maximum(syy, 1e-300)), -np.inf)
    best = float(np.max(ncc))
    if not math.isfinite(best):
        return math.nan
    # local maxima within 0.01 of the best; the one nearest zero lag
    inner = (ncc[1:-1] >= ncc[:-2]) & (ncc[1:-1] >= ncc[2:])
    peaks = np.concatenate(([ncc[0] >= ncc[1]], inner, [ncc[-1] >= ncc[-2]])) & (ncc >= best - 0.01)
    cand = np.flatnonzero(peaks)
    m = int(cand[np.argmin(np.abs(cand - lag_n))]) - lag_n
    # sub-sample refinement on the fixed window: a[i] ≈ α b(i + m + δ) + γ
    idx = np.arange(lag_n, n - lag_n, dtype=float)
    grid = np.arange(n, dtype=float)
    dy = np.gradient(y)
    xa = x[lag_n:n - lag_n]
    delta = 0.0
    for _ in range(4):
        pos = np.clip(idx + m + delta, 0.0, n - 1.0)
        yb = np.interp(pos, grid, y)
        db = np.interp(pos, grid, dy)
        design = np.column_stack((yb, db, np.ones_like(yb)))
        (alpha, beta, _), *_ = np.linalg.lstsq(design, xa, rcond=None)
        if not alpha or not math.isfinite(alpha):
            break
        step = beta / alpha
        if not math.isfinite(step) or abs(step) > 1.0:
            break
        delta += step
        if abs(step) < 1e-9:
            break
    return float((m + delta) * dt)


def compare_trajectories(t_s, a_rad, b_rad, *, t_start_s: float | None = None,
                         t_end_s: float | None = None, joints: Sequence[str] = JOINTS,
                         max_lag_s: float | None = 1.0) -> dict:
    """How b differs from a (e.g. a = measured, b = model replay), per joint over the window:
    the keys of docs/VALIDATION.md section 2 with e = b − a; ``phase_lag_s`` > 0: b behind a
    (:func:`phase_lag` within ±max_lag_s, on a uniform resampling if the times have gaps; the
    other keys use the samples as they are).  Undefined values (a constant signal) are None,
    so the dict is JSON-safe."""
    tw, aw, bw, _ = _in_window(t_s, a_rad, b_rad, ("a_rad", "b_rad"), t_start_s, t_end_s, joints)
    m = tw.shape[0]
    # the lag on a uniform grid: times with gaps resampled at the median spacing (linearly)
    d = np.diff(tw)
    dt = float(np.median(d)) if d.size else 0.0
    tu, au, bu = tw, aw, bw
    if d.size and np.max(np.abs(d - dt)) > 1e-3 * dt:
        tu = tw[0] + np.arange(int(math.floor((tw[-1] - tw[0]) / dt)) + 1) * dt
        au, bu = (np.column_stack([np.interp(tu, tw, c[:, j]) for j in range(c.shape[1])])
                  for c in (aw, bw))
    out = {}
    for j, name in enumerate(joints):
        x, y = aw[:, j], bw[:, j]
        sx, sy = float(np.std(x)), float(np.std(y))
        corr = (float(np.mean((x - x.mean()) * (y - y.mean())) / (sx * sy))
                if sx > 0.0 and sy > 0.0 else None)
        try:
            lag = phase_lag(tu, au[:, j], bu[:, j], max_lag_s)   # NaN for a short record
        except ValueError:
            lag = math.nan
        out[name] = {
            **_error_stats(np.degrees(y - x)),
            "correlation": corr,
            "amplitude_ratio": sy / sx if sx > 0.0 else None,
            "phase_lag_s": None if math.isnan(lag) else float(lag),
            "samples": m,
        }
    return out
