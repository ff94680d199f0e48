"""exo_sim.model against MODEL.md sections 1-3 and 5: equations, structure, statics, energy."""

import math
import os

import numpy as np
import pytest

from exo_rig.config import load_config, with_overrides
from exo_sim.model import Model
from exo_sim.plant import Plant, PlantDiverged

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = load_config(os.path.join(ROOT, "config", "default.yaml"))
D = math.radians

# unforced and undamped: muscles and stops off, gravity on
UNFORCED = {f"model.pma.{k}": 0.0 for k in (
    "f0_n", "f1_n_per_bar", "k0_n_per_m", "k1_n_per_m_bar", "b0_inflation_n_s_per_m",
    "b1_inflation_n_s_per_m_bar", "b0_deflation_n_s_per_m", "b1_deflation_n_s_per_m_bar")}
UNFORCED.update({"model.joint_limits.stop_stiffness_n_m_per_rad": 0.0,
                 "model.joint_limits.stop_damping_n_m_s_per_rad": 0.0})


def model(**overrides):
    return Model(with_overrides(CFG, overrides).model) if overrides else Model(CFG.model)


def energy_drift(cfg, seconds=10.0):
    """Max |E − E0| over the run, relative to the peak kinetic energy; RK4/SIE per cfg."""
    plant = Plant(cfg)
    mdl = plant.model
    plant.reset((D(60.0), D(45.0)))
    e0 = mdl.total_energy(plant.q, plant.dq)
    drift = peak_ke = 0.0
    for _ in range(int(round(seconds / plant.step_s))):
        plant.step(0.0, 0.0)
        drift = max(drift, abs(mdl.total_energy(plant.q, plant.dq) - e0))
        peak_ke = max(peak_ke, mdl.kinetic_energy(plant.q, plant.dq))
    return drift / peak_ke, peak_ke


# ------------------------------------------------------------------ energy

def test_energy_conserved_unforced_undamped_rk4():
    rel, peak = energy_drift(with_overrides(CFG, UNFORCED))
    assert peak > 1.0  # a real swing (several J), not a leg at rest
    assert rel < 1e-9


def test_energy_conserved_paper_convention_and_heavy_shank():
    for extra in ({"model.convention": "paper"}, {"model.links.m2_kg": 23.0}):
        rel, _ = energy_drift(with_overrides(CFG, {**UNFORCED, **extra}), seconds=3.0)
        assert rel < 1e-9, extra


def test_literal_m11_visibly_breaks_energy():
    rel, _ = energy_drift(with_overrides(CFG, {**UNFORCED, "model.mass_matrix": "paper"}))
    assert rel > 1e-3


def test_sie_energy_bounded_but_inexact():
    rel, _ = energy_drift(with_overrides(CFG, {**UNFORCED, "integrator.method": "sie"}))
    assert 1e-6 < rel < 0.05  # symplectic: bounded jitter of order 0.2 %, far above RK4


# ------------------------------------------------------------------ mass matrix, Coriolis

def test_mass_matrix_symmetric_positive_definite_and_values():
    for m2 in (2.3, 23.0):
        mdl = model(**{"model.links.m2_kg": m2})
        eigs = []
        for th2 in np.linspace(-math.pi, math.pi, 721):
            (m11, m12), (m21, m22) = mdl.mass_matrix((0.3, th2))
            assert m12 == m21
            eigs.append(np.linalg.eigvalsh([[m11, m12], [m21, m22]]).min())
        assert min(eigs) > 0.15  # MODEL.md: 0.155 (2.3 kg) / 0.157 (23 kg)
    (m11, m12), (_, m22) = model().mass_matrix((0.0, 0.0))
    assert m11 == pytest.approx(1.3936 + 0.4306, abs=1e-4)
    assert m12 == pytest.approx(-(0.3375 + 0.2153), abs=1e-4)  # s = -1 (anatomical)
    assert m22 == pytest.approx(0.3375, abs=1e-4)


def test_literal_m11_indefinite_with_printed_shank_mass():
    mdl = model(**{"model.links.m2_kg": 23.0, "model.mass_matrix": "paper"})
    (m11, m12), (_, m22) = mdl.mass_matrix_psi((0.0, 0.0))
    assert np.linalg.eigvalsh([[m11, m12], [m12, m22]]).min() < -0.04  # MODEL.md: -0.049


def christoffel_error(mdl, rng, n=200, eps=1e-6):
    """Max |C(ψ, ψ̇) − Σ Γ_ijk ψ̇j ψ̇k| with Γ from central differences of M(ψ)."""
    worst = 0.0
    for _ in range(n):
        psi = rng.uniform(-math.pi, math.pi, 2)
        dpsi = rng.uniform(-5.0, 5.0, 2)
        dm = []
        for k in range(2):
            e = np.zeros(2)
            e[k] = eps
            dm.append((np.array(mdl.mass_matrix_psi(psi + e)) - np.array(mdl.mass_matrix_psi(psi - e))) / (2 * eps))
        c = np.zeros(2)
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    c[i] += 0.5 * (dm[k][i, j] + dm[j][i, k] - dm[i][j, k]) * dpsi[j] * dpsi[k]
        worst = max(worst, np.max(np.abs(c - np.array(mdl.coriolis_psi(psi, dpsi)))))
    return worst


def test_coriolis_equals_christoffel_symbols_of_m():
    rng = np.random.default_rng(1)
    assert christoffel_error(model(), rng) < 1e-6
    # the printed M11 is not the M of the printed Coriolis terms (MODEL.md I-2: ~1.4 N m)
    assert christoffel_error(model(**{"model.mass_matrix": "paper"}), rng) > 0.1


def test_gravity_is_gradient_of_potential():
    mdl = model()
    eps = 1e-6
    for q in ((D(45.0), D(70.0)), (D(-5.0), D(5.0)), (1.2, -0.7)):
        g = mdl.gravity_torques(q)
        for i in range(2):
            qp, qm = list(q), list(q)
            qp[i] += eps
            qm[i] -= eps
            assert g[i] == pytest.approx((mdl.potential_energy(qp) - mdl.potential_energy(qm)) / (2 * eps), abs=1e-6)
    # MODEL.md 1.6 anatomical form G1 = g[(m1l1 + m2a1) sin θ1 + m2l2 sin(θ1 − θ2)], G2 = −g m2l2 sin(θ1 − θ2)
    q = (0.7, 1.1)
    g1, g2 = mdl.gravity_torques(q)
    assert g1 == pytest.approx(15.5232 * math.sin(q[0]) + 4.3953 * math.sin(q[0] - q[1]), rel=1e-9)
    assert g2 == pytest.approx(-4.3953 * math.sin(q[0] - q[1]), rel=1e-9)


# ------------------------------------------------------------------ PMA pair

def test_full_pair_torque_equals_tau0_plus_tau1_dp():
    rng = np.random.default_rng(2)
    for overrides in ({}, {"model.moment_arm": "const"}, {"model.damping": "switch"},
                      {"model.tau1_sign": "paper"},
                      {"model.nominal_pressure_bar.hip.a": 5.0, "model.nominal_pressure_bar.knee.b": 4.5}):
        mdl = model(**overrides)
        worst = 0.0
        for _ in range(500):
            joint = ("hip", "knee")[rng.integers(2)]
            th, dth, dp = rng.uniform(-1.5, 1.5), rng.uniform(-5, 5), rng.uniform(-3, 3)
            rising = bool(rng.integers(2))
            t0, t1 = mdl.pair_torque_affine(joint, th, dth, rising)
            worst = max(worst, abs(mdl.pair_torque(joint, th, dth, dp, rising) - (t0 + t1 * dp)))
        assert worst < 1e-10, overrides  # round-off (MODEL.md: 1.4e-13 N m)


def test_printed_tau1_sign_is_a_small_difference():
    corrected, printed = model(), model(**{"model.tau1_sign": "paper"})
    diff = max(abs(corrected.pair_torque_affine("hip", th, dth)[1]
                   - printed.pair_torque_affine("hip", th, dth)[1]) * 3.0
               for th in np.linspace(-1.5, 1.5, 31) for dth in (-2.0, 2.0))
    assert 0.0 < diff < 2e-3  # MODEL.md I-3: <= 1e-3 N m, numerically irrelevant


def test_zero_pair_torque_at_zero_angle_with_abs_sin():
    mdl = model()
    for dth in (-3.0, 0.0, 2.0):
        for dp in (-3.0, 0.0, 4.0):
            assert mdl.pair_torque("hip", 0.0, dth, dp) == 0.0
            assert mdl.pair_torque("knee", 0.0, dth, dp) == 0.0
    assert model(**{"model.moment_arm": "const"}).pair_torque("hip", 0.0, 0.0, 1.0) == pytest.approx(84.0, abs=0.1)


def test_static_torque_table():
    """MODEL.md section 3 (θ̇ = 0, P0 = 4 bar, |sin| arm, knee before α)."""
    mdl = model()
    table = {(-30, "hip", -3): -58.8, (-30, "hip", 3): 193.1, (45, "hip", -3): -320.6, (45, "hip", 3): 35.7,
             (70, "knee", -4): -610.2, (70, "knee", 4): 21.3, (20, "knee", 4): 84.3, (5, "hip", 3): 20.0}
    for (deg, joint, dp), tau in table.items():
        assert mdl.pair_torque(joint, D(deg), 0.0, dp) == pytest.approx(tau, abs=0.06)


def test_linearised_pair_coefficients():
    """τJ ≈ m(θ)[84.0 ΔP − 256.5 θ − 36.2 θ̇] (MODEL.md 1.4)."""
    mdl = model(**{"model.moment_arm": "const"})
    r = mdl.config.pma.pulley_radius_m
    assert mdl.pair_torque("hip", 0.0, 0.0, 1.0) / r == pytest.approx(84.0 / r, rel=1e-3)
    assert (mdl.pair_torque("hip", 0.01, 0.0, 0.0) / 0.01) == pytest.approx(-256.5, rel=1e-3)
    assert (mdl.pair_torque("hip", 0.0, 0.01, 0.0) / 0.01) == pytest.approx(-36.2, rel=2e-3)


def test_tension_only_clips_pushing_forces():
    mdl, push = model(), model(**{"model.tension_only": True})
    fa, fb = mdl.muscle_forces("hip", 0.0, 0.0, dp=0.0)
    assert min(fa, fb) > 0  # P0 = 4 bar > 3.51 bar: both pull at rest (I-8)
    fa, fb = mdl.muscle_forces("hip", 0.3, 0.0, dp=3.5)  # Pb = 0.5 bar: b would push
    assert fb < 0.0
    assert push.muscle_forces("hip", 0.3, 0.0, dp=3.5) == (fa, 0.0)


def test_pressures_and_clip():
    assert model().muscle_pressures("knee", 1.5) == (5.5, 2.5)
    assert model(**{"model.pressure_clip_bar": [0.0, 6.0]}).muscle_pressures("hip", 2.5) == (6.0, 1.5)


def test_switch_damping_picks_sets_by_direction():
    mdl = model(**{"model.damping": "switch"})
    pma = mdl.config.pma
    infl = (pma.b0_inflation_n_s_per_m, pma.b1_inflation_n_s_per_m_bar)
    defl = (pma.b0_deflation_n_s_per_m, pma.b1_deflation_n_s_per_m_bar)
    assert mdl.damping_coefficients(True) == (infl, defl)
    assert mdl.damping_coefficients(False) == (defl, infl)
    assert model().damping_coefficients(False) == (infl, defl)  # fixed


def test_alpha_modes():
    q = (0.4, 1.0)
    assert model().alpha(q) == math.cos(0.4)
    assert model(**{"model.alpha.mode": "cos_knee"}).alpha(q) == math.cos(1.0)
    assert model(**{"model.alpha.mode": "const", "model.alpha.alpha0": 1.0}).alpha(q) == 1.0


# ------------------------------------------------------------------ statics

def test_static_delta_p_against_gravity():
    mdl = model()
    dph, dpk = mdl.static_delta_p((D(45.0), D(70.0)))
    assert dph == pytest.approx(2.55, abs=0.01) and dpk == pytest.approx(3.76, abs=0.01)
    dph, dpk = mdl.static_delta_p((D(-5.0), D(5.0)))
    assert dph == pytest.approx(-0.56, abs=0.01) and dpk == pytest.approx(0.37, abs=0.01)
    assert math.isnan(mdl.static_delta_p((0.0, 0.5))[0])  # no authority at θ = 0 with |sin|
    # the printed f1 needs hundreds of bar (I-4)
    dph, dpk = model(**{"model.pma.f1_n_per_bar": 5.6}).static_delta_p((D(45.0), D(70.0)))
    assert dph > 200 and dpk > 300


def test_static_delta_p_holds_the_plant_still():
    plant = Plant(CFG)
    q0 = (D(45.0), D(70.0))
    dp = plant.model.static_delta_p(q0)
    plant.reset(q0)
    for _ in range(2000):
        plant.step(*dp)
    assert max(abs(plant.q[0] - q0[0]), abs(plant.q[1] - q0[1])) < 1e-9


def test_static_angle_without_gravity_is_18_8_deg_per_bar():
    for arm in ("abs_sin", "const", "abs_cos"):
        cfg = with_overrides(CFG, {"model.gravity_m_per_s2": 0.0, "model.moment_arm": arm})
        plant = Plant(cfg)
        plant.reset((0.2, -0.2))
        for _ in range(16000):  # 8 s: settled
            plant.step(1.0, -0.5)
        assert math.degrees(plant.q[0]) == pytest.approx(18.8, abs=0.05), arm
        assert math.degrees(plant.q[1]) == pytest.approx(-9.4, abs=0.05), arm
        assert max(abs(w) for w in plant.dq) < 1e-6


# ------------------------------------------------------------------ stops, literal model

def test_joint_stop_is_push_only():
    mdl = model()
    hi, lo = D(90.0), D(-90.0)
    assert mdl.stop_torques((hi - 1e-3, 0.0), (5.0, 0.0)) == (0.0, 0.0)  # inside: nothing
    t1, _ = mdl.stop_torques((hi + 0.01, 0.0), (1.0, 0.0))
    assert t1 == pytest.approx(-2000 * 0.01 - 40 * 1.0)
    t1, _ = mdl.stop_torques((hi + 0.01, 0.0), (-5.0, 0.0))  # leaving fast: damper would pull
    assert t1 == 0.0
    _, t2 = mdl.stop_torques((0.0, lo - 0.02), (0.0, -1.0))
    assert t2 == pytest.approx(2000 * 0.02 + 40 * 1.0)
    _, t2 = mdl.stop_torques((0.0, lo - 0.02), (0.0, 3.0))
    assert t2 == 0.0


def test_paper_literal_diverges_early():
    plant = Plant(load_config(os.path.join(ROOT, "config", "paper_literal.yaml")))
    with pytest.raises(PlantDiverged):
        while plant.t_s < 0.5:
            plant.step(0.0, 0.0)
    assert plant.t_s < 0.1  # MODEL.md I-5: diverges after about 0.05 s
