"""`exo monitor`: its figures (exo_tools.monitor, no ROS) and the command through real
topics in the test's ROS domain (a publisher standing in for the rig)."""
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from exo_tools.monitor import (
    Monitor,
    answered,
    format_view,
    parse_value,
    stream_figures,
)

MS = 1_000_000


# ----------------------------------------------------------------------------- pure


def test_stream_figures_rate_and_largest_stamp_gap():
    recv = [k * MS for k in range(1000)]
    stamps = [k * MS // 2 for k in range(1000)]
    stamps[600:] = [s + 250 * MS for s in stamps[600:]]        # a 250 ms hole
    f = stream_figures(recv, stamps, window_s=0.5)
    assert f["rate_hz"] == pytest.approx(2000.0) and f["messages"] == 1000
    assert f["stamp_gap_max_ms"] == pytest.approx(250.5)
    assert stream_figures([], [], 1.0) == {"rate_hz": 0.0, "messages": 0, "stamp_gap_max_ms": None}


def test_answered_pairs_commands_with_samples_also_across_windows():
    previous = {}
    samples = ([0, 10, 20, 30], [100, 200, 300, 400])
    commands = ([5, 14], [100, 200])                       # 300 and 400 not answered yet
    share, delays = answered(samples, commands, previous)
    assert share == 50.0 and delays == pytest.approx([5e-6, 4e-6])
    assert previous == {300: 20, 400: 30}
    share, delays = answered(([40], [500]), ([41, 46], [300, 500]), previous)
    assert share == 100.0 and delays == pytest.approx([21e-6, 6e-6])   # 300 answered late
    assert previous == {}
    assert answered(([], []), ([], []), {})[0] is None


def test_snapshot_from_streams_diagnostics_and_tracking():
    mon = Monitor(("/joint_states", "/valve_command"), start_ns=0)
    for k in range(2000):
        t = k * MS // 2
        mon.windows["/joint_states"].take(t, t)
        if k % 4:                                   # three commands of four
            mon.windows["/valve_command"].take(t + MS // 5, t)
    mon.on_diagnostics("/plant: valve commands", {"safe_state": "False", "commands_rejected": "7",
                                                  "rejected_bad_names": "7",
                                                  "round_trip_p50_ms": "0.31",
                                                  "ticks_fresh_command_pct": "97.5"}, 1)
    mon.on_diagnostics("/controller: control", {"lifecycle_state": "active", "mode": "TRACKING",
                                                "reference_rejected": "2", "compute_p50_us": "nan"})
    mon.on_tracking_error((math.radians(1.0), -math.radians(2.0)))
    mon.on_tracking_error((-math.radians(1.0), math.radians(2.0)))
    snap = mon.snapshot(1_000_000_000)
    json.dumps(snap, allow_nan=False)                              # one JSON line, no NaN
    assert snap["topics"]["/joint_states"]["rate_hz"] == pytest.approx(2000.0)
    assert snap["topics"]["/valve_command"]["rate_hz"] == pytest.approx(1500.0)
    assert snap["loop"]["answered_pct"] == pytest.approx(75.0)
    assert snap["loop"]["answer_delay_p50_ms"] == pytest.approx(0.2)
    assert snap["plant"] == {"node": "/plant", "safe_state": "False", "round_trip_p50_ms": 0.31,
                             "ticks_fresh_command_pct": 97.5}
    assert snap["controller"]["mode"] == "TRACKING"
    assert snap["tracking_error"]["hip"]["rms_deg"] == pytest.approx(1.0)
    assert snap["tracking_error"]["knee"]["max_abs_deg"] == pytest.approx(2.0)
    assert snap["rejected"] == {"/plant": {"commands_rejected": 7, "rejected_bad_names": 7},
                                "/controller": {"reference_rejected": 2}}
    assert snap["levels"]["/plant: valve commands"] == 1
    view = format_view(snap, "33")
    for text in ("/joint_states", "2000.0", "answered 75.0 %", "round trip p50 0.31 ms",
                 "mode TRACKING", "hip RMS 1.000", "commands_rejected 7"):
        assert text in view, view
    later = mon.snapshot(2_000_000_000)          # a new window: nothing arrived since
    assert later["topics"]["/joint_states"]["messages"] == 0 and later["tracking_error"] is None
    assert mon.windows["/joint_states"].total == 2000


def test_parse_value():
    assert parse_value("3") == 3 and parse_value("0.5") == 0.5 and parse_value("nan") is None
    assert parse_value("True") == "True" and parse_value("[4, 4]") == "[4, 4]"


# ----------------------------------------------------------------------------- command


def _monitor(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "exo_tools.cli", "monitor", *args],
                            env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kwargs)


def test_nothing_found_is_one_line_and_exit_1():
    proc = _monitor("--wait", "1", "--period", "0.2")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "nothing of the rig found" in err
    assert f"ROS domain {os.environ['ROS_DOMAIN_ID']}" in err


def test_the_monitor_counts_real_topics_and_reads_diagnostics(ros_context, executor):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from ros_fixtures import spin_until
    from sensor_msgs.msg import JointState

    from exo_msgs.msg import ValveCommand
    from exo_rig.codec import flat_layout
    from exo_rig.qos import diagnostics_qos, stream_qos

    node = rclpy.create_node("fake_rig", context=ros_context)
    executor.add_node(node)
    js = node.create_publisher(JointState, "/joint_states", stream_qos())
    vc = node.create_publisher(ValveCommand, "/valve_command", stream_qos())
    diag = node.create_publisher(DiagnosticArray, "/diagnostics", diagnostics_qos())
    layout = flat_layout("exo_msgs/msg/ValveCommand", ["hip", "knee"])
    proc = _monitor("--json", "--period", "0.5", "--duration", "6", "--topics", "/joint_states",
                    "/valve_command")
    try:
        spin_until(executor, lambda: js.get_subscription_count() >= 1
                   and vc.get_subscription_count() >= 1 and diag.get_subscription_count() >= 1,
                   30, "the monitor's subscriptions")
        status = DiagnosticStatus(name="/plant: valve commands", values=[
            KeyValue(key="safe_state", value="True"), KeyValue(key="commands_rejected", value="5")])
        diag.publish(DiagnosticArray(status=[status]))
        t0 = 1_000 * 10**9
        sent = 0
        start = time.monotonic()
        while time.monotonic() - start < 2.0:        # 500 Hz for 2 s, every sample answered
            for _ in range(5):
                t = t0 + sent * 2 * MS
                js.publish(layout.encode(t, (0.1, 0.2), (0.0, 0.0), (0.0, 0.0)))
                vc.publish(layout.encode(t, (0.5, -0.5), (4.5, 3.5), (3.5, 4.5)))
                sent += 1
            time.sleep(0.01)
            executor.spin_once(timeout_sec=0)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
    assert proc.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) >= 3
    received = sum(s["topics"]["/joint_states"]["messages"] for s in lines)
    assert received >= 0.9 * sent, (received, sent)   # best effort: a starved reader may drop a few
    busy = [s for s in lines if s["topics"]["/joint_states"]["messages"] > 100]
    assert busy and all(s["loop"]["answered_pct"] > 80 for s in busy)
    assert max(s["topics"]["/joint_states"]["rate_hz"] for s in busy) > 250
    assert lines[-1]["plant"]["safe_state"] == "True"
    assert lines[-1]["rejected"] == {"/plant": {"commands_rejected": 5}}


def test_ctrl_c_ends_the_monitor_cleanly(ros_context, executor):
    import rclpy
    from sensor_msgs.msg import JointState

    from exo_rig.qos import stream_qos

    node = rclpy.create_node("fake_rig", context=ros_context)
    js = node.create_publisher(JointState, "/joint_states", stream_qos())
    proc = _monitor("--period", "0.3")
    try:
        end = time.monotonic() + 30
        while js.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.1)
        for k in range(20):
            msg = JointState()
            msg.header.stamp.sec = 5 + k
            js.publish(msg)
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and err.strip() == ""
    assert "exo monitor" in out and "/joint_states" in out
