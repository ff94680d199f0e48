"""`exo replay` and exo_tools.validate: bag → open-loop replay → comparison (Fig. 8 row 3)."""
import json
import math

import numpy as np
import pytest
from test_validate_fixtures import (  # noqa: F401
    default_bag,
    default_config,
    khz_bag,
    rig_bag,
    rig_config,
    short_arrays,
    write_bag_arrays,
)

from exo_rig.config import JOINT_NAMES, effective_model
from exo_rig.contract import JOINT_NAMES
from exo_tools import cli
from exo_tools.metrics import compare_trajectories as compare
from exo_tools.validate import ValidationError, find_gaps, initial_velocity, load_run, validate_bag


def run_cli(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# ----------------------------------------------------------------------------- exactness


def test_replay_of_a_default_bag_reproduces_the_run_exactly(default_bag, default_config):
    v = validate_bag(default_bag, default_config)
    err = np.abs(v.replay.q_rad - v.run.q_rad)
    assert err.max() < 1e-9                      # rad; in fact bit for bit
    for j in JOINT_NAMES:
        m = v.summary["joints"][j]
        assert m["rms_error_deg"] < 1e-7 and m["max_error_deg"] < 1e-7
        assert m["correlation"] == pytest.approx(1.0, abs=1e-12)
        assert abs(m["phase_lag_s"]) < 1e-6
    info = v.summary["bag"]
    assert info["joint_states"] == 24000 and info["valve_commands"] == 24000
    assert info["sample_rate_hz"] == pytest.approx(2000.0)
    assert info["velocity_source"] == "bag"
    assert info["gaps"]["joint_states"]["count"] == 0 and info["gaps"]["valve_commands"]["count"] == 0
    assert info["commands_matching_a_joint_state"] == 24000


def test_cli_json_keys_and_plot(default_bag, capsys, tmp_path):
    png = tmp_path / "replay.png"
    rc, out, err = run_cli(capsys, "replay", str(default_bag), "--json", "--plot", str(png))
    assert rc == 0, err
    s = json.loads(out)
    assert set(s["joints"]) == {"hip", "knee"}
    for j in JOINT_NAMES:
        assert {"rms_error_deg", "max_error_deg", "correlation", "phase_lag_s"} <= set(s["joints"][j])
    assert s["bag"]["duration_s"] == pytest.approx(12.0, abs=1e-3)
    assert s["bag"]["joint_states"] == 24000
    assert png.stat().st_size > 10000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "replayed" in err


def test_other_sample_rate_is_held_and_still_exact(khz_bag, default_config):
    v = validate_bag(khz_bag, default_config)
    assert v.summary["bag"]["sample_rate_hz"] == pytest.approx(1000.0)
    assert v.summary["bag"]["command_rate_hz"] == pytest.approx(1000.0)
    assert np.abs(v.replay.q_rad - v.run.q_rad).max() < 1e-9


def test_window_starts_from_the_recorded_state(default_bag, default_config):
    v = validate_bag(default_bag, default_config, start_s=6.0, end_s=9.0)
    assert v.run.t_offset_s == pytest.approx(6.0)
    assert v.run.duration_s == pytest.approx(3.0)
    assert v.summary["bag"]["joint_states_used"] == 6001
    assert np.abs(v.replay.q_rad - v.run.q_rad).max() < 1e-9


# ----------------------------------------------------------------------------- rig vs nominal


def test_rig_bag_through_the_nominal_model_differs_in_amplitude_and_phase(rig_bag, default_config):
    s = validate_bag(rig_bag, default_config).summary
    for j in JOINT_NAMES:
        m = s["joints"][j]
        assert m["rms_error_deg"] > 0.5          # clearly visible (measured 1.8° / 2.8°)
        assert m["max_error_deg"] > 1.0
        assert m["amplitude_ratio"] > 1.02       # the nominal model swings wider (f1 +3.7 %)
        # the rig's valves delay its response (30 ms lag + 3 ms delay); the nominal model
        # has none, so the simulation is ahead of the measurement: phase_lag_s < 0
        assert -0.06 < m["phase_lag_s"] < -0.015
        assert m["correlation"] > 0.99


def test_rig_bag_through_the_rig_model_matches_to_encoder_resolution(rig_bag, rig_config):
    s = validate_bag(rig_bag, rig_config).summary
    assert s["replay"]["model"].startswith("rig")
    res_deg = math.degrees(rig_config.rig.encoder.resolution_rad)
    for j in JOINT_NAMES:
        assert s["joints"][j]["rms_error_deg"] < res_deg  # quantisation of q0 and of the samples
        assert abs(s["joints"][j]["phase_lag_s"]) < 0.002


def test_rig_flag_forces_the_nominal_model(rig_bag, rig_config, capsys):
    rc, out, err = run_cli(capsys, "replay", str(rig_bag), "--config", rig_config.source, "--no-rig", "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert s["replay"]["model"] == "nominal" and s["joints"]["knee"]["rms_error_deg"] > 0.5


# ----------------------------------------------------------------------------- bag problems


def test_missing_topic_is_named(short_arrays, tmp_path, capsys):
    path = write_bag_arrays(tmp_path / "only_js", *short_arrays, topics=("/joint_states",))
    rc, out, err = run_cli(capsys, "replay", str(path))
    assert rc == 2 and out == ""
    assert "/valve_command" in err and "exo_msgs/msg/ValveCommand" in err and "no " in err


def test_foreign_type_is_named(short_arrays, tmp_path, capsys):
    path = write_bag_arrays(tmp_path / "foreign", *short_arrays, cmd_type="sensor_msgs/msg/JointState")
    rc, out, err = run_cli(capsys, "replay", str(path))
    assert rc == 2
    assert "/valve_command" in err and "foreign type sensor_msgs/msg/JointState" in err
    assert "expected exo_msgs/msg/ValveCommand" in err


def test_not_a_bag(tmp_path, capsys):
    d = tmp_path / "notabag"
    d.mkdir()
    (d / "readme.txt").write_text("hello")
    rc, _, err = run_cli(capsys, "replay", str(d))
    assert rc == 2 and "not a bag" in err
    f = tmp_path / "file.mcap"
    f.write_bytes(b"this is no mcap file at all" * 10)
    rc, _, err = run_cli(capsys, "replay", str(f))
    assert rc == 2 and "not a bag" in err
    rc, _, err = run_cli(capsys, "replay", str(tmp_path / "nothing_here"))
    assert rc == 2 and "no such bag" in err


def test_wrong_joint_names(short_arrays, tmp_path, capsys):
    path = write_bag_arrays(tmp_path / "names", *short_arrays, names=("hip", "ankle"))
    rc, _, err = run_cli(capsys, "replay", str(path))
    assert rc == 2 and "'knee'" in err and "/joint_states" in err


def test_joint_order_by_name_not_position(short_arrays, tmp_path, default_config):
    a = write_bag_arrays(tmp_path / "ordered", *short_arrays)
    b = write_bag_arrays(tmp_path / "swapped", *short_arrays, names=("knee", "hip"), cmd_names=("knee", "hip"))
    ra, rb = load_run(a), load_run(b)
    assert np.array_equal(ra.q_rad, rb.q_rad) and np.array_equal(ra.dp_bar, rb.dp_bar)


def test_long_command_gap_is_refused_unless_allowed(short_arrays, tmp_path, capsys):
    t = short_arrays[0]
    keep = ~((t > 2.0) & (t < 2.2))              # 399 commands lost: 200 ms from one to the next
    path = write_bag_arrays(tmp_path / "gap", *short_arrays, cmd_keep=keep)
    rc, _, err = run_cli(capsys, "replay", str(path))
    assert rc == 2
    assert "/valve_command" in err and "gap" in err and "200.0 ms" in err and "--allow-gaps" in err
    rc, out, err = run_cli(capsys, "replay", str(path), "--allow-gaps", "--json")
    assert rc == 0 and "warning" in err
    g = json.loads(out)["bag"]["gaps"]["valve_commands"]
    assert g["count"] == 1 and g["missing_samples"] == 399
    assert g["longest_s"] == pytest.approx(0.2)
    # a window before the gap is fine without --allow-gaps
    rc, out, err = run_cli(capsys, "replay", str(path), "--end", "1.9", "--json")
    assert rc == 0, err


def test_short_gaps_are_reported_and_replayed(short_arrays, tmp_path, default_config):
    t = short_arrays[0]
    js_keep = np.ones(t.size, bool)
    js_keep[[1000, 1001, 1002, 3000]] = False     # JointStates lost: 2 gaps, 4 samples
    cmd_keep = np.ones(t.size, bool)
    cmd_keep[[5000, 5001]] = False                # 2 commands lost: the previous one is held
    path = write_bag_arrays(tmp_path / "small_gaps", *short_arrays, js_keep=js_keep, cmd_keep=cmd_keep)
    v = validate_bag(path, default_config)
    gj, gc = v.summary["bag"]["gaps"]["joint_states"], v.summary["bag"]["gaps"]["valve_commands"]
    assert (gj["count"], gj["missing_samples"]) == (2, 4)
    assert (gc["count"], gc["missing_samples"]) == (1, 2)
    assert gj["first"][0]["at_s"] == pytest.approx(0.4995)
    assert any("gap" in w for w in v.summary["warnings"])
    assert v.summary["joints"]["hip"]["samples"] == t.size - 4
    # two held commands change the angles only a little
    assert v.summary["joints"]["hip"]["rms_error_deg"] < 0.05


def test_missing_velocity_is_fitted(short_arrays, tmp_path, default_config):
    t, q, dq, dp = short_arrays
    path = write_bag_arrays(tmp_path / "novel", t[2000:], q[2000:], dq[2000:], dp[2000:], velocity=False)
    run = load_run(path)
    assert run.velocity_source.startswith("fit")
    assert np.allclose(run.dq0_rad_s, dq[2000], atol=5e-3)
    v = validate_bag(path, default_config)
    assert v.summary["joints"]["knee"]["rms_error_deg"] < 0.05


def test_empty_topic_and_lonely_commands(short_arrays, tmp_path):
    t = short_arrays[0]
    path = write_bag_arrays(tmp_path / "nocmd", *short_arrays, cmd_keep=np.zeros(t.size, bool))
    with pytest.raises(ValidationError, match="/valve_command.*no messages"):
        load_run(path)


def test_bad_options(default_bag, capsys, tmp_path):
    rc, _, err = run_cli(capsys, "replay", str(default_bag), "--start", "5", "--end", "4")
    assert rc == 2 and "--end" in err
    rc, _, err = run_cli(capsys, "replay", str(default_bag), "--plot", str(tmp_path / "x.pdf"))
    assert rc == 2 and ".png" in err
    rc, _, err = run_cli(capsys, "replay", str(default_bag), "--config", str(tmp_path / "none.yaml"))
    assert rc == 2 and "not found" in err
    rc, _, err = run_cli(capsys, "replay", str(default_bag), "--start", "50")
    assert rc == 2 and "fewer than 3 JointStates" in err


# ----------------------------------------------------------------------------- pieces


def test_find_gaps():
    t = np.arange(0, 100, dtype=np.int64) * 500_000
    t = np.delete(t, [10, 11, 50])
    g = find_gaps(t)
    assert g["count"] == 2 and g["missing_samples"] == 3
    assert g["longest_s"] == pytest.approx(0.0015)
    assert g["nominal_period_s"] == pytest.approx(0.0005)


def test_phase_lag_sign_and_compare():
    t = np.arange(0, 8, 0.0005)
    meas = np.column_stack([np.sin(2 * np.pi * t / 4), np.cos(2 * np.pi * t / 4)])
    sim = np.column_stack([np.sin(2 * np.pi * (t - 0.05) / 4), 1.1 * np.cos(2 * np.pi * (t + 0.02) / 4)])
    c = compare(t, meas, sim)
    assert c["hip"]["phase_lag_s"] == pytest.approx(0.05, abs=1e-4)     # simulated lags
    assert c["knee"]["phase_lag_s"] == pytest.approx(-0.02, abs=1e-4)   # simulated leads
    assert c["knee"]["amplitude_ratio"] == pytest.approx(1.1, rel=1e-3)
    e = np.degrees(sim - meas)
    assert c["hip"]["rms_error_deg"] == pytest.approx(float(np.sqrt(np.mean(e[:, 0] ** 2))))
    # gaps: non-uniform times still give the lag
    keep = np.ones(t.size, bool)
    keep[3000:3100] = False
    c2 = compare(t[keep], meas[keep], sim[keep])
    assert c2["hip"]["phase_lag_s"] == pytest.approx(0.05, abs=2e-4)


def test_initial_velocity_fit_is_robust_to_quantisation():
    t = np.arange(0, 0.05, 0.0005)
    res = 2 * np.pi / 4096
    q = np.column_stack([0.3 + 0.8 * t - 2.0 * t ** 2, -0.1 - 0.5 * t])
    qq = np.round(q / res) * res
    v = initial_velocity(t, qq)
    assert v[0] == pytest.approx(0.8, abs=0.15) and v[1] == pytest.approx(-0.5, abs=0.15)
    assert initial_velocity(t, q)[0] == pytest.approx(0.8, abs=1e-9)


def test_rig_overrides_are_what_the_bag_differs_by(rig_config):
    # the mismatch the rig tests rely on is there (read from the config, not hard-coded)
    nominal, rig = rig_config.model, effective_model(rig_config, True)
    assert rig.pma.f1_n_per_bar != nominal.pma.f1_n_per_bar
    assert rig_config.rig.valve.time_constant_s > 0


def test_log_time_replays_a_delayed_loop_exactly(tmp_path, default_config):
    """A loop with a 3 ms command delay: the stamps say which JointState a command answers,
    the log times when the plant applied it (exo_tools.simulate.write_bag)."""
    from test_validate_fixtures import SHORT_START

    from exo_rig.config import with_overrides
    from exo_tools.simulate import run_closed_loop, write_bag

    r = run_closed_loop(with_overrides(default_config, SHORT_START), duration_s=3.0, loop_delay_ticks=6)
    path = tmp_path / "delayed"
    write_bag(r, path)
    by_stamp = validate_bag(path, default_config).summary["joints"]
    by_log = validate_bag(path, default_config, command_time="log")
    for j in JOINT_NAMES:
        assert by_stamp[j]["rms_error_deg"] > 0.01 and by_stamp[j]["phase_lag_s"] < 0  # model ahead
        assert by_log.summary["joints"][j]["max_error_deg"] < 1e-7
    assert by_log.summary["bag"]["command_time"] == "log"


def test_replay_skips_the_commands_the_plant_rejects(short_arrays, tmp_path, default_config,
                                                     capsys):
    """One malformed /valve_command (other joint names, wrong length) in a bag: the plant
    rejected it live, so the replay skips it, says so, and equals the replay of the bag
    without it (what the plant applied)."""
    from exo_tools import bag as bagmod
    t = short_arrays[0]
    k = 3000
    ts = 1_700_000_000_000_000_000 + int(round(t[k] * 1e9))
    bad = [bagmod.valve_command_msg(ts, ("hip", "ankle"), [2.5, 2.5]),          # other names
           bagmod.valve_command_msg(ts, ("hip", "knee"), [2.5, 2.5, 2.5])]      # wrong length
    clean = validate_bag(write_bag_arrays(tmp_path / "clean", *short_arrays), default_config)
    path = write_bag_arrays(tmp_path / "dirty", *short_arrays, extra_commands={k: bad})
    dirty = validate_bag(path, default_config)
    assert dirty.summary["bag"]["valve_commands_skipped"] == {"bad_names": 1, "bad_length": 1}
    assert any("skipped" in w and "bad_names 1" in w for w in dirty.summary["warnings"])
    np.testing.assert_array_equal(dirty.replay.q_rad, clean.replay.q_rad)
    np.testing.assert_array_equal(dirty.run.dp_bar, clean.run.dp_bar)
    rc, _, err = run_cli(capsys, "replay", str(path), "--start", "0.5", "--end", "1.0")
    assert rc == 0 and "skipped" in err


def test_replay_holds_the_safe_state_past_the_command_timeout(short_arrays, tmp_path,
                                                              default_config):
    """Commands stop for 30 ms (longer than the plant's 20 ms timeout, shorter than the gap
    limit): the plant went to ΔP = 0 at the first sample past the timeout, so the replay
    does too."""
    t, q, dq, dp = short_arrays
    gap = (t > 1.0) & (t < 1.03)
    path = write_bag_arrays(tmp_path / "pause", *short_arrays, cmd_keep=~gap)
    run = load_run(path, cfg=default_config)
    last = int(np.flatnonzero(t <= 1.0)[-1])
    expiry_s = t[last] + 0.02
    i = int(np.searchsorted(run.cmd_t_s + run.t_offset_s, expiry_s, side="right"))
    assert run.cmd_t_s[i] + run.t_offset_s == pytest.approx(t[last + 41])   # first sample past it
    assert tuple(run.dp_bar[i]) == (0.0, 0.0)
    assert run.info["safe_state_entries"] == 1
