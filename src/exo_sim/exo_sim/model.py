"""The model's equations one by one, for a configuration (tests, statics, diagnostics).

:class:`Model` is a thin view of :mod:`exo_sim.physics` (where each law is written once, with
its units and signs) for one ``ModelConfig``: its methods name the joints and take tuples.
Joint angles θ = (θ1 hip flexion, θ2 knee flexion), anatomical or the paper's
(``convention``), mapped to the paper's ψ as docs/MODEL.md §1.6 says.
"""

import math

from exo_rig.config import ModelConfig
from exo_rig.contract import JOINT_NAMES

from . import physics as ph

__all__ = ["Model"]

Pair = tuple[float, float]


class Model:
    """The two-link leg with its two antagonistic PMA pairs, built from a ``ModelConfig``."""

    def __init__(self, model_config: ModelConfig):
        from .plant import plant_parameters  # the one place that lays out the parameters

        self.config = model_config
        self.prm, self.opt = plant_parameters(model_config, 1.0)
        p0 = model_config.nominal_pressure_bar
        self.p0 = {j: (getattr(p0, j).a, getattr(p0, j).b) for j in JOINT_NAMES}

    # ---------------------------------------------------------------- PMA pair (eq. 1-7)

    def muscle_pressures(self, joint: str, dp: float) -> Pair:
        """Eq. 1: (Pa, Pb) [bar]."""
        p0a, p0b = self.p0[joint]
        return ph.muscle_pressures(self.prm, self.opt, p0a, p0b, float(dp))

    def damping_coefficients(self, rising: bool = True) -> tuple[Pair, Pair]:
        """((b0a, b1a), (b0b, b1b)); ``rising``: ΔP increasing (matters with ``switch``)."""
        b0a, b1a, b0b, b1b = ph.damping_coefficients(self.prm, self.opt, bool(rising))
        return (b0a, b1a), (b0b, b1b)

    def muscle_forces(self, joint: str, theta: float, dtheta: float, dp: float = 0.0,
                      rising: bool = True, pressures: Pair | None = None) -> Pair:
        """Eq. 3: (Fa, Fb) [N]; ``pressures`` = (Pa, Pb) overrides eq. 1 (e.g. valve outputs)."""
        pa, pb = self.muscle_pressures(joint, dp) if pressures is None else pressures
        return ph.muscle_forces(self.prm, self.opt, self.p0[joint][1], float(theta), float(dtheta),
                                float(pa), float(pb), bool(rising))

    def moment_arm(self, theta: float) -> float:
        """Moment arm of eq. 5-6 [m], by the ``moment_arm`` option (physics.moment_arm)."""
        return ph.moment_arm(self.prm, self.opt, float(theta))

    def pair_torque(self, joint: str, theta: float, dtheta: float, dp: float,
                    rising: bool = True, pressures: Pair | None = None) -> float:
        """Full-form eq. 5-6 [N·m], knee before α."""
        pa, pb = self.muscle_pressures(joint, dp) if pressures is None else pressures
        return ph.pair_torque(self.prm, self.opt, self.p0[joint][1], float(theta), float(dtheta),
                              float(pa), float(pb), bool(rising))

    def pair_torque_affine(self, joint: str, theta: float, dtheta: float,
                           rising: bool = True) -> Pair:
        """Eq. 7: (τ0, τ1) with τJ = τ0 + τ1 ΔP."""
        p0a, p0b = self.p0[joint]
        return ph.pair_torque_affine(self.prm, self.opt, p0a, p0b, float(theta), float(dtheta), bool(rising))

    def alpha(self, q: Pair) -> float:
        """Eq. 11-12: the knee's transmission α(q)."""
        return ph.alpha(self.prm, self.opt, float(q[0]), float(q[1]))

    def actuator_torques(self, q: Pair, dq: Pair, dp: Pair, rising=(True, True)) -> Pair:
        """(τ_hip, τ_knee) = (τh, α·τk) at the joints [N·m] (eq. 8-12)."""
        p = ph.ideal_pressures(self.prm, self.opt, float(dp[0]), float(dp[1]))
        return ph.actuator_torques(self.prm, self.opt, float(q[0]), float(q[1]), float(dq[0]),
                                   float(dq[1]), p, bool(rising[0]), bool(rising[1]))

    def stop_torques(self, q: Pair, dq: Pair) -> Pair:
        """Penalty joint stops [N·m] (physics.stop_torque)."""
        return ph.stop_torques(self.prm, float(q[0]), float(q[1]), float(dq[0]), float(dq[1]))

    # ---------------------------------------------------------------- rigid body (eq. 13)

    def mass_matrix_psi(self, psi: Pair):
        """M(ψ) of eq. 13 [kg·m²] as ((M11, M12), (M21, M22))."""
        m11, m12, m22 = ph.mass_matrix_psi(self.prm, self.opt, float(psi[1]))
        return (m11, m12), (m12, m22)

    def coriolis_psi(self, psi: Pair, dpsi: Pair) -> Pair:
        """Velocity part of N [N·m]."""
        return ph.coriolis_psi(self.prm, float(psi[1]), float(dpsi[0]), float(dpsi[1]))

    def mass_matrix(self, q: Pair):
        """Mass matrix in joint coordinates, M_θ = T M_ψ T (M12 multiplied by s)."""
        m11, m12, m22 = ph.mass_matrix(self.prm, self.opt, float(q[1]))
        return (m11, m12), (m12, m22)

    def gravity_torques(self, q: Pair) -> Pair:
        """Torque [N·m] needed at the joints to hold q at rest, G_θ = T G_ψ."""
        return ph.bias_torques(self.prm, float(q[0]), float(q[1]), 0.0, 0.0)

    def accelerations(self, q: Pair, dq: Pair, dp: Pair, rising=(True, True)) -> Pair:
        """θ̈ [rad/s²] from M_θ θ̈ = τ_actuators + τ_stops − N_θ."""
        p = ph.ideal_pressures(self.prm, self.opt, float(dp[0]), float(dp[1]))
        return ph.leg_accelerations(self.prm, self.opt, float(q[0]), float(q[1]), float(dq[0]),
                                    float(dq[1]), p, bool(rising[0]), bool(rising[1]))

    # ---------------------------------------------------------------- energy, statics

    def kinetic_energy(self, q: Pair, dq: Pair) -> float:
        """½ ψ̇ᵀ M(ψ) ψ̇ [J]."""
        return ph.kinetic_energy(self.prm, self.opt, float(q[0]), float(q[1]), float(dq[0]), float(dq[1]))

    def potential_energy(self, q: Pair) -> float:
        """Gravity's potential energy [J], zero at horizontal links (muscles not included)."""
        return ph.potential_energy(self.prm, float(q[0]), float(q[1]))

    def total_energy(self, q: Pair, dq: Pair) -> float:
        return self.kinetic_energy(q, dq) + self.potential_energy(q)

    def static_delta_p(self, q: Pair) -> Pair:
        """ΔP (hip, knee) [bar] that holds posture q at rest against gravity (and stops).

        Solves τ_actuator(ΔP) = G_θ − τ_stop per joint with secant steps on the full form
        (exact also with clip / tension_only when a solution exists).  NaN where the pair has
        no authority (e.g. θ = 0 with the |sin| arm)."""
        stops = self.stop_torques(q, (0.0, 0.0))
        out = []
        for joint, theta, scale, need, stop in zip(JOINT_NAMES, q, (1.0, self.alpha(q)),
                                                   self.gravity_torques(q), stops):
            target = need - stop

            def resid(dp, joint=joint, theta=theta, scale=scale, target=target):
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
