"""The exoskeleton's physics, each rule once: plain functions of floats, compiled by numba.

Every user runs these functions (the plant node's per-tick Plant, Model, replay,
identification, the offline loop: docs/ARCHITECTURE.md), so a change of a law here changes it
everywhere. The equations are docs/MODEL.md (§1: the paper's eq. 1-13 with the project's
corrections; joint stops, switched damping, valves and encoder: §0, §2, §6), each function
naming its own. Units: rad, rad/s, bar, N, m, N·m, s. Joint order (hip, knee). Positive ΔP
inflates the flexor (muscle a) and deflates the extensor (b): a flexing torque.

Numbers travel in two flat arrays built once per configuration by :func:`exo_sim.plant.
plant_parameters`: ``prm`` (float64, indices below: model constants, step, valve, encoder)
and ``opt`` (int64: the configuration's options, run-time choices of the same code).  The
plant's state is one float64 array ``st`` (indices below) plus the transport delay line
``line`` (float64, (max(1, delay steps), 4)).
"""
from __future__ import annotations

import math

from .jit import njit

# ------------------------------------------------------------------ prm: float parameters
(R, F0, F1, K0, K1, B0_INFL, B1_INFL, B0_DEFL, B1_DEFL,
 P0A_HIP, P0B_HIP, P0A_KNEE, P0B_KNEE, CLIP_LO, CLIP_HI,
 ALPHA0, ALPHA1, M1, M2, A1, L1, L2, I1, I2, GRAVITY, SIGN, PSI1_OFFSET,
 HIP_LO, HIP_UP, KNEE_LO, KNEE_UP, STOP_K, STOP_D,
 STEP, VALVE_E_HALF, VALVE_E_FULL, SUPPLY_LO, SUPPLY_HI, ENCODER_RES) = range(39)
N_PRM = 39

# ------------------------------------------------------------------ opt: options (ints)
(ARM, ALPHA_MODE, SWITCH_DAMPING, TENSION_ONLY, TAU1_PRINTED, M11_PRINTED, PRESSURE_CLIP,
 METHOD, VALVE, VALVE_LAG, DELAY_STEPS, ENCODER_NOISE) = range(12)
N_OPT = 12
ARM_ABS_SIN, ARM_CONST, ARM_ABS_COS = 0, 1, 2
ALPHA_COS_HIP, ALPHA_COS_KNEE, ALPHA_CONST = 0, 1, 2
RK4, SIE = 0, 1

# ------------------------------------------------------------------ st: plant state
(Q_HIP, Q_KNEE, W_HIP, W_KNEE,              # joint angles [rad], velocities [rad/s]
 PV_A_HIP, PV_B_HIP, PV_A_KNEE, PV_B_KNEE,  # valve output pressures now [bar]
 LAST_DP_HIP, LAST_DP_KNEE,                 # command held over the last step [bar]
 RISE_HIP, RISE_KNEE,                       # 1.0 while that ΔP last rose (switched damping)
 LINE_POS) = range(13)                      # next slot of the transport delay line
N_ST = 13
#: Fields of :func:`diagnostics`, in order.
DIAGNOSTICS = ("pressure_a_hip", "pressure_b_hip", "pressure_a_knee", "pressure_b_knee",
               "force_a_hip", "force_b_hip", "force_a_knee", "force_b_knee",
               "pair_torque_hip", "pair_torque_knee", "alpha", "effort_hip", "effort_knee",
               "stop_torque_hip", "stop_torque_knee")
N_DIAGNOSTICS = 15

_HALF_PI = 0.5 * math.pi


# ================================================================== PMA pair (eq. 1-7)

@njit
def clip(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit
def muscle_pressures(prm, opt, p0a, p0b, dp):
    """Eq. 1: (Pa, Pb) = (P0a + ΔP, P0b − ΔP) [bar], clipped to ``pressure_clip_bar`` if set."""
    pa, pb = p0a + dp, p0b - dp
    if opt[PRESSURE_CLIP]:
        pa, pb = clip(pa, prm[CLIP_LO], prm[CLIP_HI]), clip(pb, prm[CLIP_LO], prm[CLIP_HI])
    return pa, pb


@njit
def contraction(r, theta, dtheta):
    """Eq. 4: (xa, xb, ẋa, ẋb) [m, m/s]."""
    return r * (_HALF_PI + theta), r * (_HALF_PI - theta), r * dtheta, -r * dtheta


@njit
def muscle_force(p, p_damping, x, dx, f0, f1, k0, k1, b0, b1):
    """Eq. 3 (massless): F = f(P) − k(P) x − b(P) ẋ [N], positive = tension; f = f0 + f1 P,
    k = k0 + k1 P, b = b0 + b1 P evaluated at ``p_damping`` (= P but for the printed τ1)."""
    return f0 + f1 * p - (k0 + k1 * p) * x - (b0 + b1 * p_damping) * dx


@njit
def damping_coefficients(prm, opt, rising):
    """(b0a, b1a, b0b, b1b): muscle a inflates and b deflates (``fixed``, or ``switch`` while
    ΔP rises); with ``switch`` and a falling ΔP the other way round."""
    if opt[SWITCH_DAMPING] and not rising:
        return prm[B0_DEFL], prm[B1_DEFL], prm[B0_INFL], prm[B1_INFL]
    return prm[B0_INFL], prm[B1_INFL], prm[B0_DEFL], prm[B1_DEFL]


@njit
def muscle_forces(prm, opt, p0b, theta, dtheta, pa, pb, rising):
    """(Fa, Fb) [N] of one pair at angle θ, velocity θ̇ and pressures (Pa, Pb).

    ``tau1_sign: paper`` evaluates muscle b's damping at 2·P0b − Pb (= P0b + ΔP), what the
    printed τ1 (+b1b ẋb) implies; ``tension_only`` clips pushing forces to 0."""
    xa, xb, dxa, dxb = contraction(prm[R], theta, dtheta)
    b0a, b1a, b0b, b1b = damping_coefficients(prm, opt, rising)
    pb_damping = 2.0 * p0b - pb if opt[TAU1_PRINTED] else pb
    fa = muscle_force(pa, pa, xa, dxa, prm[F0], prm[F1], prm[K0], prm[K1], b0a, b1a)
    fb = muscle_force(pb, pb_damping, xb, dxb, prm[F0], prm[F1], prm[K0], prm[K1], b0b, b1b)
    if opt[TENSION_ONLY]:
        fa, fb = max(fa, 0.0), max(fb, 0.0)
    return fa, fb


@njit
def moment_arm(prm, opt, theta):
    """Moment arm [m]: r|sin θ| (eq. 5-6, default), r (``const``), r|cos θ| (``abs_cos``)."""
    if opt[ARM] == ARM_ABS_SIN:
        return prm[R] * abs(math.sin(theta))
    if opt[ARM] == ARM_ABS_COS:
        return prm[R] * abs(math.cos(theta))
    return prm[R]


@njit
def pair_torque(prm, opt, p0b, theta, dtheta, pa, pb, rising):
    """Eq. 5-6, full form: τJ = τa − τb = (Fa − Fb)·arm(θ) [N·m] (knee: before α)."""
    fa, fb = muscle_forces(prm, opt, p0b, theta, dtheta, pa, pb, rising)
    return (fa - fb) * moment_arm(prm, opt, theta)


@njit
def pair_torque_affine(prm, opt, p0a, p0b, theta, dtheta, rising):
    """Eq. 7: (τ0, τ1) with τJ = τ0 + τ1 ΔP (no clip, no tension_only).  τ1 has −b1b ẋb
    (corrected) or the printed +b1b ẋb (``tau1_sign: paper``)."""
    xa, xb, dxa, dxb = contraction(prm[R], theta, dtheta)
    b0a, b1a, b0b, b1b = damping_coefficients(prm, opt, rising)
    arm = moment_arm(prm, opt, theta)
    k0, k1, f1 = prm[K0], prm[K1], prm[F1]
    tau0 = (f1 * (p0a - p0b) - k0 * (xa - xb) - k1 * (p0a * xa - p0b * xb)
            - (b0a + b1a * p0a) * dxa + (b0b + b1b * p0b) * dxb) * arm
    sign_b = 1.0 if opt[TAU1_PRINTED] else -1.0
    tau1 = (2.0 * f1 - k1 * (xa + xb) - b1a * dxa + sign_b * b1b * dxb) * arm
    return tau0, tau1


@njit
def alpha(prm, opt, q_hip, q_knee):
    """Eq. 11-12: knee transmission α = α0 + α1 cos θ_j (j = hip or knee) or α0 [-]."""
    if opt[ALPHA_MODE] == ALPHA_COS_HIP:
        return prm[ALPHA0] + prm[ALPHA1] * math.cos(q_hip)
    if opt[ALPHA_MODE] == ALPHA_COS_KNEE:
        return prm[ALPHA0] + prm[ALPHA1] * math.cos(q_knee)
    return prm[ALPHA0]


@njit
def stop_torque(theta, dtheta, lower, upper, stiffness, damping):
    """Penalty joint stop [N·m]: spring + damper beyond a limit, only pushing back into the
    range (the damper never pulls the joint into the stop); 0 inside the range."""
    if theta > upper:
        return min(stiffness * (upper - theta) - damping * dtheta, 0.0)
    if theta < lower:
        return max(stiffness * (lower - theta) - damping * dtheta, 0.0)
    return 0.0


@njit
def stop_torques(prm, q_hip, q_knee, w_hip, w_knee):
    """(hip, knee) stop torques [N·m]."""
    return (stop_torque(q_hip, w_hip, prm[HIP_LO], prm[HIP_UP], prm[STOP_K], prm[STOP_D]),
            stop_torque(q_knee, w_knee, prm[KNEE_LO], prm[KNEE_UP], prm[STOP_K], prm[STOP_D]))


@njit
def actuator_torques(prm, opt, q_hip, q_knee, w_hip, w_knee, pressures, rise_hip, rise_knee):
    """(τ_hip, τ_knee) = (τh, α·τk) at the joints [N·m] (eq. 8-12), pressures =
    (Pa hip, Pb hip, Pa knee, Pb knee) [bar]."""
    th = pair_torque(prm, opt, prm[P0B_HIP], q_hip, w_hip, pressures[0], pressures[1], rise_hip)
    tk = pair_torque(prm, opt, prm[P0B_KNEE], q_knee, w_knee, pressures[2], pressures[3], rise_knee)
    return th, alpha(prm, opt, q_hip, q_knee) * tk


# ================================================================== two-link leg (eq. 13)
#
# Paper coordinates ψ: anatomical ψ1 = θ1 − π/2, ψ2 = −θ2 (s = −1); paper ψ = θ (s = +1).
# M_θ = T M_ψ T and N_θ = T N_ψ with T = diag(1, s).

@njit
def to_psi(prm, q_hip, q_knee, w_hip, w_knee):
    """Joint angles θ (and velocities) -> paper coordinates (ψ1, ψ2, ψ̇1, ψ̇2)."""
    s = prm[SIGN]
    return q_hip + prm[PSI1_OFFSET], s * q_knee, w_hip, s * w_knee


@njit
def mass_matrix_psi(prm, opt, psi2):
    """(M11, M12, M22) of eq. 13 [kg·m²]: k1 = m2 l2² + I2, k2 = m2 a1 l2 cos ψ2,
    M11 = k1 + 2 k2 + m2 a1² + m1 l1² + I1 (Lagrangian; printed: k1 + k2 + ...),
    M12 = k1 + k2, M22 = k1."""
    m2, a1, l2 = prm[M2], prm[A1], prm[L2]
    k1 = m2 * l2 ** 2 + prm[I2]
    k2 = m2 * a1 * l2 * math.cos(psi2)
    n_k2 = 1.0 if opt[M11_PRINTED] else 2.0
    m11 = k1 + n_k2 * k2 + m2 * a1 ** 2 + prm[M1] * prm[L1] ** 2 + prm[I1]
    return m11, k1 + k2, k1


@njit
def coriolis_psi(prm, psi2, dpsi1, dpsi2):
    """Velocity part of N [N·m]: (−h ψ̇2² − 2h ψ̇1 ψ̇2, h ψ̇1²), h = m2 a1 l2 sin ψ2."""
    h = prm[M2] * prm[A1] * prm[L2] * math.sin(psi2)
    return -h * dpsi2 ** 2 - 2.0 * h * dpsi1 * dpsi2, h * dpsi1 ** 2


@njit
def mass_matrix(prm, opt, q_knee):
    """(M11, M12, M22) in joint coordinates (M12 multiplied by s)."""
    m11, m12, m22 = mass_matrix_psi(prm, opt, prm[SIGN] * q_knee)
    return m11, prm[SIGN] * m12, m22


@njit
def bias_torques(prm, q_hip, q_knee, w_hip, w_knee):
    """N_θ = T (C(ψ, ψ̇) + G(ψ)) in joint coordinates [N·m], gravity G(ψ) =
    (g[(m2 a1 + m1 l1) cos ψ1 + m2 l2 cos(ψ1+ψ2)], g m2 l2 cos(ψ1+ψ2))."""
    psi1, psi2, dpsi1, dpsi2 = to_psi(prm, q_hip, q_knee, w_hip, w_knee)
    c1, c2 = coriolis_psi(prm, psi2, dpsi1, dpsi2)
    c12, g = math.cos(psi1 + psi2), prm[GRAVITY]
    g1 = g * ((prm[M2] * prm[A1] + prm[M1] * prm[L1]) * math.cos(psi1) + prm[M2] * prm[L2] * c12)
    g2 = g * prm[M2] * prm[L2] * c12
    return c1 + g1, prm[SIGN] * (c2 + g2)


@njit
def joint_accelerations(prm, opt, q_hip, q_knee, w_hip, w_knee, tau_hip, tau_knee):
    """θ̈ [rad/s²] from M_θ θ̈ = τ − N_θ (2×2 solve by Cramer's rule)."""
    m11, m12, m22 = mass_matrix(prm, opt, q_knee)
    n1, n2 = bias_torques(prm, q_hip, q_knee, w_hip, w_knee)
    r1 = tau_hip - n1
    r2 = tau_knee - n2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@njit
def leg_accelerations(prm, opt, q_hip, q_knee, w_hip, w_knee, pressures, rise_hip, rise_knee):
    """θ̈ [rad/s²] of the leg driven by both pairs at ``pressures`` and held by the stops."""
    ta_hip, ta_knee = actuator_torques(prm, opt, q_hip, q_knee, w_hip, w_knee, pressures,
                                       rise_hip, rise_knee)
    ts_hip, ts_knee = stop_torques(prm, q_hip, q_knee, w_hip, w_knee)
    return joint_accelerations(prm, opt, q_hip, q_knee, w_hip, w_knee,
                               ta_hip + ts_hip, ta_knee + ts_knee)


@njit
def kinetic_energy(prm, opt, q_hip, q_knee, w_hip, w_knee):
    """½ ψ̇ᵀ M(ψ) ψ̇ [J]."""
    _, psi2, dpsi1, dpsi2 = to_psi(prm, q_hip, q_knee, w_hip, w_knee)
    m11, m12, m22 = mass_matrix_psi(prm, opt, psi2)
    return 0.5 * (m11 * dpsi1 ** 2 + 2.0 * m12 * dpsi1 * dpsi2 + m22 * dpsi2 ** 2)


@njit
def potential_energy(prm, q_hip, q_knee):
    """g[m1 l1 sin ψ1 + m2(a1 sin ψ1 + l2 sin(ψ1+ψ2))] [J] (muscles' elastic energy not included)."""
    psi1, psi2, _, _ = to_psi(prm, q_hip, q_knee, 0.0, 0.0)
    return prm[GRAVITY] * (prm[M1] * prm[L1] * math.sin(psi1)
                           + prm[M2] * (prm[A1] * math.sin(psi1) + prm[L2] * math.sin(psi1 + psi2)))


# ================================================================== integrators

@njit
def rk4_step(prm, opt, q_hip, q_knee, w_hip, w_knee, p_start, p_mid, p_end, rise_hip, rise_knee):
    """Classical RK4 over one step h = prm[STEP] with the muscle pressures at the start,
    middle and end of the step (equal for a held ΔP): the new (q_hip, q_knee, w_hip, w_knee)."""
    h = prm[STEP]
    a1, a2 = leg_accelerations(prm, opt, q_hip, q_knee, w_hip, w_knee, p_start, rise_hip, rise_knee)
    qb1, qb2 = q_hip + 0.5 * h * w_hip, q_knee + 0.5 * h * w_knee
    wb1, wb2 = w_hip + 0.5 * h * a1, w_knee + 0.5 * h * a2
    b1, b2 = leg_accelerations(prm, opt, qb1, qb2, wb1, wb2, p_mid, rise_hip, rise_knee)
    qc1, qc2 = q_hip + 0.5 * h * wb1, q_knee + 0.5 * h * wb2
    wc1, wc2 = w_hip + 0.5 * h * b1, w_knee + 0.5 * h * b2
    c1, c2 = leg_accelerations(prm, opt, qc1, qc2, wc1, wc2, p_mid, rise_hip, rise_knee)
    qd1, qd2 = q_hip + h * wc1, q_knee + h * wc2
    wd1, wd2 = w_hip + h * c1, w_knee + h * c2
    d1, d2 = leg_accelerations(prm, opt, qd1, qd2, wd1, wd2, p_end, rise_hip, rise_knee)
    h6 = h / 6.0
    return (q_hip + h6 * (w_hip + 2.0 * (wb1 + wc1) + wd1), q_knee + h6 * (w_knee + 2.0 * (wb2 + wc2) + wd2),
            w_hip + h6 * (a1 + 2.0 * (b1 + c1) + d1), w_knee + h6 * (a2 + 2.0 * (b2 + c2) + d2))


@njit
def sie_step(prm, opt, q_hip, q_knee, w_hip, w_knee, p_start, rise_hip, rise_knee):
    """Semi-implicit (symplectic) Euler: velocity first, then position with the new velocity."""
    h = prm[STEP]
    a1, a2 = leg_accelerations(prm, opt, q_hip, q_knee, w_hip, w_knee, p_start, rise_hip, rise_knee)
    w1, w2 = w_hip + h * a1, w_knee + h * a2
    return q_hip + h * w1, q_knee + h * w2, w1, w2


# ================================================================== plant tick

@njit
def rising(last_dp, dp, rose_before):
    """Switched damping: a muscle inflates while its pressure rises, i.e. while ΔP last rose;
    an unchanged command keeps the previous choice."""
    if dp != last_dp:
        return dp > last_dp
    return rose_before


@njit
def valve_responses(p, u, e):
    """Exact first-order lag of the four muscles: pressures after a time t from ``p`` towards
    the held commands ``u``, e = exp(−t/τ)."""
    return (u[0] + (p[0] - u[0]) * e, u[1] + (p[1] - u[1]) * e,
            u[2] + (p[2] - u[2]) * e, u[3] + (p[3] - u[3]) * e)


@njit
def ideal_pressures(prm, opt, dp_hip, dp_knee):
    """Eq. 1 of both pairs: (Pa hip, Pb hip, Pa knee, Pb knee) [bar]."""
    pa_h, pb_h = muscle_pressures(prm, opt, prm[P0A_HIP], prm[P0B_HIP], dp_hip)
    pa_k, pb_k = muscle_pressures(prm, opt, prm[P0A_KNEE], prm[P0B_KNEE], dp_knee)
    return pa_h, pb_h, pa_k, pb_k


@njit
def supply_commands(prm, dp_hip, dp_knee):
    """Commanded muscle pressures (eq. 1) clipped to what the supply can deliver."""
    lo, hi = prm[SUPPLY_LO], prm[SUPPLY_HI]
    return (clip(prm[P0A_HIP] + dp_hip, lo, hi), clip(prm[P0B_HIP] - dp_hip, lo, hi),
            clip(prm[P0A_KNEE] + dp_knee, lo, hi), clip(prm[P0B_KNEE] - dp_knee, lo, hi))


@njit
def transport_delay(st, line, opt, u):
    """The command that entered the line ``DELAY_STEPS`` steps ago (a ring of whole steps);
    ``u`` enters now.  No delay: ``u``."""
    if opt[DELAY_STEPS] == 0:
        return u
    i = int(st[LINE_POS])
    out = (line[i, 0], line[i, 1], line[i, 2], line[i, 3])
    for j in range(4):
        line[i, j] = u[j]
    st[LINE_POS] = (i + 1) % opt[DELAY_STEPS]
    return out


@njit
def step_pressures(st, line, prm, opt, dp_hip, dp_knee):
    """Muscle pressures (Pa hip, Pb hip, Pa knee, Pb knee) [bar] at the start, middle and end
    of the step with ΔP held over it; advances the valve state.

    Rig valves: supply clip, transport delay, then the exact first-order lag of each muscle
    towards its delayed command (no lag: the delayed command over the whole step).  Ideal
    plant: eq. 1 over the whole step."""
    if not opt[VALVE]:
        p = ideal_pressures(prm, opt, dp_hip, dp_knee)
        return p, p, p
    u = transport_delay(st, line, opt, supply_commands(prm, dp_hip, dp_knee))
    if not opt[VALVE_LAG]:
        return u, u, u
    start = (st[PV_A_HIP], st[PV_B_HIP], st[PV_A_KNEE], st[PV_B_KNEE])
    return (start, valve_responses(start, u, prm[VALVE_E_HALF]),
            valve_responses(start, u, prm[VALVE_E_FULL]))


@njit
def plant_step(st, line, prm, opt, dp_hip, dp_knee):
    """One plant step with ΔP (hip, knee) [bar] held over it (ZOH): updates ``st`` (and the
    delay line) and returns the new (q_hip, q_knee, w_hip, w_knee).  A non-finite new state
    is returned but not stored (the caller reports the divergence from the old one)."""
    rise_h = rising(st[LAST_DP_HIP], dp_hip, st[RISE_HIP] != 0.0)
    rise_k = rising(st[LAST_DP_KNEE], dp_knee, st[RISE_KNEE] != 0.0)
    p_start, p_mid, p_end = step_pressures(st, line, prm, opt, dp_hip, dp_knee)
    if opt[VALVE]:
        st[PV_A_HIP], st[PV_B_HIP], st[PV_A_KNEE], st[PV_B_KNEE] = p_end
    q1, q2, w1, w2 = st[Q_HIP], st[Q_KNEE], st[W_HIP], st[W_KNEE]
    if opt[METHOD] == RK4:
        x = rk4_step(prm, opt, q1, q2, w1, w2, p_start, p_mid, p_end, rise_h, rise_k)
    else:
        x = sie_step(prm, opt, q1, q2, w1, w2, p_start, rise_h, rise_k)
    st[LAST_DP_HIP], st[LAST_DP_KNEE] = dp_hip, dp_knee
    st[RISE_HIP], st[RISE_KNEE] = (1.0 if rise_h else 0.0), (1.0 if rise_k else 0.0)
    total = x[0] + x[1] + x[2] + x[3]
    if total - total == 0.0:   # finite (inf or NaN anywhere makes this NaN)
        st[Q_HIP], st[Q_KNEE], st[W_HIP], st[W_KNEE] = x
    return x


@njit
def encoder_reading(prm, opt, q, noise):
    """An encoder's angle [rad]: the true angle plus the noise sample (if the encoder is
    noisy), rounded to the nearest count (if it has a resolution)."""
    if opt[ENCODER_NOISE]:
        q = q + noise
    res = prm[ENCODER_RES]
    if res > 0.0:
        q = round(q / res) * res
    return q


@njit
def pressures_now(st, prm, opt):
    """Muscle pressures now [bar]: the valve outputs, or eq. 1 of the last ΔP."""
    if opt[VALVE]:
        return st[PV_A_HIP], st[PV_B_HIP], st[PV_A_KNEE], st[PV_B_KNEE]
    return ideal_pressures(prm, opt, st[LAST_DP_HIP], st[LAST_DP_KNEE])


@njit
def diagnostics(st, prm, opt):
    """The fields of :data:`DIAGNOSTICS` at the plant state ``st``: pressures [bar], muscle
    forces [N], pair torques [N·m] (knee before α), α, actuator torques at the joints (the
    JointState effort) [N·m], stop torques [N·m]."""
    q1, q2, w1, w2 = st[Q_HIP], st[Q_KNEE], st[W_HIP], st[W_KNEE]
    p = pressures_now(st, prm, opt)
    rise_h, rise_k = st[RISE_HIP] != 0.0, st[RISE_KNEE] != 0.0
    fa_h, fb_h = muscle_forces(prm, opt, prm[P0B_HIP], q1, w1, p[0], p[1], rise_h)
    fa_k, fb_k = muscle_forces(prm, opt, prm[P0B_KNEE], q2, w2, p[2], p[3], rise_k)
    effort_h, effort_k = actuator_torques(prm, opt, q1, q2, w1, w2, p, rise_h, rise_k)
    ts_h, ts_k = stop_torques(prm, q1, q2, w1, w2)
    return (p[0], p[1], p[2], p[3], fa_h, fb_h, fa_k, fb_k,
            pair_torque(prm, opt, prm[P0B_HIP], q1, w1, p[0], p[1], rise_h),
            pair_torque(prm, opt, prm[P0B_KNEE], q2, w2, p[2], p[3], rise_k),
            alpha(prm, opt, q1, q2), effort_h, effort_k, ts_h, ts_k)


# ================================================================== compiled loops

@njit
def replay_steps(st, line, prm, opt, dp_hip, dp_knee, out):
    """Open-loop run: step k holds (dp_hip[k], dp_knee[k]); ``out[0]`` = the start state,
    ``out[k + 1]`` the state after step k ((n + 1, 4)).  Returns the number of steps done
    (fewer than n if the state diverged)."""
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = st[Q_HIP], st[Q_KNEE], st[W_HIP], st[W_KNEE]
    for k in range(dp_hip.shape[0]):
        x = plant_step(st, line, prm, opt, dp_hip[k], dp_knee[k])
        total = x[0] + x[1] + x[2] + x[3]
        if total - total != 0.0:
            return k
        out[k + 1, 0], out[k + 1, 1], out[k + 1, 2], out[k + 1, 3] = x
    return dp_hip.shape[0]


@njit
def diagnostics_along(st, line, prm, opt, dp_hip, dp_knee, every, out):
    """:func:`diagnostics` before step k for k = 0, every, 2·every, ... of an open-loop run
    (rows of ``out``, (ceil(n / every), N_DIAGNOSTICS)); returns the final state."""
    j = 0
    for k in range(dp_hip.shape[0]):
        if k % every == 0:
            d = diagnostics(st, prm, opt)
            for i in range(N_DIAGNOSTICS):
                out[j, i] = d[i]
            j += 1
        plant_step(st, line, prm, opt, dp_hip[k], dp_knee[k])
    return st[Q_HIP], st[Q_KNEE], st[W_HIP], st[W_KNEE]
