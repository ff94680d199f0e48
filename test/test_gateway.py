"""The recorder's gateway (exo_tools.gateway) through real topics on two ROS domains: what
is recorded on the loop domain is republished unchanged on the user's domain, the
services of the loop domain's nodes are answered there (parameters read and set), and a
participant of the user's domain never appears on the loop domain."""
from __future__ import annotations

import time

import pytest
from ros_fixtures import other_domain_id

from exo_rig.contract import JOINT_NAMES


def _spin_both(executors, condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        for exe in executors:
            exe.spin_once(timeout_sec=0.005)


def _spin_for(executors, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for exe in executors:
            exe.spin_once(timeout_sec=0.005)


@pytest.fixture
def user_context():
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=other_domain_id())
    yield context
    context.try_shutdown()


def _joint_state(k: int):
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec = 10 + k
    msg.name = list(JOINT_NAMES)
    msg.position = [0.001 * k, -0.002 * k]
    return msg


def _relaying_recorder(ros_context, tmp_path):
    """A recorder of /joint_states that relays it onto the other test domain."""
    from rclpy.parameter import Parameter

    from exo_tools.recorder_node import Recorder

    return Recorder(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "bag")),
        Parameter("topics", value=["/joint_states"]),
        Parameter("discovery_period_s", value=0.1),
        Parameter("relay_domain_id", value=other_domain_id())])


def test_gateway_relays_topics_and_forwards_parameter_services(ros_context, user_context, tmp_path):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from exo_rig.qos import stream_qos

    loop_exe = SingleThreadedExecutor(context=ros_context)
    user_exe = SingleThreadedExecutor(context=user_context)
    plant = Node("plant", context=ros_context)
    plant.declare_parameter("gain", 1.5)
    pub = plant.create_publisher(JointState, "/joint_states", stream_qos())
    recorder = _relaying_recorder(ros_context, tmp_path)
    probe = Node("probe", context=user_context)
    received: list[bytes] = []
    sub = probe.create_subscription(JointState, "/joint_states", received.append, stream_qos(),
                                    raw=True)
    try:
        for node in (plant, recorder):
            loop_exe.add_node(node)
        user_exe.add_node(probe)
        exes = (loop_exe, user_exe)
        _spin_both(exes, lambda: sub.get_publisher_count() >= 1, 20.0,
                   "the relayed /joint_states on the user's domain")
        _spin_both(exes, lambda: pub.get_subscription_count() >= 1, 10.0, "the recorder's subscription")
        # discovery is not symmetric: relay warm-up samples until one arrives on the user's side
        deadline = time.monotonic() + 20.0
        while not received:
            assert time.monotonic() < deadline, "no relayed sample within 20 s"
            pub.publish(_joint_state(-1))
            _spin_for(exes, 0.1)
        _spin_for(exes, 0.5)   # the last warm-up samples arrive
        received.clear()
        sent = [_joint_state(k) for k in range(50)]
        for msg in sent:
            pub.publish(msg)
            loop_exe.spin_once(timeout_sec=0.001)
        _spin_both(exes, lambda: len(received) >= len(sent), 10.0, "50 relayed messages")
        # the CDR bytes differ only in alignment padding, so compare what they decode to
        assert [deserialize_message(data, JointState) for data in received] == sent

        # the relayed publisher belongs to a node of the publisher's name on the user's domain
        infos = probe.get_publishers_info_by_topic("/joint_states")
        assert [(i.node_name, i.node_namespace) for i in infos] == [("plant", "/")]

        get = probe.create_client(GetParameters, "/plant/get_parameters")
        set_ = probe.create_client(SetParameters, "/plant/set_parameters")
        _spin_both(exes, lambda: get.service_is_ready() and set_.service_is_ready(), 20.0,
                   "the forwarded parameter services of /plant")
        future = get.call_async(GetParameters.Request(names=["gain"]))
        _spin_both(exes, future.done, 10.0, "a forwarded get_parameters answer")
        assert future.result().values[0].double_value == 1.5

        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.25)
        future = set_.call_async(SetParameters.Request(parameters=[ParameterMsg(name="gain", value=value)]))
        _spin_both(exes, future.done, 10.0, "a forwarded set_parameters answer")
        assert future.result().results[0].successful
        assert plant.get_parameter("gain").value == 2.25
        assert recorder.gateway.forwarded_calls == 2

        # the user's domain stays out of the loop domain's graph
        loop_nodes = {name for name, _ in plant.get_node_names_and_namespaces()}
        assert "probe" not in loop_nodes and {"plant", "recorder"} <= loop_nodes
    finally:
        recorder.close()
        for exe, nodes in ((user_exe, (probe,)), (loop_exe, (plant, recorder))):
            for node in nodes:
                exe.remove_node(node)
                node.destroy_node()
            exe.shutdown()
    from exo_tools.bag import read_joint_states
    stamps = read_joint_states(tmp_path / "bag").t_ns.tolist()   # warm-ups (9 s), then the 50
    assert stamps[-50:] == [(10 + k) * 10**9 for k in range(50)] and set(stamps[:-50]) == {9 * 10**9}
    # every recorded message was handed to the gateway, none dropped
    assert (recorder.gateway.relayed, recorder.gateway.relay_dropped) == (len(stamps), 0)


def test_recorder_refuses_to_relay_onto_its_own_domain(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from exo_tools.bag import BagError
    from exo_tools.recorder_node import Recorder

    own = ros_context.get_domain_id()
    with pytest.raises(BagError, match=f"relay_domain_id {own} is the recorder's own domain"):
        Recorder(context=ros_context, parameter_overrides=[
            Parameter("output", value=str(tmp_path / "bag")), Parameter("relay_domain_id", value=own)])
    assert not (tmp_path / "bag").exists()


def test_a_gateway_that_ends_early_is_reported_and_what_it_missed_counted(ros_context, tmp_path, capfd):
    """The gateway process killed under a recording recorder: a warning names it at once, the
    recording goes on, and the close-time line counts as relayed only what reached its pipe."""
    import os
    import signal

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from exo_rig.qos import stream_qos

    exe = SingleThreadedExecutor(context=ros_context)
    plant = Node("plant", context=ros_context)
    pub = plant.create_publisher(JointState, "/joint_states", stream_qos())
    recorder = _relaying_recorder(ros_context, tmp_path)
    gateway = recorder.gateway
    log = ""

    def publish(ks, what: str) -> None:
        for k in ks:
            pub.publish(_joint_state(k))
            _spin_for((exe,), 0.01)
        _spin_both((exe,), lambda: recorder.writer.counts.get("/joint_states", 0) > ks[-1], 10.0, what)

    def warned() -> bool:
        nonlocal log
        log += capfd.readouterr().err
        return "before the recorder closed it" in log

    try:
        for node in (plant, recorder):
            exe.add_node(node)
        _spin_both((exe,), lambda: pub.get_subscription_count() >= 1, 10.0, "the recorder's subscription")
        publish(range(20), "20 messages recorded")
        os.kill(gateway.proc.pid, signal.SIGKILL)
        _spin_both((exe,), warned, 10.0, "the warning that the gateway ended")
        publish(range(20, 50), "50 messages recorded")
    finally:
        recorder.close()
        for node in (plant, recorder):
            exe.remove_node(node)
            node.destroy_node()
        exe.shutdown()
    log += capfd.readouterr().err
    assert (f"gateway: the process (pid {gateway.proc.pid}) ended with status -9 before the "
            f"recorder closed it; the rig is no longer shown on domain {other_domain_id()}") in log
    assert recorder.summary["topics"]["/joint_states"] == 50
    # each recorded message relayed or not delivered; all sent after the warning not delivered
    assert gateway.relay_dropped == 0 and gateway.relayed + gateway.undelivered == 50
    assert gateway.undelivered >= 30
    assert (f"gateway: {gateway.relayed} messages relayed, 0 dropped (it fell behind), "
            f"{gateway.undelivered} not delivered (it ended), 0 calls forwarded, 0 failed") in log


def test_the_gateway_process_started_by_hand_says_who_starts_it():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "exo_tools.gateway", "--help"], capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.strip() == ("exo_tools.gateway takes no options: the recorder starts it "
                                   "(parameter relay_domain_id) and feeds it over a pipe")
