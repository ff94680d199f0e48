"""exo_sim.plant rig extensions (MODEL.md section 6): valves, encoders, parameter mismatch."""

import math
import os

import numpy as np
import pytest

from exo_rig.config import load_config, with_overrides
from exo_sim.plant import Plant

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = load_config(os.path.join(ROOT, "config", "default.yaml"))
RIG = load_config(os.path.join(ROOT, "config", "rig.yaml"))
IDEAL_RIG = {"rig.valve.time_constant_s": 0.0, "rig.valve.transport_delay_s": 0.0,
             "rig.encoder.counts_per_rev": 0, "rig.model_overrides": {}}


def rig(**overrides):
    return with_overrides(RIG, {**IDEAL_RIG, **overrides})


def test_rig_switching():
    assert not Plant(CFG).rig_active and Plant(RIG).rig_active
    assert Plant(CFG, rig=True).rig_active and not Plant(RIG, rig=False).rig_active
    assert Plant(RIG).model_config.pma.f1_n_per_bar == 540.0
    assert Plant(RIG, rig=False).model_config == RIG.model
    assert Plant(RIG).model.alpha((0.0, 0.0)) == pytest.approx(1.0)
    assert Plant(RIG).model.alpha((math.pi / 3, 0.0)) == pytest.approx(0.1 + 0.9 * 0.5)


def test_ideal_rig_equals_nominal_bitwise():
    a, b = Plant(CFG), Plant(rig(), rig=True)
    for k in range(3000):
        dp = (2.9 * math.sin(k * 0.004), -3.9 * math.cos(k * 0.003))
        a.step(*dp)
        b.step(*dp)
        assert a.state == b.state


@pytest.mark.parametrize("method", ["rk4", "sie"])
def test_valve_lag_and_delay_step_response(method):
    tau, delay, h = 0.03, 0.003, 0.0005
    cfg = with_overrides(rig(**{"rig.valve.time_constant_s": tau, "rig.valve.transport_delay_s": delay}),
                         {"integrator.method": method})
    plant = Plant(cfg)
    n_delay = round(delay / h)
    for k in range(1, 400):
        plant.step(1.0, -2.0)  # command step at t = 0
        pa_hip, pa_knee = plant.diagnostics()["pressure_a_bar"]
        pb_hip, _ = plant.diagnostics()["pressure_b_bar"]
        rise = 0.0 if k <= n_delay else 1.0 - math.exp(-(k - n_delay) * h / tau)
        assert pa_hip == pytest.approx(4.0 + rise, abs=1e-12)
        assert pb_hip == pytest.approx(4.0 - rise, abs=1e-12)
        assert pa_knee == pytest.approx(4.0 - 2.0 * rise, abs=1e-12)
        if k * h == pytest.approx(delay + tau):
            assert pa_hip - 4.0 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)  # 63 %


def test_valve_lag_slows_the_leg():
    fast, slow = Plant(CFG), Plant(rig(**{"rig.valve.time_constant_s": 0.05}), rig=True)
    q0 = CFG.experiment.initial_position_deg.rad[0]
    for _ in range(100):  # 50 ms after a 2 bar step
        fast.step(2.0, 0.0)
        slow.step(2.0, 0.0)
    assert 0.0 < slow.q[0] - q0 < 0.5 * (fast.q[0] - q0)


def test_supply_clipping():
    plant = Plant(rig(**{"rig.valve.supply_max_bar": 7.0}), rig=True)
    plant.step(4.0, -4.0)
    d = plant.diagnostics()
    assert d["pressure_a_bar"] == (7.0, 0.0) and d["pressure_b_bar"] == (0.0, 7.0)
    plant.step(-0.5, 0.5)
    assert plant.diagnostics()["pressure_a_bar"] == (3.5, 4.5)


def test_encoder_quantisation():
    plant = Plant(rig(**{"rig.encoder.counts_per_rev": 4096}), rig=True)
    res = 2 * math.pi / 4096
    assert math.degrees(res) == pytest.approx(0.088, abs=1e-3)
    for k in range(500):
        plant.step(1.5 * math.sin(k * 0.01), 0.5)
        m = plant.measured_position()
        for mi, qi in zip(m, plant.q):
            assert abs(mi - qi) <= res / 2 + 1e-15
            assert abs(mi / res - round(mi / res)) < 1e-9
        assert plant.measured_position() == m  # one sample per tick


def test_encoder_noise_is_seeded():
    def run(seed):
        p = Plant(rig(**{"rig.encoder.noise_std_rad": 1e-3, "rig.encoder.seed": seed}), rig=True)
        meas, noise = [], []
        for _ in range(400):
            p.step(0.3, 0.3)
            meas.append(p.measured_position())
            noise += [m - q for m, q in zip(meas[-1], p.q)]
        return meas, noise, p
    a, noise, plant = run(7)
    b, _, _ = run(7)
    c, _, _ = run(8)
    assert a == b and a != c
    assert 0.8e-3 < float(np.std(noise)) < 1.2e-3 and abs(float(np.mean(noise))) < 2e-4
    plant.reset()  # reseeds: the same samples again
    again = []
    for _ in range(400):
        plant.step(0.3, 0.3)
        again.append(plant.measured_position())
    assert again == a


def test_rig_config_changes_the_response():
    nominal, real = Plant(RIG, rig=False), Plant(RIG)
    for _ in range(4000):
        nominal.step(1.0, 1.0)
        real.step(1.0, 1.0)
    assert abs(nominal.q[0] - real.q[0]) > math.radians(0.2)
