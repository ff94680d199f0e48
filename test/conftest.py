"""Test-wide ROS isolation.

Set before anything imports rclpy: discovery stays on loopback, and this test process
gets a ROS domain of its own (1-101, never 0), chosen from its PID so that two test
runs on one machine rarely share one. A run can pin it with EXO_TEST_ROS_DOMAIN_ID.
"""
import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = os.environ.get("EXO_TEST_ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
# ament_index_python needs the prefix; the wheels don't set it.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

pytest_plugins = ["ros_fixtures"]

# Tests that run the node graph against the wall clock (plant at 2 kHz, controller, reference
# in separate processes) need most of this 2-core machine; when it is shared they fail on
# scheduler stalls, not on the rig. They run with EXO_REALTIME_TESTS=1 (`make test-realtime`),
# each with two re-runs; the default suite skips them (lockstep and in-process node tests
# cover the same logic deterministically).
REAL_TIME_MODULES = ("test_node_faults", "test_bridge_conformance")


def pytest_collection_modifyitems(config, items):
    import pytest

    run_real_time = os.environ.get("EXO_REALTIME_TESTS") == "1"
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in REAL_TIME_MODULES:
            if run_real_time:
                item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
            else:
                item.add_marker(pytest.mark.skip(reason="wall-clock test: set EXO_REALTIME_TESTS=1"))
