"""Exoskeleton model of docs/MODEL.md section 1, as readable reference functions.

This module is the oracle: every equation is written the way MODEL.md writes it, in plain
floats (``math``), one function per equation group.  The fast per-tick integrator in
:mod:`exo_sim.plant` is generated separately for speed and is tested against this module.

Units and signs: angles rad, velocities rad/s, pressures bar, forces N, torques N·m.
Joint coordinates θ = (θ1, θ2): θ1 hip flexion, θ2 knee flexion (anatomical convention,
MODEL.md I-6) or the paper's angles (``convention: paper``).  Positive ΔP inflates muscle a
(the flexor, Pa = P0a + ΔP) and deflates muscle b (Pb = P0b − ΔP), giving positive torque.

The dynamics are the paper's eq. 13 in its coordinates ψ (ψ1 thigh angle from the horizontal,
ψ2 knee angle relative to the thigh, both counter-clockwise):

    anatomical: ψ1 = θ1 − π/2, ψ2 = −θ2, s = −1;      paper: ψ = θ, s = +1
    M(ψ) ψ̈ + N(ψ, ψ̇) = τψ,  τψ = (τ_hip, s·τ_knee),  θ̈ = (ψ̈1, s·ψ̈2)

so that in joint coordinates M_θ = T M_ψ T and N_θ = T N_ψ with T = diag(1, s).
"""

import math

from exo_rig.config import Config, ModelConfig, effective_model
from exo_rig.contract import JOINT_NAMES

__all__ = ["Model", "JOINTS"]

JOINTS = JOINT_NAMES
_HALF_PI = 0.5 * math.pi

Pair = tuple[float, float]


class Model:
    """The two-link leg with its two antagonistic PMA pairs, built from a ``ModelConfig``."""

    def __init__(self, model_config: ModelConfig):
        c = model_config
        self.config = c
        p = c.pma
        self.r = p.pulley_radius_m
        self.f0, self.f1 = p.f0_n, p.f1_n_per_bar
        self.k0, self.k1 = p.k0_n_per_m, p.k1_n_per_m_bar
        self.b_inflation = (p.b0_inflation_n_s_per_m, p.b1_inflation_n_s_per_m_bar)
        self.b_deflation = (p.b0_deflation_n_s_per_m, p.b1_deflation_n_s_per_m_bar)
        self.p0 = {j: (getattr(c.nominal_pressure_bar, j).a, getattr(c.nominal_pressure_bar, j).b)
                   for j in JOINTS}
        self.clip = c.pressure_clip_bar
        lk = c.links
        self.m1, self.m2 = lk.m1_kg, lk.m2_kg
        self.a1, self.l1, self.l2 = lk.a1_m, lk.l1_m, lk.l2_m
        self.I1, self.I2 = lk.I1_kg_m2, lk.I2_kg_m2
        self.g = c.gravity_m_per_s2
        self.s = -1.0 if c.convention == "anatomical" else 1.0
        self.psi1_offset = -_HALF_PI if c.convention == "anatomical" else 0.0
        jl = c.joint_limits
        self.limits = ((jl.hip.lower_rad, jl.hip.upper_rad), (jl.knee.lower_rad, jl.knee.upper_rad))
        self.k_stop = jl.stop_stiffness_n_m_per_rad
        self.d_stop = jl.stop_damping_n_m_s_per_rad

    @classmethod
    def from_config(cls, cfg: Config, rig: bool | None = False) -> "Model":
        """Model of ``cfg``; ``rig=True`` (or None with ``cfg.rig.enabled``) applies the rig's
        parameter mismatch ``rig.model_overrides``."""
        return cls(effective_model(cfg, rig))

    # ---------------------------------------------------------------- PMA pair (eq. 1-7)

    def muscle_pressures(self, joint: str, dp: float) -> Pair:
        """Eq. 1: (Pa, Pb) = (P0a + ΔP, P0b − ΔP) [bar], clipped if ``pressure_clip_bar``."""
        p0a, p0b = self.p0[joint]
        pa, pb = p0a + dp, p0b - dp
        if self.clip is not None:
            lo, hi = self.clip
            pa = min(max(pa, lo), hi)
            pb = min(max(pb, lo), hi)
        return pa, pb

    def damping_coefficients(self, rising: bool = True) -> tuple[Pair, Pair]:
        """((b0a, b1a), (b0b, b1b)).  ``fixed``: a inflation, b deflation.  ``switch``: by the
        sign of dΔP/dt, ``rising`` = ΔP increasing (a inflates, b deflates) else the reverse."""
        if self.config.damping == "fixed" or rising:
            return self.b_inflation, self.b_deflation
        return self.b_deflation, self.b_inflation

    def contraction(self, theta: float, dtheta: float) -> tuple[float, float, float, float]:
        """Eq. 4: (xa, xb, ẋa, ẋb) [m, m/s]; xa = r(π/2 + θ), xb = r(π/2 − θ)."""
        r = self.r
        return r * (_HALF_PI + theta), r * (_HALF_PI - theta), r * dtheta, -r * dtheta

    def muscle_forces(self, joint: str, theta: float, dtheta: float, dp: float = 0.0,
                      rising: bool = True, pressures: Pair | None = None) -> Pair:
        """Massless eq. 3 per muscle: F = f(P) − k(P) x − b(P) ẋ [N] (positive = tension).

        ``pressures`` = (Pa, Pb) overrides eq. 1 (e.g. valve outputs).  ``tau1_sign: paper``
        evaluates muscle b's damping at 2·P0b − Pb (= P0b + ΔP), which is what the printed
        τ1 (+b1b ẋb) implies; ``tension_only`` clips negative forces to 0."""
        pa, pb = self.muscle_pressures(joint, dp) if pressures is None else pressures
        xa, xb, dxa, dxb = self.contraction(theta, dtheta)
        (b0a, b1a), (b0b, b1b) = self.damping_coefficients(rising)
        pb_damp = 2.0 * self.p0[joint][1] - pb if self.config.tau1_sign == "paper" else pb
        fa = self.f0 + self.f1 * pa - (self.k0 + self.k1 * pa) * xa - (b0a + b1a * pa) * dxa
        fb = self.f0 + self.f1 * pb - (self.k0 + self.k1 * pb) * xb - (b0b + b1b * pb_damp) * dxb
        if self.config.tension_only:
            fa, fb = max(fa, 0.0), max(fb, 0.0)
        return fa, fb

    def moment_arm(self, theta: float) -> float:
        """Moment arm [m]: r|sin θ| (eq. 5-6, default), r (``const``), r|cos θ| (``abs_cos``)."""
        mode = self.config.moment_arm
        if mode == "abs_sin":
            return self.r * abs(math.sin(theta))
        if mode == "abs_cos":
            return self.r * abs(math.cos(theta))
        return self.r

    def pair_torque(self, joint: str, theta: float, dtheta: float, dp: float,
                    rising: bool = True, pressures: Pair | None = None) -> float:
        """Full-form eq. 5-6: τJ = τa − τb = (Fa − Fb)·arm [N·m], knee before α."""
        fa, fb = self.muscle_forces(joint, theta, dtheta, dp, rising, pressures)
        return (fa - fb) * self.moment_arm(theta)

    def pair_torque_affine(self, joint: str, theta: float, dtheta: float,
                           rising: bool = True) -> Pair:
        """Eq. 7: (τ0, τ1) with τJ = τ0 + τ1 ΔP (no clip, no tension_only).
        ``tau1_sign: corrected``: τ1 has −b1b ẋb (I-3); ``paper``: the printed +b1b ẋb."""
        p0a, p0b = self.p0[joint]
        xa, xb, dxa, dxb = self.contraction(theta, dtheta)
        (b0a, b1a), (b0b, b1b) = self.damping_coefficients(rising)
        arm = self.moment_arm(theta)
        tau0 = (self.f1 * (p0a - p0b) - self.k0 * (xa - xb) - self.k1 * (p0a * xa - p0b * xb)
                - (b0a + b1a * p0a) * dxa + (b0b + b1b * p0b) * dxb) * arm
        sign_b = 1.0 if self.config.tau1_sign == "paper" else -1.0
        tau1 = (2.0 * self.f1 - self.k1 * (xa + xb) - b1a * dxa + sign_b * b1b * dxb) * arm
        return tau0, tau1

    def alpha(self, q: Pair) -> float:
        """Eq. 11-12 transmission α(q) = alpha0 + alpha1·cos(θ_j) (j per ``alpha.mode``)."""
        a = self.config.alpha
        if a.mode == "cos_hip":
            return a.alpha0 + a.alpha1 * math.cos(q[0])
        if a.mode == "cos_knee":
            return a.alpha0 + a.alpha1 * math.cos(q[1])
        return a.alpha0

    def actuator_torques(self, q: Pair, dq: Pair, dp: Pair, rising=(True, True)) -> Pair:
        """(τ_hip, τ_knee) = (τh, α·τk) at the joints [N·m] (eq. 8-12)."""
        th = self.pair_torque("hip", q[0], dq[0], dp[0], rising[0])
        tk = self.pair_torque("knee", q[1], dq[1], dp[1], rising[1])
        return th, self.alpha(q) * tk

    def stop_torques(self, q: Pair, dq: Pair) -> Pair:
        """Penalty joint stops [N·m]: spring + damper only beyond a limit, and only pushing
        back into the range (the damper never pulls the joint into the stop)."""
        out = []
        for (lo, hi), th, w in zip(self.limits, q, dq):
            if th > hi:
                t = self.k_stop * (hi - th) - self.d_stop * w
                t = min(t, 0.0)
            elif th < lo:
                t = self.k_stop * (lo - th) - self.d_stop * w
                t = max(t, 0.0)
            else:
                t = 0.0
            out.append(t)
        return out[0], out[1]

    # ---------------------------------------------------------------- rigid body (eq. 13)

    def to_psi(self, q: Pair, dq: Pair = (0.0, 0.0)) -> tuple[Pair, Pair]:
        """Joint angles θ -> paper coordinates ψ (and velocities)."""
        s = self.s
        return (q[0] + self.psi1_offset, s * q[1]), (dq[0], s * dq[1])

    def mass_matrix_psi(self, psi: Pair):
        """M(ψ) of eq. 13 with M11 = k1 + 2k2 + m2a1² + m1l1² + I1 (``lagrangian``, I-1) or the
        printed k1 + k2 + ... (``paper``); k1 = m2l2² + I2, k2 = m2a1l2 cos ψ2 [kg·m²]."""
        k1 = self.m2 * self.l2 ** 2 + self.I2
        k2 = self.m2 * self.a1 * self.l2 * math.cos(psi[1])
        n_k2 = 2.0 if self.config.mass_matrix == "lagrangian" else 1.0
        m11 = k1 + n_k2 * k2 + self.m2 * self.a1 ** 2 + self.m1 * self.l1 ** 2 + self.I1
        m12 = k1 + k2
        return (m11, m12), (m12, k1)

    def coriolis_psi(self, psi: Pair, dpsi: Pair) -> Pair:
        """Velocity part of N: (−h ψ̇2² − 2h ψ̇1ψ̇2, h ψ̇1²), h = m2a1l2 sin ψ2 [N·m]."""
        h = self.m2 * self.a1 * self.l2 * math.sin(psi[1])
        return -h * dpsi[1] ** 2 - 2.0 * h * dpsi[0] * dpsi[1], h * dpsi[0] ** 2

    def gravity_psi(self, psi: Pair) -> Pair:
        """Gravity part of N: g[(m2a1 + m1l1) cos ψ1 + m2l2 cos(ψ1+ψ2)], g m2l2 cos(ψ1+ψ2)."""
        c12 = math.cos(psi[0] + psi[1])
        g = self.g
        return (g * ((self.m2 * self.a1 + self.m1 * self.l1) * math.cos(psi[0]) + self.m2 * self.l2 * c12),
                g * self.m2 * self.l2 * c12)

    def mass_matrix(self, q: Pair):
        """Mass matrix in joint coordinates, M_θ = T M_ψ T (M12 multiplied by s)."""
        (m11, m12), (_, m22) = self.mass_matrix_psi(self.to_psi(q)[0])
        return (m11, self.s * m12), (self.s * m12, m22)

    def gravity_torques(self, q: Pair) -> Pair:
        """Torque [N·m] needed at the joints to hold q at rest, G_θ = T G_ψ."""
        g1, g2 = self.gravity_psi(self.to_psi(q)[0])
        return g1, self.s * g2

    def bias_torques(self, q: Pair, dq: Pair) -> Pair:
        """N_θ = T (C(ψ, ψ̇) + G(ψ)) in joint coordinates [N·m]."""
        psi, dpsi = self.to_psi(q, dq)
        c1, c2 = self.coriolis_psi(psi, dpsi)
        g1, g2 = self.gravity_psi(psi)
        return c1 + g1, self.s * (c2 + g2)

    def accelerations(self, q: Pair, dq: Pair, dp: Pair, rising=(True, True)) -> Pair:
        """θ̈ [rad/s²] from M_θ θ̈ = τ_actuators + τ_stops − N_θ."""
        ta = self.actuator_torques(q, dq, dp, rising)
        ts = self.stop_torques(q, dq)
        n = self.bias_torques(q, dq)
        (m11, m12), (_, m22) = self.mass_matrix(q)
        r1 = ta[0] + ts[0] - n[0]
        r2 = ta[1] + ts[1] - n[1]
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    # ---------------------------------------------------------------- energy, statics

    def kinetic_energy(self, q: Pair, dq: Pair) -> float:
        """½ ψ̇ᵀ M(ψ) ψ̇ [J] (with the configured mass matrix)."""
        psi, dpsi = self.to_psi(q, dq)
        (m11, m12), (_, m22) = self.mass_matrix_psi(psi)
        return 0.5 * (m11 * dpsi[0] ** 2 + 2.0 * m12 * dpsi[0] * dpsi[1] + m22 * dpsi[1] ** 2)

    def potential_energy(self, q: Pair) -> float:
        """g[m1 l1 sin ψ1 + m2(a1 sin ψ1 + l2 sin(ψ1+ψ2))] [J] (zero at horizontal links).
        The muscles' elastic energy is not included."""
        psi = self.to_psi(q)[0]
        return self.g * (self.m1 * self.l1 * math.sin(psi[0])
                         + self.m2 * (self.a1 * math.sin(psi[0]) + self.l2 * math.sin(psi[0] + psi[1])))

    def total_energy(self, q: Pair, dq: Pair) -> float:
        return self.kinetic_energy(q, dq) + self.potential_energy(q)

    def static_delta_p(self, q: Pair) -> Pair:
        """ΔP (hip, knee) [bar] that holds posture q at rest against gravity (and stops).

        Solves τ_actuator(ΔP) = G_θ − τ_stop per joint by the affine eq. 7 and refines with
        secant steps on the full form (exact also with clip / tension_only when a solution
        exists).  NaN where the pair has no authority (e.g. θ = 0 with the |sin| arm)."""
        need = self.gravity_torques(q)
        stop = self.stop_torques(q, (0.0, 0.0))
        alpha = self.alpha(q)
        out = []
        for i, joint in enumerate(JOINTS):
            scale = 1.0 if i == 0 else alpha
            target = need[i] - stop[i]

            def resid(dp, joint=joint, theta=q[i], scale=scale, target=target):
                return scale * self.pair_torque(joint, theta, 0.0, dp) - target

            x0, x1 = 0.0, 1.0
            r0, r1 = resid(x0), resid(x1)
            for _ in range(60):
                if r1 == r0:
                    break
                x0, x1, r0 = x1, x1 - r1 * (x1 - x0) / (r1 - r0), r1
                r1 = resid(x1)
                if abs(r1) <= 1e-12 * (1.0 + abs(target)):
                    break
            out.append(x1 if abs(r1) <= 1e-9 * (1.0 + abs(target)) else math.nan)
        return out[0], out[1]
