r"""Bridge conformance suite: does a node honour docs/BRIDGE_CONTRACT.md?

Runs against any command that starts a node speaking the bridge contract in the test's ROS
domain; the simulated plant is the default:

    make conformance                                    # the simulated plant
    make conformance BRIDGE="ros2 run my_rig valve_bridge"
    make conformance BRIDGE="python -m exo_sim.plant_node --ros-args -p command_timeout_s:=0.03" \\
        BRIDGE_COMMAND_TIMEOUT_S=0.03

`make conformance` sets EXO_CONFORMANCE=1: the suite then runs (the default `make test`
skips it as a wall-clock test) and the run fails unless at least one test passed, so that a
suite that skipped everything never reads as a pass. A bridge that exits or publishes no
joint states within START_TIMEOUT_S stops the run at once with the reason.

Environment (all optional; `make conformance` passes BRIDGE_* make variables through):
  EXO_BRIDGE_CMD                 command that starts the node under test (default: the plant)
  EXO_BRIDGE_COMMAND_TIMEOUT_S   its command timeout [s] (default 0.02; the contract allows <= 0.05)
  EXO_BRIDGE_RATE_HZ             its sample rate [Hz] (default 2000)
  EXO_BRIDGE_SLACK_S             timing slack for the safe-state check [s] (default 0.002)
  EXO_BRIDGE_RESET_SERVICE       its std_srvs/Trigger reset service, '' = none (default: the
                                 plant's /plant/reset; none for another EXO_BRIDGE_CMD)

The node runs in this test run's ROS domain with discovery on loopback, started once for
the module and stopped with SIGINT. Some tests move the leg (a setpoint 20 deg / 30 deg):
never run this suite with a person in the exoskeleton.
"""
import math
import os
import sys
import time

import pytest
from ros_fixtures import spin_until, wait_for_subscribers
from sensor_msgs.msg import JointState

from conformance.harness import (  # noqa: F401 (fixtures)
    BIG_DEPTH,
    JOINTS,
    NodeProcess,
    Probe,
    Watch,
    call_trigger,
    executor,
    is_finite,
    last_stamp,
    no_gc,
    probe_node,
)
from exo_control.factory import make_controller
from exo_msgs.msg import ValveCommand
from exo_rig.codec import decode_stamped_arrays, flat_layout
from exo_rig.contract import NS_PER_S, stamp_ns
from exo_rig.qos import stream_qos

BRIDGE_CMD = os.environ.get("EXO_BRIDGE_CMD") or f"{sys.executable} -m exo_sim.plant_node"
TIMEOUT_S = float(os.environ.get("EXO_BRIDGE_COMMAND_TIMEOUT_S", "0.02"))
RATE_HZ = float(os.environ.get("EXO_BRIDGE_RATE_HZ", "2000"))
SLACK_S = float(os.environ.get("EXO_BRIDGE_SLACK_S", "0.002"))
RESET_SERVICE = os.environ.get("EXO_BRIDGE_RESET_SERVICE",
                               "" if os.environ.get("EXO_BRIDGE_CMD") else "/plant/reset")
DT_NS = int(round(NS_PER_S / RATE_HZ))
MAX_TIMEOUT_S = 0.05
SETPOINT = (math.radians(20.0), math.radians(30.0))
VC = flat_layout("exo_msgs/msg/ValveCommand", JOINTS)


START_TIMEOUT_S = 20.0   # discovery plus a bridge's own start-up


def stop_the_run(why: str, node=None) -> None:
    """End the whole conformance run with a reason: without a working bridge every test
    would fail the same way, one timeout after the other."""
    tail = node.log().strip().splitlines()[-10:] if node is not None else []
    output = ("; its last output:\n  " + "\n  ".join(tail)) if tail else ""
    pytest.exit(f"conformance: FAILED: {why}{output}", returncode=1)


@pytest.fixture(scope="module")
def bridge(tmp_path_factory):
    log_dir = str(tmp_path_factory.mktemp("bridge"))
    try:
        node = NodeProcess.command(BRIDGE_CMD, name="bridge", log_dir=log_dir)
    except (OSError, ValueError) as err:
        stop_the_run(f"cannot start the bridge command {BRIDGE_CMD!r}: {err}")
    yield node
    if node.alive():   # one that died is reported where it was found dead
        code = node.stop()
        assert code in (0, -2, 130), f"bridge exit status {code} after SIGINT:\n{node.log()}"


class Samples:
    """The bridge's joint states, read raw (cheap enough for a Python test process that
    answers at 2 kHz): ``items`` of (receive time, stamp, names, position, velocity, effort),
    ``on_sample(item)`` called for each."""

    def __init__(self, node):
        self.items = []
        self.on_sample = None
        self.subscription = node.create_subscription(JointState, "joint_states", self._take,
                                                     stream_qos(BIG_DEPTH), raw=True)

    def _take(self, data):
        t, names, (position, velocity, effort) = decode_stamped_arrays(data)
        item = (time.monotonic_ns(), t, names, position, velocity, effort)
        self.items.append(item)
        if self.on_sample is not None:
            self.on_sample(item)

    def positions(self, last: int):
        return [dict(zip(i[2], i[3])) for i in self.items[-last:]]


@pytest.fixture
def rig(bridge, probe_node, executor, no_gc):
    if not bridge.alive():
        stop_the_run(f"the bridge ({BRIDGE_CMD!r}) exited with status {bridge.proc.returncode}",
                     bridge)
    probe = Probe(probe_node, topics=("plant_diagnostics", "/diagnostics"))
    probe.samples = Samples(probe_node)
    pub = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos())
    subscription = probe.samples.subscription
    deadline = time.monotonic() + START_TIMEOUT_S
    while subscription.get_publisher_count() < 1 and bridge.alive() \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    if not bridge.alive():
        stop_the_run(f"the bridge ({BRIDGE_CMD!r}) exited with status {bridge.proc.returncode} "
                     f"before publishing joint_states", bridge)
    if subscription.get_publisher_count() < 1:
        stop_the_run(f"no publisher of joint_states in the test's ROS domain "
                     f"{os.environ.get('ROS_DOMAIN_ID')} {START_TIMEOUT_S:g} s after starting "
                     f"{BRIDGE_CMD!r}", bridge)
    wait_for_subscribers(executor, pub, timeout_s=20)
    spin_until(executor, lambda: len(probe.samples.items) > 10 and probe.plant_diagnostics, 10,
               "the first samples")
    return probe, pub


class Commander:
    """Answers every sample: a PSMC to ``SETPOINT`` (or a fixed ΔP), raw ValveCommands."""

    def __init__(self, probe, pub, fixed=None, extra=None):
        self.pub = pub
        self.fixed = fixed
        self.extra = extra
        self.on = True
        self.sent = {}
        self.extra_sent = 0
        self.ctrl = [make_controller("psmc", 60.0, 2.0, 300.0, 0.2, 3.0, DT_NS / NS_PER_S)
                     for _ in JOINTS]
        probe.samples.on_sample = self

    def __call__(self, item):
        if not self.on:
            return
        t = item[1]
        if self.fixed is not None:
            dp = tuple(self.fixed)
        else:
            pos = dict(zip(item[2], item[3]))
            dp = tuple(c.update(r, pos[j]) for c, r, j in zip(self.ctrl, SETPOINT, JOINTS))
        self.pub.publish(VC.encode(t, dp, [4.0 + x for x in dp], [4.0 - x for x in dp]))
        self.sent[t] = dp
        if self.extra is not None and len(self.sent) % 20 == 0:
            for cmd in self.extra(t):
                self.pub.publish(cmd)
                self.extra_sent += 1


def run_for(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.005)


def test_joint_states_rate_names_units_and_stamps(rig, executor):
    probe, _ = rig
    n0 = len(probe.samples.items)
    run_for(executor, 2.0)
    window = probe.samples.items[n0:]
    recv = [i[0] for i in window]
    rate = (len(recv) - 1) / ((recv[-1] - recv[0]) / NS_PER_S)
    assert rate >= 0.97 * RATE_HZ, f"received {rate:.0f} Hz"
    ts = [i[1] for i in window]
    assert all(b > a for a, b in zip(ts, ts[1:])), "stamps strictly increase"
    steps = sorted(b - a for a, b in zip(ts, ts[1:]))
    assert abs(steps[len(steps) // 2] - DT_NS) <= 0.01 * DT_NS, "median period"
    now = time.time_ns()
    assert abs(now - ts[-1]) < 0.2 * NS_PER_S, "stamps are the wall-clock sample times"
    for _, _, names, position, velocity, effort in window[::97]:
        assert sorted(names) == sorted(JOINTS) and len(set(names)) == 2
        assert len(position) == len(velocity) == len(effort) == 2
        assert is_finite(position) and is_finite(velocity) and is_finite(effort)
        assert all(abs(q) <= math.pi / 2 + 0.1 for q in position), "rad, within the range"


def test_diagnostics_and_plant_diagnostics(rig, executor):
    probe, _ = rig
    values = probe.wait_for_diagnostics(executor, "", lambda v: "safe_state" in v, 5,
                                        "/diagnostics with the valve state")
    for key in ("safe_state", "command_timeout_s", "commands_rejected", "delta_p_limit_bar"):
        assert key in values, key
    assert 0.0 < float(values["command_timeout_s"]) <= MAX_TIMEOUT_S
    _, pd = probe.plant_diagnostics[-1]
    assert sorted(pd.name) == sorted(JOINTS)
    assert len(pd.delta_p_applied) == 2 and isinstance(pd.safe_state, bool)


def test_without_commands_the_valves_are_in_the_safe_state(rig, executor):
    probe, _ = rig
    n0 = len(probe.plant_diagnostics)
    run_for(executor, 0.5)
    recent = [m for _, m in probe.plant_diagnostics[n0:]]
    assert recent and all(m.safe_state for m in recent)
    assert all(tuple(m.delta_p_applied) == (0.0, 0.0) for m in recent)


def test_follows_valve_commands_signs_and_units(rig, executor):
    """A PSMC in the test drives the leg to 20/30 deg: positive ΔP flexes, rad and bar."""
    probe, pub = rig
    cmd = Commander(probe, pub)
    n0 = len(probe.plant_diagnostics)
    run_for(executor, 5.0)
    # Near the setpoint over the last 2 s: the median error within a few degrees (should this
    # test process stall for longer than the command timeout, the bridge rightly lets the leg
    # go for a moment; with a wrong sign or unit the leg ends tens of degrees away instead).
    tail = probe.samples.positions(int(2 * RATE_HZ))
    for j, r in zip(JOINTS, SETPOINT):
        errors = sorted(abs(p[j] - r) for p in tail)
        median = errors[len(errors) // 2]
        assert median < math.radians(5.0), \
            f"{j}: median error {math.degrees(median):.2f} deg from {math.degrees(r):g} deg"
    sent = set(cmd.sent.values())
    applied = [dict(zip(m.name, m.delta_p_applied)) for _, m in probe.plant_diagnostics[n0:]
               if not m.safe_state]
    assert applied, "the commands were applied"
    assert all(tuple(a[j] for j in JOINTS) in sent for a in applied), \
        "applied = a command that was sent"
    cmd.on = False


def test_command_timeout_gives_the_safe_state_and_commands_bring_it_back(rig, executor):
    probe, pub = rig
    cmd = Commander(probe, pub, fixed=(1.0, -1.0))
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state), 5,
               "commands applied")
    run_for(executor, 0.5)
    cmd.on = False
    last = max(cmd.sent)
    spin_until(executor, lambda: last_stamp(probe.plant_diagnostics)
               > last + 10 * TIMEOUT_S * NS_PER_S, 5, "samples after the last command")
    after = [(stamp_ns(m.header.stamp), m) for _, m in probe.plant_diagnostics
             if stamp_ns(m.header.stamp) > last]
    safe = [t for t, m in after if m.safe_state]
    assert safe, "no safe state after the commands stopped"
    held = [t for t, _ in after if t <= safe[0]]
    assert len(held) <= (TIMEOUT_S + SLACK_S) * NS_PER_S / DT_NS + 2, \
        f"{len(held)} samples with the last command held"
    if all(b - a == DT_NS for a, b in zip(held, held[1:])):   # no samples dropped meanwhile
        delay = (safe[0] - last) / NS_PER_S
        assert delay <= TIMEOUT_S + 2 * DT_NS / NS_PER_S + SLACK_S, \
            f"safe state after {delay * 1e3:.1f} ms"
    for t, m in after:
        if t >= safe[0]:
            assert m.safe_state and tuple(m.delta_p_applied) == (0.0, 0.0)
    values = probe.wait_for_diagnostics(executor, "", lambda v: v.get("safe_state") == "True", 5)
    assert values["safe_state"] == "True"
    cmd.on = True
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state), 5,
               "the safe state left when commands return")
    cmd.on = False


GARBAGE_DP = 3.3   # a value that must never be applied


def garbage(t):
    """One of each kind of malformed command for sample ``t``."""
    g = GARBAGE_DP
    return [
        _vc(t, (math.nan, g)), _vc(t, (g, math.inf)), _vc(t, (g, -math.inf)),
        _vc(t, (g, g), ["hip", "ankle"]),                # unknown joint
        _vc(t, (g,), ["hip"]),                           # missing joint
        _vc(t, (g, g), ["hip", "hip"]),                  # duplicated joint
        _vc(t, (g, g, g), ["hip", "knee", "ankle"]),     # extra joint
        _vc(t, (g,)),                                    # 2 names, 1 value
        _vc(t, (g, g, g)),                               # 2 names, 3 values
        _vc(t + 10 * NS_PER_S, (g, g)),                  # a sample not taken yet
    ]


def _vc(t, dp, names=JOINTS):
    msg = ValveCommand()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, NS_PER_S)
    msg.name = list(names)
    msg.delta_p = [float(x) for x in dp]
    return msg


def test_garbage_is_rejected_counted_and_never_applied(rig, executor):
    probe, pub = rig
    before = probe.wait_for_diagnostics(executor, "", lambda v: "commands_rejected" in v, 5)
    cmd = Commander(probe, pub, extra=garbage)
    n0 = len(probe.plant_diagnostics)
    run_for(executor, 1.0)
    cmd.on = False
    sent = cmd.extra_sent
    applied = [m.delta_p_applied for _, m in probe.plant_diagnostics[n0:]]
    assert all(is_finite(a) and GARBAGE_DP not in a for a in applied), "garbage applied"
    assert all(is_finite(p.values()) for p in probe.samples.positions(200))
    # Every one counted, give or take what a starved bridge's reader queue (keep last 100)
    # dropped unread on a loaded machine.
    after = probe.wait_for_diagnostics(
        executor, "", lambda v: int(v["commands_rejected"]) - int(before["commands_rejected"])
        >= 0.9 * sent, 5, f"{sent} rejections counted")
    assert int(after["commands_rejected"]) - int(before["commands_rejected"]) >= 0.9 * sent


def test_out_of_range_delta_p_is_clipped_to_the_declared_limit(rig, executor):
    probe, pub = rig
    values = probe.wait_for_diagnostics(executor, "", lambda v: "delta_p_limit_bar" in v, 5)
    limits = [float(x) for x in values["delta_p_limit_bar"].strip("[]").split(",")]
    cmd = Commander(probe, pub, fixed=(50.0, -50.0))
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state), 5,
               "commands applied")
    run_for(executor, 0.2)
    cmd.on = False
    applied = [dict(zip(m.name, m.delta_p_applied)) for _, m in probe.plant_diagnostics[-100:]
               if not m.safe_state]
    assert applied
    for a in applied:
        assert (a["hip"], a["knee"]) == (limits[0], -limits[1])


def test_joint_order_is_by_name(rig, executor):
    probe, pub = rig
    swapped = flat_layout("exo_msgs/msg/ValveCommand", ["knee", "hip"])
    sent = []

    def answer(item):
        t = item[1]
        pub.publish(swapped.encode(t, (-0.7, 0.4), (3.3, 4.4), (4.7, 3.6)))  # knee, hip
        sent.append(t)
    probe.samples.on_sample = answer
    spin_until(executor, Watch(probe.plant_diagnostics, lambda m: not m.safe_state), 5,
               "commands applied")
    run_for(executor, 0.2)
    probe.samples.on_sample = None
    applied = [dict(zip(m.name, m.delta_p_applied)) for _, m in probe.plant_diagnostics[-50:]
               if not m.safe_state]
    assert applied and all((a["hip"], a["knee"]) == (0.4, -0.7) for a in applied)


@pytest.mark.skipif(not RESET_SERVICE, reason="the bridge has no reset service")
def test_reset_service_answers(rig, probe_node, executor):
    result = call_trigger(probe_node, executor, RESET_SERVICE)
    assert result.success
