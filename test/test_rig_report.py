"""The run summary of scripts/run_rig.sh (exo_tools.rig_report) on small synthetic bags: the
loop's run-wide figures come from the bag (stamps, send and receive times), not from the
last /diagnostics window, and a figure the bag cannot give is left out, never 0 or NaN."""
import json
import math
from pathlib import Path

import pytest

from exo_tools import bag, rig_report

ROOT = Path(__file__).resolve().parent.parent
CONFIG = str(ROOT / "config" / "default.yaml")
JOINTS = ["hip", "knee"]
T0 = 1_800_000_000_000_000_000   # wall-clock stamps, as in a real-time run
DT = 500_000                     # 2 kHz
N = 2000                         # 1 s of samples
LOST = range(600, 610)           # 10 samples the bag does not hold
SEND_LATE = 20_000               # each sample sent 20 us after its stamp ...
SLOW_SEND = 1000                 # ... except this one, 300 us later (a period of 0.8 ms)
RECV = 30_000                    # received 30 us after it was sent
ANSWER = 1_000_000               # its command received 1 ms after the sample was sent


def _final_plant_status(stamp_ns):
    """What the plant publishes once its loop has ended: empty windows (0 Hz, NaN)."""
    return bag.diagnostic_array_msg(stamp_ns, [
        {"name": "/plant: loop", "values": {
            "mode": "realtime", "rate_hz": 0.0, "period_p50_ms": math.nan, "period_p99_ms": math.nan,
            "period_max_ms": math.nan, "publish_delay_p50_ms": math.nan, "samples": N,
            "samples_published": N, "overruns": 0, "sim_time_s": ""}},
        {"name": "/plant: valve commands", "values": {
            "safe_state": False, "round_trip_p50_ms": math.nan, "round_trip_p99_ms": math.nan,
            "commands_rejected": 0, "ticks_fresh_command_pct": 99.5}},
    ])


def _write(path, live: bool):
    with bag.BagWriter(path) as writer:
        writer.add_standard_topics(["/joint_states", "/valve_command", "/diagnostics"])
        for k in range(N):
            if k in LOST:
                continue
            t = T0 + k * DT
            sent = t + SEND_LATE + (300_000 if k == SLOW_SEND else 0)
            js = bag.joint_state_msg(t, JOINTS, (0.1, 0.2), (0.0, 0.0), (0.0, 0.0))
            vc = bag.valve_command_msg(t, JOINTS, (0.0, 0.0), (4.0, 4.0), (4.0, 4.0))
            if live:
                writer.write("/joint_states", js, sent + RECV, sent)
                writer.write("/valve_command", vc, sent + ANSWER, sent + ANSWER - RECV)
                if k == 100:   # a repeat of an answered stamp, later: not a second round trip
                    writer.write("/valve_command", vc, sent + 50 * ANSWER, sent + 50 * ANSWER)
            else:              # as exo simulate writes: logged at the stamps
                writer.write("/joint_states", js, t)
                writer.write("/valve_command", vc, t)
        end = T0 + N * DT
        writer.write("/diagnostics", _final_plant_status(end), end + 1000)
    return path


def _summary(tmp_path, live):
    path = _write(tmp_path / "run", live)
    logs = tmp_path / "logs"
    logs.mkdir()
    code = rig_report.main(["summary", str(path), CONFIG, str(logs), "--check", "nodes=ok"])
    return code, json.loads((logs / "summary.json").read_text())


def test_the_loop_figures_are_run_wide_from_the_bag(tmp_path, capsys):
    _, summary = _summary(tmp_path, live=True)
    out = capsys.readouterr().out
    loop = summary["loop"]
    assert loop["samples"] == N - len(LOST) and loop["missing_samples"] == len(LOST)
    assert loop["duration_s"] == pytest.approx((N - 1) * DT / 1e9)
    assert loop["sample_rate_hz"] == pytest.approx((N - len(LOST) - 1) / ((N - 1) * DT / 1e9))
    assert loop["clock"] == "send times"
    assert loop["rate_hz"] == pytest.approx(loop["sample_rate_hz"], rel=1e-3)
    # one period of 0.8 ms (the slow send) and the next of 0.2 ms; the hole is not a period
    assert loop["period"]["p50_ms"] == pytest.approx(0.5)
    assert loop["period"]["max_ms"] == pytest.approx(0.8)
    assert loop["round_trip"] == {"p50_ms": pytest.approx(1.0), "p99_ms": pytest.approx(1.0),
                                  "max_ms": pytest.approx(1.0)}
    assert loop["answered_pct"] == pytest.approx(100.0)
    assert f"rate {loop['rate_hz']:.1f} Hz (send times)" in out
    assert "round trip (sample sent -> command received): p50 1.000" in out


def test_the_last_diagnostics_window_gives_no_zero_or_nan(tmp_path, capsys):
    _, summary = _summary(tmp_path, live=True)
    out = capsys.readouterr().out
    plant_loop = summary["counters"]["/plant: loop"]
    commands = summary["counters"]["/plant: valve commands"]
    for key in ("rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms", "publish_delay_p50_ms"):
        assert key not in plant_loop
    assert "round_trip_p50_ms" not in commands and "round_trip_p99_ms" not in commands
    assert "sim_time_s" not in plant_loop                       # empty: not available
    assert plant_loop["samples_published"] == N and commands["ticks_fresh_command_pct"] == 99.5
    assert "nan" not in out.lower() and "rate_hz 0" not in out


def test_an_offline_bag_has_no_wall_clock_figures(tmp_path, capsys):
    """Logged at its stamps: no send or receive times, so no rate, period or round trip."""
    _, summary = _summary(tmp_path, live=False)
    out = capsys.readouterr().out
    loop = summary["loop"]
    assert loop["samples"] == N - len(LOST) and loop["missing_samples"] == len(LOST)
    for key in ("clock", "rate_hz", "period", "round_trip", "answered_pct"):
        assert key not in loop
    line = next(s for s in out.splitlines() if s.startswith("loop (from the bag"))
    assert "rate n/a" in line and "period n/a" in line
    assert "round trip (no receive times in the bag): n/a" in out
    assert "nan" not in out.lower()


def test_tracking_leaves_out_the_ticks_without_a_reference_and_counts_them(tmp_path, capsys):
    """Ticks answered in SAFE_STALE_REFERENCE carry no reference (NaN): the RMS error is over
    the others, never NaN, and the summary says how many were left out."""
    from exo_msgs.msg import ControllerState as CS
    path = tmp_path / "run"
    error_deg, stale = 0.5, range(300, 400)
    with bag.BagWriter(path) as writer:
        writer.add_standard_topics(["/joint_states", "/controller_state"])
        for k in range(N):
            t = T0 + k * DT
            ref = (math.nan, math.nan) if k in stale else (0.1 + math.radians(error_deg), 0.2)
            mode = CS.MODE_SAFE_STALE_REFERENCE if k in stale else CS.MODE_TRACKING
            writer.write("/joint_states", bag.joint_state_msg(t, JOINTS, (0.1, 0.2), (0, 0), (0, 0)), t)
            writer.write("/controller_state", bag.controller_state_msg(
                t, JOINTS, "psmc", mode, ref, (0.1, 0.2), (0, 0), (0.1, 0.2), (0, 0),
                (False, False), (0.0, 0.0)), t)
    from exo_rig.config import load_config
    with bag.BagReader(path) as reader:
        tr = rig_report.tracking(reader, load_config(CONFIG))
    assert tr["without_reference"] == len(stale)
    assert tr["joints"]["hip"]["rms_error_deg"] == pytest.approx(error_deg)
    assert tr["joints"]["knee"]["rms_error_deg"] == pytest.approx(0.0)
    assert tr["joints"]["hip"]["samples"] == N - len(stale)
