"""Test-wide ROS isolation.

Set before anything imports rclpy: discovery stays on loopback, and this test process
gets a ROS domain of its own (1-101, never 0), chosen from its PID so that two test
runs on one machine rarely share one. A run can pin it with EXO_TEST_ROS_DOMAIN_ID.
"""
import os
import sys
from pathlib import Path

# bench/_procs.py: the process helpers the script tests share with the benchmarks
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from _procs import children_take_sigint  # noqa: E402

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = os.environ.get("EXO_TEST_ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
# ament_index_python needs the prefix; the wheels don't set it.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

pytest_plugins = ["ros_fixtures"]

# A suite started in the background (`make test &`, nohup, a runner without a terminal)
# inherits SIGINT ignored, and so would every script, node and `exo` command it starts: the
# tests that stop one with SIGINT would see it ignored (a background job ignores Ctrl-C by
# design).
children_take_sigint()

# Tests that run the node graph against the wall clock (plant at 2 kHz, controller, reference
# in separate processes) need most of this 2-core machine; when it is shared they fail on
# scheduler stalls, not on the rig. They run with EXO_REALTIME_TESTS=1 (`make test-realtime`),
# each with two re-runs; the default suite skips them (lockstep and in-process node tests
# cover the same logic deterministically) and says so in its last line.
#
# EXO_CONFORMANCE=1 (`make conformance`) runs the bridge conformance suite (with the same
# re-runs, named in its verdict line) and fails the run when no conformance test passed: a
# suite that skipped everything has checked nothing.
REAL_TIME_MODULES = ("test_node_faults", "test_bridge_conformance")
CONFORMANCE_MODULE = "test_bridge_conformance"
WALL_CLOCK_SKIP = "wall-clock test: set EXO_REALTIME_TESTS=1"
_conformance_verdict = []


def _module_name(item) -> str:
    return item.module.__name__.rsplit(".", 1)[-1]


def pytest_collection_modifyitems(config, items):
    import pytest

    run_real_time = os.environ.get("EXO_REALTIME_TESTS") == "1"
    conformance = os.environ.get("EXO_CONFORMANCE") == "1"
    for item in items:
        name = _module_name(item)
        if name not in REAL_TIME_MODULES:
            continue
        if run_real_time or (conformance and name == CONFORMANCE_MODULE):
            # a re-run is shown in the verdict line (conformance) and in pytest's summary
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
        else:
            item.add_marker(pytest.mark.skip(reason=WALL_CLOCK_SKIP))


def pytest_sessionfinish(session, exitstatus):
    if os.environ.get("EXO_CONFORMANCE") != "1":
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    stats = reporter.stats if reporter is not None else {}

    def conformance(key):
        return [r for r in stats.get(key, ()) if CONFORMANCE_MODULE in getattr(r, "nodeid", "")
                and getattr(r, "when", "call") in ("call", "setup")]
    passed, failed = conformance("passed"), conformance("failed") + conformance("error")
    skipped = conformance("skipped")
    if exitstatus != 0 and not (passed or failed or skipped):   # pytest.exit() or a crash
        _conformance_verdict.append("conformance: FAILED: stopped before any test finished "
                                    "(the reason is above)")
        session.exitstatus = exitstatus if exitstatus in (1, 2) else 1
    elif failed or exitstatus != 0:
        _conformance_verdict.append(f"conformance: FAILED ({len(failed)} failed, "
                                    f"{len(passed)} passed, {len(skipped)} skipped)")
        if session.exitstatus == 0:
            session.exitstatus = 1
    elif not passed:
        _conformance_verdict.append(f"conformance: FAILED: no conformance test ran "
                                    f"({len(skipped)} skipped); nothing was checked")
        session.exitstatus = 1
    else:
        skips = f", {len(skipped)} skipped: {'; '.join(_skip_reasons(skipped))}" if skipped else ""
        reruns = sorted({r.nodeid.rsplit("::", 1)[-1] for r in conformance("rerun")})
        again = f", passed only on a re-run: {', '.join(reruns)}" if reruns else ""
        _conformance_verdict.append(f"conformance: passed ({len(passed)} passed{skips}{again})")


def _skip_reasons(reports) -> list:
    reasons = []
    for r in reports:
        longrepr = r.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
        reasons.append(f"{r.nodeid.rsplit('::', 1)[-1]} ({reason.removeprefix('Skipped: ')})")
    return reasons


def pytest_unconfigure(config):
    # After pytest's own summary line, so that these are the run's last lines.
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    lines = []
    skipped = reporter.stats.get("skipped", ()) if reporter is not None else ()
    wall_clock = [r for r in skipped if WALL_CLOCK_SKIP in str(r.longrepr)]
    if wall_clock:
        lines.append(f"{len(wall_clock)} wall-clock tests skipped (node faults, bridge "
                     f"conformance): run `make test-realtime` and `make conformance`")
    lines += _conformance_verdict
    for line in lines:
        if reporter is not None:
            reporter.write_line(line)
        else:
            print(line)
