"""exo_rig.config: loading, base merge, validation messages, dump/overrides round trips."""

import glob
import math
import os

import pytest

from exo_rig.config import (
    ConfigError,
    config_from_dict,
    config_to_dict,
    dump_config,
    effective_model,
    load_config,
    model_with_overrides,
    parse_override,
    with_overrides,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT = os.path.join(ROOT, "config", "default.yaml")
SHIPPED = ([DEFAULT, os.path.join(ROOT, "config", "paper_literal.yaml"),
            os.path.join(ROOT, "config", "rig.yaml")]
           + sorted(glob.glob(os.path.join(ROOT, "config", "variants", "*.yaml"))))


def variant(tmp_path, text, name="x.yaml"):
    """A variant file in tmp_path on top of the shipped default."""
    p = tmp_path / name
    p.write_text(f"base: {DEFAULT}\n{text}")
    return str(p)


def refused(path, *fragments):
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    msg = str(exc.value)
    for f in fragments:
        assert f in msg, msg
    return msg


# ------------------------------------------------------------------ shipped files

@pytest.mark.parametrize("path", SHIPPED, ids=os.path.basename)
def test_shipped_configs_load(path):
    cfg = load_config(path)
    assert cfg.integrator.step_s > 0


def test_default_values_are_model_md_defaults():
    c = load_config(DEFAULT)
    m = c.model
    assert (m.convention, m.mass_matrix, m.moment_arm, m.damping, m.tau1_sign, m.tension_only) == \
        ("anatomical", "lagrangian", "abs_sin", "fixed", "corrected", False)
    assert m.pma.f1_n_per_bar == 560.0 and m.links.m2_kg == 2.3
    assert (m.links.l1_m, m.links.l2_m) == (0.24, 0.195)
    assert m.nominal_pressure_bar.hip.a == m.nominal_pressure_bar.knee.b == 4.0
    assert (m.alpha.mode, m.alpha.alpha0, m.alpha.alpha1) == ("cos_hip", 0.0, 1.0)
    assert m.joint_limits.hip.upper_rad == math.pi / 2
    assert c.integrator.method == "rk4" and c.integrator.step_s == 0.0005
    assert not c.rig.enabled
    assert c.controller.joints.hip.F_bar == 3.0 and c.controller.joints.knee.F_bar == 4.0
    ref = c.reference.params
    assert c.reference.type == "sinusoid" and ref.period_s == 4.0 and ref.start_s == 5.0
    assert (ref.hip.center_deg, ref.hip.amplitude_deg, ref.knee.center_deg, ref.knee.amplitude_deg) == \
        (20.0, 25.0, 37.5, 32.5)
    assert c.experiment.initial_position_deg.rad == (math.radians(-5.0), math.radians(5.0))
    assert c.reference.gait.data_path is None  # the project's own copy of the gait data
    assert isinstance(m.links.m1_kg, float) and isinstance(c.rig.encoder.counts_per_rev, int)


def test_paper_literal_keeps_printed_values():
    m = load_config(os.path.join(ROOT, "config", "paper_literal.yaml")).model
    assert (m.pma.f1_n_per_bar, m.links.m2_kg, m.mass_matrix, m.convention, m.tau1_sign) == \
        (5.6, 23.0, "paper", "paper", "paper")
    assert m.pma.k0_n_per_m == 22800.0  # inherited from default


def test_rig_file_and_effective_model():
    c = load_config(os.path.join(ROOT, "config", "rig.yaml"))
    assert c.rig.enabled and c.rig.encoder.counts_per_rev == 4096
    assert 0.01 <= c.rig.valve.time_constant_s <= 0.1 and c.rig.valve.transport_delay_s > 0
    rig_m = effective_model(c)
    assert rig_m.pma.f1_n_per_bar != c.model.pma.f1_n_per_bar
    assert rig_m.alpha != c.model.alpha
    assert effective_model(c, rig=False) == c.model


# ------------------------------------------------------------------ base merge

def test_variant_overrides_only_its_differences(tmp_path):
    c = load_config(variant(tmp_path, "model:\n  links:\n    m2_kg: 3.0\n"))
    d = load_config(DEFAULT)
    assert c.model.links.m2_kg == 3.0
    assert c.model.links.m1_kg == d.model.links.m1_kg and c.controller == d.controller


def test_base_chain_and_relative_paths(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.yaml").write_text(f"base: {DEFAULT}\nintegrator:\n  method: sie\n")
    (tmp_path / "sub" / "ref.csv").write_text("t_s,hip_deg,knee_deg\n0,0,0\n")
    (tmp_path / "sub" / "b.yaml").write_text(
        "base: ../a.yaml\nreference:\n  type: csv\n  csv:\n    path: ref.csv\n")
    c = load_config(str(tmp_path / "sub" / "b.yaml"))
    assert c.integrator.method == "sie"
    assert c.reference.params.path == str(tmp_path / "sub" / "ref.csv")


def test_unknown_key_in_override_names_override_file(tmp_path):
    p = variant(tmp_path, "model:\n  links:\n    m3_kg: 1.0\n", "over.yaml")
    refused(p, "over.yaml", "model.links.m3_kg", "unknown key")


def test_error_names_the_file_that_set_the_value(tmp_path):
    (tmp_path / "base.yaml").write_text(open(DEFAULT).read().replace("m2_kg: 2.3 ", "m2_kg: -1 "))
    (tmp_path / "top.yaml").write_text("base: base.yaml\nintegrator:\n  method: sie\n")
    msg = refused(str(tmp_path / "top.yaml"), "model.links.m2_kg", "must be > 0", "-1")
    assert msg.startswith(os.path.normpath(str(tmp_path / "base.yaml")) + ":")


def test_bad_base_path(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("base: nowhere.yaml\n")
    refused(str(p), "x.yaml", "base", "not found")


def test_circular_base(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    refused(str(tmp_path / "a.yaml"), "circular")


# ------------------------------------------------------------------ validation

@pytest.mark.parametrize("text, key, what", [
    ("model:\n  links:\n    m2_kg: -1\n", "model.links.m2_kg", "must be > 0, got -1"),
    ("model:\n  links:\n    I1_kg_m2: -0.1\n", "model.links.I1_kg_m2", "must be >= 0"),
    ("model:\n  links:\n    a1_m: 0\n", "model.links.a1_m", "must be > 0"),
    ("model:\n  links:\n    l1_m: 0.6\n", "model.links.l1_m", "on the thigh"),
    ("model:\n  links:\n    m1_kg: heavy\n", "model.links.m1_kg", "must be a number"),
    ("model:\n  links:\n    m1_kg: true\n", "model.links.m1_kg", "must be a number"),
    ("model:\n  tension_only: 1\n", "model.tension_only", "true or false"),
    ("model:\n  moment_arm: abs_tan\n", "model.moment_arm", "must be one of abs_sin, const, abs_cos"),
    ("model:\n  convention: horizontal\n", "model.convention", "must be one of"),
    ("integrator:\n  method: euler\n", "integrator.method", "must be one of rk4, sie"),
    ("integrator:\n  step_s: 0\n", "integrator.step_s", "must be > 0"),
    ("integrator:\n  step_s: -0.0005\n", "integrator.step_s", "must be > 0"),
    ("controller:\n  sample_time_s: 0.0\n", "controller.sample_time_s", "must be > 0"),
    ("controller:\n  sample_time_s: 0.0007\n", "controller.sample_time_s", "whole multiple"),
    ("controller:\n  joints:\n    knee:\n      F_bar: 4.5\n", "controller.joints.knee.F_bar",
     "P0a = 4.0, P0b = 4.0"),
    ("model:\n  nominal_pressure_bar:\n    hip:\n      b: 2.5\n", "controller.joints.hip.F_bar",
     "must be <="),
    ("controller:\n  type: lqr\n", "controller.type", "must be one of psmc, pid, pid_antiwindup"),
    ("model:\n  pressure_clip_bar: [8, 0]\n", "model.pressure_clip_bar", "min < max"),
    ("model:\n  pressure_clip_bar: 8\n", "model.pressure_clip_bar", "list of 2 numbers"),
    ("model:\n  joint_limits:\n    hip:\n      upper_deg: 120\n", "model.joint_limits.hip.upper_deg",
     "must be <= 90"),
    ("model:\n  joint_limits:\n    knee:\n      upper_deg: -95\n", "model.joint_limits.knee.upper_deg",
     "must be >= -90"),
    ("model:\n  alpha:\n    mode: const\n    alpha0: 0\n", "model.alpha.alpha0", "must be > 0"),
    ("model:\n  pma:\n    pulley_radius_m: 0\n", "model.pma.pulley_radius_m", "must be > 0"),
    ("model:\n  pma:\n    f1_n_per_bar: .nan\n", "model.pma.f1_n_per_bar", "finite"),
    ("rig:\n  encoder:\n    counts_per_rev: 4096.5\n", "rig.encoder.counts_per_rev", "integer"),
    ("rig:\n  valve:\n    time_constant_s: -0.03\n", "rig.valve.time_constant_s", "must be >= 0"),
    ("rig:\n  valve:\n    supply_max_bar: 0.0\n", "rig.valve.supply_max_bar", "must be > 0"),
    ("rig:\n  model_overrides:\n    pma.f9: 1.0\n", "rig.model_overrides.pma.f9", "unknown model parameter"),
    ("rig:\n  model_overrides:\n    links.m2_kg: -2.0\n", "rig.model_overrides.links.m2_kg", "must be > 0"),
    ("reference:\n  type: spline\n", "reference.type", "must be one of"),
    ("reference:\n  type: csv\n", "reference.csv", "missing key"),
    ("reference:\n  ramp:\n    end_s: 1.0\n", "reference.ramp.end_s", "must be > start_s"),
    ("reference:\n  gait:\n    speed: Jog\n", "reference.gait.speed", "VerySlow"),
    ("reference:\n  type: gait\n  gait:\n    data_path: missing.csv\n", "reference.gait.data_path",
     "file not found"),
    ("experiment:\n  duration_s: -30\n", "experiment.duration_s", "must be > 0"),
    ("experiment:\n  metric_start_s: 40\n", "experiment.metric_start_s", "< duration_s"),
    ("model:\n  joint_limits:\n    hip:\n      upper_deg: 30\nexperiment:\n  initial_position_deg:\n"
     "    hip: 40\n", "experiment.initial_position_deg.hip", "within the joint limits"),
    ("model:\n  links: 3\n", "model.links", "must be a mapping"),
    ("extra_section: 1\n", "extra_section", "unknown key"),
])
def test_bad_values_refused_with_key(tmp_path, text, key, what):
    p = variant(tmp_path, text)
    msg = refused(p, key, what)
    assert msg.startswith(os.path.normpath(p) + ": " + key + ":"), msg


def test_missing_key(tmp_path):
    text = open(DEFAULT).read().replace("    a2_m: 0.39", "")
    p = tmp_path / "m.yaml"
    p.write_text(text)
    refused(str(p), "m.yaml: model.links.a2_m: missing key")


def test_duplicate_key_refused(tmp_path):
    p = variant(tmp_path, "model:\n  damping: fixed\n  damping: switch\n")
    refused(p, "x.yaml", "duplicate key 'damping'")


def test_invalid_yaml(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("model: [unclosed\n")
    refused(str(p), "bad.yaml", "invalid YAML")


def test_exponent_floats_and_ints_read_as_floats(tmp_path):
    c = load_config(variant(tmp_path, "integrator:\n  step_s: 5e-4\nmodel:\n  links:\n    m1_kg: 2\n"))
    assert c.integrator.step_s == 0.0005 and isinstance(c.model.links.m1_kg, float)


# ------------------------------------------------------------------ dump, overrides

def test_dump_round_trip_with_comments(tmp_path):
    for path in SHIPPED:
        cfg = load_config(path)
        out = tmp_path / "dump.yaml"
        text = dump_config(cfg, out, header="fitted\nby test")
        assert text.startswith("# fitted\n# by test\n")
        assert "  m2_kg: " in text and "# shank mass [kg]" in text
        assert load_config(str(out)) == cfg
        assert config_from_dict(config_to_dict(cfg)) == cfg


def test_with_overrides():
    c = load_config(DEFAULT)
    c2 = with_overrides(c, {"model.pma.f1_n_per_bar": 540.0, "controller.joints.hip.K_bar_per_rad": 80,
                            "rig.model_overrides.pma.k0_n_per_m": 23000.0})
    assert c2.model.pma.f1_n_per_bar == 540.0 and c2.controller.joints.hip.K_bar_per_rad == 80.0
    assert dict(c2.rig.model_overrides) == {"pma.k0_n_per_m": 23000.0}
    assert c.model.pma.f1_n_per_bar == 560.0  # frozen original untouched
    assert c2.source == c.source
    with pytest.raises(ConfigError, match=r"model\.pma\.f9_n: unknown key"):
        with_overrides(c, {"model.pma.f9_n": 1.0})
    with pytest.raises(ConfigError, match=r"model\.links\.m2_kg: must be > 0"):
        with_overrides(c, {"model.links.m2_kg": -1.0})
    with pytest.raises(ConfigError, match=r"controller\.joints\.hip\.F_bar"):
        with_overrides(c, {"controller.joints.hip.F_bar": 5.0})


def test_model_with_overrides():
    m = load_config(DEFAULT).model
    assert model_with_overrides(m, {"pma.f1_n_per_bar": 500.0}).pma.f1_n_per_bar == 500.0
    with pytest.raises(ConfigError, match="model.pma.nope"):
        model_with_overrides(m, {"pma.nope": 1.0})
    with pytest.raises(ConfigError, match="model.links.m1_kg: must be > 0"):
        model_with_overrides(m, {"links.m1_kg": 0.0})


def test_parse_override():
    assert parse_override("model.pma.f1_n_per_bar=540") == ("model.pma.f1_n_per_bar", 540)
    assert parse_override("integrator.step_s = 1e-4") == ("integrator.step_s", 1e-4)
    assert parse_override("model.damping=switch") == ("model.damping", "switch")
    assert parse_override("model.pressure_clip_bar=[0, 8]") == ("model.pressure_clip_bar", [0, 8])
    with pytest.raises(ConfigError):
        parse_override("no_equals_sign")
