"""The reference node in-process: windows ahead of time, on the sample grid, with the
exact floats the offline loop evaluates; epoch from the first JointState or 0; late
subscribers get the windows (transient local); type override; the CDR codec."""
import math
import subprocess
import sys

import pytest
from conformance.harness import DT_NS, JOINTS, executor, joint_state, probe_node, spin_for  # noqa: F401 (fixtures)
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from ros_fixtures import spin_until, wait_for_subscribers
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from exo_rig.codec import CdrError, decode_joint_trajectory, encode_joint_trajectory
from exo_rig.config import load_config, with_overrides
from exo_rig.contract import NS_PER_S, stamp_ns
from exo_rig.nodes import default_config_file
from exo_rig.qos import reference_qos, stream_qos
from exo_tools.reference_node import ReferenceNode
from exo_tools.trajectories import make_reference, write_trajectory_csv

CFG = load_config(default_config_file())


@pytest.fixture
def start_reference(ros_context, executor):
    def start(**params):
        node = ReferenceNode(context=ros_context,
                             parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        executor.add_node(node)
        return node
    return start


def subscribe(node, depth=100):
    windows = []
    node.create_subscription(JointTrajectory, "reference", windows.append, reference_qos(depth))
    return windows


def tfs(point) -> int:
    return point.time_from_start.sec * NS_PER_S + point.time_from_start.nanosec


def test_windows_with_time_origin_zero_carry_the_offline_samples(start_reference, probe_node,
                                                                  executor):
    windows = subscribe(probe_node)
    ref = start_reference(time_origin="zero", use_sim_time=True, window_s=0.25, lead_s=1.0)
    spin_until(executor, lambda: len(windows) >= 5, 10, "windows up to the lead")
    traj = make_reference(CFG)
    k = 0
    for w in windows[:5]:
        assert list(w.joint_names) == JOINTS
        assert stamp_ns(w.header.stamp) == 0, "header.stamp = experiment epoch"
        assert len(w.points) == 500
        for p in w.points:
            assert tfs(p) == k * DT_NS, "contiguous windows on the 0.5 ms grid"
            q, dq, ddq = traj.sample(k * CFG.integrator.step_s)
            assert tuple(p.positions) == q and tuple(p.velocities) == dq
            assert tuple(p.accelerations) == ddq and len(p.effort) == 0
            k += 1
    # sim time stands at 0: nothing beyond the lead yet (windows start at 0, .25, ..., 1.0)
    assert ref.next_window == 5


def test_epoch_is_the_first_joint_state(start_reference, probe_node, executor):
    windows = subscribe(probe_node)
    js = probe_node.create_publisher(JointState, "joint_states", stream_qos())
    ref = start_reference()  # time_origin first_joint_state
    wait_for_subscribers(executor, js)
    spin_for(executor, 0.3)
    assert not windows
    epoch = probe_node.get_clock().now().nanoseconds
    js.publish(joint_state(epoch, (0.0, 0.0)))
    spin_until(executor, lambda: len(windows) >= 3, 10, "windows after the first sample")
    assert ref.epoch_ns == epoch
    w = windows[0]
    assert stamp_ns(w.header.stamp) == epoch and tfs(w.points[0]) == 0
    assert len(w.points) == 1000 and tfs(w.points[-1]) == 999 * DT_NS
    js.publish(joint_state(epoch + 10 * NS_PER_S, (0.0, 0.0)))   # later samples change nothing
    spin_until(executor, lambda: ref._js_sub is None, 5, "subscription dropped")
    assert ref.epoch_ns == epoch


def test_a_late_subscriber_gets_the_windows(start_reference, probe_node, executor):
    start_reference(time_origin="zero", use_sim_time=True)
    spin_for(executor, 0.3)
    windows = subscribe(probe_node)
    spin_until(executor, lambda: len(windows) >= 3, 10, "transient local windows")
    assert [tfs(w.points[0]) for w in windows[:3]] == [0, 1000 * DT_NS, 2000 * DT_NS]


def test_reference_type_override_and_csv(start_reference, probe_node, executor, tmp_path):
    csv = tmp_path / "ref.csv"
    write_trajectory_csv(csv, [0.0, 1.0, 2.0], [0.0, 0.5, 0.1], [0.2, 0.4, 0.3])
    windows = subscribe(probe_node)
    start_reference(time_origin="zero", use_sim_time=True, reference_type="csv", csv_file=str(csv), lead_s=0.0)
    spin_until(executor, lambda: windows, 10, "csv window")
    traj = make_reference(with_overrides(CFG, {"reference.type": "csv",
                                               "reference.csv.path": str(csv)}))
    for i, p in enumerate(windows[0].points[:50]):
        assert tuple(p.positions) == traj.sample(i * 0.0005)[0]
    assert windows[0].points[0].positions[0] == 0.0


def test_a_step_reference(start_reference, probe_node, executor):
    windows = subscribe(probe_node)
    start_reference(time_origin="zero", use_sim_time=True, reference_type="step", lead_s=6.0)
    spin_until(executor, lambda: len(windows) >= 12, 10, "windows")
    step = CFG.reference.step
    before = windows[0].points[0].positions
    after = windows[11].points[-1].positions
    assert before[0] == pytest.approx(math.radians(step.hip.from_deg))
    assert after[1] == pytest.approx(math.radians(step.knee.to_deg))


def test_duration_ends_the_windows(start_reference, probe_node, executor):
    windows = subscribe(probe_node)
    start_reference(time_origin="zero", use_sim_time=True, lead_s=100.0, duration_s=2.0)
    spin_until(executor, lambda: len(windows) >= 4, 10, "windows")
    spin_for(executor, 0.3)
    assert len(windows) == 4


def test_bad_parameters_are_refused(ros_context):
    with pytest.raises(ValueError, match="time_origin"):
        ReferenceNode(context=ros_context,
                      parameter_overrides=[Parameter("time_origin", value="tomorrow")])
    with pytest.raises(ValueError, match="reference_type"):
        ReferenceNode(context=ros_context,
                      parameter_overrides=[Parameter("reference_type", value="zigzag")])


# ----------------------------------------------------------------------------- the codec


def test_the_encoder_writes_what_rclpy_reads_and_the_decoder_reads_what_rclpy_writes():
    times = [7 * NS_PER_S + i * DT_NS for i in range(300)]
    pos = [(math.sin(i), math.cos(i), float(i)) for i in range(300)]
    vel = [(1.0, 2.0, 3.0)] * 300
    data = encode_joint_trajectory(123_456_789_012, ["a", "bb", "knee"], times, pos, vel,
                                   frame_id="map")
    msg = deserialize_message(data, JointTrajectory)
    assert msg.header.stamp.sec == 123 and msg.header.stamp.nanosec == 456_789_012
    assert msg.header.frame_id == "map" and list(msg.joint_names) == ["a", "bb", "knee"]
    assert [tuple(p.positions) for p in msg.points] == pos
    assert [tuple(p.velocities) for p in msg.points] == vel
    assert all(len(p.accelerations) == 0 and len(p.effort) == 0 for p in msg.points)
    assert [tfs(p) for p in msg.points] == times
    # rclpy's serialiser (trailing bytes, other fields filled) -> the decoder
    msg.points[5].effort = [1.0, 2.0, 3.0]
    msg.points.append(JointTrajectoryPoint())
    stamp, names, t, p = decode_joint_trajectory(serialize_message(msg))
    assert stamp == 123_456_789_012 and names == ["a", "bb", "knee"]
    assert t == times + [0] and p == pos + [()]


def test_the_decoder_refuses_garbage():
    with pytest.raises(CdrError):
        decode_joint_trajectory(b"\x00\x01\x00\x00\x01")
    with pytest.raises(CdrError):
        decode_joint_trajectory(b"junk")
    data = encode_joint_trajectory(0, JOINTS, [0, DT_NS], [(0.0, 0.0), (1.0, 1.0)])
    with pytest.raises(CdrError):
        decode_joint_trajectory(data[:-6])


def test_the_reference_node_imports_no_offline_loop_and_no_controller():
    """The reference node builds its trajectory from the config alone: importing it pulls in
    neither the offline loop nor the controllers nor the simulator."""
    code = ("import sys, exo_tools.reference_node; "
            "print(sorted(m for m in sys.modules if m == 'exo_tools.simulate' "
            "or m.split('.')[0] in ('exo_control', 'exo_sim')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def _thread_priorities(pid):
    """{thread name: [SCHED_FIFO priorities]} of a running process."""
    import os
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/comm") as f:
            name = f.read().strip()
        out.setdefault(name, []).append(os.sched_getparam(int(tid)).sched_priority)
    return out


@pytest.mark.parametrize("chrt", [["chrt", "-f", "40"], []], ids=["fifo40", "normal"])
def test_the_shared_memory_reception_threads_run_above_every_loop(tmp_path, chrt):
    """Started under `chrt -f 40` (as scripts/run_rig.sh starts the reference) or on normal
    scheduling, the node's Fast DDS shared-memory reception threads run at
    reception_priority (60, above the plant's and controller's loops) and every other
    thread keeps what the process was given."""
    import shutil
    import time

    from conformance.harness import NodeProcess

    from exo_rig.params import RECEPTION_PRIORITY
    if shutil.which("chrt") is None or subprocess.run(
            ["chrt", "-f", "40", "true"], capture_output=True).returncode != 0:
        pytest.skip("no right to SCHED_FIFO here")
    node = NodeProcess([*chrt, sys.executable, "-m", "exo_tools.reference_node"],
                       name="reference", log_dir=str(tmp_path))
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and "reception threads" not in node.log():
            assert node.alive(), node.log()
            time.sleep(0.2)
        threads = _thread_priorities(node.pid)
    finally:
        node.stop()
    reception = {n: p for n, p in threads.items()
                 if n.startswith("dds.shm.") and n != "dds.shm.wdog"}
    assert reception, f"no shared-memory reception thread among {sorted(threads)}"
    assert all(p == [RECEPTION_PRIORITY.default] * len(p) for p in reception.values()), threads
    others = {p for n, ps in threads.items() if n not in reception for p in ps}
    assert others == ({40} if chrt else {0}), threads
