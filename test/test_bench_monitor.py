"""bench/bench_monitor.py's reading of a run (no run, no timing): the rig's round trip and
rate come from the summary's run-wide ``loop`` block, and only numbers reach a median (text,
NaN and missing figures are left out, not a crash)."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_monitor", ROOT / "bench" / "bench_monitor.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _summary(loop=None, round_trip_text="nan"):
    summary = {
        "counters": {
            "/plant: loop": {"samples": 12001, "rate_hz": 0},
            "/plant: valve commands": {"ticks_fresh_command_pct": 99.1, "safe_state_entries": 0,
                                       "round_trip_p50_ms": round_trip_text, "safe_state": "False"},
        },
        "tracking": {"joints": {"hip": {"rms_error_deg": 0.5}, "knee": {"rms_error_deg": None}}},
    }
    if loop is not None:
        summary["loop"] = loop
    return summary


def test_the_round_trip_and_rate_are_the_run_wide_figures(bench):
    loop = {"rate_hz": 1999.5, "round_trip": {"p50_ms": 0.41, "p99_ms": 1.9, "max_ms": 3.0}}
    f = bench.rig_figures(_summary(loop))
    assert f["round_trip_p50_ms"] == 0.41 and f["round_trip_p99_ms"] == 1.9
    assert f["loop_rate_hz"] == 1999.5                     # not the last window's 0 Hz
    assert f["fresh_pct"] == 99.1 and f["safe_state_entries"] == 0
    assert f["hip_rms_deg"] == 0.5 and f["knee_rms_deg"] is None


def test_a_figure_the_run_could_not_give_is_none(bench):
    f = bench.rig_figures(_summary(loop=None))     # a summary without the loop block
    assert f["round_trip_p50_ms"] is None and f["loop_rate_hz"] is None


def test_medians_take_numbers_only(bench):
    runs = [{"monitor": False, "round_trip_p50_ms": "nan", "fresh_pct": 98.0},
            {"monitor": False, "round_trip_p50_ms": 0.5, "fresh_pct": float("nan")},
            {"monitor": False, "round_trip_p50_ms": 0.7, "fresh_pct": True},
            {"monitor": True, "round_trip_p50_ms": None}]
    m = bench.side_medians(runs, ["round_trip_p50_ms", "fresh_pct"])
    assert m["without"] == {"round_trip_p50_ms": pytest.approx(0.6), "fresh_pct": 98.0}
    assert m["with"] == {"round_trip_p50_ms": None, "fresh_pct": None}


def test_the_monitor_medians_skip_text_and_empty_windows(bench):
    def line(messages, rate, answered):
        return {"topics": {"/joint_states": {"messages": messages, "rate_hz": rate},
                           "/valve_command": {"messages": messages, "rate_hz": rate}},
                "loop": {"answered_pct": answered}}
    lines = [line(0, 0.0, None), line(10, 1.0, 1.0), line(2000, 2000.0, 99.0),
             line(2000, 1990.0, "n/a"), line(2000, 2010.0, 97.0), line(5, 5.0, 5.0)]
    f = bench.monitor_figures(lines, cpu=float("nan"))
    assert f["monitor_windows"] == 3
    assert f["monitor_joint_states_hz"] == 2000.0 and f["monitor_answered_pct"] == 98.0
    assert f["monitor_cpu_pct"] is None
