"""exo_sim.plant: the plant step is classical RK4 / semi-implicit Euler of the model's
equations (checked against an independent numpy integrator), stepping, stops."""

import itertools
import math
import os

import numpy as np
import pytest

from exo_rig.config import load_config, with_overrides
from exo_sim.model import Model
from exo_sim.plant import Plant

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = load_config(os.path.join(ROOT, "config", "default.yaml"))
D = math.radians


def reference_rk4(mdl, x, dp, h, rising):
    """One classical RK4 step of Model.accelerations (the readable equations)."""
    def f(s):
        a = mdl.accelerations(s[:2], s[2:], dp, rising)
        return np.array([s[2], s[3], a[0], a[1]])
    x = np.array(x, dtype=float)
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


OPTIONS = list(itertools.product(
    ("abs_sin", "const", "abs_cos"), ("anatomical", "paper"), ("lagrangian", "paper"),
    ("fixed", "switch"), (False, True), ("cos_hip", "cos_knee", "const"), ("corrected", "paper"),
    (None, [0.5, 7.0])))


@pytest.mark.parametrize("arm, conv, mass, damp, tension, alpha, tau1, clip", OPTIONS)
def test_plant_step_is_rk4_of_the_model(arm, conv, mass, damp, tension, alpha, tau1, clip):
    cfg = with_overrides(CFG, {"model.moment_arm": arm, "model.convention": conv, "model.mass_matrix": mass,
                               "model.damping": damp, "model.tension_only": tension, "model.alpha.mode": alpha,
                               "model.alpha.alpha0": 0.2, "model.pressure_clip_bar": clip,
                               "model.tau1_sign": tau1})
    mdl = Model(cfg.model)
    plant = Plant(cfg)
    h = plant.step_s
    rng = np.random.default_rng(abs(hash((arm, conv, mass, damp, tension, alpha, tau1, str(clip)))) % 2**32)
    states = [rng.uniform([-1.4, -1.4, -4, -4], [1.4, 1.4, 4, 4]) for _ in range(3)]
    states += [(D(91.0), D(-92.0), 3.0, -2.0), (D(91.0), D(-92.0), -6.0, 6.0)]  # in the stops
    for x in states:
        dp = tuple(rng.uniform(-3.8, 3.8, 2))
        plant.reset(x[:2], x[2:])
        plant.step(*dp)   # from ΔP = 0: a muscle inflates if its ΔP rose (switched damping)
        got = np.array(plant.state)
        want = reference_rk4(mdl, x, dp, h, (dp[0] > 0.0, dp[1] > 0.0))
        assert np.all(np.abs(got - want) <= 1e-12 * (1.0 + np.abs(want))), (x, got - want)


def test_sie_step_matches_reference_model():
    mdl = Model(CFG.model)
    plant = Plant(CFG, method="sie")
    h = plant.step_s
    x, dp = (0.3, 0.9, 1.0, -2.0), (1.2, -0.4)
    a = mdl.accelerations(x[:2], x[2:], dp)
    w = (x[2] + h * a[0], x[3] + h * a[1])
    want = (x[0] + h * w[0], x[1] + h * w[1], w[0], w[1])
    plant.reset(x[:2], x[2:])
    plant.step(*dp)
    assert np.allclose(plant.state, want, rtol=1e-13, atol=1e-13)


def test_reset_time_and_state():
    plant = Plant(CFG)
    assert plant.joint_names == ("hip", "knee")
    assert plant.q == CFG.experiment.initial_position_deg.rad and plant.dq == (0.0, 0.0)
    assert plant.t_s == 0.0 and plant.rig_active is False
    for _ in range(10):
        plant.step(0.0, 0.0)
    assert plant.tick == 10 and plant.t_s == 10 * 0.0005
    plant.reset((0.1, 0.2), (0.3, 0.4), t_s=2.0)
    assert (plant.q, plant.dq, plant.t_s, plant.tick) == ((0.1, 0.2), (0.3, 0.4), 2.0, 0)
    assert all(type(v) is float for v in plant.q + plant.dq)
    assert plant.measured_position() == plant.q


def test_hanging_leg_swings_passively_then_is_held():
    """MODEL.md I-7: the leg near 0 is a lightly damped pendulum (ΔP = 0 for t < 5 s)."""
    plant = Plant(CFG)
    hip = []
    while plant.t_s < 5.0:
        plant.step(0.0, 0.0)
        hip.append(plant.q[0])
    assert max(hip) > 0.0 > min(hip)  # crosses the hanging posture
    assert max(abs(v) for v in hip) < D(6.0)


def test_diagnostics_consistent_with_model():
    plant = Plant(CFG)
    plant.reset((0.5, 1.0), (0.2, -0.3))
    plant.step(1.5, -2.0)
    d = plant.diagnostics()
    mdl = plant.model
    q, dq = plant.q, plant.dq
    assert d["delta_p_bar"] == (1.5, -2.0)
    assert d["pressure_a_bar"] == (5.5, 2.0) and d["pressure_b_bar"] == (2.5, 6.0)
    assert d["force_a_n"][0] == mdl.muscle_forces("hip", q[0], dq[0], 1.5)[0]
    assert d["pair_torque_n_m"][1] == pytest.approx(mdl.pair_torque("knee", q[1], dq[1], -2.0), rel=1e-12)
    assert d["alpha"] == math.cos(q[0])
    assert d["effort_n_m"] == pytest.approx(mdl.actuator_torques(q, dq, (1.5, -2.0)), rel=1e-12)
    assert d["stop_torque_n_m"] == (0.0, 0.0)
    assert d["pair_torque_n_m"][0] == pytest.approx(
        (d["force_a_n"][0] - d["force_b_n"][0]) * mdl.moment_arm(q[0]), rel=1e-12)


@pytest.mark.parametrize("joint, side", [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)])
def test_joint_stop_limits_penetration_and_never_pulls(joint, side):
    """Hit a stop at 10 rad/s from the limit itself (default model, muscles on)."""
    plant = Plant(CFG)
    limit = side * D(90.0)
    q0, dq0 = [0.0, 0.0], [0.0, 0.0]
    q0[joint], dq0[joint] = limit, side * 10.0
    plant.reset(q0, dq0)
    depth = 0.0
    came_back = False
    for _ in range(2000):
        plant.step(0.0, 0.0)
        beyond = side * (plant.q[joint] - limit)  # > 0: inside the stop
        depth = max(depth, beyond)
        stop = plant.diagnostics()["stop_torque_n_m"][joint]
        assert side * stop <= 0.0  # it only ever pushes back into the range
        if beyond <= 0.0:
            assert stop == 0.0
            came_back = came_back or depth > 0.0
    assert 0.0 < depth < D(4.0)  # about 2.8 deg at the hip, 0.8 deg at the knee
    assert came_back  # bounces back out, does not stick to the wall


def test_sie_and_rk4_agree_roughly():
    cfgs = with_overrides(CFG, {"integrator.method": "sie"})
    a, b = Plant(CFG), Plant(cfgs)
    worst = 0.0
    for k in range(8000):
        dp = (2.0 * math.sin(k * 0.001), 3.0 * math.sin(k * 0.0013))
        a.step(*dp)
        b.step(*dp)
        worst = max(worst, abs(a.q[0] - b.q[0]), abs(a.q[1] - b.q[1]))
    assert D(1e-4) < worst < D(0.2)  # MODEL.md: SIE errors of about 0.03-0.05 deg


def test_warm_up_leaves_the_plant_and_its_noise_draws_untouched():
    """warm_up() runs the per-tick path on a twin: the warmed plant then gives the same
    encoder readings (seeded noise included) and states, tick for tick, as a cold one."""
    cfg = with_overrides(CFG, {"rig.enabled": True, "rig.encoder.noise_std_rad": 1e-3})
    cold, warm = Plant(cfg), Plant(cfg)
    warm.warm_up()
    for k in range(50):
        dp = (0.5 * math.sin(0.1 * k), -0.3)
        assert warm.measured_position() == cold.measured_position()
        assert warm.diagnostics() == cold.diagnostics()
        warm.step(*dp)
        cold.step(*dp)
    assert warm.measured_position() == cold.measured_position() and warm.t_s == cold.t_s
