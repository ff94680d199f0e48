"""`exo identify` and exo_tools.identify: least squares on the replay residuals."""
import json
import math

import numpy as np
import pytest
from test_validate_fixtures import default_bag, default_config, rig_bag, rig_config, short_arrays  # noqa: F401

from exo_rig.config import JOINT_NAMES, effective_model, load_config, with_overrides
from exo_rig.contract import JOINT_NAMES
from exo_sim.replay import replay
from exo_tools import cli
from exo_tools.identify import IdentifyError, RunData, flatten_config, identify, replay_members, resolve_params
from exo_tools.validate import load_run, to_run_data


def run_cli(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# ----------------------------------------------------------------------------- replay engine


@pytest.mark.parametrize("over,rig", [
    ({}, False),
    ({"model.damping": "switch"}, False),
    ({"integrator.method": "sie"}, False),
    ({}, True),                                          # valve lag 30 ms + delay 3 ms
    ({"model.damping": "switch", "integrator.method": "sie"}, True),
    ({"rig.valve.time_constant_s": 0.0}, True),          # delay only
])
def test_member_replay_equals_exo_sim_replay(short_arrays, rig_config, over, rig):
    t, q, dq, dp = short_arrays
    cfg = with_overrides(rig_config, over)
    ref = replay(cfg, t, dp, q[0], dq[0], rig=rig)
    run = RunData(t, q, t, dp, tuple(q[0]), tuple(dq[0]))
    flat = flatten_config(cfg, rig)
    sim = replay_members(flat, [{}], [run], valve=rig)[0][0]
    assert np.array_equal(sim, ref.q_rad[:t.size])         # bit for bit


def test_member_overrides_equal_with_overrides(short_arrays, default_config):
    t, q, dq, dp = short_arrays
    run = RunData(t, q, t, dp, tuple(q[0]), tuple(dq[0]))
    mem = {"model.pma.f1_n_per_bar": 530.0, "model.alpha.alpha0": 0.05}
    sim = replay_members(default_config, [mem, {}], [run, run])
    ref = replay(with_overrides(default_config, mem), t, dp, q[0], dq[0])
    assert np.array_equal(sim[0][0], ref.q_rad[:t.size]) and np.array_equal(sim[0][1], sim[0][0])
    assert not np.array_equal(sim[1][0], sim[0][0])
    bad = replay_members(default_config, [{"model.pma.k0_n_per_m": -1.0}], [run])
    assert bad == [None]


# ----------------------------------------------------------------------------- parameter names


def test_aliases_and_dotted_keys(default_config):
    specs, warnings = resolve_params(["f1", "model.pma.k0_n_per_m", "pma.pulley_radius_m"], default_config)
    assert [s.keys for s in specs] == [("model.pma.f1_n_per_bar",), ("model.pma.k0_n_per_m",),
                                       ("model.pma.pulley_radius_m",)]
    assert specs[0].start == default_config.model.pma.f1_n_per_bar and warnings == []


def test_both_damping_coefficients_become_their_sum(default_config):
    specs, warnings = resolve_params(["f1", "b0_inflation", "b0d"], default_config)
    assert [s.name for s in specs] == ["f1", "b0_sum"]
    s = specs[1]
    p = default_config.model.pma
    assert s.start == pytest.approx(p.b0_inflation_n_s_per_m + p.b0_deflation_n_s_per_m)
    d = s.assign(7000.0)
    assert d["model.pma.b0_inflation_n_s_per_m"] + d["model.pma.b0_deflation_n_s_per_m"] == pytest.approx(7000.0)
    assert d["model.pma.b0_inflation_n_s_per_m"] / d["model.pma.b0_deflation_n_s_per_m"] == pytest.approx(
        p.b0_inflation_n_s_per_m / p.b0_deflation_n_s_per_m)
    assert any("I-11" in w and "sum" in w for w in warnings)
    _, w1 = resolve_params(["b0i"], default_config)
    assert any("only the sum" in w for w in w1)


def test_identifiability_warnings_and_refusals(default_config):
    _, w = resolve_params(["k1", "b1_sum", "alpha0"], default_config)
    assert sum("I-4" in x for x in w) == 2 and any("I-9" in x for x in w)
    with pytest.raises(IdentifyError, match="f0 cancels"):
        resolve_params(["f0"], default_config)
    with pytest.raises(IdentifyError, match="transport delay"):
        resolve_params(["rig.valve.transport_delay_s"], default_config)
    with pytest.raises(IdentifyError, match="unknown parameter 'stiffness'"):
        resolve_params(["stiffness"], default_config)
    with pytest.raises(IdentifyError, match="no parameters"):
        resolve_params([], default_config)
    specs, _ = resolve_params(["valve_tau"], default_config)   # config has no lag: start at a guess
    assert specs[0].start > 0 and "started at" in specs[0].note


def test_flatten_folds_rig_overrides(rig_config):
    flat = flatten_config(rig_config)
    assert flat.model == effective_model(rig_config, True) and dict(flat.rig.model_overrides) == {}
    assert flatten_config(rig_config, rig=False) is rig_config


# ----------------------------------------------------------------------------- identification


def test_identify_rig_bag_recovers_the_rig_parameters(rig_bag, rig_config, capsys, tmp_path):
    """The acceptance test: a 12 s rig bag (valve lag, encoder quantisation, parameter
    mismatch), fitted from the nominal default config with the valve lag as an unknown."""
    out_cfg = tmp_path / "fitted.yaml"
    rc, out, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f1,k0,b0_sum,valve_tau",
                           "--out-config", str(out_cfg), "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert "iteration" in err and "cost" in err and "f1=" in err          # progress on stderr
    truth = effective_model(rig_config, True).pma                       # the rig's model_overrides
    p = s["parameters"]
    assert p["f1"]["estimate"] == pytest.approx(truth.f1_n_per_bar, rel=0.02)
    assert p["k0"]["estimate"] == pytest.approx(truth.k0_n_per_m, rel=0.02)
    assert p["b0_sum"]["estimate"] == pytest.approx(
        truth.b0_inflation_n_s_per_m + truth.b0_deflation_n_s_per_m, rel=0.03)
    # the first-order lag absorbs the 3 ms transport delay that the fit holds at 0
    v = rig_config.rig.valve
    assert p["valve_tau"]["estimate"] == pytest.approx(v.time_constant_s + v.transport_delay_s, rel=0.1)
    for name in p:
        assert p[name]["std_error"] > 0 and math.isfinite(p[name]["std_error"])
        assert p[name]["std_error_ar1"] >= p[name]["std_error"]
    c = s["correlation"]
    assert c["f1"]["k0"] == pytest.approx(c["k0"]["f1"]) and c["f1"]["f1"] == pytest.approx(1.0)
    before, after = s["rms_error_deg"]["before"], s["rms_error_deg"]["after"]
    for j in JOINT_NAMES:
        assert before[j] > 0.5
        assert after[j] < 0.5 * before[j]                                 # measured: 60x smaller
        assert s["bags"][0]["rms_error_deg"]["after"][j] == pytest.approx(after[j])
    assert s["status"] == "converged" and s["valve_dynamics"] is True
    assert s["wall_time_s"] > 0   # how fast: bench/bench_replay.py
    # the written config reproduces the rig through `exo replay`
    fitted = load_config(out_cfg)
    assert fitted.rig.enabled and fitted.rig.valve.time_constant_s == pytest.approx(p["valve_tau"]["estimate"])
    assert fitted.model.pma.f1_n_per_bar == pytest.approx(p["f1"]["estimate"])
    rc, out, err = run_cli(capsys, "replay", str(rig_bag), "--config", str(out_cfg), "--json")
    assert rc == 0, err
    rep = json.loads(out)
    for j in JOINT_NAMES:
        assert rep["joints"][j]["rms_error_deg"] == pytest.approx(after[j], rel=1e-6)


def test_negligible_parameter_gives_warnings(rig_bag, capsys):
    rc, out, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f1,k1", "--end", "3",
                           "--max-iterations", "4", "--json")
    assert rc == 0, err
    s = json.loads(out)
    w = " ".join(s["warnings"])
    assert "I-4" in w and "poorly identified" in w
    k1 = s["parameters"]["k1"]
    assert k1["std_error"] > 10 * k1["start"]          # k1 of Table I is lost in the noise
    assert "lower bound" in w or k1["rel_std_error"] > 1.0


def test_redundant_parameters_are_flagged(rig_bag, capsys):
    # r enters only as r·f1, r²·k0, r²·b: with those three it is exactly redundant
    rc, out, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f1,k0,b0_sum,r", "--end", "2",
                           "--max-iterations", "2", "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert s["cond_jtj"] is None or s["cond_jtj"] > 1e8
    w = " ".join(s["warnings"])
    assert "poorly conditioned" in w and "strongly correlated" in w
    assert abs(s["correlation"]["f1"]["r"]) > 0.99


def test_two_names_for_one_key_are_refused(default_config):
    with pytest.raises(IdentifyError, match="both set model.pma.b0_inflation_n_s_per_m"):
        resolve_params(["b0_sum", "b0_inflation"], default_config)


def test_time_limit_returns_the_best_so_far(rig_bag, capsys, tmp_path):
    rc, out, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f1,k0", "--end", "3",
                           "--max-time", "0.001", "--json", "--out-config", str(tmp_path / "f.yaml"),
                           "--out-format", "base")
    assert rc == 0, err
    s = json.loads(out)
    assert s["status"].startswith("time limit") and "time limit" in err
    assert s["out_config"]["format"] == "base"
    text = (tmp_path / "f.yaml").read_text()
    assert "base: " in text and "f1_n_per_bar" in text
    fitted = load_config(tmp_path / "f.yaml")
    assert fitted.model.pma.f1_n_per_bar == pytest.approx(s["parameters"]["f1"]["estimate"])


def test_base_format_writes_the_fit_into_the_rig_overrides_that_would_shadow_it(rig_bag, capsys, tmp_path):
    from exo_rig.config import default_config_path

    out = tmp_path / "f.yaml"
    rc, text, err = run_cli(capsys, "identify", str(rig_bag), "--config", default_config_path("rig.yaml"),
                            "--params", "f1", "--end", "3", "--max-iterations", "2", "--json",
                            "--out-config", str(out), "--out-format", "base")
    assert rc == 0, err
    s = json.loads(text)
    f1 = s["parameters"]["f1"]["estimate"]
    assert s["out_config"]["format"] == "base"
    fitted = load_config(out)
    assert fitted.rig.model_overrides["pma.f1_n_per_bar"] == pytest.approx(f1)
    assert effective_model(fitted, True).pma.f1_n_per_bar == pytest.approx(f1)


def test_several_bags_are_stacked(rig_bag, default_bag, default_config):
    runs = [to_run_data(load_run(rig_bag, end_s=3.0)), to_run_data(load_run(default_bag, end_s=3.0))]
    res = identify(default_config, runs, ["f1"], max_iterations=3)
    assert res.rms_before_rad.shape == (2, 2) and res.n_residuals == 2 * 2 * 6001
    # the default bag is fitted exactly at the start value: all of the error is in the rig bag
    assert res.rms_before_rad[1].max() < 1e-12


def test_identify_cli_errors(rig_bag, tmp_path, capsys):
    rc, _, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f0")
    assert rc == 2 and "f0" in err and "not identifiable" in err
    rc, _, err = run_cli(capsys, "identify", str(rig_bag), "--params", "f1,nonsense")
    assert rc == 2 and "nonsense" in err
    rc, _, err = run_cli(capsys, "identify", str(tmp_path / "missing"))
    assert rc == 2 and "no such bag" in err
    rc, _, err = run_cli(capsys, "identify", str(rig_bag), "--out-config", str(tmp_path / "x.txt"))
    assert rc == 2 and ".yaml" in err
    d = tmp_path / "empty"
    d.mkdir()
    rc, _, err = run_cli(capsys, "identify", str(d))
    assert rc == 2 and "not a bag" in err
