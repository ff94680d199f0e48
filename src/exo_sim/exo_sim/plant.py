"""Per-tick plant: the leg of :mod:`exo_sim.physics` stepped at a fixed step, ΔP held (ZOH).

A :class:`Plant` holds one configuration's parameters and state in the flat arrays of
:mod:`exo_sim.physics` and calls the compiled functions that the offline loop, replay and
identification call too. Joint coordinates and signs as in :mod:`exo_sim.physics`.
"""

import math
import random
from operator import attrgetter

import numpy as np

from exo_rig.config import Config, ModelConfig, ValveConfig, effective_model
from exo_rig.contract import JOINT_NAMES

from . import physics as ph
from .model import Model

__all__ = ["Plant", "PlantDiverged", "diverged_error", "plant_parameters"]


class PlantDiverged(ArithmeticError):
    """The state became non-finite (e.g. the ill-posed paper_literal model)."""


def diverged_error(t_s: float, state: tuple, why) -> PlantDiverged:
    """The PlantDiverged of the step from ``t_s`` [s] at ``state`` (q, dq) for reason ``why``."""
    return PlantDiverged(f"plant state diverged in the step from t = {t_s:.4f} s (q, dq = {state}): {why}")


_ARM = {"abs_sin": ph.ARM_ABS_SIN, "const": ph.ARM_CONST, "abs_cos": ph.ARM_ABS_COS}
_ALPHA = {"cos_hip": ph.ALPHA_COS_HIP, "cos_knee": ph.ALPHA_COS_KNEE, "const": ph.ALPHA_CONST}
_METHOD = {"rk4": ph.RK4, "sie": ph.SIE}


def plant_parameters(m: ModelConfig, step_s: float, method: str = "rk4",
                     valve: ValveConfig | None = None, encoder_resolution_rad: float = 0.0,
                     encoder_noise: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The (prm, opt) arrays of :mod:`exo_sim.physics` for model ``m`` stepped at ``step_s``
    [s] with ``method`` ("rk4" | "sie"); ``valve`` = the rig's valve dynamics (None: ideal
    pressures); the encoder's resolution [rad] (0: exact) and whether it adds noise."""
    if method not in _METHOD:
        raise ValueError(f"unknown integrator method {method!r}; expected rk4 or sie")
    prm = np.zeros(ph.N_PRM)
    opt = np.zeros(ph.N_OPT, dtype=np.int64)
    p, lk, jl, p0 = m.pma, m.links, m.joint_limits, m.nominal_pressure_bar
    prm[[ph.R, ph.F0, ph.F1, ph.K0, ph.K1, ph.B0_INFL, ph.B1_INFL, ph.B0_DEFL, ph.B1_DEFL]] = (
        p.pulley_radius_m, p.f0_n, p.f1_n_per_bar, p.k0_n_per_m, p.k1_n_per_m_bar,
        p.b0_inflation_n_s_per_m, p.b1_inflation_n_s_per_m_bar,
        p.b0_deflation_n_s_per_m, p.b1_deflation_n_s_per_m_bar)
    prm[[ph.P0A_HIP, ph.P0B_HIP, ph.P0A_KNEE, ph.P0B_KNEE]] = p0.hip.a, p0.hip.b, p0.knee.a, p0.knee.b
    if m.pressure_clip_bar is not None:
        prm[ph.CLIP_LO], prm[ph.CLIP_HI] = m.pressure_clip_bar
        opt[ph.PRESSURE_CLIP] = 1
    prm[ph.ALPHA0], prm[ph.ALPHA1] = m.alpha.alpha0, m.alpha.alpha1
    prm[[ph.M1, ph.M2, ph.A1, ph.L1, ph.L2, ph.I1, ph.I2]] = (
        lk.m1_kg, lk.m2_kg, lk.a1_m, lk.l1_m, lk.l2_m, lk.I1_kg_m2, lk.I2_kg_m2)
    prm[ph.GRAVITY] = m.gravity_m_per_s2
    anatomical = m.convention == "anatomical"
    prm[ph.SIGN] = -1.0 if anatomical else 1.0
    prm[ph.PSI1_OFFSET] = -0.5 * math.pi if anatomical else 0.0
    prm[[ph.HIP_LO, ph.HIP_UP, ph.KNEE_LO, ph.KNEE_UP]] = (
        jl.hip.lower_rad, jl.hip.upper_rad, jl.knee.lower_rad, jl.knee.upper_rad)
    prm[ph.STOP_K], prm[ph.STOP_D] = jl.stop_stiffness_n_m_per_rad, jl.stop_damping_n_m_s_per_rad
    prm[ph.STEP] = step_s
    opt[ph.ARM] = _ARM[m.moment_arm]
    opt[ph.ALPHA_MODE] = _ALPHA[m.alpha.mode]
    opt[ph.SWITCH_DAMPING] = m.damping == "switch"
    opt[ph.TENSION_ONLY] = bool(m.tension_only)
    opt[ph.TAU1_PRINTED] = m.tau1_sign == "paper"
    opt[ph.M11_PRINTED] = m.mass_matrix == "paper"
    opt[ph.METHOD] = _METHOD[method]
    if valve is not None:
        lo, hi = valve.supply_min_bar, valve.supply_max_bar
        if m.pressure_clip_bar is not None:   # the tighter of the supply and the model's clip
            lo, hi = max(lo, m.pressure_clip_bar[0]), min(hi, m.pressure_clip_bar[1])
        prm[ph.SUPPLY_LO], prm[ph.SUPPLY_HI] = lo, hi
        tau = valve.time_constant_s
        opt[ph.VALVE] = 1
        opt[ph.VALVE_LAG] = tau > 0.0
        if tau > 0.0:   # exact first-order response to a command held over the step (ZOH)
            prm[ph.VALVE_E_HALF] = math.exp(-0.5 * step_s / tau)
            prm[ph.VALVE_E_FULL] = math.exp(-step_s / tau)
        opt[ph.DELAY_STEPS] = int(round(valve.transport_delay_s / step_s))
    prm[ph.ENCODER_RES] = encoder_resolution_rad
    opt[ph.ENCODER_NOISE] = bool(encoder_noise)
    return prm, opt


def settled_state(prm: np.ndarray, opt: np.ndarray, q_rad, dq_rad_s) -> tuple[np.ndarray, np.ndarray]:
    """(st, line) of a plant at rest command: state (q, dq), ΔP = 0, valves settled at P0
    (within the supply) and the delay line full of those pressures."""
    st, line = np.zeros(ph.N_ST), np.zeros((max(1, int(opt[ph.DELAY_STEPS])), 4))
    st[[ph.Q_HIP, ph.Q_KNEE]] = q_rad
    st[[ph.W_HIP, ph.W_KNEE]] = dq_rad_s
    st[ph.RISE_HIP] = st[ph.RISE_KNEE] = 1.0
    if opt[ph.VALVE]:
        p0 = np.clip(prm[[ph.P0A_HIP, ph.P0B_HIP, ph.P0A_KNEE, ph.P0B_KNEE]],
                     prm[ph.SUPPLY_LO], prm[ph.SUPPLY_HI])
        st[[ph.PV_A_HIP, ph.PV_B_HIP, ph.PV_A_KNEE, ph.PV_B_KNEE]] = p0
        line[:] = p0
    return st, line


class Plant:
    """The exoskeleton leg stepped at a fixed step with the ΔP input held (ZOH).

    ``rig`` None follows ``config.rig.enabled``; True/False forces the rig extensions (valves,
    encoder, ``rig.model_overrides``: docs/MODEL.md §6) on or off. ``step_s`` / ``method``
    override ``config.integrator``. State: ``t_s`` [s], ``q`` [rad], ``dq`` [rad/s], floats.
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
        if not self.step_s > 0.0 or self.method not in _METHOD:
            raise ValueError(f"Plant: bad step_s {self.step_s} or method {self.method!r}")
        enc = config.rig.encoder
        self._enc_noise = enc.noise_std_rad if self.rig_active else 0.0
        self.prm, self.opt = plant_parameters(
            self.model_config, self.step_s, self.method,
            valve=config.rig.valve if self.rig_active else None,
            encoder_resolution_rad=enc.resolution_rad if self.rig_active else 0.0,
            encoder_noise=self._enc_noise > 0.0)
        self._exact_encoder = not (self.prm[ph.ENCODER_RES] > 0.0 or self._enc_noise > 0.0)
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self, q_rad: tuple[float, float] | None = None,
              dq_rad_s: tuple[float, float] = (0.0, 0.0), t_s: float = 0.0) -> None:
        """Put the leg at ``q_rad`` (default: ``experiment.initial_position_deg``) with
        velocity ``dq_rad_s`` at time ``t_s``, at rest command (:func:`settled_state`), the
        noise generator reseeded."""
        if q_rad is None:
            q_rad = self.config.experiment.initial_position_deg.rad
        self._x = (float(q_rad[0]), float(q_rad[1]), float(dq_rad_s[0]), float(dq_rad_s[1]))
        self._st, self._line = settled_state(self.prm, self.opt, self._x[:2], self._x[2:])
        self._t0 = float(t_s)
        self.tick = 0
        self._rng = random.Random(self.config.rig.encoder.seed)
        self._meas_tick = -1

    @property
    def t_s(self) -> float:
        return self._t0 + self.tick * self.step_s

    @property
    def q(self) -> tuple[float, float]:
        return self._x[0], self._x[1]

    @property
    def dq(self) -> tuple[float, float]:
        return self._x[2], self._x[3]

    state = property(attrgetter("_x"), doc="(q_hip, q_knee, dq_hip, dq_knee).")

    def state_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (st, line) of :mod:`exo_sim.physics`, for compiled loops that go on from here."""
        return self._st.copy(), self._line.copy()

    # ------------------------------------------------------------------ stepping

    def step(self, dp_hip_bar: float, dp_knee_bar: float) -> None:
        """Advance one ``step_s`` with ΔP (hip, knee) [bar] held over the step."""
        x = ph.plant_step(self._st, self._line, self.prm, self.opt, float(dp_hip_bar), float(dp_knee_bar))
        total = x[0] + x[1] + x[2] + x[3]
        if total - total != 0.0:   # inf or nan anywhere in the state
            raise diverged_error(self.t_s, self._x, "non-finite state")
        self._x = x
        self.tick += 1

    # ------------------------------------------------------------------ outputs

    noise_std_rad = property(attrgetter("_enc_noise"), doc="Standard deviation of the encoder "
                             "noise [rad] (0: none, or the rig is off).")

    def noise_sample(self) -> tuple[float, float]:
        """The next (hip, knee) encoder noise draw [rad] (0 without noise), one per tick."""
        if self._enc_noise > 0.0:
            return self._rng.gauss(0.0, self._enc_noise), self._rng.gauss(0.0, self._enc_noise)
        return 0.0, 0.0

    def measured_position(self) -> tuple[float, float]:
        """Joint angles as the encoders report them [rad]: with the rig active, true angle
        plus seeded Gaussian noise, rounded to the nearest count; else the true angle.
        Repeated calls within one tick return the same sample."""
        if self._exact_encoder:
            return self._x[0], self._x[1]
        if self._meas_tick != self.tick:
            n_h, n_k = self.noise_sample()
            self._meas = (ph.encoder_reading(self.prm, self.opt, self._x[0], n_h),
                          ph.encoder_reading(self.prm, self.opt, self._x[1], n_k))
            self._meas_tick = self.tick
        return self._meas

    def muscle_pressures(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((Pa, Pb) hip, (Pa, Pb) knee) [bar] now: valve outputs, or eq. 1 of the last ΔP."""
        p = ph.pressures_now(self._st, self.prm, self.opt)
        return (p[0], p[1]), (p[2], p[3])

    def warm_up(self) -> None:
        """Call every compiled function of the per-tick path once, on a copy of the plant (state
        and noise draws untouched): a first call loads (or compiles) the machine code, hundreds
        of ms that a real-time loop must not spend on its first tick."""
        twin = Plant(self.config, self.rig_active, step_s=self.step_s, method=self.method)
        twin.measured_position()
        twin.diagnostics()
        twin.step(0.0, 0.0)
        twin.measured_position()

    def diagnostics(self) -> dict:
        """The last command and the muscle pressures, forces and torques now, each a (hip,
        knee) tuple (the keys: docs/API_exo_sim.md)."""
        d = ph.diagnostics(self._st, self.prm, self.opt)   # the fields of physics.DIAGNOSTICS
        return {
            "t_s": self.t_s,
            "delta_p_bar": (float(self._st[ph.LAST_DP_HIP]), float(self._st[ph.LAST_DP_KNEE])),
            "pressure_a_bar": (d[0], d[2]),
            "pressure_b_bar": (d[1], d[3]),
            "force_a_n": (d[4], d[6]),
            "force_b_n": (d[5], d[7]),
            "pair_torque_n_m": (d[8], d[9]),
            "alpha": d[10],
            "effort_n_m": (d[11], d[12]),
            "stop_torque_n_m": (d[13], d[14]),
        }
