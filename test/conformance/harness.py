"""Test-side pieces for driving the rig's nodes through real topics: a probe node that
records what the graph publishes, command builders, and child processes of our own that
are started in their own process group and stopped with SIGINT.

Used by test/test_node_*.py, test/test_lockstep.py and the bridge conformance suite.
"""
from __future__ import annotations

import math
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_fixtures import close_executor, ros_env, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from exo_msgs.msg import ControllerState, PlantDiagnostics, ValveCommand
from exo_rig.contract import JOINT_NAMES, NS_PER_S, set_stamp, stamp_ns
from exo_rig.nodes import make_executor
from exo_rig.qos import diagnostics_qos, stream_qos

JOINTS = list(JOINT_NAMES)


@pytest.fixture
def executor(ros_context):
    """ros_fixtures' ``executor`` with the executor the nodes use (EventsExecutor): import
    it into a test module to replace the SingleThreadedExecutor, which cannot keep up with
    a 2 kHz node in the same process (the probe would answer samples long gone)."""
    exe = make_executor(context=ros_context)
    yield exe
    close_executor(exe)


@pytest.fixture
def no_gc():
    """The cyclic garbage collector off for the test: with tens of thousands of stored
    messages its full passes stall this process for 100+ ms, and a test that stands in
    for a 2 kHz controller must not stall (the messages hold no cycles)."""
    import gc
    gc.collect()
    gc.disable()
    yield
    gc.enable()
    gc.collect()


@pytest.fixture
def probe_node(ros_context, executor):
    """A plain node for the test's publishers and subscriptions, spun by ``executor``."""
    import rclpy
    node = rclpy.create_node("probe", context=ros_context)
    executor.add_node(node)
    return node
DT_NS = 500_000
BIG_DEPTH = 100_000  # keep everything: a slow test reader must not lose samples


def valve_command(stamp: int, delta_p: Sequence[float], names: Sequence[str] = JOINTS,
                  pressure_a: Sequence[float] | None = None,
                  pressure_b: Sequence[float] | None = None, p0: float = 4.0) -> ValveCommand:
    msg = ValveCommand()
    set_stamp(msg.header.stamp, stamp)
    msg.name = list(names)
    msg.delta_p = [float(x) for x in delta_p]
    msg.pressure_a = ([p0 + x for x in msg.delta_p] if pressure_a is None
                      else [float(x) for x in pressure_a])
    msg.pressure_b = ([p0 - x for x in msg.delta_p] if pressure_b is None
                      else [float(x) for x in pressure_b])
    return msg


def joint_state(stamp: int, position: Sequence[float], names: Sequence[str] = JOINTS,
                velocity: Sequence[float] = (0.0, 0.0)) -> JointState:
    msg = JointState()
    set_stamp(msg.header.stamp, stamp)
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    return msg


def diag_values(array: DiagnosticArray, name_part: str) -> dict:
    """Key/values of the first status whose name contains ``name_part``; with ``""``, the
    key/values of all its statuses together."""
    if not name_part:
        return {kv.key: kv.value for status in array.status for kv in status.values}
    for status in array.status:
        if name_part in status.name:
            return {kv.key: kv.value for kv in status.values}
    return {}


class Probe:
    """A test node's subscriptions to the rig topics; every message is kept with its
    receive time (``time.monotonic_ns()``). Topic names are relative (remappable)."""

    def __init__(self, node, depth: int = BIG_DEPTH, topics: Sequence[str] = (
            "joint_states", "plant_diagnostics", "valve_command", "controller_state",
            "/diagnostics", "/clock")) -> None:
        self.node = node
        self.joint_states: list = []
        self.plant_diagnostics: list = []
        self.valve_commands: list = []
        self.controller_states: list = []
        self.diagnostics: list = []
        self.clock: list = []
        self.on_joint_state: Callable | None = None
        types = {"joint_states": (JointState, self.joint_states, stream_qos(depth)),
                 "plant_diagnostics": (PlantDiagnostics, self.plant_diagnostics,
                                       stream_qos(depth)),
                 "valve_command": (ValveCommand, self.valve_commands, stream_qos(depth)),
                 "controller_state": (ControllerState, self.controller_states,
                                      stream_qos(depth)),
                 "/diagnostics": (DiagnosticArray, self.diagnostics, diagnostics_qos()),
                 "/clock": (Clock, self.clock, stream_qos(depth))}
        self.subscriptions = {}
        for topic in topics:
            msg_type, store, qos = types[topic]
            self.subscriptions[topic] = node.create_subscription(
                msg_type, topic, self._store(store, topic), qos)

    def _store(self, store: list, topic: str):
        def callback(msg):
            store.append((time.monotonic_ns(), msg))
            if topic == "joint_states" and self.on_joint_state is not None:
                self.on_joint_state(msg)
        return callback

    def latest_diagnostics(self, name_part: str) -> dict:
        for _, array in reversed(self.diagnostics):
            values = diag_values(array, name_part)
            if values:
                return values
        return {}

    def wait_for_diagnostics(self, executor, name_part: str, condition: Callable[[dict], bool],
                             timeout_s: float = 5.0, what="diagnostics") -> dict:
        """Spin until a /diagnostics status (published after now) satisfies ``condition``."""
        start = len(self.diagnostics)

        def ok():
            for _, array in self.diagnostics[start:]:
                values = diag_values(array, name_part)
                if values and condition(values):
                    return True
            return False
        spin_until(executor, ok, timeout_s, what)
        for _, array in reversed(self.diagnostics[start:]):
            values = diag_values(array, name_part)
            if values and condition(values):
                return values
        return {}


def call_trigger(node, executor, service: str, timeout_s: float = 10.0):
    client = node.create_client(Trigger, service)
    spin_until(executor, client.service_is_ready, timeout_s, f"service {service}")
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, timeout_s, f"answer of {service}")
    node.destroy_client(client)
    return future.result()


class Watch:
    """``Watch(messages, predicate)()`` is true once a message stored after its creation
    (or from index ``start``) satisfies ``predicate``; each call only looks at the new
    ones, so it can be a spin_until condition at 2 kHz. ``hit`` is that message."""

    def __init__(self, messages: list, predicate: Callable, start: int | None = None):
        self.messages = messages
        self.predicate = predicate
        self.index = len(messages) if start is None else start
        self.hit = None

    def __call__(self) -> bool:
        messages = self.messages
        while self.hit is None and self.index < len(messages):
            if self.predicate(messages[self.index][1]):
                self.hit = messages[self.index][1]
            self.index += 1
        return self.hit is not None


def spin_for(executor, seconds_: float) -> None:
    """Spin for a while (to show that something does *not* happen)."""
    end = time.monotonic() + seconds_
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def last_stamp(messages) -> int:
    """Stamp of the newest stored message (-1 if none)."""
    return stamp_ns(messages[-1][1].header.stamp) if messages else -1


def stamps(messages) -> list:
    return [stamp_ns(m.header.stamp) for _, m in messages]


def is_finite(values) -> bool:
    return all(math.isfinite(x) for x in values)


# ----------------------------------------------------------------------------- processes


class NodeProcess:
    """A node of ours in a child process (own process group, this test's ROS domain),
    stopped with SIGINT to its group (``ros2 run`` wrappers do not forward signals)."""

    def __init__(self, args: Sequence[str], name: str = "", log_dir: str | None = None):
        self.args = list(args)
        self.name = name or os.path.basename(self.args[0])
        self.log_path = None
        out = subprocess.DEVNULL
        if log_dir:
            self.log_path = os.path.join(log_dir, f"{self.name}.log")
            out = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.args, env=ros_env(), stdout=out,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        if out is not subprocess.DEVNULL:
            out.close()

    @classmethod
    def module(cls, module: str, *ros_args: str, name: str = "", log_dir: str | None = None):
        args = [sys.executable, "-m", module]
        if ros_args:
            args += ["--ros-args", *ros_args]
        return cls(args, name=name or module.rsplit(".", 1)[-1], log_dir=log_dir)

    @classmethod
    def command(cls, command: str, *ros_args: str, name: str = "",
                log_dir: str | None = None):
        args = shlex.split(command)
        if ros_args:
            args += (["--ros-args"] if "--ros-args" not in args else []) + list(ros_args)
        return cls(args, name=name, log_dir=log_dir)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        if self.log_path and os.path.exists(self.log_path):
            with open(self.log_path) as f:
                return f.read()[-4000:]
        return ""

    def stop(self, timeout_s: float = 15.0) -> int:
        """SIGINT to the process group, then wait; SIGKILL only if it does not stop."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None


def seconds(ns: int) -> float:
    return ns / NS_PER_S
