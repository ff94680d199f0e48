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
from typing import Optional, Tuple

from .config import Config, ModelConfig, effective_model
from .model import Model

__all__ = ["Plant", "PlantDiverged", "model_constants", "build_step_function"]


class PlantDiverged(ArithmeticError):
    """The state became non-finite (e.g. the ill-posed paper_literal model, MODEL.md I-5)."""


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

    def __init__(self, m: ModelConfig, vector: bool):
        self.m = m
        self.vector = vector
        self.lines = []
        self.anat = m.convention == "anatomical"
        self.sin = "_np.sin" if vector else "_sin"
        self.cos = "_np.cos" if vector else "_cos"
        self.abs = "_np.abs" if vector else "_abs"

    def emit(self, line: str, indent: int = 2):
        self.lines.append("    " * indent + line)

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

    def stop(self, t: str, q: str, w: str, lo: str, up: str):
        if self.vector:  # skip the wheres while no member touches a stop
            self.emit(f"if ({q} > {up}).any() or ({q} < {lo}).any():")
            self.emit(f"{t} = _np.where({q} > {up}, _np.minimum(KS*({up} - {q}) - DS*{w}, 0.0), "
                      f"_np.where({q} < {lo}, _np.maximum(KS*({lo} - {q}) - DS*{w}, 0.0), 0.0))", 3)
            self.emit("else:")
            self.emit(f"{t} = 0.0", 3)
        else:
            self.emit(f"if {q} > {up}:")
            self.emit(f"{t} = KS*({up} - {q}) - DS*{w}", 3)
            self.emit(f"if {t} > 0.0: {t} = 0.0", 3)
            self.emit(f"elif {q} < {lo}:")
            self.emit(f"{t} = KS*({lo} - {q}) - DS*{w}", 3)
            self.emit(f"if {t} < 0.0: {t} = 0.0", 3)
            self.emit("else:")
            self.emit(f"{t} = 0.0", 3)

    def stage(self, q1: str, q2: str, w1: str, w2: str, n: str, out: str):
        """Accelerations (dw1_out, dw2_out) at state (q1, q2, w1, w2), pressure set n."""
        m, sin, cos, ab = self.m, self.sin, self.cos, self.abs
        # four trig calls per stage; the gravity angle sum comes from the addition theorem
        self.emit(f"s1 = {sin}({q1}); c1 = {cos}({q1}); s2 = {sin}({q2}); c2 = {cos}({q2})")
        arm = {"abs_sin": ("R*{a}(s1)", "R*{a}(s2)"), "abs_cos": ("R*{a}(c1)", "R*{a}(c2)"),
               "const": ("R", "R")}[m.moment_arm]
        for j, q, w, a in (("h", q1, w1, arm[0]), ("k", q2, w2, arm[1])):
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


def _source(m: ModelConfig, method: str, lag: bool, vector: bool) -> Tuple[str, list]:
    """Source of ``_make(constants...) -> step`` and the constant names ``_make`` takes."""
    e = _Emitter(m, vector)
    consts = list(model_constants(m)) + ["H", "H2", "H6"]
    args = ["q1", "q2", "w1", "w2"]
    sets = ("0", "1", "2") if (lag and method == "rk4") else ("0",)
    if lag:
        args += [f"p{x}{j}{n}" for n in sets for j in "hk" for x in "ab"]
    else:
        args += ["dph", "dpk"]
    if m.damping == "switch":
        args += ["riseh", "risek"]
    # math functions as parameters of _make: closure lookups are cheaper than globals
    e.emit(f"def _make({', '.join(consts)}, _sin, _cos, _abs, _np):", 0)
    e.emit(f"def step({', '.join(args)}):", 1)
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
        e.emit("return (q1 + H6*(w1 + 2.0*(w1b + w1c) + w1d), q2 + H6*(w2 + 2.0*(w2b + w2c) + w2d),")
        e.emit("        w1 + H6*(da1 + 2.0*(db1 + dc1) + dd1), w2 + H6*(da2 + 2.0*(db2 + dc2) + dd2))")
    else:  # semi-implicit (symplectic) Euler: velocity first, then position with the new velocity
        e.stage("q1", "q2", "w1", "w2", "0", "da")
        e.emit("w1n = w1 + H*da1; w2n = w2 + H*da2")
        e.emit("return (q1 + H*w1n, q2 + H*w2n, w1n, w2n)")
    e.emit("return step", 1)
    return "\n".join(e.lines) + "\n", consts


_GEN_COUNT = [0]


def build_step_function(m: ModelConfig, step_s: float, method: str = "rk4", lag: bool = False,
                        vector: bool = False, constants: Optional[dict] = None):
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

class Plant:
    """The exoskeleton leg stepped at a fixed step with the ΔP input held (ZOH).

    ``Plant(config, rig=None)``: ``rig`` None follows ``config.rig.enabled``; True/False
    forces the rig extensions (MODEL.md section 6: valve lag + transport delay + supply clip
    per muscle, encoder quantisation/noise, ``rig.model_overrides`` parameter mismatch) on or
    off.  Off, the plant is the nominal ideal model of ``config.model``.

    ``step_s`` / ``method`` override ``config.integrator`` (e.g. for replay at another step).
    State: ``t_s`` [s], ``q`` (θ_hip, θ_knee) [rad], ``dq`` [rad/s], plain floats.
    """

    joint_names = ("hip", "knee")

    def __init__(self, config: Config, rig: Optional[bool] = None, *,
                 step_s: Optional[float] = None, method: Optional[str] = None):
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

    def reset(self, q_rad: Optional[Tuple[float, float]] = None,
              dq_rad_s: Tuple[float, float] = (0.0, 0.0), t_s: float = 0.0) -> None:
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
    def q(self) -> Tuple[float, float]:
        return self._x[0], self._x[1]

    @property
    def dq(self) -> Tuple[float, float]:
        return self._x[2], self._x[3]

    @property
    def state(self) -> Tuple[float, float, float, float]:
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
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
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
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise self._diverged(exc) from None
        d = x[0] + x[1] + x[2] + x[3]
        if d - d != 0.0:  # inf or nan anywhere in the state
            raise self._diverged("non-finite state")
        self._x = x
        self._dp = (dp_hip_bar, dp_knee_bar)
        self.tick += 1

    def _diverged(self, why):
        return PlantDiverged(f"plant state diverged in the step from t = {self.t_s:.4f} s "
                             f"(q, dq = {self._x}): {why}")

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

    # ------------------------------------------------------------------ outputs

    def measured_position(self) -> Tuple[float, float]:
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

    def muscle_pressures(self) -> Tuple[Tuple[float, float], Tuple[float, float]]:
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
