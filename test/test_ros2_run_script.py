"""scripts/ros2_run_rig.sh, the README's `ros2 run` pattern: the four nodes started from a
non-interactive script and stopped cleanly. There is no `ros2` command here, so a stand-in
on PATH behaves as `ros2 run` does: it starts the node as its child, does not pass SIGINT on
(started from a script it has SIGINT ignored), and dies on SIGTERM leaving its child behind.
The script must still stop every node, and the recorder must finish its bag."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _procs import alive, cleanup, descendants

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "ros2_run_rig.sh"

FAKE_ROS2 = f"""#!{sys.executable}
# `ros2 run PKG EXE ARGS...` as far as signals go: the node is a child; SIGINT is not
# forwarded (ignored here), SIGTERM kills this process and orphans the node.
import os, signal, subprocess, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
assert sys.argv[1] == "run", sys.argv
exe = os.path.join(os.environ["VIRTUAL_ENV"], "lib", sys.argv[2], sys.argv[3])
sys.exit(subprocess.Popen([exe, *sys.argv[4:]]).wait())
"""


def _env(fake_bin=None):
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] != "0"
    if fake_bin is not None:
        env["PATH"] = f"{fake_bin}{os.pathsep}{env['PATH']}"
    return env


@pytest.fixture
def fake_ros2(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "ros2").write_text(FAKE_ROS2)
    (bin_dir / "ros2").chmod(0o755)
    return bin_dir


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_script_stops_every_node_through_ros2_run(sig, fake_ros2, tmp_path):
    proc = subprocess.Popen(["bash", str(SCRIPT), "600"], cwd=tmp_path, env=_env(fake_ros2),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    tree = []
    try:
        end = time.monotonic() + 90
        # four `ros2 run` stand-ins, each with its node, and the recorder writing
        while time.monotonic() < end:
            tree = descendants(proc.pid)
            if len(tree) >= 8 and list((tmp_path / "runs").glob("*/*.mcap")):
                break
            time.sleep(0.2)
        assert len(tree) >= 8, f"nodes did not start: {tree}"
        time.sleep(1.0)
        proc.send_signal(sig)
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the script still runs 60 s after {sig.name}; left: "
                        f"{[p for p in tree if alive(p)]}")
    finally:
        if proc.poll() is None:
            proc.kill()
        cleanup(tree)
    left = [p for p in tree if alive(p)]
    assert not left, f"processes left running: {left}\n{out}"
    assert proc.returncode == 130, out
    bags = list((tmp_path / "runs").glob("*/metadata.yaml"))
    assert bags, f"the recorder did not finish its bag (SIGINT did not reach it):\n{out}"


def test_a_run_to_its_end_without_ros2(tmp_path):
    """No `ros2` on PATH: the venv's lib/PKG/EXE wrappers; the plant ends the run."""
    proc = subprocess.Popen(["bash", str(SCRIPT), "2"], cwd=tmp_path, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    tree = []
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and len(tree) < 4:
            tree = descendants(proc.pid)
            time.sleep(0.2)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        cleanup(tree)
    assert proc.returncode == 0, out
    assert not [p for p in tree if alive(p)]
    assert list((tmp_path / "runs").glob("*/metadata.yaml")), out
