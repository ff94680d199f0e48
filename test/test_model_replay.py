"""exo_sim.replay: exact reproduction of a closed loop, ZOH, step convergence, batch replay."""

import math
import os

import numpy as np
import pytest

from exo_rig.config import ConfigError, load_config, with_overrides
from exo_sim.plant import Plant
from exo_sim.replay import batch_replay, replay

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = load_config(os.path.join(ROOT, "config", "default.yaml"))
RIG = load_config(os.path.join(ROOT, "config", "rig.yaml"))


def closed_loop(cfg, seconds, rig=None):
    """The paper's sinusoid tracked on the plant's measured angles by the discrete PSMC of
    MODEL.md 1.7 (a test fixture, not the controller package); returns per-tick (t, q, ΔP)
    as arrays, ΔP = 0 before the start."""
    plant = Plant(cfg, rig=rig)
    h = plant.step_s
    ref = cfg.reference.sinusoid
    gains = (cfg.controller.joints.hip, cfg.controller.joints.knee)
    a, da, last = [0.0, 0.0], [0.0, 0.0], [None, None]
    ts, qs, us = [], [], []
    for _ in range(int(round(seconds / h))):
        t, q = plant.t_s, plant.measured_position()
        u = [0.0, 0.0]
        if t >= ref.start_s:
            for i, (j, g) in enumerate(zip((ref.hip, ref.knee), gains)):
                K, B, L, H, F = g.K_bar_per_rad, g.B_bar_s_per_rad, g.L_bar_per_rad_s, g.H_s, g.F_bar
                phase = 2 * math.pi * (t - ref.start_s) / ref.period_s
                qd = math.radians(j.center_deg - j.amplitude_deg * math.cos(phase))
                qd0, q0 = last[i] or (qd, q[i])
                sigma = qd - q[i] + H * ((qd - qd0) - (q[i] - q0)) / h
                star = (B + K * h + L * h * h) / (H + h) * sigma + (K * H - B + L * H * h) / (H + h) * da[i] + L * a[i]
                u[i] = max(-F, min(F, star))
                da[i] = (h * u[i] + B * da[i] - L * h * a[i]) / (B + K * h + L * h * h)
                a[i] += h * da[i]
                last[i] = (qd, q[i])
        ts.append(t)
        qs.append(plant.q)
        us.append(u)
        plant.step(u[0], u[1])
    return np.array(ts), np.array(qs), np.array(us)


def test_fixture_tracks_like_model_md(recorded):
    """Sanity check of the recording: steady tracking error well below 1 deg (MODEL.md: 0.31/0.36 RMS)."""
    t, q, u = recorded
    ref = CFG.reference.sinusoid
    m = t >= 10.0
    for i, j in enumerate((ref.hip, ref.knee)):
        qd = np.radians(j.center_deg - j.amplitude_deg * np.cos(2 * np.pi * (t[m] - ref.start_s) / ref.period_s))
        assert np.degrees(np.sqrt(np.mean((q[m, i] - qd) ** 2))) < 0.45


@pytest.fixture(scope="module")
def recorded():
    return closed_loop(CFG, 12.0)


def test_replay_reproduces_closed_loop_exactly(recorded):
    t, q, u = recorded
    r = replay(CFG, t, u, q[0])
    assert r.q_rad.shape == q.shape and r.t_s[0] == t[0] and r.t_s[-1] == t[-1]
    assert np.array_equal(r.q_rad, q)  # bit for bit
    assert np.array_equal(r.t_s, t)


def test_replay_reproduces_rig_closed_loop_exactly():
    t, q, u = closed_loop(RIG, 7.0)  # valve lag/delay, encoder, parameter mismatch
    assert np.array_equal(replay(RIG, t, u, q[0], rig=True).q_rad, q)
    nominal = replay(RIG, t, u, q[0])  # the nominal model sees the same command differently
    assert np.max(np.abs(nominal.q_rad - q)) > math.radians(0.5)


def test_rk4_step_converged(recorded):
    """Replay at Ts and Ts/10 (same ZOH samples): within 1e-5 deg (MODEL.md: 2.5e-6)."""
    t, q, u = recorded
    fine = replay(CFG, t, u, q[0], step_s=CFG.integrator.step_s / 10)
    coarse = replay(CFG, t, u, q[0])
    assert np.array_equal(fine.t_s[::10], coarse.t_s) or np.allclose(fine.t_s[::10], coarse.t_s, atol=1e-12)
    err = np.degrees(np.max(np.abs(fine.q_rad[::10] - coarse.q_rad)))
    assert err < 1e-5


def test_replay_of_slower_samples_is_close(recorded):
    """ΔP sampled at 2 ms and held: small differences (MODEL.md: 0.021/0.025 deg RMS)."""
    t, q, u = recorded
    r = replay(CFG, t[::4], u[::4], q[0], t_end_s=t[-1])
    assert np.array_equal(r.t_s, t)
    rms = np.degrees(np.sqrt(np.mean((r.q_rad - q) ** 2, axis=0)))
    assert np.all(rms < 0.05) and np.all(rms > 0.0)


def test_zoh_uses_latest_sample_at_or_before_each_step():
    ts = np.array([0.0, 0.0021, 0.004])  # not on the 0.5 ms grid
    dp = np.array([[0.5, -0.5], [1.0, 2.0], [-1.0, 0.0]])
    r = replay(CFG, ts, dp, (0.2, 0.3), t_end_s=0.006)
    plant = Plant(CFG)
    plant.reset((0.2, 0.3))
    for k in range(12):
        tk = k * 0.0005
        i = 0 if tk < 0.0021 else (1 if tk < 0.004 else 2)
        plant.step(*dp[i])
        assert tuple(r.q_rad[k + 1]) == plant.q
    assert len(r.t_s) == 13


def test_replay_from_nonzero_start_time():
    ts = 3.0 + np.arange(10) * 0.0005
    r = replay(CFG, ts, np.ones((10, 2)), (0.1, 0.1), (0.5, 0.0))
    assert r.t_s[0] == 3.0 and tuple(r.dq_rad_s[0]) == (0.5, 0.0) and len(r.t_s) == 10


def test_replay_input_checks():
    with pytest.raises(ValueError):
        replay(CFG, [0.0, 1.0], [[0.0, 0.0]], (0, 0))
    with pytest.raises(ValueError):
        replay(CFG, [1.0, 0.0], [[0.0, 0.0], [0.0, 0.0]], (0, 0))


# ------------------------------------------------------------------ batch

SETS = [{"model.pma.f1_n_per_bar": 540.0},
        {"model.pma.k0_n_per_m": 23500.0, "model.alpha.alpha0": 0.1, "model.alpha.alpha1": 0.9},
        {"pma.b0_inflation_n_s_per_m": 4200.0, "links.m2_kg": 2.6},
        {}]


def test_batch_equals_single_replay(recorded):
    t, q, u = (a[:12000] for a in recorded)  # 6 s, including the control start at 5 s
    b = batch_replay(CFG, SETS, t, u, q[0])
    assert b.q_rad.shape == (4, len(t), 2) and b.dq_rad_s.shape == (4, len(t), 2)
    for i, p in enumerate(SETS):
        cfg = with_overrides(CFG, {(k if k.startswith("model.") else "model." + k): v for k, v in p.items()})
        r = replay(cfg, t, u, q[0])
        assert np.max(np.abs(b.q_rad[i] - r.q_rad)) < 1e-12
        assert np.max(np.abs(b.dq_rad_s[i] - r.dq_rad_s)) < 1e-9
    assert np.max(np.abs(b.q_rad[0] - b.q_rad[3])) > 1e-4  # members really differ


def test_batch_array_form_stride_and_per_member_initial_state(recorded):
    t, q, u = (a[:4000] for a in recorded)
    f1 = np.array([530.0, 560.0, 590.0])
    q0 = np.array([[0.1, 0.2], [0.0, 0.3], [-0.1, 0.1]])
    b = batch_replay(CFG, {"model.pma.f1_n_per_bar": f1}, t, u, q0, output_stride=10)
    assert b.q_rad.shape == (3, 400, 2) and np.array_equal(b.t_s, t[::10])
    for i in range(3):
        r = replay(with_overrides(CFG, {"model.pma.f1_n_per_bar": f1[i]}), t, u, q0[i])
        assert np.max(np.abs(b.q_rad[i] - r.q_rad[::10])) < 1e-12


def test_batch_with_switch_damping(recorded):
    cfg = with_overrides(CFG, {"model.damping": "switch"})
    t, q, u = (a[10000:12000] for a in recorded)  # commands changing direction
    b = batch_replay(cfg, [{"model.pma.f1_n_per_bar": 550.0}], t, u, q[0])
    r = replay(with_overrides(cfg, {"model.pma.f1_n_per_bar": 550.0}), t, u, q[0])
    assert np.max(np.abs(b.q_rad[0] - r.q_rad)) < 1e-12


def test_batch_refuses_non_numeric_or_invalid_parameters():
    t, u = np.arange(3) * 0.0005, np.zeros((3, 2))
    with pytest.raises(ConfigError, match="numeric model parameters"):
        batch_replay(CFG, [{"model.moment_arm": "const"}], t, u, (0, 0))
    with pytest.raises(ConfigError, match="model.links.m2_kg: must be > 0"):
        batch_replay(CFG, [{"model.links.m2_kg": -1.0}], t, u, (0, 0))
