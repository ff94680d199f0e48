"""`exo simulate` through the real CLI: JSON summary, bag (read back by two independent
readers), CSV, plot, and the error paths.  The bag library's own tests cover its format;
these check what the simulation puts into it."""
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from exo_rig.config import default_config_path, load_config, with_overrides
from exo_rig.contract import JOINT_NAMES
from exo_tools import cli
from exo_tools.simulate import run_closed_loop

NS = 1_000_000_000
TICK_NS = 500_000


def exo(*argv):
    return cli.main(["simulate", *argv])


def test_an_error_through_python_m_is_one_line_and_exit_status_2(tmp_path):
    """`python -m exo_tools.cli` runs cli.py as __main__: its errors must still be the
    subcommands' CliError, told in a line, not a traceback."""
    proc = subprocess.run([sys.executable, "-m", "exo_tools.cli", "replay",
                           str(tmp_path / "no_bag")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("exo replay: error:") and "no_bag" in proc.stderr


def test_json_summary_through_the_installed_command():
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "exo_tools.cli", "simulate", "--json"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) == {"joints", "settings", "outputs"}
    for joint in JOINT_NAMES:
        assert set(out["joints"][joint]) == {"rms_error_deg", "max_error_deg", "max_abs_delta_p_bar",
                                             "saturated_fraction"}
    assert out["joints"]["hip"]["rms_error_deg"] == pytest.approx(0.31, abs=0.03)
    assert out["joints"]["knee"]["rms_error_deg"] == pytest.approx(0.36, abs=0.03)
    assert out["joints"]["knee"]["max_abs_delta_p_bar"] == pytest.approx(3.80, abs=0.05)
    s = out["settings"]
    assert s["config"] == os.path.abspath(default_config_path("default.yaml"))
    assert (s["controller"], s["reference"], s["duration_s"], s["ticks"]) == ("psmc", "sinusoid", 30.0, 60000)
    assert s["metric_start_s"] == 10.0 and s["overrides"] == {} and s["rig"] is False
    # reported, not judged here (bench/bench_simulate.py measures the speed)
    assert s["wall_time_s"] > 0 and s["real_time_factor"] > 0 and s["cpu_real_time_factor"] > 0
    assert out["outputs"] == {"bag": None, "csv": None, "plot": None}
    assert "simulating" in proc.stderr          # progress on stderr, JSON alone on stdout


# ------------------------------------------------------------------ one run with every output

ARGS = ["--duration", "1.0", "--metric-start", "0.5", "--set", "experiment.control_start_s=0.2",
        "--set", "reference.sinusoid.start_s=0.2", "--set", "experiment.metric_start_s=0.5"]


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("simulate")
    bag, csv, png = d / "run", d / "run.csv", d / "run.png"
    import io
    from contextlib import redirect_stdout
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = exo(*ARGS, "--controller", "pid", "--out", str(bag), "--csv", str(csv), "--plot", str(png), "--json")
    assert rc == 0
    summary = json.loads(buf.getvalue())
    cfg = with_overrides(load_config(default_config_path("default.yaml")), {
        "experiment.control_start_s": 0.2, "reference.sinusoid.start_s": 0.2,
        "experiment.metric_start_s": 0.5})
    result = run_closed_loop(cfg, controller="pid", duration_s=1.0)
    return {"bag": bag, "csv": csv, "png": png, "summary": summary, "result": result}


def test_summary_names_the_outputs(outputs):
    s = outputs["summary"]
    assert s["settings"]["controller"] == "pid"
    assert s["settings"]["overrides"] == {"experiment.control_start_s": 0.2, "reference.sinusoid.start_s": 0.2,
                                          "experiment.metric_start_s": 0.5}
    assert s["outputs"]["bag"]["path"] == str(outputs["bag"])
    assert s["outputs"]["bag"]["topics"] == {"/joint_states": 2000, "/valve_command": 2000,
                                             "/controller_state": 2000, "/plant_diagnostics": 2000,
                                             "/reference": 13}
    assert s["outputs"]["csv"]["rows"] == 2000
    assert s["outputs"]["plot"]["path"] == str(outputs["png"])


def read_rosbags(path):
    from rosbags.highlevel import AnyReader
    msgs = {}
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return types, msgs


def read_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    mcap_file = next(Path(path).glob("*.mcap"))
    msgs, types = {}, {}
    with open(mcap_file, "rb") as fh:
        for schema, channel, message, decoded in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            types[channel.topic] = schema.name
            msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return types, msgs


def stamp(m):
    return m.header.stamp.sec * NS + m.header.stamp.nanosec


@pytest.mark.parametrize("reader", [read_rosbags, read_mcap])
def test_bag_has_the_live_graph_layout(outputs, reader):
    r = outputs["result"]
    types, msgs = reader(outputs["bag"])
    assert types == {"/joint_states": "sensor_msgs/msg/JointState",
                     "/valve_command": "exo_msgs/msg/ValveCommand",
                     "/controller_state": "exo_msgs/msg/ControllerState",
                     "/plant_diagnostics": "exo_msgs/msg/PlantDiagnostics",
                     "/reference": "trajectory_msgs/msg/JointTrajectory"}
    n = r.n_ticks
    assert {t: len(v) for t, v in msgs.items()} == {"/joint_states": n, "/valve_command": n,
                                                     "/controller_state": n, "/plant_diagnostics": n,
                                                     "/reference": 13}
    ticks = [k * TICK_NS for k in range(n)]
    js, vc, cs, pd = (msgs[t] for t in ("/joint_states", "/valve_command", "/controller_state",
                                        "/plant_diagnostics"))
    assert [stamp(m) for _, m in js] == ticks and [t for t, _ in js] == ticks
    assert [stamp(m) for _, m in vc] == ticks           # the stamp of the JointState it answers
    assert [stamp(m) for _, m in cs] == ticks and [stamp(m) for _, m in pd] == ticks
    for k in (0, 399, 400, 1234, n - 1):
        j, v, c, d = js[k][1], vc[k][1], cs[k][1], pd[k][1]
        assert list(j.name) == ["hip", "knee"] and list(v.name) == ["hip", "knee"]
        assert list(j.position) == list(r.q_meas_rad[k])          # exact float64
        assert list(j.velocity) == list(r.dq_rad_s[k])
        assert list(j.effort) == list(r.effort_n_m[k]) == list(d.actuator_torque)
        assert list(v.delta_p) == list(r.delta_p_computed_bar[k])
        assert list(v.pressure_a) == pytest.approx(list(4.0 + r.delta_p_computed_bar[k]), abs=1e-15)
        assert list(v.pressure_b) == pytest.approx(list(4.0 - r.delta_p_computed_bar[k]), abs=1e-15)
        assert c.controller_type == "pid" and c.mode == int(r.mode[k])
        assert list(c.reference) == list(r.q_ref_rad[k]) and list(c.position) == list(r.q_meas_rad[k])
        assert list(c.error) == list(r.q_ref_rad[k] - r.q_meas_rad[k])
        assert list(c.delta_p) == list(v.delta_p)
        assert list(c.saturated) == list(r.saturated[k])
        assert list(c.proxy_position) == list(r.proxy_position_rad[k])
        assert list(c.sliding_variable) == list(r.sliding_variable_rad[k])
        assert list(d.delta_p_applied) == (list(r.delta_p_applied_bar[k - 1]) if k else [0.0, 0.0])
        assert d.pressure_a[0] == pytest.approx(4.0 + d.delta_p_applied[0], abs=1e-15)
        assert list(d.stop_torque) == [0.0, 0.0] and d.safe_state is False
    assert cs[0][1].mode == 5 and cs[n - 1][1].mode == 1        # WAITING before 0.2 s, then TRACKING
    # reference windows: overlapping, logged before their start, exactly the controller's samples
    ref = msgs["/reference"]
    starts = [stamp(m) for _, m in ref]
    assert starts[0] == 0 and all(b > a for a, b in zip(starts, starts[1:]))
    covered = set()
    ends = []
    for (log_t, m), s0 in zip(ref, starts):
        assert log_t <= s0 and list(m.joint_names) == ["hip", "knee"]
        for i, p in enumerate(m.points):
            t = s0 + p.time_from_start.sec * NS + p.time_from_start.nanosec
            assert t == s0 + i * TICK_NS
            k = t // TICK_NS
            assert list(p.positions) == list(r.q_ref_rad[k])
            assert list(p.velocities) == list(r.dq_ref_rad_s[k])
            assert list(p.accelerations) == list(r.ddq_ref_rad_s2[k])
            covered.add(k)
        ends.append(s0 + (len(m.points) - 1) * TICK_NS)
    assert all(end > nxt for end, nxt in zip(ends, starts[1:]))   # each overlaps the next
    assert covered == set(range(n))


def test_csv_per_tick_with_units(outputs):
    r = outputs["result"]
    with open(outputs["csv"]) as fh:
        header = fh.readline().strip().split(",")
    assert header[:3] == ["t_s", "q_hip_rad", "q_knee_rad"]
    units = ("_s", "_rad", "_rad_s", "_rad_s2", "_bar", "_n", "_n_m", "_bool", "_enum", "_1")
    assert all(h.endswith(units) for h in header), header
    for col in ("q_ref_hip_rad", "delta_p_applied_knee_bar", "effort_hip_n_m", "pressure_a_knee_bar",
                "force_b_hip_n", "saturated_hip_bool", "mode_enum", "proxy_position_knee_rad"):
        assert col in header
    data = np.loadtxt(outputs["csv"], delimiter=",", skiprows=1)
    assert data.shape == (r.n_ticks, len(header))
    col = {h: data[:, i] for i, h in enumerate(header)}
    assert np.allclose(col["t_s"], r.t_s, rtol=0, atol=1e-12)
    assert np.allclose(col["q_knee_rad"], r.q_rad[:, 1], rtol=1e-9, atol=1e-15)
    assert np.allclose(col["delta_p_applied_hip_bar"], r.delta_p_applied_bar[:, 0], rtol=1e-9, atol=1e-15)
    assert np.allclose(col["effort_knee_n_m"], r.effort_n_m[:, 1], rtol=1e-9, atol=1e-12)
    assert np.array_equal(col["mode_enum"], r.mode)


def test_plot_is_a_png_with_the_fig8_layout(outputs):
    raw = outputs["png"].read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n" and len(raw) > 30_000
    width, height = struct.unpack(">II", raw[16:24])
    assert width > 1000 and height > 1000            # 3 rows x 2 columns


def test_readable_summary_without_json(capsys):
    assert exo("--duration", "0.5", "--metric-start", "0.25") == 0
    out = capsys.readouterr().out
    assert "hip:" in out and "rms_error_deg:" in out and "real_time_factor:" in out


def test_short_run_measures_all_of_it(capsys):
    assert exo("--duration", "0.5", "--json") == 0     # metric_start_s = 10 s is past the end
    cap = capsys.readouterr()
    assert json.loads(cap.out)["settings"]["metric_start_s"] == 0.0 and "whole run" in cap.err


# ------------------------------------------------------------------ errors

@pytest.mark.parametrize("argv, message", [
    (["--config", "no/such/config.yaml"], "not found"),
    (["--set", "model.pma.no_such_key=1"], "no_such_key"),
    (["--set", "model.links.m2_kg=-1"], "m2_kg"),
    (["--set", "just-a-word"], "key=value"),
    (["--controller", "lqr"], "unknown controller 'lqr'"),
    (["--reference", "spline"], "unknown reference"),
    (["--duration", "0"], "--duration"),
    (["--duration", "2", "--metric-start", "5"], "--metric-start"),
    (["--loop-delay-ticks", "-1"], "--loop-delay-ticks"),
    (["--duration", "0.1", "--out", "/no/such/dir/bag"], "does not exist"),
    (["--duration", "0.1", "--plot", "x.pdf"], ".png"),
])
def test_user_errors_exit_2_with_a_message(argv, message, capsys):
    assert exo(*argv) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err.startswith("exo simulate: error:") and message in cap.err
    assert len(cap.err.strip().splitlines()) == 1


def test_refuses_to_overwrite_a_bag(outputs, capsys):
    before = sorted(p.name for p in outputs["bag"].iterdir())
    assert exo("--duration", "0.1", "--out", str(outputs["bag"])) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert sorted(p.name for p in outputs["bag"].iterdir()) == before


def test_options_reach_the_run(capsys):
    rig = default_config_path("rig.yaml")
    assert exo("--config", rig, "--no-rig", "--duration", "0.5", "--loop-delay-ticks", "3",
               "--reference", "step", "--controller", "pid_antiwindup", "--json") == 0
    s = json.loads(capsys.readouterr().out)["settings"]
    assert (s["rig"], s["loop_delay_ticks"], s["reference"], s["controller"]) == (False, 3, "step", "pid_antiwindup")
    assert s["config"] == os.path.abspath(rig)
    assert exo("--duration", "0.5", "--rig", "--json") == 0      # default config, rig forced on
    assert json.loads(capsys.readouterr().out)["settings"]["rig"] is True
