"""Per-tick plant: the model of :mod:`exo_sim.model` integrated with a fixed step.

Speed matters here (a 2 kHz ROS node steps it every tick), so the integrator step is
*generated* once per configuration as straight-line Python: the configuration's options
(moment arm, convention, damping, clip, ...) are resolved at generation time, derived
constants are precomputed, the four RK4 stages are inlined, and the hot path does plain
float arithmetic on local variables (no numpy, no attribute lookups, no per-stage calls).
The same generator also emits a numpy version whose constants may be arrays over a batch
of parameter sets (used by :func:`exo_sim.replay.batch_replay`); tests check both against
the readable reference in :mod:`exo_sim.model`.

Joint coordinates and signs as in :mod:`exo_sim.model`: q = (θ_hip, θ_knee) [rad],
ΔP [bar] positive inflates the flexor (muscle a).  The input is held (ZOH) over each step.
"""

import linecache
import math
import random
from typing import NamedTuple

from exo_rig.config import Config, ModelConfig, effective_model
from exo_rig.contract import JOINT_NAMES

from .model import Model

__all__ = ["Plant", "PlantDiverged", "model_constants", "build_step_function", "inline_step_source",
           "step_constants", "step_constant_names", "InlinePlant", "STEP_ERRORS", "diverged_error"]


class PlantDiverged(ArithmeticError):
    """The state became non-finite (e.g. the ill-posed paper_literal model, MODEL.md I-5)."""


#: What a step may raise on a diverging state (math domain, 1/0); reported as PlantDiverged.
STEP_ERRORS = (ValueError, OverflowError, ZeroDivisionError)


def diverged_error(t_s: float, state: tuple, why) -> PlantDiverged:
    """The PlantDiverged of the step from ``t_s`` [s] at ``state`` (q, dq) for reason ``why``."""
    return PlantDiverged(f"plant state diverged in the step from t = {t_s:.4f} s (q, dq = {state}): {why}")


_HALF_PI = 0.5 * math.pi


def model_constants(m: ModelConfig) -> dict:
    """Derived constants used by the generated step (plain floats; names are code names)."""
    p, lk, jl = m.pma, m.links, m.joint_limits
    m2a1l2 = lk.m2_kg * lk.a1_m * lk.l2_m
    k1 = lk.m2_kg * lk.l2_m ** 2 + lk.I2_kg_m2
    s = -1.0 if m.convention == "anatomical" else 1.0
    clip = m.pressure_clip_bar or (0.0, 0.0)
    return {
        "R": p.pulley_radius_m,
        "F0": p.f0_n, "F1": p.f1_n_per_bar, "K0": p.k0_n_per_m, "K1": p.k1_n_per_m_bar,
        "BI0": p.b0_inflation_n_s_per_m, "BI1": p.b1_inflation_n_s_per_m_bar,
        "BD0": p.b0_deflation_n_s_per_m, "BD1": p.b1_deflation_n_s_per_m_bar,
        "P0AH": m.nominal_pressure_bar.hip.a, "P0BH": m.nominal_pressure_bar.hip.b,
        "P0AK": m.nominal_pressure_bar.knee.a, "P0BK": m.nominal_pressure_bar.knee.b,
        "CLO": clip[0], "CHI": clip[1],
        "ALPHA0": m.alpha.alpha0, "ALPHA1": m.alpha.alpha1,
        # M11 = M11C + M11V cos ψ2, M12 = M22 + HC cos ψ2, M22 = k1 (MODEL.md 1.6, I-1)
        "M11C": k1 + lk.m2_kg * lk.a1_m ** 2 + lk.m1_kg * lk.l1_m ** 2 + lk.I1_kg_m2,
        "M11V": (2.0 if m.mass_matrix == "lagrangian" else 1.0) * m2a1l2,
        "M22": k1, "HC": m2a1l2,
        # h = m2a1l2 sin ψ2 = s·HC·sin θ2
        "HS": s * m2a1l2,
        "G1C": m.gravity_m_per_s2 * (lk.m2_kg * lk.a1_m + lk.m1_kg * lk.l1_m),
        "G2C": m.gravity_m_per_s2 * lk.m2_kg * lk.l2_m,
        "KS": jl.stop_stiffness_n_m_per_rad, "DS": jl.stop_damping_n_m_s_per_rad,
        "LO1": jl.hip.lower_rad, "UP1": jl.hip.upper_rad,
        "LO2": jl.knee.lower_rad, "UP2": jl.knee.upper_rad,
    }


# ---------------------------------------------------------------------------------------
# code generation
# ---------------------------------------------------------------------------------------

class _Emitter:
    """Builds the step function's source; ``vector`` emits numpy (batch) code."""

    def __init__(self, m: ModelConfig, vector: bool, base: int = 0):
        self.m = m
        self.vector = vector
        self.base = base  # indent of the block the lines go into (0 = top level)
        self.lines = []
        self.anat = m.convention == "anatomical"
        self.sin = "_np.sin" if vector else "_sin"
        self.cos = "_np.cos" if vector else "_cos"
        self.abs = "_np.abs" if vector else "_abs"

    def emit(self, line: str, indent: int = 0):
        """Append ``line``, ``indent`` levels below the block's base indent."""
        self.lines.append("    " * (self.base + indent) + line)

    def clamp_nonneg(self, x: str):
        if self.vector:
            self.emit(f"{x} = _np.maximum({x}, 0.0)")
        else:
            self.emit(f"if {x} < 0.0: {x} = 0.0")

    def clip(self, x: str):
        if self.vector:
            self.emit(f"{x} = _np.minimum(_np.maximum({x}, CLO), CHI)")
        else:
            self.emit(f"{x} = CLO if {x} < CLO else (CHI if {x} > CHI else {x})")

    def muscle_coefficients(self, j: str, n: str):
        """f(P), k(P), b(P) of joint j's muscles at pressure set n (eq. 2)."""
        m = self.m
        pa, pb = f"pa{j}{n}", f"pb{j}{n}"
        p0b = "P0BH" if j == "h" else "P0BK"
        # printed τ1 (I-3) = muscle b's damping evaluated at P0b + ΔP = 2 P0b − Pb
        pbd = f"(2.0*{p0b} - {pb})" if m.tau1_sign == "paper" else pb
        self.emit(f"fa{j}{n} = F0 + F1*{pa}; ka{j}{n} = K0 + K1*{pa}")
        self.emit(f"fb{j}{n} = F0 + F1*{pb}; kb{j}{n} = K0 + K1*{pb}")
        if m.damping == "fixed":
            self.emit(f"ba{j}{n} = BI0 + BI1*{pa}; bb{j}{n} = BD0 + BD1*{pbd}")
        else:  # switch: rising ΔP inflates a and deflates b
            self.emit(f"ba{j}{n} = (BI0 + BI1*{pa}) if rise{j} else (BD0 + BD1*{pa})")
            self.emit(f"bb{j}{n} = (BD0 + BD1*{pbd}) if rise{j} else (BI0 + BI1*{pbd})")
        if not m.tension_only:
            # With both forces signed, the pair torque is linear in (θ, θ̇) over the step:
            # (Fa − Fb)·r = c0 − cq·θ − cw·θ̇ (eq. 5 expanded), three products a stage
            # instead of nine. Same value, another rounding (the lockstep graph and the
            # offline loop share this step, so they stay equal bit for bit).
            self.emit(f"c0{j}{n} = R*(fa{j}{n} - fb{j}{n} - (R*{_HALF_PI!r})*(ka{j}{n} - kb{j}{n})); "
                      f"cq{j}{n} = (R*R)*(ka{j}{n} + kb{j}{n}); cw{j}{n} = (R*R)*(ba{j}{n} + bb{j}{n})")

    def stop(self, t: str, q: str, w: str, lo: str, up: str):
        if self.vector:  # skip the wheres while no member touches a stop
            self.emit(f"if ({q} > {up}).any() or ({q} < {lo}).any():")
            self.emit(f"{t} = _np.where({q} > {up}, _np.minimum(KS*({up} - {q}) - DS*{w}, 0.0), "
                      f"_np.where({q} < {lo}, _np.maximum(KS*({lo} - {q}) - DS*{w}, 0.0), 0.0))", 1)
            self.emit("else:")
            self.emit(f"{t} = 0.0", 1)
        else:
            self.emit(f"if {q} > {up}:")
            self.emit(f"{t} = KS*({up} - {q}) - DS*{w}", 1)
            self.emit(f"if {t} > 0.0: {t} = 0.0", 1)
            self.emit(f"elif {q} < {lo}:")
            self.emit(f"{t} = KS*({lo} - {q}) - DS*{w}", 1)
            self.emit(f"if {t} < 0.0: {t} = 0.0", 1)
            self.emit("else:")
            self.emit(f"{t} = 0.0", 1)

    def stage(self, q1: str, q2: str, w1: str, w2: str, n: str, out: str):
        """Accelerations (dw1_out, dw2_out) at state (q1, q2, w1, w2), pressure set n."""
        m, sin, cos, ab = self.m, self.sin, self.cos, self.abs
        # four trig calls per stage; the gravity angle sum comes from the addition theorem
        self.emit(f"s1 = {sin}({q1}); c1 = {cos}({q1}); s2 = {sin}({q2}); c2 = {cos}({q2})")
        arm = {"abs_sin": ("R*{a}(s1)", "R*{a}(s2)"), "abs_cos": ("R*{a}(c1)", "R*{a}(c2)"),
               "const": ("R", "R")}[m.moment_arm]
        # the arm without its factor r (in c0, cq, cw already): |sin θ|, |cos θ| or 1
        shape = {"abs_sin": ("*{a}(s1)", "*{a}(s2)"), "abs_cos": ("*{a}(c1)", "*{a}(c2)"),
                 "const": ("", "")}[m.moment_arm]
        for j, q, w, a, sh in (("h", q1, w1, arm[0], shape[0]), ("k", q2, w2, arm[1], shape[1])):
            if not m.tension_only:
                self.emit(f"t{j} = (c0{j}{n} - cq{j}{n}*{q} - cw{j}{n}*{w}){sh.format(a=ab)}")
                continue
            # eq. 3-6 with xa = r(π/2 + θ), xb = r(π/2 − θ), ẋa = rθ̇ = −ẋb
            self.emit(f"v = R*{w}")
            self.emit(f"fa = fa{j}{n} - ka{j}{n}*(R*({_HALF_PI!r} + {q})) - ba{j}{n}*v")
            self.emit(f"fb = fb{j}{n} - kb{j}{n}*(R*({_HALF_PI!r} - {q})) + bb{j}{n}*v")
            if m.tension_only:
                self.clamp_nonneg("fa")
                self.clamp_nonneg("fb")
            self.emit(f"t{j} = (fa - fb)*({a.format(a=ab)})")
        alpha = {"cos_hip": "ALPHA0 + ALPHA1*c1", "cos_knee": "ALPHA0 + ALPHA1*c2",
                 "const": "ALPHA0"}[m.alpha.mode]
        self.stop("ts1", q1, w1, "LO1", "UP1")
        self.stop("ts2", q2, w2, "LO2", "UP2")
        # eq. 13 in ψ with cos ψ2 = cos θ2, h = m2a1l2 sin ψ2 = HS sin θ2, ψ̇1 = w1, ψ̇2 = s·w2.
        # anatomical (s = −1): cos ψ1 = sin θ1, cos(ψ1 + ψ2) = sin(θ1 − θ2),
        #   Δ1 = −h ψ̇2² − 2h ψ̇1ψ̇2 + ... = h w2 (2 w1 − w2) + ...
        # paper (s = +1): cos θ1, cos(θ1 + θ2), Δ1 = −h w2 (2 w1 + w2) + ...
        if self.anat:
            self.emit("g12 = G2C*(s1*c2 - c1*s2)")
            self.emit(f"h = HS*s2; hw2 = h*{w2}*(2.0*{w1} - {w2})")
            gc1, s = "s1", "-"
        else:
            self.emit("g12 = G2C*(c1*c2 - s1*s2)")
            self.emit(f"h = HS*s2; hw2 = -h*{w2}*(2.0*{w1} + {w2})")
            gc1, s = "c1", ""
        self.emit("m11 = M11C + M11V*c2; m12 = M22 + HC*c2")
        self.emit(f"r1 = th + ts1 - (hw2 + G1C*{gc1} + g12)")
        self.emit(f"r2 = {s}(({alpha})*tk + ts2) - (h*{w1}*{w1} + g12)")
        self.emit("idet = 1.0/(m11*M22 - m12*m12)")
        self.emit(f"{out}1 = (M22*r1 - m12*r2)*idet")
        self.emit(f"{out}2 = {s}(m11*r2 - m12*r1)*idet")


def _step_inputs(m: ModelConfig, method: str, lag: bool) -> list:
    """Names of the step's inputs after the state (q1, q2, w1, w2)."""
    sets = ("0", "1", "2") if (lag and method == "rk4") else ("0",)
    args = [f"p{x}{j}{n}" for n in sets for j in "hk" for x in "ab"] if lag else ["dph", "dpk"]
    if m.damping == "switch":
        args += ["riseh", "risek"]
    return args


def _step_body(e: _Emitter, method: str, lag: bool) -> tuple[str, str, str, str]:
    """Emit one step from the state (q1, q2, w1, w2) and the inputs of :func:`_step_inputs`;
    return the expressions of the new (q1, q2, w1, w2)."""
    m = e.m
    sets = ("0", "1", "2") if (lag and method == "rk4") else ("0",)
    if not lag:  # eq. 1, held over the step
        e.emit("pah0 = P0AH + dph; pbh0 = P0BH - dph; pak0 = P0AK + dpk; pbk0 = P0BK - dpk")
        if m.pressure_clip_bar is not None:
            for x in ("pah0", "pbh0", "pak0", "pbk0"):
                e.clip(x)
    for n in sets:
        for j in "hk":
            e.muscle_coefficients(j, n)
    if method == "rk4":  # classical RK4; pressure sets at the start, middle and end of the step
        mid, end = (sets[1], sets[2]) if len(sets) > 1 else ("0", "0")
        e.stage("q1", "q2", "w1", "w2", "0", "da")
        e.emit("q1b = q1 + H2*w1; q2b = q2 + H2*w2; w1b = w1 + H2*da1; w2b = w2 + H2*da2")
        e.stage("q1b", "q2b", "w1b", "w2b", mid, "db")
        e.emit("q1c = q1 + H2*w1b; q2c = q2 + H2*w2b; w1c = w1 + H2*db1; w2c = w2 + H2*db2")
        e.stage("q1c", "q2c", "w1c", "w2c", mid, "dc")
        e.emit("q1d = q1 + H*w1c; q2d = q2 + H*w2c; w1d = w1 + H*dc1; w2d = w2 + H*dc2")
        e.stage("q1d", "q2d", "w1d", "w2d", end, "dd")
        return ("q1 + H6*(w1 + 2.0*(w1b + w1c) + w1d)", "q2 + H6*(w2 + 2.0*(w2b + w2c) + w2d)",
                "w1 + H6*(da1 + 2.0*(db1 + dc1) + dd1)", "w2 + H6*(da2 + 2.0*(db2 + dc2) + dd2)")
    # semi-implicit (symplectic) Euler: velocity first, then position with the new velocity
    e.stage("q1", "q2", "w1", "w2", "0", "da")
    e.emit("w1n = w1 + H*da1; w2n = w2 + H*da2")
    return ("q1 + H*w1n", "q2 + H*w2n", "w1n", "w2n")


def _source(m: ModelConfig, method: str, lag: bool, vector: bool) -> tuple[str, list]:
    """Source of ``_make(constants...) -> step`` and the constant names ``_make`` takes."""
    e = _Emitter(m, vector)
    consts = step_constant_names(m)
    args = ["q1", "q2", "w1", "w2"] + _step_inputs(m, method, lag)
    # math functions as parameters of _make: closure lookups are cheaper than globals
    e.emit(f"def _make({', '.join(consts)}, _sin, _cos, _abs, _np):")
    e.emit(f"def step({', '.join(args)}):", 1)
    e.base = 2
    new = _step_body(e, method, lag)
    e.emit(f"return ({new[0]}, {new[1]},")
    e.emit(f"        {new[2]}, {new[3]})")
    e.base = 0
    e.emit("return step", 1)
    return "\n".join(e.lines) + "\n", consts


def step_constant_names(m: ModelConfig) -> list:
    """Names of the constants the step source reads: :func:`model_constants` + H, H2, H6."""
    return list(model_constants(m)) + ["H", "H2", "H6"]


def step_constants(m: ModelConfig, step_s: float) -> dict:
    """Values of :func:`step_constant_names` for model ``m`` and step ``step_s`` [s]."""
    c = model_constants(m)
    c.update(H=step_s, H2=0.5 * step_s, H6=step_s / 6.0)
    return c


def inline_step_source(m: ModelConfig, method: str, lag: bool, base: int) -> tuple[list, tuple]:
    """The scalar step as lines to paste into other generated code (the fused closed loop of
    :mod:`exo_tools.simulate`), indented by ``base`` levels: the same lines as the generated
    :attr:`Plant.step` uses, so the same float operations.

    Reads the state ``q1, q2, w1, w2``, the inputs of :func:`_step_inputs` (``dph, dpk``, or
    the valve pressures ``pah0 ...`` with ``lag``, plus ``riseh, risek`` with switch damping),
    the constants of :func:`step_constant_names` and ``_sin, _cos, _abs``.  Returns (lines,
    the four expressions of the new state); the lines use scratch names (``s1, fa, h, r1,
    da1, q1b, ...``) that the caller must not use for anything else."""
    e = _Emitter(m, vector=False, base=base)
    new = _step_body(e, method, lag)
    return e.lines, new


_GEN_COUNT = [0]


def build_step_function(m: ModelConfig, step_s: float, method: str = "rk4", lag: bool = False,
                        vector: bool = False, constants: dict | None = None):
    """Compile the step function for model ``m``.

    Scalar (``vector=False``): ``step(q1, q2, w1, w2, dph, dpk[, riseh, risek])`` with the
    pressures of eq. 1 held over the step, or with ``lag=True`` the muscle pressures
    (pa/pb per joint) at the start, middle and end of the step (12 values, start/mid/end;
    SIE: only the start set) -> new ``(q1, q2, w1, w2)``.  ``rise*`` (``damping: switch``)
    tell whether ΔP of that joint last rose.

    ``vector=True`` gives the same arithmetic on numpy arrays; ``constants`` may then hold
    arrays over a batch (see :func:`model_constants` for the names).  Returns (step, source).
    """
    src, names = _source(m, method, lag, vector)
    c = dict(model_constants(m) if constants is None else constants)
    c.update(H=step_s, H2=0.5 * step_s, H6=step_s / 6.0)
    _GEN_COUNT[0] += 1
    fname = f"<exo_sim.plant generated {method}{' lag' if lag else ''}{' vector' if vector else ''} #{_GEN_COUNT[0]}>"
    linecache.cache[fname] = (len(src), None, src.splitlines(True), fname)  # readable tracebacks
    glb = {}
    exec(compile(src, fname, "exec"), glb)
    np_mod = None
    if vector:
        import numpy as np_mod
    fn = glb["_make"](**{k: c[k] for k in names}, _sin=math.sin, _cos=math.cos, _abs=abs, _np=np_mod)
    return fn, src


# ---------------------------------------------------------------------------------------
# Plant
# ---------------------------------------------------------------------------------------

class InlinePlant(NamedTuple):
    """Parts of :meth:`Plant.inline_source` (lines at relative indent 0)."""

    constants: dict      # name -> value the lines read (floats, ints, the delay list, functions)
    init: list           # lines once before the loop: the plant's state into local names
    measure: list        # lines per tick: the encoder view (empty: it is the true angle)
    measured: tuple      # names of the measured (hip, knee) angles after ``measure``
    step: list           # lines per tick: one step with the command dph, dpk held
    on_error: str        # line for ``except STEP_ERRORS as exc:`` around the loop


class Plant:
    """The exoskeleton leg stepped at a fixed step with the ΔP input held (ZOH).

    ``Plant(config, rig=None)``: ``rig`` None follows ``config.rig.enabled``; True/False
    forces the rig extensions (MODEL.md section 6: valve lag + transport delay + supply clip
    per muscle, encoder quantisation/noise, ``rig.model_overrides`` parameter mismatch) on or
    off.  Off, the plant is the nominal ideal model of ``config.model``.

    ``step_s`` / ``method`` override ``config.integrator`` (e.g. for replay at another step).
    State: ``t_s`` [s], ``q`` (θ_hip, θ_knee) [rad], ``dq`` [rad/s], plain floats.
    """

    joint_names = JOINT_NAMES

    def __init__(self, config: Config, rig: bool | None = None, *,
                 step_s: float | None = None, method: str | None = None):
        self.config = config
        self.rig_active = config.rig.enabled if rig is None else bool(rig)
        self.model_config = effective_model(config, self.rig_active)
        self.model = Model(self.model_config)
        self.step_s = float(config.integrator.step_s if step_s is None else step_s)
        self.method = config.integrator.method if method is None else method
        if not self.step_s > 0.0 or self.method not in ("rk4", "sie"):
            raise ValueError(f"Plant: bad step_s {self.step_s} or method {self.method!r}")
        mc = self.model_config
        self._switch = mc.damping == "switch"
        self._p0 = (mc.nominal_pressure_bar.hip.a, mc.nominal_pressure_bar.hip.b,
                    mc.nominal_pressure_bar.knee.a, mc.nominal_pressure_bar.knee.b)
        v, enc = config.rig.valve, config.rig.encoder
        self._valve = self.rig_active
        self._enc_res = enc.resolution_rad if self.rig_active else 0.0
        self._enc_noise = enc.noise_std_rad if self.rig_active else 0.0
        self._enc_seed = enc.seed
        if self._valve:
            lo, hi = v.supply_min_bar, v.supply_max_bar
            if mc.pressure_clip_bar is not None:
                lo, hi = max(lo, mc.pressure_clip_bar[0]), min(hi, mc.pressure_clip_bar[1])
            self._supply = (lo, hi)
            tau = v.time_constant_s
            h = self.step_s
            # exact first-order response to a command held over the step (ZOH)
            self._e_half = math.exp(-0.5 * h / tau) if tau > 0.0 else 0.0
            self._e_full = math.exp(-h / tau) if tau > 0.0 else 0.0
            self._delay_n = int(round(v.transport_delay_s / h))
        self._fn, self.source = build_step_function(mc, self.step_s, self.method, lag=self._valve)
        self.step = self._step_valve if self._valve else (
            self._step_switch if self._switch else self._step_nominal)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self, q_rad: tuple[float, float] | None = None,
              dq_rad_s: tuple[float, float] = (0.0, 0.0), t_s: float = 0.0) -> None:
        """Put the leg at ``q_rad`` (default: ``experiment.initial_position_deg``) with
        velocity ``dq_rad_s`` at time ``t_s``; ΔP = 0, valves settled at P0, delay line full
        of P0, noise generator reseeded."""
        if q_rad is None:
            q_rad = self.config.experiment.initial_position_deg.rad
        self._x = (float(q_rad[0]), float(q_rad[1]), float(dq_rad_s[0]), float(dq_rad_s[1]))
        self._t0 = float(t_s)
        self.tick = 0
        self._dp = (0.0, 0.0)
        self._rise = [True, True]
        if self._valve:
            p = tuple(self._clip_supply(x) for x in self._p0)
            self._pv = p
            self._delay_buf = [p] * self._delay_n
            self._delay_i = 0
        self._rng = random.Random(self._enc_seed)
        self._meas_tick = -1
        self._meas = (0.0, 0.0)

    @property
    def t_s(self) -> float:
        return self._t0 + self.tick * self.step_s

    @property
    def q(self) -> tuple[float, float]:
        return self._x[0], self._x[1]

    @property
    def dq(self) -> tuple[float, float]:
        return self._x[2], self._x[3]

    @property
    def state(self) -> tuple[float, float, float, float]:
        """(q_hip, q_knee, dq_hip, dq_knee)."""
        return self._x

    # ------------------------------------------------------------------ stepping

    def step(self, dp_hip_bar: float, dp_knee_bar: float) -> None:  # replaced per instance
        """Advance one ``step_s`` with ΔP (hip, knee) [bar] held over the step."""
        raise NotImplementedError

    def _step_nominal(self, dp_hip_bar, dp_knee_bar):
        # the per-tick fast path: _advance inlined (saves a call and a tuple)
        try:  # free unless raised
            x = self._fn(*self._x, dp_hip_bar, dp_knee_bar)
        except STEP_ERRORS as exc:
            raise self._diverged(exc) from None
        d = x[0] + x[1] + x[2] + x[3]
        if d - d != 0.0:  # inf or nan anywhere in the state
            raise self._diverged("non-finite state")
        self._x = x
        self._dp = (dp_hip_bar, dp_knee_bar)
        self.tick += 1

    def _update_rise(self, dph, dpk):
        # switch damping: a muscle inflates while its pressure rises (sign of dΔP/dt);
        # unchanged command keeps the previous choice
        last, rise = self._dp, self._rise
        if dph != last[0]:
            rise[0] = dph > last[0]
        if dpk != last[1]:
            rise[1] = dpk > last[1]

    def _step_switch(self, dp_hip_bar, dp_knee_bar):
        self._update_rise(dp_hip_bar, dp_knee_bar)
        self._advance((dp_hip_bar, dp_knee_bar, self._rise[0], self._rise[1]), dp_hip_bar, dp_knee_bar)

    def _advance(self, args, dp_hip_bar, dp_knee_bar):
        """One generated step with ``args`` after the state (what _step_nominal inlines)."""
        try:  # free unless raised
            x = self._fn(*self._x, *args)
        except STEP_ERRORS as exc:
            raise self._diverged(exc) from None
        d = x[0] + x[1] + x[2] + x[3]
        if d - d != 0.0:  # inf or nan anywhere in the state
            raise self._diverged("non-finite state")
        self._x = x
        self._dp = (dp_hip_bar, dp_knee_bar)
        self.tick += 1

    def _diverged(self, why):
        return diverged_error(self.t_s, self._x, why)

    def _clip_supply(self, p):
        lo, hi = self._supply
        return lo if p < lo else (hi if p > hi else p)

    def _step_valve(self, dp_hip_bar, dp_knee_bar):
        p0ah, p0bh, p0ak, p0bk = self._p0
        lo, hi = self._supply
        ua, ub, uc, ud = p0ah + dp_hip_bar, p0bh - dp_hip_bar, p0ak + dp_knee_bar, p0bk - dp_knee_bar
        ua = lo if ua < lo else (hi if ua > hi else ua)
        ub = lo if ub < lo else (hi if ub > hi else ub)
        uc = lo if uc < lo else (hi if uc > hi else uc)
        ud = lo if ud < lo else (hi if ud > hi else ud)
        if self._delay_n:  # transport delay: a ring buffer of step_s samples
            i = self._delay_i
            (ua, ub, uc, ud), self._delay_buf[i] = self._delay_buf[i], (ua, ub, uc, ud)
            self._delay_i = (i + 1) % self._delay_n
        a, b, c, d = self._pv
        eh = self._e_half
        if eh:  # exact first-order response to the (delayed) command held over the step
            ef = self._e_full
            end = (ua + (a - ua) * ef, ub + (b - ub) * ef, uc + (c - uc) * ef, ud + (d - ud) * ef)
            if self.method == "rk4":
                args = (a, b, c, d, ua + (a - ua) * eh, ub + (b - ub) * eh, uc + (c - uc) * eh,
                        ud + (d - ud) * eh) + end
            else:
                args = (a, b, c, d)
        else:  # no lag: the pressure is the command over the whole step
            end = (ua, ub, uc, ud)
            args = end * 3 if self.method == "rk4" else end
        if self._switch:
            self._update_rise(dp_hip_bar, dp_knee_bar)
            args = args + (self._rise[0], self._rise[1])
        self._pv = end
        self._advance(args, dp_hip_bar, dp_knee_bar)

    # ------------------------------------------------------------------ generated code

    def inline_source(self, tick: str = "k") -> "InlinePlant":
        """This plant's tick (encoder view, then :meth:`step`) as source lines for generated
        code: the fused closed loop of :mod:`exo_tools.simulate`.  The same float operations
        in the same order as :meth:`measured_position` and :meth:`step` from the current
        state (test/test_fast_loop.py checks the two bit for bit); the Plant object itself is
        not advanced (only its encoder noise generator, which the lines draw from).

        Names: the state ``q1, q2, w1, w2`` (θ_hip, θ_knee [rad], velocities [rad/s]), the
        applied command ``dph, dpk`` [bar], the tick number ``tick`` (for the error message)
        and the scratch names of :func:`inline_step_source`; the valve keeps ``va ... vd``,
        ``vi``, the switch damping ``lph, lpk``.  See :class:`InlinePlant` for the parts."""
        mc = self.model_config
        c = step_constants(mc, self.step_s)
        c.update(_sin=math.sin, _cos=math.cos, _abs=abs, T0=self._t0, _x0=self._x,
                 _diverged=diverged_error)
        init = ["q1, q2, w1, w2 = _x0"]
        measure = []
        measured = ("q1", "q2")
        if self._enc_res or self._enc_noise:  # measured_position() with the rig's encoder
            measured = ("qm1", "qm2")
            if self._enc_noise:
                c.update(NOISE=self._enc_noise, _gauss=self._rng.gauss)
            if self._enc_res:
                c["RES"] = self._enc_res
            for x, qm in (("q1", "qm1"), ("q2", "qm2")):
                measure.append(f"{qm} = {x} + _gauss(0.0, NOISE)" if self._enc_noise else f"{qm} = {x}")
                if self._enc_res:
                    measure.append(f"{qm} = round({qm} / RES)*RES")
        step = []
        if self._switch:  # _update_rise(): compared with the command of the previous step
            lph, lpk = self._dp
            c.update(LPH0=lph, LPK0=lpk, RISEH0=self._rise[0], RISEK0=self._rise[1])
            init.append("lph = LPH0; lpk = LPK0; riseh = RISEH0; risek = RISEK0")
            step += ["if dph != lph: riseh = dph > lph", "if dpk != lpk: risek = dpk > lpk"]
        if self._valve:  # _step_valve(): supply clip, transport delay, first-order lag
            c.update(SLO=self._supply[0], SHI=self._supply[1], _pv0=self._pv)
            init.append("va, vb, vc, vd = _pv0")
            step.append("ua = P0AH + dph; ub = P0BH - dph; uc = P0AK + dpk; ud = P0BK - dpk")
            for u in ("ua", "ub", "uc", "ud"):
                step.append(f"{u} = SLO if {u} < SLO else (SHI if {u} > SHI else {u})")
            if self._delay_n:
                c.update(DN=self._delay_n, _dbuf=list(self._delay_buf), VI0=self._delay_i)
                init.append("vi = VI0")
                step += ["(ua, ub, uc, ud), _dbuf[vi] = _dbuf[vi], (ua, ub, uc, ud)",
                         "vi += 1",
                         "if vi == DN: vi = 0"]
            rk4 = self.method == "rk4"
            # (muscle, joint, command, valve state) in the order of the step's pressure inputs
            pairs = (("a", "h", "ua", "va"), ("b", "h", "ub", "vb"),
                     ("a", "k", "uc", "vc"), ("b", "k", "ud", "vd"))
            if self._e_half:  # the valve state at the start, middle and end of the step
                c.update(EH=self._e_half, EF=self._e_full)
                for x, j, u, v in pairs:
                    step.append(f"p{x}{j}0 = {v}")
                    if rk4:
                        step.append(f"p{x}{j}1 = {u} + ({v} - {u})*EH")
                    step.append(f"{v} = {u} + ({v} - {u})*EF")
                    if rk4:
                        step.append(f"p{x}{j}2 = {v}")
            else:  # no lag: the (delayed) command over the whole step
                for x, j, u, v in pairs:
                    sets = f"p{x}{j}0 = p{x}{j}1 = p{x}{j}2" if rk4 else f"p{x}{j}0"
                    step.append(f"{sets} = {u}; {v} = {u}")
        body, new = inline_step_source(mc, self.method, self._valve, 0)
        step += body
        # _advance(): a non-finite state raises before it is taken (the message shows the old one)
        step += [f"nq1 = {new[0]}", f"nq2 = {new[1]}", f"nw1 = {new[2]}", f"nw2 = {new[3]}",
                 "chk = nq1 + nq2 + nw1 + nw2",
                 "if chk - chk != 0.0:",
                 f"    raise _diverged(T0 + {tick}*H, (q1, q2, w1, w2), 'non-finite state')",
                 "q1 = nq1; q2 = nq2; w1 = nw1; w2 = nw2"]
        if self._switch:
            step.append("lph = dph; lpk = dpk")
        return InlinePlant(c, init, measure, measured, step,
                           f"raise _diverged(T0 + {tick}*H, (q1, q2, w1, w2), exc) from None")

    # ------------------------------------------------------------------ outputs

    def measured_position(self) -> tuple[float, float]:
        """Joint angles as the encoders report them [rad]: with the rig active, true angle
        plus seeded Gaussian noise, rounded to the nearest count; else the true angle.
        Repeated calls within one tick return the same sample."""
        if not (self._enc_res or self._enc_noise):
            return self._x[0], self._x[1]
        if self._meas_tick != self.tick:
            out = []
            for x in self._x[:2]:
                if self._enc_noise:
                    x += self._rng.gauss(0.0, self._enc_noise)
                if self._enc_res:
                    x = round(x / self._enc_res) * self._enc_res
                out.append(x)
            self._meas = (out[0], out[1])
            self._meas_tick = self.tick
        return self._meas

    def muscle_pressures(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((Pa, Pb) hip, (Pa, Pb) knee) [bar] now: valve outputs, or eq. 1 of the last ΔP."""
        if self._valve:
            p = self._pv
            return (p[0], p[1]), (p[2], p[3])
        mdl = self.model
        return mdl.muscle_pressures("hip", self._dp[0]), mdl.muscle_pressures("knee", self._dp[1])

    def diagnostics(self) -> dict:
        """Muscle pressures, forces and torques at the current state (each a (hip, knee)
        tuple): ``delta_p_bar`` (last command), ``pressure_a_bar``, ``pressure_b_bar``,
        ``force_a_n``, ``force_b_n``, ``pair_torque_n_m`` (τa − τb, knee before α), ``alpha``,
        ``effort_n_m`` (actuator torque at the joint, knee = α·pair), ``stop_torque_n_m``."""
        mdl = self.model
        q, dq = self.q, self.dq
        pr = self.muscle_pressures()
        forces = [mdl.muscle_forces(j, q[i], dq[i], rising=self._rise[i], pressures=pr[i])
                  for i, j in enumerate(self.joint_names)]
        pair = tuple((fa - fb) * mdl.moment_arm(q[i]) for i, (fa, fb) in enumerate(forces))
        alpha = mdl.alpha(q)
        return {
            "t_s": self.t_s,
            "delta_p_bar": self._dp,
            "pressure_a_bar": (pr[0][0], pr[1][0]),
            "pressure_b_bar": (pr[0][1], pr[1][1]),
            "force_a_n": (forces[0][0], forces[1][0]),
            "force_b_n": (forces[0][1], forces[1][1]),
            "pair_torque_n_m": pair,
            "alpha": alpha,
            "effort_n_m": (pair[0], alpha * pair[1]),
            "stop_torque_n_m": mdl.stop_torques(q, dq),
        }
