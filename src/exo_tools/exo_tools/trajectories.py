"""Reference trajectories for the two joints (hip, knee); pure Python, no rclpy.

A trajectory gives position, velocity and acceleration (rad, rad/s, rad/s²) of both joints at
a time t (s), each position clamped to its joint limits (default ±π/2, the model's validity
range). Joint order (hip, knee), anatomical angles, flexion positive (docs/ARCHITECTURE.md).
:meth:`Trajectory.sample` is the per-tick path: plain floats, O(1) (O(log n) for CSV
playback), no numpy. The API, each type's semantics, the gait data and the CSV format:
docs/API_exo_control_tools.md, "exo_tools.trajectories".
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from exo_rig.config import Config, ReferenceConfig
from exo_rig.contract import JOINT_NAMES as JOINTS

__all__ = [
    "JOINTS", "DEFAULT_JOINT_LIMITS_RAD", "GAIT_DATA_FILE", "TrajectorySample", "Trajectory",
    "SinusoidTrajectory", "StepTrajectory", "RampTrajectory", "GaitTrajectory", "CsvTrajectory",
    "GaitData", "load_gait_data", "read_trajectory_csv", "write_trajectory_csv", "make_trajectory",
    "make_reference",
]

DEFAULT_JOINT_LIMITS_RAD = ((-math.pi / 2, math.pi / 2), (-math.pi / 2, math.pi / 2))
#: File name of the gait data inside the package folder ``exo_tools/data``.
GAIT_DATA_FILE = "schwartz2008_sagittal_hip_knee.csv"

_DEG = math.pi / 180.0
_TWO_PI = 2.0 * math.pi


class TrajectorySample(NamedTuple):
    """One sample; unpacks as ``(q, dq, ddq)``, each a (hip, knee) tuple."""

    q_rad: tuple[float, float]
    dq_rad_s: tuple[float, float]
    ddq_rad_s2: tuple[float, float]


# ---- the analytic laws: plain functions of floats, (q_h, q_k, dq_h, dq_k, ddq_h, ddq_k) at t [s]
# from a parameter tuple p.  The classes below call them; the offline loop compiles these
# same functions to sample a whole run at once (exo_tools.closed_loop).
def sinusoid_point(t, p):
    """q_j = c_j − A_j cos(w (t − start)) for t ≥ start, held at c_j − A_j before;
    p = (start [s], w [rad/s], c_hip, c_knee, A_hip, A_knee [rad])."""
    start, w, ch, ck, ah, ak = p[0], p[1], p[2], p[3], p[4], p[5]
    if t < start:
        return ch - ah, ck - ak, 0.0, 0.0, 0.0, 0.0
    ph = w * (t - start)
    c = math.cos(ph)
    s = math.sin(ph)
    w2 = w * w
    return ch - ah * c, ck - ak * c, ah * w * s, ak * w * s, ah * w2 * c, ak * w2 * c


def step_point(t, p):
    """``from`` before the step time, ``to`` from it on; p = (t_step [s], from_hip,
    from_knee, to_hip, to_knee [rad])."""
    if t >= p[0]:
        return p[3], p[4], 0.0, 0.0, 0.0, 0.0
    return p[1], p[2], 0.0, 0.0, 0.0, 0.0


def ramp_point(t, p):
    """Linear from ``from`` at start to ``to`` at end, held outside; p = (start, end [s],
    from_hip, from_knee, to_hip, to_knee [rad], v_hip, v_knee [rad/s])."""
    if t < p[0]:
        return p[2], p[3], 0.0, 0.0, 0.0, 0.0
    if t >= p[1]:
        return p[4], p[5], 0.0, 0.0, 0.0, 0.0
    s = t - p[0]
    return p[2] + p[6] * s, p[3] + p[7] * s, p[6], p[7], 0.0, 0.0


def clamp_to_limits(x, limits):
    """A sample x = (q_h, q_k, dq_h, dq_k, ddq_h, ddq_k) clamped to limits = (lo_h, hi_h,
    lo_k, hi_k) [rad]: a clamped joint rests on its limit (no velocity, no acceleration)."""
    qh, qk, dh, dk, ah, ak = x[0], x[1], x[2], x[3], x[4], x[5]
    if qh < limits[0]:
        qh, dh, ah = limits[0], 0.0, 0.0
    elif qh > limits[1]:
        qh, dh, ah = limits[1], 0.0, 0.0
    if qk < limits[2]:
        qk, dk, ak = limits[2], 0.0, 0.0
    elif qk > limits[3]:
        qk, dk, ak = limits[3], 0.0, 0.0
    return qh, qk, dh, dk, ah, ak


# ---------------------------------------------------------------------- base class
class Trajectory:
    """Base class: subclasses implement ``_eval(t) -> 6 floats``
    (q_hip, q_knee, dq_hip, dq_knee, ddq_hip, ddq_knee), unclamped, or give the analytic
    law ``_law(t, args)`` (a plain function of floats, compiled as is by the offline loop)
    with the instance's ``_law_args`` tuple.

    Args:
        joint_limits_rad: ((hip_lo, hip_hi), (knee_lo, knee_hi)) in rad; None = ±π/2.
    """

    type_name = "base"
    _law = None
    _law_args: tuple = ()

    def __init__(self, joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        (lo_h, hi_h), (lo_k, hi_k) = DEFAULT_JOINT_LIMITS_RAD if joint_limits_rad is None else joint_limits_rad
        self._limits_flat = (float(lo_h), float(hi_h), float(lo_k), float(hi_k))

    def _eval(self, t: float) -> tuple[float, float, float, float, float, float]:
        if self._law is None:
            raise NotImplementedError
        return self._law(t, self._law_args)

    def sample(self, t_s: float) -> TrajectorySample:
        """Position, velocity, acceleration of (hip, knee) at t_s (s), clamped to the joint
        limits; ValueError if t_s is not a finite number."""
        t = float(t_s)
        if not math.isfinite(t):
            raise ValueError(f"t_s must be finite (got {t_s!r})")
        qh, qk, dh, dk, ah, ak = clamp_to_limits(self._eval(t), self._limits_flat)
        return TrajectorySample((qh, qk), (dh, dk), (ah, ak))


def _pair(v: Sequence[float]) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


# ---- analytic trajectories: angles (hip, knee) in rad, times in s
class SinusoidTrajectory(Trajectory):
    """q_j = c_j − A_j cos(2π (t − start)/period) for t ≥ start; held at
    c_j − A_j with zero velocity before (MODEL.md §4); period_s > 0."""

    type_name = "sinusoid"
    _law = staticmethod(sinusoid_point)

    def __init__(self, center_rad: Sequence[float], amplitude_rad: Sequence[float],
                 period_s: float, start_time_s: float,
                 joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        super().__init__(joint_limits_rad)
        self._law_args = (float(start_time_s), _TWO_PI / period_s, *_pair(center_rad), *_pair(amplitude_rad))


class StepTrajectory(Trajectory):
    """``from_rad`` for t < step_time_s, ``to_rad`` for t ≥ step_time_s;
    velocity and acceleration 0 (no smoothing)."""

    type_name = "step"
    _law = staticmethod(step_point)

    def __init__(self, from_rad: Sequence[float], to_rad: Sequence[float], step_time_s: float,
                 joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        super().__init__(joint_limits_rad)
        self._law_args = (float(step_time_s), *_pair(from_rad), *_pair(to_rad))


class RampTrajectory(Trajectory):
    """Linear from ``from_rad`` at start_time_s to ``to_rad`` at end_time_s (> start),
    held before and after."""

    type_name = "ramp"
    _law = staticmethod(ramp_point)

    def __init__(self, from_rad: Sequence[float], to_rad: Sequence[float],
                 start_time_s: float, end_time_s: float,
                 joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        super().__init__(joint_limits_rad)
        (h0, k0), (h1, k1) = _pair(from_rad), _pair(to_rad)
        d = end_time_s - start_time_s
        self._law_args = (float(start_time_s), float(end_time_s), h0, k0, h1, k1, (h1 - h0) / d, (k1 - k0) / d)


# ---- piecewise cubic evaluation for both joints at once (per-tick, plain floats)
class _Cubic2:
    """Piecewise cubics for (hip, knee) on breakpoints x[0] < … < x[m]:
    on [x_i, x_{i+1}) y = ((c3 s + c2) s + c1) s + c0, s = x − x_i.
    Outside [x_0, x_m] the end segments are extrapolated; callers clamp."""

    __slots__ = ("_x", "_c", "_m", "_x0", "_inv_h")

    def __init__(self, x: np.ndarray, coef_h: np.ndarray, coef_k: np.ndarray,
                 uniform: bool = False) -> None:
        # coef_*: shape (4, m), rows = powers 3, 2, 1, 0 (scipy's PPoly order)
        self._x = [float(v) for v in x]
        self._m = len(self._x) - 1
        self._c = [tuple(float(v) for v in (*coef_h[:, i], *coef_k[:, i]))
                   for i in range(self._m)]
        self._x0 = self._x[0]
        self._inv_h = (self._m / (self._x[-1] - self._x0)) if uniform else 0.0

    def eval(self, x: float) -> tuple[float, float, float, float, float, float]:
        if self._inv_h:
            i = int((x - self._x0) * self._inv_h)
        else:
            i = bisect.bisect_right(self._x, x) - 1
        i = 0 if i < 0 else min(i, self._m - 1)
        s = x - self._x[i]
        a3, a2, a1, a0, b3, b2, b1, b0 = self._c[i]
        return (((a3 * s + a2) * s + a1) * s + a0,
                ((b3 * s + b2) * s + b1) * s + b0,
                (3.0 * a3 * s + 2.0 * a2) * s + a1,
                (3.0 * b3 * s + 2.0 * b2) * s + b1,
                6.0 * a3 * s + 2.0 * a2,
                6.0 * b3 * s + 2.0 * b2)


def _spline_coefs(x: np.ndarray, y: np.ndarray, kind: str) -> np.ndarray:
    """(4, m) coefficients (powers 3..0) of an interpolant of y(x)."""
    if kind == "linear":
        c = np.zeros((4, len(x) - 1))
        c[2] = np.diff(y) / np.diff(x)
        c[3] = y[:-1]
        return c
    from scipy.interpolate import CubicSpline  # construction only
    return CubicSpline(x, y, bc_type="periodic" if kind == "periodic" else "not-a-knot").c


# ---- the two CSV readers' common part
def _csv_table(text: str, name: str):
    """(header line number, header fields, rows): blank and ``#`` lines skipped, fields
    comma separated and stripped; rows yields (line number, fields), each row checked to have
    as many fields as the header."""
    lines = [(n, [f.strip() for f in raw.split(",")])
             for n, raw in enumerate(text.splitlines(), 1)
             if raw.strip() and not raw.strip().startswith("#")]
    if not lines:
        raise ValueError(f"{name}: no header line")
    (header_line, header), body = lines[0], lines[1:]

    def rows():
        for lineno, fields in body:
            if len(fields) != len(header):
                raise ValueError(f"{name}: line {lineno}: {len(fields)} fields, "
                                 f"header has {len(header)}")
            yield lineno, fields
    return header_line, header, rows()


def _parse(field: str, name: str, lineno: int, column: str) -> float:
    try:
        x = float(field)
    except ValueError:
        raise ValueError(f"{name}: line {lineno}: column '{column}': cannot "
                         f"read {field!r} as a number") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: line {lineno}: column '{column}': value "
                         f"{field!r} is not finite")
    return x


# ---------------------------------------------------------------------- gait data
class GaitData(NamedTuple):
    """Mean sagittal angles of one speed: arrays over the gait cycle."""

    cycle_percent: np.ndarray
    hip_deg: np.ndarray
    knee_deg: np.ndarray


_GAIT_COLUMNS = ("speed", "cycle_percent",
                 "hip_flexion_mean_minus_sd_deg", "hip_flexion_mean_plus_sd_deg",
                 "knee_flexion_mean_minus_sd_deg", "knee_flexion_mean_plus_sd_deg")


def load_gait_data(path: str | Path | None = None) -> dict[str, GaitData]:
    """Read the Schwartz 2008 gait file (default the package's copy); return {speed: GaitData}
    with the mean = (mean−SD + mean+SD)/2 of each joint, sorted by cycle percent.  ValueError
    for a malformed file (file, line and column named)."""
    if path is None:
        name = f"exo_tools/data/{GAIT_DATA_FILE}"
        res = resources.files(__package__ or "exo_tools").joinpath("data", GAIT_DATA_FILE)
        text = res.read_text(encoding="utf-8")
    else:
        name, text = str(path), Path(path).read_text(encoding="utf-8")
    header_line, header, rows = _csv_table(text, name)
    missing = [c for c in _GAIT_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{name}: line {header_line}: missing column(s) {', '.join(missing)}")
    idx = [header.index(c) for c in _GAIT_COLUMNS]
    by_speed: dict[str, list[tuple[float, float, float]]] = {}
    for lineno, fields in rows:
        pct, h_lo, h_hi, k_lo, k_hi = (_parse(fields[i], name, lineno, c)
                                       for i, c in zip(idx[1:], _GAIT_COLUMNS[1:]))
        by_speed.setdefault(fields[idx[0]], []).append(
            (pct, 0.5 * (h_lo + h_hi), 0.5 * (k_lo + k_hi)))
    return {speed: GaitData(*np.array(sorted(r)).T) for speed, r in by_speed.items()}


class GaitTrajectory(Trajectory):
    """Periodic normal gait (mean of Schwartz et al. 2008 at ``speed``, one of
    ``exo_rig.config.GAIT_SPEEDS``), one cycle every ``cycle_time_s`` > 0 from ``start_time_s``;
    the spline, the posture held before and the blend: docs/API_exo_control_tools.md, "Gait"."""

    type_name = "gait"

    def __init__(self, speed: str, cycle_time_s: float, start_time_s: float,
                 blend_time_s: float = 0.0,
                 initial_rad: Sequence[float] | None = None,
                 data_file: str | Path | None = None,
                 joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        super().__init__(joint_limits_rad)
        self.start_time_s = float(start_time_s)
        self.blend_time_s = float(blend_time_s)
        data = load_gait_data(data_file)
        if speed not in data:
            raise ValueError(f"gait data has no speed {speed!r}")
        d = data[speed]
        pct = d.cycle_percent
        if not (len(pct) >= 4 and pct[0] == 0.0 and pct[-1] == 100.0
                and np.allclose(np.diff(pct), pct[1] - pct[0])):
            raise ValueError("gait data must be uniformly sampled from 0 to 100 %")
        # Close the cycle: the 0 % and 100 % rows are different strides.
        h = d.hip_deg * _DEG
        k = d.knee_deg * _DEG
        for y in (h, k):
            y[0] = y[-1] = 0.5 * (y[0] + y[-1])
        self._spline = _Cubic2(pct, _spline_coefs(pct, h, "periodic"),
                               _spline_coefs(pct, k, "periodic"), uniform=True)
        self._pct_per_s = 100.0 / float(cycle_time_s)
        self.initial_rad = (self._gait(self.start_time_s)[:2] if initial_rad is None
                            else _pair(initial_rad))

    def _gait(self, t: float):
        # Cycle percent in [0, 100); velocity/acceleration scaled by d%/dt.
        p = ((t - self.start_time_s) * self._pct_per_s) % 100.0
        qh, qk, dh, dk, ah, ak = self._spline.eval(p)
        r = self._pct_per_s
        r2 = r * r
        return qh, qk, dh * r, dk * r, ah * r2, ak * r2

    def _eval(self, t):
        if t < self.start_time_s:
            q0h, q0k = self.initial_rad
            return q0h, q0k, 0.0, 0.0, 0.0, 0.0
        g = self._gait(t)
        tb = self.blend_time_s
        if tb <= 0.0 or t >= self.start_time_s + tb:
            return g
        # Quintic blend from the initial posture onto the moving gait.
        x = (t - self.start_time_s) / tb
        x2 = x * x
        s = x2 * x * (10.0 + x * (-15.0 + 6.0 * x))
        ds = 30.0 * x2 * (1.0 - x) * (1.0 - x) / tb
        dds = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (tb * tb)
        q0h, q0k = self.initial_rad
        qh, qk, dh, dk, ah, ak = g
        eh = qh - q0h
        ek = qk - q0k
        return (q0h + s * eh, q0k + s * ek,
                ds * eh + s * dh, ds * ek + s * dk,
                dds * eh + 2.0 * ds * dh + s * ah,
                dds * ek + 2.0 * ds * dk + s * ak)


# ---------------------------------------------------------------------- CSV playback
def read_trajectory_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time_s, hip_rad, knee_rad) float arrays (degrees converted) of a trajectory CSV
    (format in docs/API_exo_control_tools.md).  ValueError for a malformed file (the message
    names file, line and column), OSError if it cannot be read."""
    name = str(path)
    header_line, header, rows = _csv_table(Path(path).read_text(encoding="utf-8"), name)
    if len(set(header)) != len(header):
        dup = sorted({c for c in header if header.count(c) > 1})
        raise ValueError(f"{name}: line {header_line}: duplicate column(s) {', '.join(dup)}")
    if "time_s" not in header:
        raise ValueError(f"{name}: line {header_line}: missing column 'time_s'")
    cols = [(header.index("time_s"), 1.0)]   # (column index, factor to s or rad)
    for joint in JOINTS:
        have = [c for c in (f"{joint}_rad", f"{joint}_deg") if c in header]
        if len(have) != 1:
            what = "both" if have else "neither of"
            raise ValueError(f"{name}: line {header_line}: need exactly one of the "
                             f"columns '{joint}_rad', '{joint}_deg' ({what} given)")
        cols.append((header.index(have[0]), 1.0 if have[0].endswith("_rad") else _DEG))
    rows_out: list[tuple[float, float, float]] = []   # (time_s, hip, knee)
    for lineno, fields in rows:
        row = tuple(_parse(fields[i], name, lineno, header[i]) * scale for i, scale in cols)
        if rows_out and not row[0] > rows_out[-1][0]:
            raise ValueError(f"{name}: line {lineno}: column 'time_s': "
                             f"{fields[cols[0][0]]} is not greater than "
                             f"the previous time {rows_out[-1][0]!r} (must increase)")
        rows_out.append(row)
    if len(rows_out) < 2:
        raise ValueError(f"{name}: needs at least 2 data rows (has {len(rows_out)})")
    return tuple(np.array(rows_out).T.copy())   # each column contiguous


def write_trajectory_csv(path: str | Path, time_s: Sequence[float],
                         hip: Sequence[float], knee: Sequence[float],
                         comment: str | None = None) -> None:
    """Write a trajectory CSV readable by :func:`read_trajectory_csv`: equal-length
    ``time_s`` [s], ``hip``, ``knee`` [rad], the optional ``comment`` as leading ``#`` lines.
    Values are written with ``repr`` so that a round trip is exact."""
    t, a, b = ([float(v) for v in seq] for seq in (time_s, hip, knee))
    if not len(t) == len(a) == len(b):
        raise ValueError("time_s, hip and knee must have the same length")
    lines = [f"# {c}" for c in (comment or "").splitlines()] + ["time_s,hip_rad,knee_rad"]
    lines += [f"{ti!r},{ai!r},{bi!r}" for ti, ai, bi in zip(t, a, b)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


class CsvTrajectory(Trajectory):
    """Playback of a trajectory CSV file (format in docs/API_exo_control_tools.md) with
    "linear" or "cubic" (not-a-knot spline) interpolation; file time 0 is played at
    ``start_time_s``."""

    type_name = "csv"

    def __init__(self, path: str | Path, interpolation: str = "linear",
                 start_time_s: float = 0.0,
                 joint_limits_rad: Sequence[Sequence[float]] | None = None) -> None:
        super().__init__(joint_limits_rad)
        if interpolation not in ("linear", "cubic"):
            raise ValueError("interpolation must be 'linear' or 'cubic' "
                             f"(got {interpolation!r})")
        self.start_time_s = float(start_time_s)
        t, h, k = read_trajectory_csv(path)
        self._t_first = float(t[0])
        self._t_last = float(t[-1])
        self._first = (float(h[0]), float(k[0]))
        self._last = (float(h[-1]), float(k[-1]))
        self._pp = _Cubic2(t, _spline_coefs(t, h, interpolation),
                           _spline_coefs(t, k, interpolation))

    def _eval(self, t):
        x = t - self.start_time_s
        if x <= self._t_first:
            return self._first[0], self._first[1], 0.0, 0.0, 0.0, 0.0
        if x >= self._t_last:
            return self._last[0], self._last[1], 0.0, 0.0, 0.0, 0.0
        return self._pp.eval(x)


# ---- factory from the typed `reference` config
def _rad(block, name: str) -> tuple[float, float]:
    return (getattr(block.hip, name) * _DEG, getattr(block.knee, name) * _DEG)


#: reference.type -> the trajectory of its block ``p`` with joint limits ``lim``
_FROM_CONFIG = {
    "sinusoid": lambda p, lim: SinusoidTrajectory(
        _rad(p, "center_deg"), _rad(p, "amplitude_deg"), p.period_s, p.start_s, lim),
    "step": lambda p, lim: StepTrajectory(_rad(p, "from_deg"), _rad(p, "to_deg"), p.time_s, lim),
    "ramp": lambda p, lim: RampTrajectory(
        _rad(p, "from_deg"), _rad(p, "to_deg"), p.start_s, p.end_s, lim),
    "gait": lambda p, lim: GaitTrajectory(
        p.speed, p.cycle_time_s, p.start_s, data_file=p.data_path, joint_limits_rad=lim),
    "csv": lambda p, lim: CsvTrajectory(p.path, joint_limits_rad=lim),
}


def make_trajectory(reference: ReferenceConfig,
                    joint_limits_rad: Sequence[Sequence[float]] | None = None) -> Trajectory:
    """The trajectory of ``config.reference`` (``exo_rig.config.ReferenceConfig``, validated by
    the loader, paths absolute; ``reference.type`` selects its block), ``joint_limits_rad`` as
    for :class:`Trajectory`.  ValueError for a data file that cannot be read or parsed (named
    with the block)."""
    where = f"reference.{reference.type}"
    try:
        return _FROM_CONFIG[reference.type](reference.params, joint_limits_rad)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{where}: cannot read {exc.filename}: {exc.strerror}") from None


def make_reference(config: Config, reference: Trajectory | None = None,
                   model_config=None) -> Trajectory:
    """The reference trajectory of a run: ``reference`` if given, else the trajectory of
    ``config.reference`` clamped to the joint limits of ``model_config`` (default
    ``config.model``)."""
    if reference is not None:
        if not isinstance(reference, Trajectory):
            raise ValueError(f"reference must be None or a Trajectory, got {reference!r}")
        return reference
    jl = (model_config or config.model).joint_limits
    return make_trajectory(config.reference, ((jl.hip.lower_rad, jl.hip.upper_rad),
                                              (jl.knee.lower_rad, jl.knee.upper_rad)))
