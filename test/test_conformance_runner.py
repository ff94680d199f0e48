"""`make conformance` tells the truth: a bridge command that does not start, or a run in
which no conformance test passed, fails with the reason in its last line; the default suite
says in its last line that it skipped the wall-clock tests. (The suite itself, against the
plant, is a wall-clock run: `make conformance`.)"""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _env(**extra):
    env = dict(os.environ)
    env["EXO_TEST_ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]   # this test's own domain
    env.pop("EXO_REALTIME_TESTS", None)
    env.pop("EXO_CONFORMANCE", None)
    env.update(extra)
    return env


def _pytest(*args, **env):
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          cwd=ROOT, env=_env(**env), capture_output=True, text=True, timeout=300, check=False)


def test_make_conformance_with_a_bridge_that_exits_fails_and_says_why():
    proc = subprocess.run(["make", "-s", "conformance", "BRIDGE=/bin/false"], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=120, check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    assert "the bridge ('/bin/false') exited with status 1" in out
    assert "conformance: FAILED" in out
    assert "Traceback" not in out


def test_a_conformance_run_that_checked_nothing_fails():
    proc = _pytest("test/conformance", "-k", "reset", EXO_CONFORMANCE="1",
                   EXO_BRIDGE_RESET_SERVICE="")
    assert proc.returncode != 0, proc.stdout
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("conformance: FAILED: no conformance test ran") and "nothing was checked" in last


def test_the_default_suite_says_it_skipped_the_wall_clock_tests():
    proc = _pytest("test/conformance", "-k", "reset or garbage")
    assert proc.returncode == 0, proc.stdout
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("2 wall-clock tests skipped") and "make conformance" in last
