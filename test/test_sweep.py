"""`exo sweep` through the real CLI: the grid and its table, a point equal to `exo simulate`
of its values, resuming, refusing foreign output, random points, the value syntax and its
errors."""
import csv
import json
import subprocess
import sys

import pytest

from exo_rig.config import default_config_path, load_config
from exo_tools import cli
from exo_tools.sweep_cmd import make_points, parse_axis

CFG = load_config(default_config_path("default.yaml"))
SHORT = ["--duration", "1.5", "--set", "experiment.control_start_s=0.2",
         "--set", "reference.sinusoid.start_s=0.2", "--metric-start", "0.5"]


def sweep(*argv, check=True):
    proc = subprocess.run([sys.executable, "-m", "exo_tools.cli", "sweep", "--json", *argv],
                          capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "grid"
    proc = sweep("--out", str(out), "--jobs", "2", *SHORT,
                 "--vary", "model.pma.f1_n_per_bar=-20%:+20%:3", "--vary", "controller.type=psmc,pid")
    return out, json.loads(proc.stdout), proc.stderr


def test_grid_table_and_outputs(grid):
    out, summary, stderr = grid
    assert (summary["points"], summary["ran"], summary["failed"], summary["jobs"]) == (6, 6, 0, 2)
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert [r["index"] for r in rows] == [str(i) for i in range(6)]
    assert sorted({float(r["model.pma.f1_n_per_bar"]) for r in rows}) == pytest.approx([448.0, 560.0, 672.0])
    assert {r["controller.type"] for r in rows} == {"psmc", "pid"}
    for r in rows:
        for j in ("hip", "knee"):
            assert 0.0 < float(r[f"{j}_rms_error_deg"]) <= float(r[f"{j}_max_error_deg"])
    # more force per bar tracks better (the same controller, the same gains)
    by = {(float(r["model.pma.f1_n_per_bar"]), r["controller.type"]): float(r["knee_rms_error_deg"]) for r in rows}
    assert by[(672.0, "psmc")] < by[(448.0, "psmc")]
    assert (out / "plot.png").stat().st_size > 1000 and summary["outputs"]["plot_kind"] == "sensitivity bars"
    assert len(summary["table"]) == 6 and "sweep: 6/6 points" in stderr


def test_a_point_equals_exo_simulate_of_its_values(grid, capsys):
    out, summary, _ = grid
    row = summary["table"][4]
    sets = [f"model.pma.f1_n_per_bar={row['model.pma.f1_n_per_bar']!r}", f"controller.type={row['controller.type']}"]
    assert cli.main(["simulate", "--json", *SHORT, *sum((["--set", s] for s in sets), [])]) == 0
    sim = json.loads(capsys.readouterr().out)
    for j in ("hip", "knee"):
        for m in ("rms_error_deg", "max_error_deg", "max_abs_delta_p_bar", "saturated_fraction"):
            assert row[f"{j}_{m}"] == sim["joints"][j][m], (j, m)


def test_resume_skips_finished_points_and_refuses_other_output(grid, tmp_path):
    out, summary, _ = grid
    lines = (out / "points.jsonl").read_text().splitlines()
    (out / "points.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:10])   # cut short
    again = json.loads(sweep("--out", str(out), "--jobs", "1", *SHORT, "--vary", "model.pma.f1_n_per_bar=-20%:+20%:3",
                             "--vary", "controller.type=psmc,pid").stdout)
    assert (again["ran"], again["resumed"]) == (2, 4)
    assert again["table"] == summary["table"]
    other = sweep("--out", str(out), *SHORT, "--vary", "model.pma.f1_n_per_bar=-10%:+10%:3", check=False)
    assert other.returncode == 2 and "holds another sweep" in other.stderr and "Traceback" not in other.stderr
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    proc = sweep("--out", str(foreign), *SHORT, "--vary", "model.pma.f1_n_per_bar=500,600", check=False)
    assert proc.returncode == 2 and "refusing to overwrite" in proc.stderr
    assert (foreign / "notes.txt").read_text() == "mine" and len(list(foreign.iterdir())) == 1


def test_random_points_heat_map_and_one_key(tmp_path):
    s = json.loads(sweep("--out", str(tmp_path / "r"), "--jobs", "1", "--random", "3", "--seed", "4", *SHORT,
                         "--vary", "model.pma.k0_n_per_m=-10%:+10%", "--vary", "model.links.m2_kg=2.0,2.6").stdout)
    assert s["points"] == 3 and s["failed"] == 0
    k0 = [r["model.pma.k0_n_per_m"] for r in s["table"]]
    assert all(0.9 * 22800 <= v <= 1.1 * 22800 for v in k0) and len(set(k0)) == 3
    assert {r["model.links.m2_kg"] for r in s["table"]} <= {2.0, 2.6}
    assert make_points([parse_axis("model.pma.k0_n_per_m=-10%:+10%", CFG, True)], 3, 4) == \
        make_points([parse_axis("model.pma.k0_n_per_m=-10%:+10%", CFG, True)], 3, 4)   # reproducible


def test_value_syntax():
    a = parse_axis("model.pma.f1_n_per_bar=-20%:+20%:5", CFG, False)
    assert a.values == pytest.approx((448.0, 504.0, 560.0, 616.0, 672.0))
    assert parse_axis("model.pma.f1_n_per_bar=500:600:3", CFG, False).values == (500.0, 550.0, 600.0)
    assert parse_axis("controller.joints.hip.K_bar_per_rad=20,40,-50%", CFG, False).values == (20.0, 40.0, 30.0)
    assert parse_axis("model.damping=fixed,switch", CFG, False).values == ("fixed", "switch")
    assert parse_axis("rig.encoder.counts_per_rev=1000:4000:3", CFG, False).values == (1000, 2500, 4000)
    points = make_points([parse_axis("model.pma.f1_n_per_bar=1,2", CFG, False),
                          parse_axis("model.damping=fixed,switch", CFG, False)], None, 0)
    assert points == [{"model.pma.f1_n_per_bar": 1.0, "model.damping": "fixed"},
                      {"model.pma.f1_n_per_bar": 1.0, "model.damping": "switch"},
                      {"model.pma.f1_n_per_bar": 2.0, "model.damping": "fixed"},
                      {"model.pma.f1_n_per_bar": 2.0, "model.damping": "switch"}]


@pytest.mark.parametrize("vary, message", [
    ("model.pma.nothing=1,2", "not a key of the config"),
    ("model.pma.f1_n_per_bar=1:2", "needs --random"),
    ("model.pma.f1_n_per_bar=1:2:0", "whole number >= 1"),
    ("model.pma.f1_n_per_bar=a:2:3", "not a number"),
    ("model.damping=-5%:5%:3", "numeric config value"),
    ("model.pma.f1_n_per_bar", "expected KEY=SPEC"),
])
def test_bad_values_are_one_line_errors(tmp_path, capsys, vary, message):
    assert cli.main(["sweep", "--out", str(tmp_path / "x"), "--vary", vary]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "x").exists()
