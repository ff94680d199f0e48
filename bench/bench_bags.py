"""The project's bag stack against the general libraries, side by side in one run.

    python bench/bench_bags.py [--repeats 5] [--json]

No ROS graph. Printed (medians over --repeats, all measured in the same process):

- encoding one sensor_msgs/JointState (2 joints): exo_rig.codec from the node's template
  (``flat_layout("sensor_msgs/msg/JointState", ...).encode``) and from a dict (what ``BagWriter.write`` does),
  rosbags' typestore (``serialize_cdr`` of a prebuilt message object), mcap_ros2's
  serializer;
- writing 360 000 messages of CDR bytes (three 2 kHz topics for 60 s: JointState,
  ValveCommand, ControllerState), µs per message: ``exo_tools.bag.BagWriter.write_raw``
  (the hand-written MCAP writer), ``mcap.writer.Writer`` and ``rosbags.rosbag2.Writer``
  (MCAP storage);
- loading a 30 s bag (60 000 JointState + 60 000 ValveCommand) into numpy arrays:
  ``read_joint_states`` + ``read_valve_commands`` (the columnar loaders), rosbags
  (``AnyReader`` + ``deserialize``), mcap + mcap_ros2 (``iter_decoded_messages``).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

from exo_rig import codec  # noqa: E402 - after AMENT_PREFIX_PATH
from exo_rig.config import JOINT_NAMES  # noqa: E402
from exo_tools import bag  # noqa: E402
from exo_tools.bag_schema import message_definition, type_hash, typestore  # noqa: E402

JS, VC, CS = "sensor_msgs/msg/JointState", "exo_msgs/msg/ValveCommand", "exo_msgs/msg/ControllerState"
TOPICS = {"/joint_states": JS, "/valve_command": VC, "/controller_state": CS}
T0 = 1_700_000_000_000_000_000
DT = 500_000


def median_of(fn, repeats: int) -> float:
    """Median wall time of fn() over repeats [s]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_encode(repeats: int) -> dict:
    n = 20_000
    t_ns = T0
    q, dq, tau = (0.1, 0.2), (0.3, 0.4), (0.5, 0.6)
    msg = bag.joint_state_msg(t_ns, JOINT_NAMES, q, dq, tau)
    layout = codec.flat_layout("sensor_msgs/msg/JointState", JOINT_NAMES)
    flat = codec.flat_type(JS)
    store = typestore(JS)
    obj = store.types[JS](
        header=store.types["std_msgs/msg/Header"](
            stamp=store.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id=""),
        name=list(JOINT_NAMES), position=np.array(q), velocity=np.array(dq), effort=np.array(tau))
    # mcap_ros2 has no public encoder apart from its Writer; its serializer is measured directly.
    from mcap_ros2._dynamic import serialize_dynamic
    mcap_ros2_encode = serialize_dynamic(JS, message_definition(JS))[JS]
    want = layout.encode(t_ns, q, dq, tau)
    assert flat.encode(msg) == bytes(store.serialize_cdr(obj, JS)) == mcap_ros2_encode(msg) == want
    cases = {
        "exo_rig.codec (node template)": lambda: layout.encode(t_ns, q, dq, tau),
        "exo_rig.codec (from a dict)": lambda: flat.encode(msg),
        "rosbags typestore": lambda: store.serialize_cdr(obj, JS),
        "mcap_ros2": lambda: mcap_ros2_encode(msg),
    }
    out = {}
    for name, fn in cases.items():
        def loop(fn=fn):
            for _ in range(n):
                fn()
        out[name] = median_of(loop, repeats) / n * 1e6
    return out


def sample_bytes(k: int) -> dict:
    t = T0 + k * DT
    a = 1e-4 * k
    return {
        "/joint_states": codec.flat_layout("sensor_msgs/msg/JointState", JOINT_NAMES).encode(
            t, (a, -a), (0.1, 0.2), (1.5, -0.5)),
        "/valve_command": codec.flat_layout("exo_msgs/msg/ValveCommand", JOINT_NAMES).encode(
            t, (0.1, -0.1), (2.6, 2.4), (2.4, 2.6)),
        "/controller_state": codec.flat_layout("exo_msgs/msg/ControllerState", JOINT_NAMES,
                                               controller_type="psmc").encode(
            t, 1, (a, 0.2), (a, 0.1), (0.0, 0.1), (a, 0.15), (1e-3, -1e-3), (False, False), (0.1, -0.1)),
    }


def bench_write(tmp: Path, repeats: int, seconds: float = 60.0) -> dict:
    n = int(round(seconds / (DT / 1e9)))   # per topic
    payload = [sample_bytes(k) for k in range(1000)]
    total = n * len(TOPICS)

    def ours(path: Path) -> None:
        with bag.BagWriter(path) as w:
            w.add_standard_topics(list(TOPICS))
            write = w.write_raw
            for k in range(n):
                t = T0 + k * DT
                for topic, data in payload[k % 1000].items():
                    write(topic, data, t, t)

    def mcap_writer(path: Path) -> None:
        from mcap.writer import Writer

        path.mkdir()
        with open(path / "x.mcap", "wb") as fh:
            w = Writer(fh)
            w.start(profile="ros2", library="bench")
            cids = {}
            for topic, type_name in TOPICS.items():
                sid = w.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
                cids[topic] = w.register_channel(topic, "cdr", sid, {"topic_type_hash": type_hash(type_name)})
            add = w.add_message
            for k in range(n):
                t = T0 + k * DT
                for topic, data in payload[k % 1000].items():
                    add(cids[topic], log_time=t, data=data, publish_time=t)
            w.finish()

    def rosbags_writer(path: Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {topic: w.add_connection(topic, type_name, msgdef=message_definition(type_name),
                                             rihs01=type_hash(type_name))
                     for topic, type_name in TOPICS.items()}
            write = w.write
            for k in range(n):
                t = T0 + k * DT
                for topic, data in payload[k % 1000].items():
                    write(conns[topic], t, data)

    out = {}
    for name, fn in (("exo_tools.bag (hand-written)", ours), ("mcap Writer", mcap_writer),
                     ("rosbags Writer (MCAP)", rosbags_writer)):
        def once(fn=fn):
            path = tmp / "written"
            fn(path)
            shutil.rmtree(path)
        out[name] = median_of(once, repeats) / total * 1e6
    out["messages"] = total
    return out


def bench_load(tmp: Path, repeats: int) -> dict:
    path = tmp / "bag30s"
    n = 60_000
    with bag.BagWriter(path) as w:
        w.add_standard_topics(["/joint_states", "/valve_command"])
        for k in range(n):
            t = T0 + k * DT
            data = sample_bytes(k)
            w.write_raw("/joint_states", data["/joint_states"], t, t)
            w.write_raw("/valve_command", data["/valve_command"], t + 250_000, t)

    def ours():
        js = bag.read_joint_states(path)
        vc = bag.read_valve_commands(path)
        assert js.position.shape == (n, 2) and vc.delta_p.shape == (n, 2)

    def with_rosbags():
        from rosbags.highlevel import AnyReader

        cols = {"/joint_states": [], "/valve_command": []}
        with AnyReader([path]) as reader:
            for conn, _t, raw in reader.messages():
                m = reader.deserialize(raw, conn.msgtype)
                if conn.topic == "/joint_states":
                    cols[conn.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, m.position,
                                             m.velocity, m.effort))
                else:
                    cols[conn.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, m.delta_p,
                                             m.pressure_a, m.pressure_b))
        arrays = {k: np.array([r[2] for r in v]) for k, v in cols.items()}
        assert arrays["/joint_states"].shape == (n, 2)

    def with_mcap():
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        cols = {"/joint_states": [], "/valve_command": []}
        with open(path / "bag30s_0.mcap", "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, _, m in reader.iter_decoded_messages():
                if channel.topic == "/joint_states":
                    cols[channel.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, m.position,
                                                m.velocity, m.effort))
                else:
                    cols[channel.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, m.delta_p,
                                                m.pressure_a, m.pressure_b))
        arrays = {k: np.array([r[2] for r in v]) for k, v in cols.items()}
        assert arrays["/joint_states"].shape == (n, 2)

    out = {}
    for name, fn in (("exo_tools.bag (columnar)", ours), ("rosbags AnyReader", with_rosbags),
                     ("mcap + mcap_ros2", with_mcap)):
        out[name] = median_of(fn, repeats)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="repeats per case (median)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        enc = bench_encode(args.repeats)
        write = bench_write(tmp, args.repeats)
        load = bench_load(tmp, args.repeats)
    if args.json:
        print(json.dumps({"encode_us": enc, "write_us_per_message": write, "load_s": load}))
        return 0
    print(f"encode one JointState (µs, median of {args.repeats}):")
    for name, v in enc.items():
        print(f"  {name:34s} {v:7.2f}")
    print(f"write {write['messages']} messages of CDR bytes (µs per message):")
    ref = write["exo_tools.bag (hand-written)"]
    for name, v in write.items():
        if name != "messages":
            print(f"  {name:34s} {v:7.2f}   ({v / ref:.1f}x)")
    print("load a 30 s bag (60 000 JointState + 60 000 ValveCommand) into numpy (s):")
    ref = load["exo_tools.bag (columnar)"]
    for name, v in load.items():
        print(f"  {name:34s} {v:7.3f}   ({v / ref:.0f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
