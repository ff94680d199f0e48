"""The hardware bridge template (exo_rig.bridge_template) on a recording driver, through
real topics: what reaches the valves for good, bad and missing commands, and a driver
fault. (The full contract, timing included, is the conformance suite's:
`make conformance BRIDGE="$(ls .venv/lib/*/bridge_template)"`.)"""
import threading

import pytest
from conformance.harness import JOINTS, Probe, executor, probe_node, valve_command  # noqa: F401 (fixtures)
from rclpy.parameter import Parameter
from ros_fixtures import spin_until, wait_for_publishers, wait_for_subscribers

from exo_msgs.msg import ValveCommand
from exo_rig.bridge_driver import Driver, DriverFault, Reading, SimulatedDriver
from exo_rig.bridge_template import BridgeNode
from exo_rig.contract import stamp_ns
from exo_rig.qos import stream_qos

P0 = ((4.0, 3.0), (5.0, 4.5))


class RecordingDriver(Driver):
    """Fixed encoder readings; every valve write kept; faults on request."""

    nominal_pressure_bar = P0

    def __init__(self):
        self.writes = []
        self.fail_reads = False

    def read(self):
        if self.fail_reads:
            raise DriverFault("encoder bus timeout")
        return Reading((0.1, 0.2), (0.0, 0.0), (1.0, 2.0))

    def write(self, pressure_a_bar, pressure_b_bar):
        self.writes.append((tuple(pressure_a_bar), tuple(pressure_b_bar)))


@pytest.fixture
def bridge(ros_context, executor):
    driver = RecordingDriver()
    node = BridgeNode(driver=driver, context=ros_context, parameter_overrides=[
        # 200 Hz: this test process answers every sample in Python, in the bridge's process
        Parameter("sample_time_s", value=0.005), Parameter("command_timeout_s", value=0.05),
        Parameter("diagnostics_period_s", value=0.1),
        Parameter("delta_p_limit_bar", value=[1, 2])])    # integers for a float list
    executor.add_node(node)
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()
    yield node, driver
    node.stop()
    loop.join(5)
    assert not loop.is_alive()
    assert driver.writes[-1] == ((4.0, 5.0), (3.0, 4.5)), "left at P0"


def test_commands_reach_the_valves_by_name_clipped_and_garbage_never(bridge, probe_node,
                                                                      executor):
    node, driver = bridge
    probe = Probe(probe_node, topics=("joint_states", "/diagnostics"))
    pub = probe_node.create_publisher(ValveCommand, "valve_command", stream_qos())
    wait_for_publishers(executor, probe.subscriptions["joint_states"])
    wait_for_subscribers(executor, pub)
    spin_until(executor, lambda: len(probe.joint_states) > 5, 10, "samples")
    assert driver.writes[-1] == ((4.0, 5.0), (3.0, 4.5)), "safe state: P0 without commands"
    _, msg = probe.joint_states[-1]
    assert list(msg.name) == JOINTS and tuple(msg.position) == (0.1, 0.2)

    def answer(msg):
        t = stamp_ns(msg.header.stamp)
        pub.publish(valve_command(t, (9.0, 9.0), names=["hip", "ankle"]))   # bad names
        pub.publish(valve_command(t, (0.5, -5.0), names=["knee", "hip"]))   # knee, hip
    probe.on_joint_state = answer
    # knee ΔP 0.5, hip ΔP -5 clipped to the hip limit 1 bar
    want = ((4.0 - 1.0, 5.0 + 0.5), (3.0 + 1.0, 4.5 - 0.5))
    spin_until(executor, lambda: driver.writes and driver.writes[-1] == want, 10,
               "the clipped command at the valves")
    values = probe.wait_for_diagnostics(executor, "bridge", lambda v: int(v["rejected_bad_names"])
                                        > 0 and v["safe_state"] == "False", 5)
    probe.on_joint_state = None
    assert int(values["commands_clipped"]) > 0 and values["delta_p_limit_bar"] == "[1, 2]"
    assert all(w[0] != (13.0, 14.0) for w in driver.writes), "garbage never applied"
    # commands stop: P0 again after the timeout
    spin_until(executor, lambda: driver.writes[-1] == ((4.0, 5.0), (3.0, 4.5)), 5,
               "the safe state after the command timeout")
    values = probe.wait_for_diagnostics(executor, "bridge", lambda v: v["safe_state"] == "True", 5)
    assert int(values["safe_state_entries"]) >= 1


def test_a_driver_fault_is_the_safe_state_and_is_reported(bridge, probe_node, executor):
    node, driver = bridge
    probe = Probe(probe_node, topics=("joint_states", "/diagnostics"))
    wait_for_publishers(executor, probe.subscriptions["joint_states"])
    spin_until(executor, lambda: len(probe.joint_states) > 5, 10, "samples")
    driver.fail_reads = True
    values = probe.wait_for_diagnostics(executor, "bridge", lambda v: int(v["driver_faults"]) > 0,
                                        5, "the fault reported")
    assert values["safe_state"] == "True"
    n, w = len(probe.joint_states), len(driver.writes)
    spin_until(executor, lambda: len(driver.writes) > w + 20, 5, "valve writes")
    assert len(probe.joint_states) <= n + 1, "no sample published while the encoders fail"
    assert driver.writes[-1] == ((4.0, 5.0), (3.0, 4.5))
    driver.fail_reads = False
    spin_until(executor, lambda: len(probe.joint_states) > n + 5, 10, "samples again")


def test_simulated_driver_flexes_with_positive_delta_p():
    d = SimulatedDriver()
    (p0a, p0b), _ = d.nominal_pressure_bar
    d.read()
    d.write([p0a + 1.0, p0a - 1.0], [p0b - 1.0, p0b + 1.0])   # hip +1 bar, knee -1 bar
    d.advance_to(d.t_ns + 200_000_000)                        # 0.2 s later
    r = d.read()
    assert r.position_rad[0] > 0.05 and r.position_rad[1] < -0.05
    assert r.effort_n_m == (d.torque_n_m_per_bar, -d.torque_n_m_per_bar)
    assert d.reset() and d.read().position_rad == (0.0, 0.0)
