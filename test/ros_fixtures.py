"""Fixtures and helpers for launch-free ROS tests: a fresh rclpy context per test,
and waits on real conditions (matched endpoints, received messages) with timeouts."""
import os
import subprocess
import sys
import time
from collections.abc import Callable

import pytest


def ros_env() -> dict:
    """Environment for a child process that must join this test's ROS graph."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] != "0"
    return env


@pytest.fixture
def ros_context():
    """An initialised rclpy context of its own, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    context.try_shutdown()


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on the test's context; nodes added to it are destroyed after the test."""
    from rclpy.executors import SingleThreadedExecutor

    exe = SingleThreadedExecutor(context=ros_context)
    yield exe
    close_executor(exe)


def close_executor(exe) -> None:
    """Destroy the nodes added to ``exe``, then shut it down (fixture teardown)."""
    for node in list(exe.get_nodes()):
        exe.remove_node(node)
        node.destroy_node()
    exe.shutdown()


def spin_until(executor, condition: Callable[[], bool], timeout_s: float,
               what: str | Callable[[], str] = "condition") -> None:
    """Spin `executor` until `condition()` is true; fail the test after `timeout_s`, saying
    `what` was awaited (a callable is asked at that moment, so it can tell what is missing)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for "
                        f"{what() if callable(what) else what}")
        executor.spin_once(timeout_sec=0.01)


def wait_for_subscribers(executor, publisher, count: int = 1, timeout_s: float = 10.0) -> None:
    spin_until(executor, lambda: publisher.get_subscription_count() >= count, timeout_s,
               f"{count} subscriber(s) on {publisher.topic_name}")


def wait_for_publishers(executor, subscription, count: int = 1, timeout_s: float = 10.0) -> None:
    spin_until(executor, lambda: subscription.get_publisher_count() >= count, timeout_s,
               f"{count} publisher(s) on {subscription.topic_name}")


def start_python(code_or_args, **kwargs) -> subprocess.Popen:
    """Start a child Python in this test's ROS domain (a list = module args, a str = code)."""
    args = ["-c", code_or_args] if isinstance(code_or_args, str) else list(code_or_args)
    return subprocess.Popen([sys.executable, *args], env=ros_env(), **kwargs)


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """Stop a child we started: SIGINT (so Fast DDS cleans its shared memory), then wait."""
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def other_domain_id() -> int:
    """A second ROS domain for this test process (1-101, never 0, not its own): the user's
    domain of a rig whose loop runs on the test's own domain."""
    own = int(os.environ["ROS_DOMAIN_ID"])
    return 1 + (own - 1 + 50) % 101
