"""Faults in the real-time node graph (plant, controller, reference as child processes):

- the controller killed mid-run -> the plant is in its safe state within its command
  timeout and the leg stays stable;
- the controller restarted -> it picks the leg up where it is and brings it back to the
  reference without overshoot (PSMC reset: proxy on the leg);
- garbage commands from a second publisher -> rejected and counted, the leg unaffected.
"""
import math
import os
import time

import pytest
from conformance.harness import (  # noqa: F401 (fixtures)
    BIG_DEPTH,
    DT_NS,
    NodeProcess,
    Probe,
    Watch,
    executor,
    is_finite,
    last_stamp,
    no_gc,
    probe_node,
)
from ros_fixtures import spin_until, wait_for_publishers, wait_for_subscribers

from exo_msgs.msg import ValveCommand
from exo_rig.config import load_config
from exo_rig.contract import NS_PER_S, stamp_ns
from exo_rig.nodes import default_config_file
from exo_rig.qos import stream_qos

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMS = os.path.join(ROOT, "config", "nodes.yaml")
TIMEOUT_S = 0.02
# Waiting times are upper bounds for data that this test process, starved on a loaded
# machine, has yet to take (the streams are reliable and kept in full): generous.
WAIT_S = 90.0
PRIORITY = tuple(os.environ.get("EXO_TEST_PRIORITY", "").split())
STEP_S = 1.0          # the step reference jumps at 1 s (experiment time) ...
START_S = 0.5         # ... control on from 0.5 s


@pytest.fixture
def step_config(tmp_path):
    path = tmp_path / "step.yaml"
    path.write_text(f"base: {default_config_file()}\n"
                    "reference:\n  type: step\n  step:\n    time_s: 1.0\n"
                    "experiment:\n  control_start_s: 0.5\n")
    return str(path)


class Graph:
    """The rig as scripts/run_rig.sh starts it (config/nodes.yaml: plant and controller on
    SCHED_FIFO where permitted), with PlantDiagnostics at every sample.
    EXO_TEST_PRIORITY="-p realtime_priority:=0" runs it on normal scheduling instead. (Deep
    queues for this test's sake would harm: a controller must answer the newest sample, not
    work through a backlog.)"""

    def __init__(self, config, log_dir):
        self.common = ("--params-file", PARAMS, "-p", f"config_file:={config}", *PRIORITY)
        self.log_dir = log_dir
        self.reference = NodeProcess.module("exo_tools.reference_node", *self.common,
                                            log_dir=log_dir)
        self.controller = self.start_controller()
        self.plant = NodeProcess.module("exo_sim.plant_node", *self.common, "-p",
                                        f"command_timeout_s:={TIMEOUT_S}", "-p",
                                        "diagnostics_decimation:=1", "-p",
                                        "wait_for_subscribers:=3", log_dir=log_dir)

    def start_controller(self, name="controller"):
        return NodeProcess.module("exo_control.controller_node", *self.common,
                                  name=name, log_dir=self.log_dir)

    def stop(self):
        return {p.name: p.stop() for p in (self.plant, self.controller, self.reference)}


def exp_time(probe, msg):
    return (stamp_ns(msg.header.stamp) - stamp_ns(probe.joint_states[0][1].header.stamp)) / NS_PER_S


def positions(msg):
    return dict(zip(msg.name, msg.position))


class Settled:
    """Condition: ``samples`` consecutive joint states within the tolerance of the target
    (incremental, cheap enough to be checked at every spin)."""

    def __init__(self, probe, target, samples=400, tolerance_deg=1.0):
        self.messages = probe.joint_states
        self.target = target
        self.samples = samples
        self.tolerance = math.radians(tolerance_deg)
        self.index = 0
        self.run = 0

    def __call__(self) -> bool:
        while self.index < len(self.messages):
            p = positions(self.messages[self.index][1])
            near = all(abs(p[j] - r) < self.tolerance for j, r in self.target.items())
            self.run = self.run + 1 if near else 0
            self.index += 1
        return self.run >= self.samples


class SafeSpell:
    """Condition: the plant diagnostics end in an unbroken safe-state run of at least
    ``span_ns`` of sample time; ``start`` is its first stamp, ``end`` the last seen."""

    def __init__(self, messages, span_ns):
        self.messages = messages
        self.span_ns = span_ns
        self.index = 0
        self.start = None
        self.end = None

    def __call__(self) -> bool:
        while self.index < len(self.messages):
            m = self.messages[self.index][1]
            self.index += 1
            t = stamp_ns(m.header.stamp)
            if not m.safe_state:
                self.start = None
            elif self.start is None:
                self.start = t
            self.end = t
        return self.start is not None and self.end - self.start >= self.span_ns


def test_controller_killed_then_restarted(probe_node, executor, no_gc, step_config, tmp_path):
    cfg = load_config(step_config)
    target = {"hip": math.radians(cfg.reference.step.hip.to_deg),
              "knee": math.radians(cfg.reference.step.knee.to_deg)}
    probe = Probe(probe_node, topics=("joint_states", "plant_diagnostics", "valve_command"))
    graph = Graph(step_config, str(tmp_path))
    try:
        spin_until(executor, lambda: probe.joint_states and
                   exp_time(probe, probe.joint_states[-1][1]) > STEP_S + 1.5, WAIT_S,
                   "the step")
        spin_until(executor, Settled(probe, target, tolerance_deg=0.3), WAIT_S, "tracking the step")

        wait_for_publishers(executor, probe.subscriptions["valve_command"])
        spin_until(executor, lambda: probe.valve_commands, WAIT_S, "valve commands")

        # --- the controller dies
        n_before_death = len(probe.plant_diagnostics)
        assert graph.controller.stop() == 0
        # The plant's own record decides (this process may be far behind on one stream or
        # another): the safe state that the death caused is the one that lasts; on a loaded
        # machine a stall before the death may show as a short safe spell of its own.
        spell = SafeSpell(probe.plant_diagnostics, 2.0 * NS_PER_S)
        spell.index = n_before_death
        spin_until(executor, lambda: spell() and last_stamp(probe.joint_states) > spell.end,
                   WAIT_S, "2 s of the safe state without a controller")
        first_safe = spell.start
        after = [(stamp_ns(m.header.stamp), m) for _, m in probe.plant_diagnostics
                 if stamp_ns(m.header.stamp) >= first_safe]
        # Before the safe state the plant held the controller's last command: from that
        # command's stamp to the first safe sample is at most the command timeout. (Found
        # among the commands this process saw; a starved reader may have missed it.)
        before = [m for t, m in ((stamp_ns(m.header.stamp), m) for _, m in probe.plant_diagnostics)
                  if t < first_safe]
        held_dp = tuple(before[-1].delta_p_applied)
        sources = [stamp_ns(m.header.stamp) for _, m in probe.valve_commands
                   if tuple(m.delta_p) == held_dp and stamp_ns(m.header.stamp) < first_safe]
        if sources:
            held_ns = first_safe - max(sources)
            assert held_ns <= TIMEOUT_S * NS_PER_S + 2 * DT_NS, \
                f"the last command held for {held_ns / 1e6:.1f} ms before the safe state"
        else:
            # (A process that exits takes along what its slowest reader has not yet taken:
            # the hold itself is judged in-process, test_node_plant.py.)
            print("the plant's last command is not among those this process saw: not judged")
        assert all(m.safe_state and tuple(m.delta_p_applied) == (0.0, 0.0)
                   for t, m in after if t >= first_safe)
        fallen = [m for _, m in probe.joint_states if stamp_ns(m.header.stamp) > first_safe]
        assert all(is_finite(m.position) and is_finite(m.velocity) for m in fallen)
        assert all(abs(q) < math.radians(90.0) for m in fallen for q in m.position)
        speed_start = max(abs(v) for m in fallen[:1000] for v in m.velocity)
        speed_end = max(abs(v) for m in fallen[-400:] for v in m.velocity)
        assert speed_end < max(0.5, 0.5 * speed_start), "the unpowered leg settles"
        low = positions(fallen[-1])

        # --- a new controller picks the leg up without overshoot
        n = len(probe.plant_diagnostics)
        graph.controller = graph.start_controller("controller_restarted")
        back = Watch(probe.plant_diagnostics, lambda m: not m.safe_state, n)
        spin_until(executor, back, WAIT_S, "commands from the restarted controller")
        resumed = stamp_ns(back.hit.header.stamp)
        spin_until(executor, lambda: last_stamp(probe.joint_states) > resumed + 3.0 * NS_PER_S,
                   WAIT_S, "3 s after the restart")
        settled = Settled(probe, target)
        settled.index = len(probe.joint_states)
        spin_until(executor, settled, WAIT_S, "back on the reference after the restart")
        path = [positions(m) for _, m in probe.joint_states if stamp_ns(m.header.stamp) >= resumed]
        for j in target:
            direction = 1.0 if target[j] > low[j] else -1.0
            overshoot = max(direction * (p[j] - target[j]) for p in path)
            assert overshoot < math.radians(0.5), f"{j} overshoot {math.degrees(overshoot):.2f} deg"
            assert abs(path[-1][j] - target[j]) < math.radians(1.0), f"{j} back on the reference"
    finally:
        codes = graph.stop()
    assert all(c == 0 for c in codes.values()), codes


def test_garbage_commands_are_rejected_and_the_leg_is_unaffected(probe_node, executor, no_gc,
                                                                  step_config, tmp_path):
    cfg = load_config(step_config)
    target = {"hip": math.radians(cfg.reference.step.hip.to_deg),
              "knee": math.radians(cfg.reference.step.knee.to_deg)}
    probe = Probe(probe_node, topics=("joint_states", "plant_diagnostics", "valve_command",
                                      "/diagnostics"))
    # deep history: should this process be starved, no unacknowledged junk is overwritten
    junk = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos(BIG_DEPTH))
    graph = Graph(step_config, str(tmp_path))
    try:
        spin_until(executor, lambda: probe.joint_states and
                   exp_time(probe, probe.joint_states[-1][1]) > STEP_S + 1.5, WAIT_S, "the step")
        spin_until(executor, Settled(probe, target, tolerance_deg=0.3), WAIT_S, "tracking the step")
        wait_for_subscribers(executor, junk)
        n_js, n_pd = len(probe.joint_states), len(probe.plant_diagnostics)
        sent = 0
        end = time.monotonic() + 2.0
        next_burst = time.monotonic()
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.001)
            if time.monotonic() < next_burst:
                continue
            next_burst += 0.02    # 50 bursts a second, 250 bad commands a second
            t = last_stamp(probe.joint_states)
            for names, dp in ((["hip", "knee"], [math.nan, 3.3]), (["hip", "knee"], [3.3]),
                              (["hip", "ankle"], [3.3, 3.3]), (["hip", "knee"], [math.inf, 0.0]),
                              (["knee"], [3.3])):
                msg = ValveCommand()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, NS_PER_S)
                msg.name, msg.delta_p = names, dp
                junk.publish(msg)
                sent += 1
        values = probe.wait_for_diagnostics(
            executor, "valve commands", lambda v: int(v["commands_rejected"]) >= sent, WAIT_S,
            lambda: f"{sent} rejections (counted so far: "
            f"{probe.latest_diagnostics('valve commands').get('commands_rejected')}, received "
            f"{probe.latest_diagnostics('valve commands').get('commands_received')})")
        assert int(values["rejected_non_finite"]) > 0 and int(values["rejected_bad_names"]) > 0
        assert int(values["rejected_bad_length"]) > 0
        # The valves only ever got the controller's commands (or the safe state): every
        # ΔP applied is one the controller sent (the probe sees ours too, told apart by 3.3).
        # First this process catches up with the controller's stream.
        applied_until = last_stamp(probe.plant_diagnostics)
        spin_until(executor, lambda: last_stamp(probe.valve_commands) >= applied_until, WAIT_S,
                   "the controller's commands up to the last sample judged")
        ours = {tuple(m.delta_p) for _, m in probe.valve_commands
                if list(m.name) == ["hip", "knee"] and len(m.delta_p) == 2
                and is_finite(m.delta_p) and 3.3 not in m.delta_p}
        applied = [(m.safe_state, dict(zip(m.name, m.delta_p_applied)))
                   for _, m in probe.plant_diagnostics[n_pd:]
                   if stamp_ns(m.header.stamp) <= applied_until]
        assert applied
        # Did this process see every controller command of the window? (A starved reader
        # loses what the controller's keep-last history overwrote before it was taken.)
        seen = sorted({stamp_ns(m.header.stamp) for _, m in probe.valve_commands
                       if 3.3 not in m.delta_p})
        window = seen[-len(applied):]
        complete = all(b - a == DT_NS for a, b in zip(window, window[1:]))
        for safe, a in applied:
            dp = (a["hip"], a["knee"])
            assert is_finite(dp) and 3.3 not in dp, f"garbage applied: {dp}"
            if safe:
                assert dp == (0.0, 0.0), f"safe state with {dp} applied"
            elif complete:
                assert dp in ours, f"applied {dp}: not a command of the controller"
        # And the leg stays on the reference -- unless this machine was too loaded for real
        # time meanwhile: a stalled process shows as samples answered with the safe output
        # (ΔP = 0), garbage or not. (The load-free statement, in lockstep, bit for bit:
        # test_node_plant.py.)
        stalled = sum(1 for safe, a in applied if safe or (a["hip"], a["knee"]) == (0.0, 0.0))
        if stalled:
            print(f"real time not kept ({stalled} safe samples): tracking not judged")
        else:
            for j in target:
                errors = [abs(positions(m)[j] - target[j]) for _, m in probe.joint_states[n_js:]]
                assert max(errors) < math.radians(1.0), f"{j} off the reference"
    finally:
        codes = graph.stop()
    assert all(c == 0 for c in codes.values()), codes
