"""The live recorder node through real topics: in process, and as a process stopped with
SIGINT (complete bag) or SIGKILL (`exo bag recover` rebuilds a bag missing well under 1 s).
Every bag is read with both independent readers (see test_bag.check_with_both_readers)."""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from ros_fixtures import start_python, stop_process
from test_bag import check_with_both_readers, plain, read_with_mcap

from exo_rig.contract import JOINT_NAMES as JOINTS
from exo_tools import bag


def _js(k: int):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec = 100 + k // 1000
    m.header.stamp.nanosec = (k % 1000) * 1000
    m.name = JOINTS
    m.position = [k * 1e-3, -k * 1e-3]
    if k % 3:
        m.velocity = [0.5, float(k)]
    m.effort = [1.0, 2.0]
    return m


def _vc(k: int):
    from exo_msgs.msg import ValveCommand

    m = ValveCommand()
    m.header.stamp.sec = 100 + k // 1000
    m.header.stamp.nanosec = (k % 1000) * 1000
    m.name = JOINTS
    m.delta_p = [0.1 * (k % 7), -0.2]
    m.pressure_a = [2.5, 2.6]
    m.pressure_b = [1.5, 1.4]
    return m


def _dict_js(k: int) -> dict:
    m = _js(k)
    return bag.joint_state_msg(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.name, m.position,
                               m.velocity, m.effort)


def _wait(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


def _publish_at(rate_hz: float, n: int, publish) -> None:
    period = 1.0 / rate_hz
    t_next = time.monotonic()
    for k in range(n):
        publish(k)
        t_next += period
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def test_recorder_in_process_records_every_message_byte_for_byte(ros_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from exo_msgs.msg import ValveCommand
    from exo_tools.recorder_node import Recorder

    out = tmp_path / "rec"
    src = __import__("rclpy").create_node("source", context=ros_context)
    pub_js = src.create_publisher(JointState, "/joint_states", 100)
    pub_vc = src.create_publisher(ValveCommand, "/valve_command", 100)
    latched = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_ref = src.create_publisher(JointTrajectory, "/reference", latched)
    pub_diag = src.create_publisher(DiagnosticArray, "/diagnostics",
                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    # published before the recorder exists: transient local delivers it late
    ref = JointTrajectory()
    ref.joint_names = JOINTS
    ref.points = [JointTrajectoryPoint(positions=[0.1, 0.2], time_from_start=__import__(
        "builtin_interfaces.msg", fromlist=["Duration"]).Duration(sec=0, nanosec=500_000))]
    pub_ref.publish(ref)

    # what the middleware delivers, for the byte-for-byte comparison
    sent: dict[str, list[bytes]] = {"/joint_states": [], "/valve_command": []}
    tap = __import__("rclpy").create_node("tap", context=ros_context)
    for topic, typ in (("/joint_states", JointState), ("/valve_command", ValveCommand)):
        tap.create_subscription(typ, topic, lambda data, t=topic: sent[t].append(data),
                                QoSProfile(depth=1000), raw=True)

    recorder = Recorder(context=ros_context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("discovery_period_s", value=0.1),
        Parameter("topics", value=["/joint_states", "/valve_command", "/reference", "/diagnostics",
                                   "/controller_state"])])
    executor = SingleThreadedExecutor(context=ros_context)   # honours the streams' group
    for node in (recorder, tap):
        executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        _wait(lambda: pub_js.get_subscription_count() >= 2 and pub_vc.get_subscription_count() >= 2
              and pub_diag.get_subscription_count() >= 1 and pub_ref.get_subscription_count() >= 1,
              15, "the recorder's subscriptions")
        n = 400

        def publish(k):
            pub_js.publish(_js(k))
            pub_vc.publish(_vc(k))

        _publish_at(400.0, n, publish)
        diag = DiagnosticArray()
        pub_diag.publish(diag)
        def count(topic):   # written to the bag so far
            return recorder.writer.counts.get(topic, 0)

        _wait(lambda: count("/joint_states") >= n and count("/valve_command") >= n
              and len(sent["/joint_states"]) >= n and count("/reference") >= 1
              and count("/diagnostics") >= 1, 10, "all messages")
    finally:
        stop.set()
        thread.join(5)
        summary = recorder.close()
        assert recorder.close() == summary  # once
        executor.shutdown()
        for node in (recorder, tap, src):
            node.destroy_node()

    assert summary["topics"]["/joint_states"] == n and summary["topics"]["/valve_command"] == n
    with pytest.raises(bag.BagError, match="already exists"):
        Recorder(context=ros_context, parameter_overrides=[Parameter("output", value=str(out))])
    assert "/controller_state" not in summary["topics"]  # no publisher: not in the bag
    expected = {"/joint_states": [(None, None, _dict_js(k)) for k in range(n)]}
    counts = check_with_both_readers(out)
    assert counts == {"/joint_states": n, "/valve_command": n, "/reference": 1, "/diagnostics": 1}
    mc, _ = read_with_mcap(out / "rec_0.mcap")
    for topic in sent:
        got = [raw for _, _, _, raw in sorted(mc[topic], key=lambda x: x[0])]
        assert got == sent[topic], topic  # byte-identical, in order
    for (_lt, _pt, decoded, _raw), (_, _, want) in zip(sorted(mc["/joint_states"], key=lambda x: x[0]),
                                                       expected["/joint_states"]):
        assert plain(decoded, want) == want
    with bag.BagReader(out) as r:
        assert r.topics["/reference"].qos[0].durability == "transient_local"
        assert r.topics["/diagnostics"].qos[0].reliability == "best_effort"
        assert r.topics["/joint_states"].qos[0].describe() == "reliable, keep_last 100, volatile"
        js = bag.read_joint_states(r)
        assert (js.log_time_ns >= js.publish_time_ns).all()
        # (receive − send latency: bench/bench_recorder.py)
        assert js.position[:, 0].tolist() == [k * 1e-3 for k in range(n)]


RECORDER = ["-m", "exo_tools.recorder_node", "--ros-args", "-p", "topics:=[/joint_states,/valve_command]",
            "-p", "discovery_period_s:=0.1"]


def _publisher_node(ros_context):
    import rclpy
    from sensor_msgs.msg import JointState

    from exo_msgs.msg import ValveCommand

    node = rclpy.create_node("bench_source", context=ros_context)
    return node, node.create_publisher(JointState, "/joint_states", 100), \
        node.create_publisher(ValveCommand, "/valve_command", 100)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_process_signal_writes_a_complete_bag(ros_context, tmp_path, signum):
    out = tmp_path / "run"
    proc = start_python(RECORDER + ["-p", f"output:={out}"])
    node, pub_js, pub_vc = _publisher_node(ros_context)
    try:
        _wait(lambda: pub_js.get_subscription_count() >= 1 and pub_vc.get_subscription_count() >= 1,
              20, "the recorder process to subscribe")
        n = 600
        _publish_at(500.0, n, lambda k: (pub_js.publish(_js(k)), pub_vc.publish(_vc(k))))
        time.sleep(0.5)  # let the last messages arrive
    finally:
        if signum == signal.SIGTERM and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(15)
        rc = stop_process(proc)
        node.destroy_node()
    assert rc == 0
    assert (out / "metadata.yaml").is_file()
    expected = {"/joint_states": [(None, None, _dict_js(k)) for k in range(n)]}
    counts = check_with_both_readers(out)
    assert counts == {"/joint_states": n, "/valve_command": n}
    js = bag.read_joint_states(out)
    assert [[float(x) for x in row] for row in js.position.tolist()] == \
        [m["position"] for _, _, m in expected["/joint_states"]]
    with bag.BagReader(out) as r:
        for m, (_, _, want) in zip(r.messages(["/joint_states"]), expected["/joint_states"]):
            assert plain(m.message, want) == want


def test_recorder_process_sigkill_then_exo_bag_recover(ros_context, tmp_path):
    from exo_tools import cli

    out = tmp_path / "killed"
    proc = start_python(RECORDER + ["-p", f"output:={out}"])
    node, pub_js, pub_vc = _publisher_node(ros_context)
    sent_at: list[float] = []
    try:
        _wait(lambda: pub_js.get_subscription_count() >= 1 and pub_vc.get_subscription_count() >= 1,
              20, "the recorder process to subscribe")

        def publish(k):
            pub_js.publish(_js(k))
            pub_vc.publish(_vc(k))
            sent_at.append(time.monotonic())

        _publish_at(1000.0, 2500, publish)  # 2.5 s at 1 kHz per topic
        killed_at = time.monotonic()
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            stop_process(proc)
        node.destroy_node()
    assert not (out / "metadata.yaml").exists()
    with pytest.raises(bag.BagError, match="exo bag recover"):
        bag.BagReader(out)
    fixed = tmp_path / "fixed"
    assert cli.main(["bag", "recover", str(out), str(fixed)]) == 0
    counts = check_with_both_readers(fixed)
    js = bag.read_joint_states(fixed)
    # the messages recovered are the first ones sent, with no gap
    ks = [int(round(p / 1e-3)) for p in js.position[:, 0].tolist()]
    assert ks == list(range(len(ks)))
    # what is missing was sent in (about) the last chunk interval before the kill
    lost_s = killed_at - sent_at[len(ks) - 1]
    print(f"recovered {counts}; the last recovered message was sent {lost_s:.3f} s before the kill")
    assert ks and counts["/valve_command"] >= len(ks) - 300


def test_the_shipped_reader_profile_lets_a_recorded_topic_hold_more_than_fast_dds_default(tmp_path):
    """Fast DDS keeps at most 5000 samples per reader without a profile, whatever depth ROS
    asks for; with config/fastdds_recorder.xml, loaded the recorder's way (use_reader_profile,
    from the installed config), a reader that is not taken from (a starved recorder) holds
    its whole backlog. Run in a process of its own: profiles are read when the first
    participant is made."""
    import subprocess
    import sys

    from exo_tools.recorder_node import FAST_DDS_DEFAULT_MAX_SAMPLES, reader_history_limit

    profile = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config",
                           "fastdds_recorder.xml")
    limit = reader_history_limit(profile)
    assert limit > FAST_DDS_DEFAULT_MAX_SAMPLES
    assert reader_history_limit(None) == FAST_DDS_DEFAULT_MAX_SAMPLES
    assert reader_history_limit(str(tmp_path / "missing.xml")) == FAST_DDS_DEFAULT_MAX_SAMPLES
    backlog = FAST_DDS_DEFAULT_MAX_SAMPLES + 1500
    script = f"""
import sys, time
from exo_tools.recorder_node import use_reader_profile
if sys.argv[1] == "profile":
    print(use_reader_profile())
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState
from exo_rig.codec import flat_layout
from exo_rig.nodes import DrainedGroup, drained_subscription
rclpy.init()
node = rclpy.create_node("backlog")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth={limit}, reliability=ReliabilityPolicy.RELIABLE)
sub = drained_subscription(node, JointState, "backlog", qos, DrainedGroup())
pub = node.create_publisher(JointState, "backlog", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + 20
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.05)
layout = flat_layout("sensor_msgs/msg/JointState", ["hip", "knee"])
for k in range({backlog}):
    pub.publish(layout.encode(k * 500000, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    if k % 50 == 0:
        time.sleep(0.002)   # a reliable writer 100 deep: let the reader acknowledge
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
held = 0
while sub.handle.take_message(JointState, True) is not None:
    held += 1
print(held)
"""
    held = {}
    env = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    for name in ("profile", "none"):
        out = subprocess.run([sys.executable, "-c", script, name], env=env, capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        lines = out.stdout.split()
        held[name] = int(lines[-1])
        if name == "profile":
            loaded = lines[0]
            assert os.path.basename(loaded) == "fastdds_recorder.xml"
            assert reader_history_limit(loaded) == limit
    assert held["profile"] == backlog
    assert held["none"] == FAST_DDS_DEFAULT_MAX_SAMPLES   # what the profile is for
