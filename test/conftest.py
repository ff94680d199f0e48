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
