"""scripts/run_rig.sh through its exit status and output: usage errors before anything
starts, a lockstep run with its summary (printed and in summary.json), a node that dies at
start-up, an interrupted run, a killed recorder, and a failed replay check naming itself.
The runs are lockstep (deterministic) and short."""
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from _procs import cleanup, descendants

from exo_tools import bag, rig_report

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "run_rig.sh"
JOINTS = ["hip", "knee"]


def _env():
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] != "0"
    return env


def run_rig(*args, timeout=400):
    """Run the script to its end; on a timeout, SIGINT lets it stop its nodes first (they run
    in process groups of their own, which no signal to the script's group reaches)."""
    proc = start_rig(*args)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        pytest.fail(f"run_rig.sh {' '.join(args)} still ran after {timeout} s:\n{err[-2000:]}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def start_rig(*args):
    return subprocess.Popen(["bash", str(SCRIPT), *args], cwd=ROOT, env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.mark.parametrize("args,message", [
    (["--duration", "0"], "--duration 0: must be"),
    (["--duration", "-1"], "--duration -1: must be"),
    (["--duration", "abc"], "--duration 'abc'"),
    (["--duration", "inf"], "--duration inf: must be"),
    (["--duration"], "--duration needs a value"),
    (["--config", "no/such.yaml"], "no such file"),
    (["--controller", "lqr"], "controller.type"),
    (["--frobnicate"], "unknown option --frobnicate"),
    (["--loop-domain", "abc"], "--loop-domain abc: a ROS domain 1-232"),
    (["--loop-domain", "0"], "--loop-domain 0: a ROS domain 1-232"),
    (["--loop-domain", os.environ["ROS_DOMAIN_ID"]], "other than ROS_DOMAIN_ID"),
])
def test_usage_errors_exit_2_at_once_with_one_line(args, message, tmp_path):
    proc = run_rig(*args, "--output", str(tmp_path / "bag"), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("run_rig: ") and message in proc.stderr
    assert not any(tmp_path.iterdir()), "nothing is started or created"


def test_a_broken_config_is_one_line_with_line_and_column(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("experiment:\n  duration_s: [3\n")
    proc = run_rig("--config", str(bad), "--output", str(tmp_path / "bag"), timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert f"{bad}:3:" in proc.stderr and "Traceback" not in proc.stderr


def test_a_lockstep_run_passes_and_saves_its_summary(tmp_path):
    out = tmp_path / "run"
    proc = run_rig("--lockstep", "--duration", "6", "--output", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    logs = Path(f"{out}_logs")
    assert f"logs: {logs}" in proc.stderr and f"summary: {logs / 'summary.json'}" in proc.stderr
    own = int(os.environ["ROS_DOMAIN_ID"])
    loop = own + 1 if own < 101 else own - 1
    assert f"loop domain {loop}, shown on domain {own}" in proc.stderr   # the default
    summary = json.loads((logs / "summary.json").read_text())
    assert set(summary["checks"]) == {"nodes", "shutdown", "bag", "tracking", "replay"}
    assert all(v is None for v in summary["checks"].values())
    modes = summary["tracking"]["controller_modes"]
    assert set(modes) == {"WAITING", "TRACKING"}, modes          # names, not numbers
    assert summary["tracking"]["metric_start_s"] == 5.0          # the control start (6 s run)
    assert summary["replay"]["joints"]["hip"]["rms_error_deg"] < 0.01   # lockstep: exact
    counters = summary["counters"]
    assert any(k.startswith("/plant") and v.get("commands_rejected") == 0 for k, v in counters.items())
    modes_line = next(line for line in proc.stdout.splitlines() if "controller modes:" in line)
    assert "checks:" in proc.stdout and "WAITING" in modes_line and "TRACKING" in modes_line
    assert "Traceback" not in proc.stdout + proc.stderr


def test_a_node_that_dies_at_start_up_ends_the_run_at_once(tmp_path):
    params = tmp_path / "nodes.yaml"
    params.write_text((ROOT / "config" / "nodes.yaml").read_text().replace(
        "feedback_timeout_s: 0.02 ", "feedback_timeout_s: -5.0 "))
    started = time.monotonic()
    proc = run_rig("--lockstep", "--duration", "300", "--params", str(params), "--output",
                   str(tmp_path / "run"), timeout=120)
    assert proc.returncode == 1
    assert time.monotonic() - started < 100, "the run waited for its duration"
    assert "node controller (exit status 1" in proc.stderr and "feedback_timeout_s" in proc.stderr
    assert "FAILED checks: nodes" in proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr


def _stop(proc):
    """A script still running after a failed check: SIGINT, so that it stops its nodes; if it
    does not stop, it and every process it started are ended (its nodes, each in a process
    group of its own, would outlive a killed script)."""
    if proc.poll() is None:
        tree = descendants(proc.pid)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            tree = sorted(set(tree) | set(descendants(proc.pid)))
            proc.kill()
            proc.wait()
            cleanup(tree)


def _pid_of(proc, name, deadline_s=60):
    """The pid run_rig.sh printed for node ``name`` (reads its stderr line by line)."""
    end = time.monotonic() + deadline_s
    lines = []
    while time.monotonic() < end:
        line = proc.stderr.readline()
        lines.append(line)
        m = re.search(rf"started {name} \(pid (\d+)\)", line)
        if m:
            return int(m.group(1)), lines
    pytest.fail(f"no pid of {name}: {''.join(lines)}")


def _wait_for(condition, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_an_interrupted_run_exits_130_and_finishes_its_bag(tmp_path):
    out = tmp_path / "run"
    proc = start_rig("--lockstep", "--duration", "600", "--output", str(out))
    try:
        _pid_of(proc, "plant")
        _wait_for(lambda: any(p.stat().st_size > 20000 for p in out.glob("*.mcap")), 90,
                  "the bag to grow")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        _stop(proc)
    assert proc.returncode == 130, err
    assert "interrupted" in err and (out / "metadata.yaml").is_file()
    assert (Path(f"{out}_logs") / "summary.json").is_file()
    assert "Traceback" not in err


def test_a_killed_recorder_is_named_and_the_recovery_command_given(tmp_path):
    out = tmp_path / "run"
    proc = start_rig("--lockstep", "--duration", "600", "--output", str(out))
    try:
        pid, _ = _pid_of(proc, "recorder")
        _wait_for(lambda: any(p.stat().st_size > 20000 for p in out.glob("*.mcap")), 90,
                  "the bag to grow")
        os.kill(pid, signal.SIGKILL)
        stdout, err = proc.communicate(timeout=90)
    finally:
        _stop(proc)
    assert proc.returncode == 1, err
    assert "node recorder (exit status" in err
    assert f"exo bag recover {out} {out}_recovered" in err + stdout
    summary = json.loads((Path(f"{out}_logs") / "summary.json").read_text())
    assert summary["checks"]["bag"] is not None and summary["recover"].startswith("exo bag recover")
    assert "Traceback" not in stdout + err


def test_the_replay_check_fails_on_a_gap_and_names_itself(tmp_path, capsys):
    """The summary of a bag with a 250 ms hole in its samples: exit 1, check `replay`."""
    path = tmp_path / "gap"
    t0, dt = 1_800_000_000_000_000_000, 500_000
    with bag.BagWriter(path) as writer:
        writer.add_standard_topics(["/joint_states", "/valve_command"])
        for k in range(4000):
            if 1000 <= k < 1500:
                continue   # 250 ms of samples and commands lost
            t = t0 + k * dt
            writer.write("/joint_states", bag.joint_state_msg(t, JOINTS, (0.1, 0.2), (0.0, 0.0),
                                                              (0.0, 0.0)), t)
            writer.write("/valve_command", bag.valve_command_msg(t, JOINTS, (0.0, 0.0), (4.0, 4.0),
                                                                 (4.0, 4.0)), t + 100_000)
    logs = tmp_path / "logs"
    logs.mkdir()
    config = str(ROOT / "config" / "default.yaml")
    code = rig_report.main(["summary", str(path), config, str(logs), "--check", "nodes=ok"])
    cap = capsys.readouterr()
    assert code == 1
    summary = json.loads((logs / "summary.json").read_text())
    assert summary["checks"]["nodes"] is None
    assert summary["checks"]["replay"] is not None and "gap" in summary["checks"]["replay"]
    assert "FAILED checks: tracking, replay" in cap.err    # no /controller_state either
    assert "replay     FAILED" in cap.out

