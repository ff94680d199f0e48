"""Shared pieces of the joint controllers (pure Python, no rclpy): what lets the controller
node and the offline loop swap the PSMC and the PID without knowing which one they drive.

Units and signs (every controller of this package; the public API is
docs/API_exo_control_tools.md): angles rad, time s, the output ΔP bar; the error is
``e = q_ref − q_meas`` (rad); a positive ΔP inflates the flexor (muscle a) and deflates the
extensor (b), a flexing torque, so a positive error gives a positive output. The gains
(:class:`Gains`, docs/MODEL.md §1.7) are the config's ``controller.joints.<joint>`` keys of
:data:`exo_control.factory.GAIN_KEYS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from numbers import Real
from operator import attrgetter
from typing import NamedTuple


class Fault(str, Enum):
    """Why the last :meth:`update` did (not) produce a control output (a ``str`` enum: it
    compares equal to, and copies into a message as, its value)."""

    OK = "ok"
    #: q_meas was NaN, ±inf or not a number; the output was 0.0 bar.
    BAD_MEASUREMENT = "bad_measurement"
    #: q_ref was NaN, ±inf or not a number; the output was 0.0 bar.
    BAD_REFERENCE = "bad_reference"


#: Output when an input is bad: ΔP = 0 leaves both muscles at P0 (MODEL.md §1.2), passive.
SAFE_OUTPUT_BAR = 0.0


class Gains(NamedTuple):
    """Controller gains in the units of the module docstring."""

    K: float  # bar/rad
    B: float  # bar·s/rad
    L: float  # bar/(rad·s)
    H: float  # s
    F: float  # bar


@dataclass(frozen=True)
class ControllerState:
    """Snapshot of a controller after its last :meth:`update`: its properties of the same
    names, ``fault`` as its string value."""

    output_bar: float
    error_rad: float
    proxy_position_rad: float
    sliding_variable_rad: float
    saturated: bool
    fault: str
    integral_rad_s: float


# Rules shared by the laws of psmc and pid: plain functions of floats that the controller
# node runs as Python and the offline loop compiles (exo_sim.jit.compile_plain).

def saturate(u: float, F: float) -> tuple:
    """The output clip of every controller: (F·sat(u/F) [bar], saturated when |u| ≥ F)."""
    if u >= F:
        return F, True
    if u <= -F:
        return -F, True
    return u, False


def integral_for_output(u0: float, L: float) -> float:
    """The integral state [rad·s] whose term L·I delivers ``u0`` bar (bumpless start); 0 if
    L = 0."""
    return u0 / L if L > 0.0 else 0.0


def _number(name: str, value: object) -> float:
    """Return ``value`` as a finite float or raise ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a real number (got {value!r})")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite (got {x!r})")
    return x


_GAIN_NAMES = ("K (bar/rad)", "B (bar*s/rad)", "L (bar/(rad*s))", "H (s)", "F (bar)")


def validate_gains(K: object, B: object, L: object, H: object, F: object) -> Gains:
    """The gain set as floats, or ValueError naming the offending gain and the reason. Rules:
    all finite; K, B, L ≥ 0; H, F > 0; K, B, L not all zero (B + K·T + L·T² divides in the
    PSMC closed form)."""
    g = Gains(*(_number(name, v) for name, v in zip(_GAIN_NAMES, (K, B, L, H, F))))
    for name, v in zip(_GAIN_NAMES[:3], g[:3]):   # K, B, L
        if v < 0.0:
            raise ValueError(f"{name} must be >= 0 (got {v!r})")
    for name, v in zip(_GAIN_NAMES[3:], g[3:]):   # H, F
        if v <= 0.0:
            raise ValueError(f"{name} must be > 0 (got {v!r})")
    if g.K == 0.0 and g.B == 0.0 and g.L == 0.0:
        raise ValueError("K, B and L must not all be zero")
    return g


def is_finite_number(x: object) -> bool:
    """True for a finite real number; False for NaN, ±inf and non-numbers (the per-tick
    check: bad inputs must not raise there)."""
    try:
        return math.isfinite(x)  # type: ignore[arg-type]
    except TypeError:
        return False


class ControllerBase:
    """State, read-out, reset and update shared by the PSMC and the PID; gains K [bar/rad], B
    [bar·s/rad], L [bar/(rad·s)] ≥ 0, H [s] > 0, F [bar] > 0, sample time T [s] > 0.

    A subclass names its law: ``_law_update(c, q, qr, mem, gap)`` -> (output, saturated,
    error, σ, proxy, mem) and ``_law_reset(c, q, qr, u0)`` -> (mem, L·integral), plain
    functions of floats over the coefficients ``c = _coefficients(gains, T)`` and the memory
    tuple ``mem``, and where in ``mem`` its integral (``_integral_index``) and proxy offset
    (``_offset_index``, None for none) are.
    """

    __slots__ = (
        "_T", "_gains", "_coef", "_mem", "_initialised", "_missed",
        # outputs of the last update
        "_out", "_err", "_sigma", "_proxy", "_sat", "_fault",
    )

    def __init__(self, K: float, B: float, L: float, H: float, F: float, T: float) -> None:
        self._T = _number("T (s)", T)
        if self._T <= 0.0:
            raise ValueError(f"T (s) must be > 0 (got {self._T!r})")
        self._initialised = False
        self._missed = 0
        self._mem = (0.0, 0.0, 0.0, 0.0)
        self._out = self._err = self._sigma = self._proxy = 0.0
        self._sat = False
        self._fault = Fault.OK
        self._gains = validate_gains(K, B, L, H, F)
        self._coef = self._coefficients(self._gains, self._T)

    @property
    def integral_rad_s(self) -> float:
        """The integral state (rad·s): PSMC a = ∫(proxy − object) dt, PID I = Σ T e; L times
        it is the integral term."""
        return self._mem[self._integral_index]

    @property
    def proxy_offset_rad(self) -> float:
        """∇a = proxy − object (rad); 0.0 for a law without a proxy (the PID)."""
        return 0.0 if self._offset_index is None else self._mem[self._offset_index]

    # ------------------------------------------------------------------ reset
    def reset(self, q_meas_rad: float, q_ref_rad: float | None = None,
              output_bar: float = 0.0) -> float:
        """Restart at the measured ``q_meas_rad`` and the reference ``q_ref_rad`` [rad] (default
        q_meas) from ``output_bar`` [bar] clipped to ±F, without a derivative kick (the rules:
        docs/API_exo_control_tools.md, "Reset and start"); clears the fault. Returns the
        integral part of the output [bar]; ValueError for a non-finite argument."""
        q = _number("q_meas_rad", q_meas_rad)
        qr = q if q_ref_rad is None else _number("q_ref_rad", q_ref_rad)
        u0, _ = saturate(_number("output_bar", output_bar), self._gains.F)
        self._mem, integral_part = self._law_reset(self._coef, q, qr, u0)
        self._initialised = True
        self._missed = 0
        self._err = self._sigma = qr - q
        self._proxy = q
        self._out = integral_part
        self._sat = False
        self._fault = Fault.OK
        return self._out

    # ----------------------------------------------------------------- update
    def update(self, q_ref_rad: float, q_meas_rad: float) -> float:
        """One control sample at the reference ``q_ref_rad`` and the measured angle
        ``q_meas_rad`` [rad]: ΔP in [−F, F] bar to hold for the next T; 0.0 if an input is bad
        (see :attr:`fault`)."""
        if not is_finite_number(q_meas_rad):
            return self._reject(Fault.BAD_MEASUREMENT)
        if not is_finite_number(q_ref_rad):
            return self._reject(Fault.BAD_REFERENCE)
        q = float(q_meas_rad)
        qr = float(q_ref_rad)
        if not self._initialised:
            self.reset(q, qr, 0.0)
        # the differences span the samples rejected since the last valid one (no kick)
        self._out, self._sat, self._err, self._sigma, self._proxy, self._mem = self._law_update(
            self._coef, q, qr, self._mem, self._missed + 1)
        self._missed = 0
        self._fault = Fault.OK
        return self._out

    # ------------------------------------------------------------------ gains
    def set_gains(self, K: float | None = None, B: float | None = None,
                  L: float | None = None, H: float | None = None,
                  F: float | None = None, *, bumpless: bool = True) -> None:
        """Change gains at run time (``None`` keeps one; ValueError: none changes). With
        ``bumpless`` the integral state is rescaled so that L times it, the part of the output
        that holds the load, is unchanged by a change of L (dropped if the new L is 0)."""
        old = self._gains
        new = validate_gains(*(o if v is None else v for o, v in zip(old, (K, B, L, H, F))))
        if bumpless and new.L != old.L:
            mem = list(self._mem)
            mem[self._integral_index] *= old.L / new.L if new.L > 0.0 else 0.0
            self._mem = tuple(mem)
        self._gains = new
        self._coef = self._coefficients(new, self._T)

    def _reject(self, why: Fault) -> float:
        # The state (integral, previous samples) is deliberately left untouched;
        # the next valid sample takes its differences across the gap.
        self._fault = why
        self._missed += 1
        self._out = SAFE_OUTPUT_BAR
        self._sat = False
        return SAFE_OUTPUT_BAR

    # ------------------------------------------------------------ read state
    output_bar = property(attrgetter("_out"), doc="Last commanded ΔP (bar); 0.0 after a rejected update.")
    error_rad = property(attrgetter("_err"), doc="Last valid error q_ref − q_meas (rad).")
    proxy_position_rad = property(attrgetter("_proxy"),
                                  doc="Proxy position after the last valid update (rad); q_meas for the PID.")
    sliding_variable_rad = property(attrgetter("_sigma"), doc="σ(k) = e + H·∇e of the last valid update (rad).")
    saturated = property(attrgetter("_sat"),
                         doc="True if the output reached the bound (|τ*| ≥ F) in the last update.")
    fault = property(attrgetter("_fault"), doc="Fault of the last update (Fault.OK if it was valid).")
    gains = property(attrgetter("_gains"), doc="Current gains (K, B, L, H, F).")
    sample_time_s = property(attrgetter("_T"), doc="Sample time T (s).")
    coefficients = property(attrgetter("_coef"),
                            doc="The law's coefficient tuple for the current gains (what its update function takes).")

    def state(self) -> ControllerState:
        """All readable state of the last update as one snapshot."""
        return ControllerState(self._out, self._err, self._proxy, self._sigma, self._sat,
                               self._fault.value, self.integral_rad_s)
