"""The plant node in-process, driven and observed through real topics: samples, ZOH of
the newest command, every rejection, the clip, the command timeout, the reset service,
lockstep stepping, /diagnostics and parameter descriptors."""
import math
import threading

import pytest
from conformance.harness import (  # noqa: F401 (fixtures)
    DT_NS,
    JOINTS,
    Probe,
    Watch,
    call_trigger,
    executor,
    is_finite,
    last_stamp,
    probe_node,
    spin_for,
    stamps,
    valve_command,
)
from rclpy.parameter import Parameter
from ros_fixtures import spin_until, wait_for_subscribers

from exo_msgs.msg import ValveCommand
from exo_rig.config import load_config
from exo_rig.contract import stamp_ns
from exo_rig.nodes import default_config_file
from exo_rig.qos import stream_qos
from exo_sim.plant import Plant
from exo_sim.plant_node import PlantNode

CFG = load_config(default_config_file())


@pytest.fixture
def start_plant(ros_context, executor):
    """start_plant(**params) -> PlantNode whose loop runs in a thread; stopped after the test."""
    running = []

    def start(**params):
        node = PlantNode(context=ros_context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        executor.add_node(node)
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        running.append((node, thread))
        return node

    yield start
    for node, thread in running:
        node.stop()
        thread.join(5.0)
        assert not thread.is_alive(), "plant loop did not stop"


def lockstep_setup(start_plant, probe_node, executor, respond, **params):
    """A lockstep plant and a probe that answers every sample with respond(stamp, msg)."""
    probe = Probe(probe_node)
    pub = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos())

    def on_sample(msg):
        for cmd in respond(stamp_ns(msg.header.stamp), msg):
            pub.publish(cmd)
    probe.on_joint_state = on_sample
    plant = start_plant(mode="lockstep", wait_for_subscribers=1, **params)
    wait_for_subscribers(executor, pub)
    return plant, probe, pub


def reference_run(commands, q0=None):
    """Offline Plant stepped with the given ΔP per sample: the states at every sample."""
    plant = Plant(CFG)
    plant.reset(q_rad=q0)
    states = [plant.measured_position()]
    for dp in commands:
        plant.step(*dp)
        states.append(plant.measured_position())
    return states


def dp_of(k: int):
    """A ΔP sequence that moves the leg (bar)."""
    return (2.0 * math.sin(0.01 * k), -1.5 * math.cos(0.013 * k))


def answer_once_per_sample(n, sent, commands):
    """A lockstep responder: samples 0 … n−1 each answered once (a re-published sample is
    not), with ``commands(t_ns, k, dp)`` for ΔP = dp_of(k); (t_ns, dp) appended to ``sent``."""
    def respond(t_ns, msg):
        k = t_ns // DT_NS
        if k >= n or (sent and sent[-1][0] >= t_ns):
            return []
        dp = dp_of(k)
        sent.append((t_ns, dp))
        return commands(t_ns, k, dp)
    return respond


def test_lockstep_steps_once_per_command_and_equals_the_model(start_plant, probe_node, executor):
    n = 400
    sent = []

    def commands(t_ns, k, dp):
        if k % 7 == 3:  # joint order is by name, never by position
            return [valve_command(t_ns, (dp[1], dp[0]), names=["knee", "hip"])]
        return [valve_command(t_ns, dp)]
    respond = answer_once_per_sample(n, sent, commands)

    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, respond,
                                     lockstep_wait_s=100.0)
    spin_until(executor, lambda: last_stamp(probe.joint_states) >= n * DT_NS
               and last_stamp(probe.plant_diagnostics) >= n * DT_NS and len(probe.clock) > n, 30,
               f"{n + 1} lockstep samples")
    by_stamp = {}
    for _, msg in probe.joint_states:
        by_stamp.setdefault(stamp_ns(msg.header.stamp), msg)
    ks = sorted(by_stamp)[:n + 1]
    assert ks == [k * DT_NS for k in range(n + 1)], "one sample per step, on the 0.5 ms grid"
    expected = reference_run([dp for _, dp in sent[:n]])
    for k, t in enumerate(ks):
        msg = by_stamp[t]
        assert list(msg.name) == JOINTS
        assert tuple(msg.position) == expected[k], f"sample {k} differs from the model"
        assert len(msg.velocity) == 2 and len(msg.effort) == 2 and is_finite(msg.effort)
    # the plant waits: with no command for the last sample it does not step past it
    assert max(by_stamp) == n * DT_NS
    clock = [stamp_ns(m.clock) for _, m in probe.clock]
    assert clock[:n + 1] == ks
    applied = {stamp_ns(m.header.stamp): tuple(m.delta_p_applied) for _, m in probe.plant_diagnostics}
    for k in range(1, n + 1):
        assert applied[k * DT_NS] == sent[k - 1][1]
    assert not any(m.safe_state for _, m in probe.plant_diagnostics[1:])


def test_first_sample_is_the_initial_state(start_plant, probe_node, executor):
    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, lambda t, m: [])
    spin_until(executor, lambda: probe.joint_states and probe.plant_diagnostics, 10,
               "first sample")
    msg = probe.joint_states[0][1]
    q0 = CFG.experiment.initial_position_deg.rad
    assert tuple(msg.position) == tuple(q0)
    assert tuple(msg.velocity) == (0.0, 0.0)
    assert stamp_ns(msg.header.stamp) == 0
    assert probe.plant_diagnostics[0][1].safe_state  # no command yet: safe state


GARBAGE = {
    "non_finite": [lambda t: valve_command(t, (math.nan, 0.0)),
                   lambda t: valve_command(t, (0.0, math.inf)),
                   lambda t: valve_command(t, (0.5, 0.5), pressure_a=(math.nan, 4.0))],
    "bad_names": [lambda t: valve_command(t, (1.0, 1.0), names=["hip", "ankle"]),
                  lambda t: valve_command(t, (1.0,), names=["hip"]),
                  lambda t: valve_command(t, (1.0, 1.0), names=["hip", "hip"]),
                  lambda t: valve_command(t, (1.0, 1.0, 1.0), names=["hip", "knee", "ankle"])],
    "bad_length": [lambda t: valve_command(t, (1.0,), names=JOINTS),
                   lambda t: valve_command(t, (1.0, 1.0, 1.0), names=JOINTS),
                   lambda t: valve_command(t, (1.0, 1.0), pressure_a=(5.0,), pressure_b=(3.0,))],
    "future_stamp": [lambda t: valve_command(t + DT_NS, (3.0, 3.0))],
    # older than the command timeout (20 ms = 40 samples), or a zero stamp once time has
    # moved on (a stamp left unset): never applied, a rejection of its own
    "stale_stamp": [lambda t: valve_command(t - 41 * DT_NS, (3.0, 3.0)),
                    lambda t: valve_command(0 if t > DT_NS else -50 * DT_NS, (3.0, 3.0))],
}


def test_garbage_commands_are_rejected_counted_and_never_integrated(start_plant, probe_node,
                                                                     executor):
    n = 120
    sent = []

    def commands(t_ns, k, dp):
        garbage = [make(t_ns) for makes in GARBAGE.values() for make in makes]
        return garbage + [valve_command(t_ns, dp)]
    respond = answer_once_per_sample(n, sent, commands)

    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, respond,
                                     diagnostics_period_s=0.2, lockstep_wait_s=100.0)
    spin_until(executor, lambda: last_stamp(probe.joint_states) >= n * DT_NS, 30, "samples")
    expected = reference_run([dp for _, dp in sent[:n]])
    got = {}
    for _, msg in probe.joint_states:
        got.setdefault(stamp_ns(msg.header.stamp), tuple(msg.position))
    assert [got[k * DT_NS] for k in range(n + 1)] == expected, "garbage reached the leg"
    values = probe.wait_for_diagnostics(
        executor, "valve commands", lambda v: int(v["commands_rejected"]) >= n * 11, 10,
        "rejection counts")
    for reason, makes in GARBAGE.items():
        assert int(values[f"rejected_{reason}"]) >= n * len(makes), reason
    assert int(values["commands_accepted"]) >= n
    assert plant.gate.counts["rejected"] >= n * sum(len(m) for m in GARBAGE.values())


def test_out_of_range_delta_p_is_clipped_to_the_limit_and_counted(start_plant, probe_node,
                                                                  executor):
    def respond(t_ns, msg):
        return [valve_command(t_ns, (10.0, -10.0))] if t_ns < 20 * DT_NS else []

    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, respond,
                                     delta_p_limit_bar=[2.0, 3.5])
    spin_until(executor, lambda: len(probe.plant_diagnostics) > 20, 20, "samples")
    applied = [tuple(m.delta_p_applied) for _, m in probe.plant_diagnostics[1:21]]
    assert set(applied) == {(2.0, -3.5)}
    assert plant.gate.counts["clipped"] >= 20


def test_default_limit_is_the_nominal_pressure(start_plant, probe_node, executor):
    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, lambda t, m: [])
    p0 = CFG.model.nominal_pressure_bar
    assert plant.delta_p_limit_bar == [min(p0.hip.a, p0.hip.b), min(p0.knee.a, p0.knee.b)]


def test_command_timeout_puts_the_valves_in_the_safe_state_until_commands_return(
        start_plant, probe_node, executor):
    timeout_s = 0.05  # generous: the answers come from this (busy) test process
    probe = Probe(probe_node)
    pub = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos())
    phase = {"answer": True}
    answered = []

    def on_sample(msg):
        if phase["answer"]:
            t = stamp_ns(msg.header.stamp)
            pub.publish(valve_command(t, (1.0, -1.0)))
            answered.append(t)
    probe.on_joint_state = on_sample
    # The answers come from this process: with the default deep writer history a probe that
    # falls behind is fed up to a second of old samples, and answers them too late to count.
    start_plant(command_timeout_s=timeout_s, diagnostics_period_s=0.1, writer_depth=100)
    wait_for_subscribers(executor, pub)
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state, 0), 10,
               "commands applied")
    spin_until(executor, lambda: len(answered) > 400, 10, "400 answered samples")
    phase["answer"] = False
    last = answered[-1]
    spin_until(executor, lambda: last_stamp(probe.plant_diagnostics) > last + 20 * timeout_s * 1e9,
               10, "samples after")
    after = [(stamp_ns(m.header.stamp), m) for _, m in probe.plant_diagnostics
             if stamp_ns(m.header.stamp) > last]
    # Safe from the timeout on (+ the step it decides, + one sample period); a stalled loop
    # steps the samples it is late for without publishing them, so the first published one
    # after the expiry may come later. An answer still in flight when the plant went safe is
    # a valid command when it lands: it may lift the safe state, but never past its expiry.
    expiry = last + timeout_s * 1e9 + 2 * DT_NS
    assert any(t > expiry for t, _ in after)
    for t, m in after:
        if m.safe_state:
            assert tuple(m.delta_p_applied) == (0.0, 0.0)
        assert m.safe_state or t <= expiry, f"valves driven {(t - last) / 1e6:.1f} ms after the last command"
    values = probe.wait_for_diagnostics(executor, "valve commands",
                                        lambda v: v["safe_state"] == "True", 5)
    assert int(values["safe_state_entries"]) >= 1
    # commands return -> safe state left, the command applied again
    phase["answer"] = True
    n = len(probe.plant_diagnostics)
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state, n), 10,
               "safe state left")
    back = [m for _, m in probe.plant_diagnostics[n:] if not m.safe_state]
    assert tuple(back[-1].delta_p_applied) == (1.0, -1.0)


def test_realtime_samples_on_the_grid_near_wall_time(start_plant, probe_node, executor):
    probe = Probe(probe_node)
    start_plant(diagnostics_period_s=0.2)
    spin_until(executor, lambda: len(probe.joint_states) > 1500, 15, "1500 samples")
    ts = stamps(probe.joint_states)
    steps = [b - a for a, b in zip(ts, ts[1:])]
    assert all(s > 0 and s % DT_NS == 0 for s in steps), "stamps on the 0.5 ms grid, increasing"
    # (how closely the loop keeps the 2 kHz grid is measured by bench/bench_graph.py)
    now = probe_node.get_clock().now().nanoseconds
    assert 1.5e18 < ts[0] <= ts[-1] <= now, "stamps are wall-clock (system time) sample times"
    for _, msg in probe.joint_states[-10:]:
        assert list(msg.name) == JOINTS and is_finite(msg.position) and is_finite(msg.velocity)
    values = probe.wait_for_diagnostics(executor, "loop", lambda v: float(v["rate_hz"]) > 0, 5)
    for key in ("rate_hz", "period_p50_ms", "period_p99_ms", "period_max_ms", "overruns"):
        assert key in values
    cmd = probe.latest_diagnostics("valve commands")
    for key in ("safe_state", "safe_state_entries", "commands_rejected", "commands_clipped",
                "commands_late", "delta_p_limit_bar", "command_timeout_s"):
        assert key in cmd
    assert cmd["safe_state"] == "True"  # nobody commands it


def test_reset_service_puts_the_leg_back_to_its_initial_state(start_plant, probe_node, executor):
    sent = []

    def respond(t_ns, msg):
        if sent and sent[-1] >= t_ns:
            return []
        sent.append(t_ns)
        return [valve_command(t_ns, (2.5, 3.0))]

    plant, probe, _ = lockstep_setup(start_plant, probe_node, executor, respond)
    spin_until(executor, lambda: len(probe.joint_states) > 300, 20, "samples")
    q0 = tuple(CFG.experiment.initial_position_deg.rad)
    assert tuple(probe.joint_states[-1][1].position) != q0
    n = len(probe.joint_states)
    result = call_trigger(probe_node, executor, "/plant/reset")
    assert result.success and "initial" in result.message
    spin_until(executor, Watch(probe.joint_states, lambda m: tuple(m.position) == q0
                               and tuple(m.velocity) == (0.0, 0.0), n), 10, "reset sample")
    assert plant.counts["resets"] == 1
    ts = stamps(probe.joint_states)
    assert all(b >= a for a, b in zip(ts, ts[1:])), "time goes on through a reset"


def test_parameters_are_declared_with_descriptions_and_ranges(start_plant):
    plant = start_plant(mode="lockstep", wait_for_subscribers=1, wait_timeout_s=0.0)
    for name in ("command_timeout_s", "lockstep_wait_s", "duration_s"):
        desc = plant.describe_parameter(name)
        assert "[s" in desc.description
        assert desc.floating_point_range
    assert plant.describe_parameter("mode").read_only
    assert "bar" in plant.describe_parameter("delta_p_limit_bar").description


def test_an_unknown_mode_is_refused(ros_context):
    with pytest.raises(ValueError, match="mode"):
        PlantNode(context=ros_context, parameter_overrides=[Parameter("mode", value="fast")])


@pytest.mark.parametrize("stall_periods", [5, 60])
def test_a_stall_steps_the_leg_over_the_lost_periods_unpublished(ros_context, stall_periods):
    """After a stall (resync) the leg has moved on over the lost periods with the held
    command, and with the safe state once that command was older than the timeout, so that
    a replay with ΔP held over the gap follows it. (The loop's stall itself is wall-clock
    luck; here the node's resync step is driven directly, tick by tick as the loop does.)"""
    node = PlantNode(context=ros_context, parameter_overrides=[
        Parameter("command_timeout_s", value=0.02)])
    try:
        t0, dp = 7 * 10**9, (1.2, -0.8)
        node._prepare_sample(t0)
        node._send_sample()                       # sample 0, at t0
        node.gate.held = (t0, dp)                 # its command (what the gate holds)
        node._step()                              # the tick from sample 0 to sample 1
        node._prepare_sample(t0 + DT_NS)
        node._step_unpublished(stall_periods)     # the loop woke stall_periods too late

        timeout_ticks = int(round(0.02 / (DT_NS / 1e9)))
        ref = Plant(CFG)
        ref.reset()
        for k in range(1 + stall_periods):        # steps from samples 0 … stall_periods
            ref.step(*(dp if k <= timeout_ticks else (0.0, 0.0)))
        assert node._next_t_ns == t0 + (1 + stall_periods) * DT_NS
        assert node.tick == stall_periods         # the next sample sent is 1 + stall_periods
        assert node.plant.state == ref.state      # bit for bit
        assert node.gate.safe_state == (stall_periods > timeout_ticks)
        assert node.gate.counts["safe_state_entries"] == (1 if stall_periods > timeout_ticks else 0)
    finally:
        node.destroy_node()


def test_realtime_start_waits_for_the_command_answering_the_first_sample(start_plant, probe_node,
                                                                         executor):
    """wait_for_first_command: one sample, then nothing until its command; the next sample
    is on the same grid, and the wait is not reported as a stall."""
    probe = Probe(probe_node)
    pub = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos())
    plant = start_plant(wait_for_first_command=True, wait_for_subscribers=1, wait_timeout_s=60.0)
    wait_for_subscribers(executor, pub)
    spin_until(executor, lambda: probe.joint_states, 15, "the first sample")
    spin_for(executor, 0.3)
    assert len(probe.joint_states) == 1, "a second sample before the first one was answered"
    t0 = stamps(probe.joint_states)[0]
    pub.publish(valve_command(t0, (0.0, 0.0)))
    spin_until(executor, lambda: len(probe.joint_states) > 20, 15, "samples after the answer")
    ts = stamps(probe.joint_states)
    assert ts[1] - t0 >= 0.3e9 and (ts[1] - t0) % DT_NS == 0, "the next sample, on the grid"
    assert all(b > a and (b - a) % DT_NS == 0 for a, b in zip(ts, ts[1:]))
    waited = (ts[1] - t0) // DT_NS - 1   # periods stepped unpublished while waiting
    assert plant.counts["periods_unpublished"] < waited, "the start wait counted as a stall"


def test_start_waits_until_the_recorder_subscribes_to_every_topic(start_plant, ros_context,
                                                                  probe_node, executor):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from exo_msgs.msg import ControllerState, PlantDiagnostics
    from exo_rig.contract import RIG_TOPICS
    probe = Probe(probe_node)
    recorder = rclpy_node("rig_recorder", ros_context)
    executor.add_node(recorder)
    types = {"/joint_states": JointState, "/valve_command": ValveCommand,
             "/controller_state": ControllerState, "/reference": JointTrajectory,
             "/plant_diagnostics": PlantDiagnostics, "/diagnostics": DiagnosticArray}
    assert set(types) == set(RIG_TOPICS)
    plant = start_plant(wait_for_recorder="rig_recorder", wait_timeout_s=60.0)
    for topic in RIG_TOPICS[:-1]:
        recorder.create_subscription(types[topic], topic, lambda _m: None, stream_qos())
    spin_for(executor, 0.5)
    assert not probe.joint_states, "a sample before the recorder subscribed to every topic"
    assert plant._missing_peers(0, False) == [f"rig_recorder not subscribed to {RIG_TOPICS[-1]}"]
    recorder.create_subscription(types[RIG_TOPICS[-1]], RIG_TOPICS[-1], lambda _m: None,
                                 stream_qos())
    spin_until(executor, lambda: probe.joint_states, 15, "samples once everything is recorded")


def rclpy_node(name, context):
    import rclpy
    return rclpy.create_node(name, context=context)


def test_realtime_effort_on_every_nth_sample(start_plant, probe_node, executor):
    probe = Probe(probe_node)
    start_plant(effort_decimation=4)
    spin_until(executor, lambda: len(probe.joint_states) > 40, 15, "40 samples")
    t0 = stamps(probe.joint_states)[0]
    for _, msg in probe.joint_states[:40]:
        k = (stamp_ns(msg.header.stamp) - t0) // DT_NS
        assert len(msg.effort) == (2 if k % 4 == 0 else 0), k
        assert len(msg.position) == len(msg.velocity) == 2
