"""exo_tools.bag: rosbag2 (Jazzy, MCAP) bags written and read by the project.

Every bag written here is read back, message by message, by two independent readers:
rosbags (AnyReader on the bag directory, types from the embedded schema only) and the
mcap library with mcap_ros2's decoder. No ROS graph is needed (see test_recorder.py).
"""
from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from exo_rig import codec
from exo_rig.contract import JOINT_NAMES as JOINTS
from exo_tools import bag
from exo_tools.bag_mcap import MAGIC, McapWriter, scan
from exo_tools.bag_schema import encoder, flat_kinds, message_definition, type_hash, typestore

T0 = 1_700_000_000_000_000_000
DT = 500_000


# ---------------------------------------------------------------------------- helpers
def plain(obj, like):
    """`obj` (a rosbags or mcap_ros2 message) in the shape of `like` (the dict written)."""
    if isinstance(like, dict):
        return {k: plain(obj[k] if isinstance(obj, dict) else getattr(obj, k), v) for k, v in like.items()}
    if isinstance(like, (list, tuple)):
        seq = obj.tolist() if isinstance(obj, np.ndarray) else list(obj)
        assert len(seq) == len(like), (seq, like)
        return [plain(o, e) for o, e in zip(seq, like)]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, bytes) and isinstance(like, int):
        return obj[0]
    return obj


def read_with_rosbags(path: Path) -> dict[str, list]:
    """{topic: [(log_time, message)]} through rosbags.highlevel.AnyReader (bag directory)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([Path(path)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
        types = {c.topic: c.msgtype for c in reader.connections}
    return out, types


def read_with_mcap(mcap_path: Path) -> tuple[dict[str, list], object]:
    """{topic: [(log_time, publish_time, message, raw bytes)]} through mcap + mcap_ros2."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(mcap_path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, decoded, bytes(message.data)))
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out, (summary, header, metadata)


def check_with_both_readers(path: Path, expected: dict[str, list] | None = None) -> dict[str, int]:
    """Read every message of a bag with both readers; compare with `expected`
    ({topic: [(log_time, publish_time, message dict)]}) when given. Returns counts."""
    path = Path(path)
    rb, rb_types = read_with_rosbags(path)
    mc, _ = read_with_mcap(next(path.glob("*.mcap")))
    with bag.BagReader(path) as reader:
        counts = {n: t.count for n, t in reader.topics.items() if t.count}
        for topic, info in reader.topics.items():
            assert rb_types.get(topic, info.type_name) == info.type_name
    assert {t: len(v) for t, v in rb.items()} == counts
    assert {t: len(v) for t, v in mc.items()} == counts
    if expected is not None:
        assert {t: len(v) for t, v in expected.items() if v} == counts
        for topic, items in expected.items():
            got_rb = sorted(rb.get(topic, []), key=lambda x: x[0])
            got_mc = sorted(mc.get(topic, []), key=lambda x: x[0])
            want = sorted(items, key=lambda x: x[0])
            for (lt, pt, msg), (rt, rmsg), (mlt, mpt, mmsg, _raw) in zip(want, got_rb, got_mc):
                assert rt == lt and mlt == lt and mpt == pt
                assert plain(rmsg, msg) == msg, topic
                assert plain(mmsg, msg) == msg, topic
    return counts


def sample_messages(k: int, t: int) -> dict[str, dict]:
    """One message of each standard topic for tick k (values that exercise the encoders)."""
    a = 0.1 * math.sin(k / 7.0)
    return {
        "/joint_states": bag.joint_state_msg(t, JOINTS, (a, -2 * a), (0.5 * k, 1e-9), (1.0, -1.0 / 3)),
        "/valve_command": bag.valve_command_msg(t, JOINTS, (a, -a), (2.5 + a, 2.0), (1.5 - a, 2.2)),
        "/controller_state": bag.controller_state_msg(
            t, JOINTS, "psmc" if k % 2 else "pid_antiwindup", k % 6, (a, 0.2), (a, 0.1), (0.0, 0.1),
            (a, 0.15), (1e-3, -1e-3), (k % 3 == 0, False), (a, -a)),
        "/plant_diagnostics": bag.plant_diagnostics_msg(
            t, JOINTS, (a, -a), (3.0, 3.1), (2.0, 2.1), (100.0, 110.0), (90.0, 95.5), (4.0, -2.0),
            (0.0, 0.0), k % 5 == 0),
        "/reference": bag.joint_trajectory_msg(t, JOINTS, [[a + i * 1e-3, 0.2] for i in range(5)],
                                               [[0.1, 0.0]] * 5, [[0.0, -0.1]] * 5),
        "/diagnostics": bag.diagnostic_array_msg(t, [{"name": "plant", "level": k % 3, "message": "ok",
                                                      "hardware_id": "sim", "values": {"tick": k}}]),
        "/clock": {"clock": bag.ns_to_stamp(t)},
    }


def write_sample_bag(path: Path, n: int = 200, **kwargs) -> dict[str, list]:
    expected: dict[str, list] = {}
    with bag.BagWriter(path, **kwargs) as writer:
        writer.add_standard_topics()
        for k in range(n):
            t = T0 + k * DT
            for topic, msg in sample_messages(k, t).items():
                if topic in ("/reference", "/diagnostics") and k % 20:
                    continue
                writer.write(topic, msg, t + 1000, t)
                expected.setdefault(topic, []).append((t + 1000, t, msg))
    return expected


def write_js_vc(path: Path, n: int, **kwargs) -> None:
    with bag.BagWriter(path, **kwargs) as writer:
        writer.add_standard_topics(["/joint_states", "/valve_command"])
        for k in range(n):
            t = T0 + k * DT
            writer.write("/joint_states", bag.joint_state_msg(t, JOINTS, (k * 1e-4, -k * 1e-4), (1.0, 2.0),
                                                              (0.5, 0.25)), t)
            writer.write("/valve_command", bag.valve_command_msg(t, JOINTS, (0.1, -0.1), (2.6, 2.1),
                                                                 (1.4, 2.3)), t + 250_000)


# ---------------------------------------------------------------------------- definitions
def test_schema_text_is_what_rosbag2_writes():
    text = message_definition("trajectory_msgs/msg/JointTrajectory")
    sep = "\n" + "=" * 80 + "\n"
    parts = text.split(sep)
    from exo_tools.bag_schema import find_interface_file

    assert parts[0] == find_interface_file("trajectory_msgs/msg/JointTrajectory").read_text()
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    # each dependency once, depth first, a file's dependencies in sorted order
    assert names == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                     "MSG: trajectory_msgs/JointTrajectoryPoint", "MSG: builtin_interfaces/Duration"]
    assert parts[1].split("\n", 1)[1] == find_interface_file("std_msgs/msg/Header").read_text()
    js = message_definition("sensor_msgs/JointState").split(sep)
    assert [p.split("\n", 1)[0] for p in js[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    cs = message_definition("exo_msgs/msg/ControllerState")
    assert cs.startswith("# Internal state of the joint controller")
    assert cs.count("MSG: ") == 2


def test_type_hash_equals_the_ament_index(tmp_path):
    from exo_tools.bag_schema import find_interface_file

    for t in sorted({spec.type_name for spec in bag.standard_topics().values()}):
        data = json.loads(find_interface_file(t, ".json").read_text())
        want = [h["hash_string"] for h in data["type_hashes"] if h["type_name"] == t][0]
        assert type_hash(t) == want and want.startswith("RIHS01_")
    with bag.BagWriter(tmp_path / "b") as w:
        with pytest.raises(bag.BagError, match="no msg/Nope.msg"):
            w.add_topic("/x", "exo_msgs/msg/Nope")


# ---------------------------------------------------------------------------- encoding
def _variants():
    yield from sample_messages(3, T0).items()
    yield from sample_messages(4, 5).items()
    yield "/joint_states", bag.joint_state_msg(-1, ("a", "bb", "ccc", "dddd", "ëë"), [1.0] * 5, frame_id="wörld")
    yield "/joint_states", bag.joint_state_msg(0, (), ())
    yield "/controller_state", bag.controller_state_msg(1, ["x"], "", 255, [], [], [], [], [], [], [])
    yield "/reference", bag.joint_trajectory_msg(7, JOINTS, [])
    yield "/diagnostics", bag.diagnostic_array_msg(8, [])


def test_flat_layouts_are_the_installed_definitions():
    for t, fields in codec.FLAT_TYPES.items():
        assert flat_kinds(t, message_definition(t)) == fields, t
    assert flat_kinds("trajectory_msgs/msg/JointTrajectory",
                      message_definition("trajectory_msgs/msg/JointTrajectory")) is None


def test_encoders_are_byte_identical_to_rosbags(tmp_path):
    """What a bag stores (the codec for the rig's types, rosbags' typestore for the others)
    equals rosbags' serializer, and the codec's parser reads it back."""
    specs = bag.standard_topics()
    with bag.BagWriter(tmp_path / "b") as w:
        w.add_standard_topics()
        for topic, msg in _variants():
            t = specs[topic].type_name
            reference = encoder(t)(msg)
            assert w.encode(topic, msg) == reference, (topic, msg)
            back = typestore(t).deserialize_cdr(reference, t)
            assert plain(back, msg) == msg
            ft = codec.flat_type(t)
            if ft is not None:
                values = dict(zip((name for name, _ in ft.fields), ft.values(reference)))
                assert values["header"] == (bag.stamp_to_ns(msg["header"]["stamp"]),
                                            msg["header"]["frame_id"])
                assert list(values["name"]) == msg["name"]


def test_node_layouts_write_what_the_bag_writes():
    """The 2 kHz publishers' templates and the bag writer give the same bytes."""
    t = 1_234_567_890_123
    js = bag.joint_state_msg(t, JOINTS, (0.1, 0.2), (0.3, 0.4), (0.5, 0.6))
    assert codec.flat_layout("sensor_msgs/msg/JointState", JOINTS).encode(t, (0.1, 0.2), (0.3, 0.4), (0.5, 0.6)) == \
        codec.flat_type("sensor_msgs/msg/JointState").encode(js) == encoder(
            "sensor_msgs/msg/JointState")(js)
    cs = bag.controller_state_msg(t, JOINTS, "psmc", 1, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0),
                                  (7.0, 8.0), (9.0, 10.0), (True, False), (0.5, -0.5))
    layout = codec.flat_layout("exo_msgs/msg/ControllerState", JOINTS, controller_type="psmc")
    assert layout.encode(t, 1, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0), (7.0, 8.0), (9.0, 10.0),
                         (True, False), (0.5, -0.5)) == encoder("exo_msgs/msg/ControllerState")(cs)
    pd = bag.plant_diagnostics_msg(t, JOINTS, (0.1, 0.2), (3.0, 3.1), (2.0, 2.1), (1.0, 2.0),
                                   (3.0, 4.0), (5.0, 6.0), (0.0, -1.0), True)
    assert codec.flat_layout("exo_msgs/msg/PlantDiagnostics", JOINTS).encode(
        t, (0.1, 0.2), (3.0, 3.1), (2.0, 2.1), (1.0, 2.0), (3.0, 4.0), (5.0, 6.0), (0.0, -1.0),
        True) == encoder("exo_msgs/msg/PlantDiagnostics")(pd)
    ref = bag.joint_trajectory_msg(t, JOINTS, [[0.1, 0.2], [0.3, 0.4]], [[1.0, 2.0]] * 2,
                                   [[0.0, 0.5]] * 2, dt_s=0.001)
    assert codec.encode_joint_trajectory(t, JOINTS, [0, 1_000_000], [[0.1, 0.2], [0.3, 0.4]],
                                         [[1.0, 2.0]] * 2, [[0.0, 0.5]] * 2) == \
        encoder("trajectory_msgs/msg/JointTrajectory")(ref)


def test_codec_rejects_bad_bytes_and_messages():
    ft = codec.flat_type("exo_msgs/msg/ValveCommand")
    data = ft.encode(bag.valve_command_msg(5, JOINTS, (0.1, -0.1), (2.6, 2.4), (2.4, 2.6)))
    for bad in (data[:-9], data[:20], b"\x00\x00\x00\x00" + data[4:], data + b"\x00" * 8):
        with pytest.raises(codec.CdrError):
            ft.walk(bad)
    with pytest.raises(codec.CdrError, match="lacks field"):
        ft.encode({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}})
    with pytest.raises(codec.CdrError, match="bad field value"):
        ft.encode(dict(bag.valve_command_msg(5, JOINTS, (1.0, 1.0)), delta_p=["x", 1.0]))


def test_compiled_decoder_reads_what_walk_reads():
    # values() reads a message through the compiled template of the last layout seen at its
    # length; messages of that length with other strings or counts must fall back to walk().
    cs = codec.flat_type("exo_msgs/msg/ControllerState")
    msgs = [bag.controller_state_msg(k, names, kind, k % 256, *[(0.5 * k,) * len(names)] * 5,
                                     [k % 2 == 0] * len(names), (-1.0 * k,) * len(names))
            for k, (names, kind) in enumerate([(JOINTS, "psmc"), (JOINTS, "psmc"), (("hop", "knee"), "psmc"),
                                               (JOINTS, "pidc"), (("a",), ""), (JOINTS, "psmc")])]
    for msg in msgs:
        data = cs.encode(msg)
        for padded in (data, data + b"\x00" * (-len(data) % 4)):   # Fast DDS pads to 4 bytes
            assert cs.values(padded) == cs.walk(padded)[0]
            assert cs.values(padded)[2] == msg["mode"]
    js = codec.flat_type("sensor_msgs/msg/JointState")
    vc = bag.valve_command_msg(7, JOINTS, (0.1, -0.1), (2.6, 2.4), (2.4, 2.6))
    assert codec.decode_stamped_arrays(js.encode(bag.joint_state_msg(7, JOINTS, (0.1, 0.2)))) == (
        7, ["hip", "knee"], [(0.1, 0.2), (), ()])
    assert codec.decode_stamped_arrays(codec.flat_type("exo_msgs/msg/ValveCommand").encode(vc)) == (
        7, ["hip", "knee"], [(0.1, -0.1), (2.6, 2.4), (2.4, 2.6)])
    good = js.encode(bag.joint_state_msg(7, JOINTS, (0.1, 0.2), (0.3, 0.4), (0.5, 0.6)))
    for bad in (good[:-4], b"\x00\x00" + good[2:], good + b"\x00" * 4):   # after a good one of its length
        with pytest.raises(codec.CdrError):
            codec.decode_stamped_arrays(bad)


def test_encoder_accepts_numpy_arrays_and_objects():
    ft = codec.flat_type("sensor_msgs/msg/JointState")
    msg = bag.joint_state_msg(5, JOINTS, (0.25, 0.5), (1.0, 2.0), (3.0, 4.0))
    arr = dict(msg, position=np.array([0.25, 0.5]), velocity=np.array([1.0, 2.0]))
    obj = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=5), frame_id=""),
                          name=["hip", "knee"], position=[0.25, 0.5], velocity=[1.0, 2.0], effort=[3.0, 4.0])
    assert ft.encode(arr) == ft.encode(msg) == ft.encode(obj)
    with pytest.raises(Exception, match="lacks field"):
        ft.encode({"header": {}})


def test_the_known_fast_dds_bytes_of_a_joint_state():
    # What a raw subscription delivered for this message (measured with a raw subscription): 76 bytes.
    data = codec.flat_type("sensor_msgs/msg/JointState").encode(bag.joint_state_msg(0, JOINTS, (0.1, 0.2)))
    assert len(data) == 76
    assert data[:4] == b"\x00\x01\x00\x00" and data.endswith(b"\x00" * 8)


# ---------------------------------------------------------------------------- round trips
def test_round_trip_of_every_standard_topic_with_two_readers(tmp_path):
    path = tmp_path / "run"
    expected = write_sample_bag(path, n=200)
    counts = check_with_both_readers(path, expected)
    assert counts["/joint_states"] == 200 and counts["/reference"] == 10
    # our reader too: decoded messages and raw bytes
    with bag.BagReader(path) as reader:
        got = list(reader.messages(["/controller_state"]))
        assert [m.log_time_ns for m in got] == [lt for lt, _, _ in expected["/controller_state"]]
        for m, (_, pt, msg) in zip(got, expected["/controller_state"]):
            assert m.publish_time_ns == pt
            assert plain(m.message, msg) == msg
        raws = [m.message for m in reader.messages(["/valve_command"], raw=True)]
        with bag.BagWriter(tmp_path / "scratch") as w:
            w.add_topic("/valve_command")
            assert raws == [w.encode("/valve_command", msg) for _, _, msg in expected["/valve_command"]]


def test_fast_loaders_match_the_messages(tmp_path):
    path = tmp_path / "run"
    expected = write_sample_bag(path, n=120)
    js = bag.read_joint_states(path)
    want = expected["/joint_states"]
    assert js.names == JOINTS and js.position.shape == (120, 2)
    assert js.t_ns.tolist() == [lt - 1000 for lt, _, _ in want]
    assert js.log_time_ns.tolist() == [lt for lt, _, _ in want]
    assert js.publish_time_ns.tolist() == [pt for _, pt, _ in want]
    assert js.position.tolist() == [m["position"] for _, _, m in want]
    assert js.velocity.tolist() == [m["velocity"] for _, _, m in want]
    assert js.effort.tolist() == [m["effort"] for _, _, m in want]
    vc = bag.read_valve_commands(path)
    assert vc.delta_p.tolist() == [m["delta_p"] for _, _, m in expected["/valve_command"]]
    assert vc.pressure_b.tolist() == [m["pressure_b"] for _, _, m in expected["/valve_command"]]
    cs = bag.read_controller_state(path)
    cw = [m for _, _, m in expected["/controller_state"]]
    assert set(cs.controller_type) == {"psmc", "pid_antiwindup"}
    assert cs.mode.tolist() == [m["mode"] for m in cw]
    assert cs.saturated.tolist() == [m["saturated"] for m in cw]
    assert cs.sliding_variable.tolist() == [m["sliding_variable"] for m in cw]
    pd = bag.read_plant_diagnostics(path)
    pw = [m for _, _, m in expected["/plant_diagnostics"]]
    assert pd.safe_state.tolist() == [m["safe_state"] for m in pw]
    assert pd.force_b.tolist() == [m["force_b"] for m in pw]


def test_fast_loader_handles_irregular_messages_like_mcap_ros2(tmp_path):
    """Names in another order, empty velocity, changing frame_id: the columns still match a
    message-by-message decode with mcap_ros2."""
    path = tmp_path / "odd"
    rng = np.random.default_rng(1)
    with bag.BagWriter(path) as w:
        w.add_topic("/joint_states")
        for k in range(300):
            names = JOINTS if k % 7 else ("knee", "hip")
            vel = () if k % 5 == 0 else tuple(rng.normal(size=2))
            w.write("/joint_states", bag.joint_state_msg(k, names, tuple(rng.normal(size=2)), vel,
                                                         tuple(rng.normal(size=2)),
                                                         frame_id="f" * (k % 3)), k)
    js = bag.read_joint_states(path)
    with bag.BagReader(path) as r:
        msgs = [m.message for m in r.messages()]
    assert js.names == ("knee", "hip")  # the first message's order
    for i, m in enumerate(msgs):
        order = [list(m.name).index(n) for n in js.names]
        assert js.position[i].tolist() == [m.position[j] for j in order]
        if len(m.velocity):
            assert js.velocity[i].tolist() == [m.velocity[j] for j in order]
        else:
            assert np.isnan(js.velocity[i]).all()
        assert js.t_ns[i] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


def test_loading_a_30_s_bag(tmp_path):
    # how fast: bench/bench_bags.py
    path = tmp_path / "30s"
    write_js_vc(path, 60_000)
    js = bag.read_joint_states(path)
    vc = bag.read_valve_commands(path)
    assert js.position.shape == (60_000, 2) and vc.delta_p.shape == (60_000, 2)
    assert js.position[-1].tolist() == [5.9999, -5.9999]
    assert vc.pressure_b[-1].tolist() == [1.4, 2.3]
    assert np.all(np.diff(js.t_ns) == DT)


# ---------------------------------------------------------------------------- layout
def test_metadata_and_mcap_are_what_rosbag2_jazzy_expects(tmp_path):
    path = tmp_path / "run"
    write_sample_bag(path, n=2000, custom_data={"exo.source": "test"}, chunk_size=32 * 1024)
    assert sorted(p.name for p in path.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert list(meta) == ["version", "storage_identifier", "duration", "starting_time", "message_count",
                          "topics_with_message_count", "compression_format", "compression_mode",
                          "relative_file_paths", "files", "custom_data", "ros_distro"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0 + 1000
    assert meta["duration"]["nanoseconds"] == 1999 * DT
    assert meta["custom_data"] == {"exo.source": "test"}
    assert meta["files"] == [{"path": "run_0.mcap", "starting_time": meta["starting_time"],
                              "duration": meta["duration"], "message_count": meta["message_count"]}]
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert sum(t["message_count"] for t in topics.values()) == meta["message_count"]
    js = topics["/joint_states"]
    assert js["message_count"] == 2000
    tm = js["topic_metadata"]
    assert tm["type"] == "sensor_msgs/msg/JointState" and tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == type_hash("sensor_msgs/msg/JointState")
    assert tm["offered_qos_profiles"] == [{
        "history": "keep_last", "depth": 100, "reliability": "reliable", "durability": "volatile",
        "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {"sec": 9223372036, "nsec": 854775807},
        "liveliness": "automatic", "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False}]
    ref_qos = topics["/reference"]["topic_metadata"]["offered_qos_profiles"][0]
    assert ref_qos["durability"] == "transient_local" and ref_qos["depth"] == 10

    _, (summary, header, mmeta) = read_with_mcap(path / "run_0.mcap")
    assert header.profile == "ros2" and header.library
    assert yaml.safe_load(mmeta["rosbag2"]["serialized_metadata"]) == meta
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg" and s.data.decode() == message_definition(s.name)
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == \
            topics[ch.topic]["topic_metadata"]["offered_qos_profiles"]
        assert ch.metadata["topic_type_hash"] == topics[ch.topic]["topic_metadata"]["type_description_hash"]
    assert summary.statistics.message_count == meta["message_count"]
    assert len(summary.chunk_indexes) > 10  # small chunks: little is lost at a kill
    for ci in summary.chunk_indexes:
        assert ci.compression == "" and ci.message_index_offsets
        assert ci.uncompressed_size <= 32 * 1024 + 400


def test_bag_info_summary_and_bare_mcap(tmp_path):
    path = tmp_path / "run"
    write_sample_bag(path, n=50)
    with bag.BagReader(path / "run_0.mcap") as r:  # a bare .mcap opens too
        assert r.metadata["version"] == 9  # from the rosbag2 metadata record
        s = r.summary()
        assert {t["name"]: t["count"] for t in s["topics"]}["/joint_states"] == 50
        assert r.topics["/reference"].qos[0].durability == "transient_local"
        assert r.duration_ns == 49 * DT


# ---------------------------------------------------------------------------- errors
def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "run"
    write_js_vc(path, 3)
    with pytest.raises(bag.BagError, match="already exists.*overwrite"):
        bag.BagWriter(path)
    write_js_vc(path, 5, overwrite=True)
    assert bag.read_joint_states(path).position.shape == (5, 2)
    other = tmp_path / "notabag"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(bag.BagError, match="not a bag's"):
        bag.BagWriter(other, overwrite=True)
    assert (other / "notes.txt").exists()
    with pytest.raises(bag.BagError, match="not an .mcap"):
        bag.BagWriter(tmp_path / "x.mcap")
    (tmp_path / "empty").mkdir()
    bag.BagWriter(tmp_path / "empty").close()  # an empty directory is fine


def test_bag_errors_say_what_is_wrong(tmp_path):
    path = tmp_path / "run"
    write_js_vc(path, 10)
    with pytest.raises(bag.BagError, match="no topic '/controller_state'.*/joint_states"):
        bag.read_controller_state(path)
    with pytest.raises(bag.BagError, match="has type exo_msgs/msg/ValveCommand, not sensor_msgs/msg/JointState"):
        bag.read_joint_states(path, "/valve_command")
    with pytest.raises(bag.BagError, match="no such bag"):
        bag.BagReader(tmp_path / "missing")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(bag.BagError, match="not a bag"):
        bag.BagReader(tmp_path / "emptydir")
    (tmp_path / "junk.mcap").write_bytes(b"hello world, not mcap at all")
    with pytest.raises(bag.BagError, match="not a bag.*bad magic"):
        bag.BagReader(tmp_path / "junk.mcap")
    bad = tmp_path / "badmeta"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("just: [a, list")
    with pytest.raises(bag.BagError, match="not rosbag2 metadata"):
        bag.BagReader(bad)
    # truncated: what a killed recorder leaves
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (path / "run_0.mcap").read_bytes()
    (cut / "cut_0.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(bag.BagError, match="truncated.*exo bag recover"):
        bag.BagReader(cut)
    with pytest.raises(bag.BagError, match="truncated.*exo bag recover"):
        bag.read_joint_states(cut)
    with bag.BagWriter(tmp_path / "w") as w:
        w.add_topic("/joint_states")
        with pytest.raises(bag.BagError, match="was not added"):
            w.write("/valve_command", {}, 0)
        with pytest.raises(bag.BagError, match="already in the bag with type"):
            w.add_topic("/joint_states", "exo_msgs/msg/ValveCommand")
        with pytest.raises(bag.BagError, match="cannot encode|lacks field"):
            w.write("/joint_states", {"header": 3}, 0)
        with pytest.raises(bag.BagError, match="not a standard topic"):
            w.add_topic("/mystery")
    with pytest.raises(bag.BagError, match="closed"):
        w.write_raw("/joint_states", b"", 0)


# ---------------------------------------------------------------------------- recovery
def test_recover_a_bag_cut_anywhere(tmp_path):
    src = tmp_path / "run"
    write_js_vc(src, 3000, chunk_size=16 * 1024)
    data = (src / "run_0.mcap").read_bytes()
    with bag.BagReader(src) as r:
        all_raw = [(m.topic, m.log_time_ns, m.message) for m in r.messages(raw=True)]
    previous = -1
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    (tiny / "tiny_0.mcap").write_bytes(data[:300])  # not even the first topic's records
    with pytest.raises(bag.BagError, match="nothing to recover"):
        bag.recover(tiny, tmp_path / "tiny_fixed")
    for frac in (0.01, 0.1, 0.37, 0.5, 0.81, 0.999):
        broken = tmp_path / f"broken{frac}"
        broken.mkdir()
        (broken / f"{broken.name}_0.mcap").write_bytes(data[: int(len(data) * frac)])
        out = tmp_path / f"fixed{frac}"
        report = bag.recover(broken, out)
        assert not report["complete_source"] and report["problems"]
        n = report["message_count"]
        assert n >= previous
        previous = n
        counts = check_with_both_readers(out) if n else {}
        assert sum(counts.values()) == n
        with bag.BagReader(out) as r:
            got = [(m.topic, m.log_time_ns, m.message) for m in r.messages(raw=True)]
            assert r.topics["/joint_states"].qos[0].depth == 100
        # the first messages written, byte for byte
        assert got == sorted(all_raw[: len(got)], key=lambda x: x[1])
        if frac > 0.3:
            # at most one 16 KiB chunk (~65 ms of these two topics) plus the cut record is missing
            written_before_cut = int(len(all_raw) * frac)
            assert n >= written_before_cut - 2 * 16 * 1024 // 100
    # a complete bag "recovers" to itself
    report = bag.recover(src, tmp_path / "same")
    assert report["complete_source"] and report["message_count"] == len(all_raw)
    with pytest.raises(bag.BagError, match="other than"):
        bag.recover(src, src)
    with pytest.raises(bag.BagError, match="already exists"):
        bag.recover(src, tmp_path / "same")


def test_open_chunks_reach_the_disk_within_the_chunk_interval(tmp_path):
    """A writer that is never closed (as if killed) leaves its messages in closed chunks."""
    path = tmp_path / "live"
    w = bag.BagWriter(path, chunk_interval_s=0.05)
    w.add_topic("/joint_states")
    for k in range(5):
        w.write("/joint_states", bag.joint_state_msg(k, JOINTS, (0.0, 0.0)), k)
    time.sleep(0.06)
    w.write("/joint_states", bag.joint_state_msg(5, JOINTS, (0.0, 0.0)), 5)  # closes the chunk (due)
    w.write("/joint_states", bag.joint_state_msg(6, JOINTS, (0.0, 0.0)), 6)  # still in memory
    on_disk = scan(w.mcap_path.read_bytes())
    assert len(on_disk.message_offsets) == 6 and not on_disk.complete
    time.sleep(0.06)
    w.flush_if_due()
    assert len(scan(w.mcap_path.read_bytes()).message_offsets) == 7
    killed = tmp_path / "killed"   # what the writer left on disk before any close: no summary
    killed.mkdir()
    shutil.copy(w.mcap_path, killed)
    w.close()
    report = bag.recover(killed, tmp_path / "fixed")
    assert report["topics"] == {"/joint_states": 7} and not report["complete_source"]


def test_scan_keeps_whole_messages_of_a_cut_chunk(tmp_path):
    f = tmp_path / "x.mcap"
    w = McapWriter(f, chunk_size=1 << 20, chunk_interval_s=0.25)
    sid = w.add_schema("std_msgs/msg/Empty", "ros2msg", b"")
    cid = w.add_channel("/e", "cdr", sid, {})
    for k in range(100):
        w.add_message(cid, k, k, b"\x00\x01\x00\x00\x00" + bytes([k]))
    w.finish()
    data = f.read_bytes()
    assert data[:8] == MAGIC and data[-8:] == MAGIC
    full = scan(data)
    assert full.complete and len(full.message_offsets) == 100 and full.chunks_complete == 1
    # cut inside the single chunk: the whole message records before the cut are kept
    cut = scan(data[:400])
    assert not cut.complete and cut.messages_from_partial == len(cut.message_offsets)
    assert 0 < len(cut.message_offsets) < 100
    assert cut.message_log_times.tolist() == list(range(len(cut.message_offsets)))


def test_recover_skips_a_topic_whose_schema_is_not_text(tmp_path):
    """A schema record that is not UTF-8 loses its topic, named in the report, not the bag."""
    f = tmp_path / "x.mcap"
    w = McapWriter(f, chunk_size=1 << 20, chunk_interval_s=0.25)
    good = w.add_channel("/e", "cdr", w.add_schema("std_msgs/msg/Empty", "ros2msg", b""), {})
    bad = w.add_channel("/b", "cdr", w.add_schema("std_msgs/msg/Empty", "ros2msg", b"\xff\xfe"), {})
    for k in range(10):
        w.add_message(good, k, k, b"\x00\x01\x00\x00\x00")
        w.add_message(bad, k, k, b"\x00\x01\x00\x00\x00")
    w.finish()
    report = bag.recover(f, tmp_path / "fixed")
    assert report["topics"] == {"/e": 10}
    assert any("/b" in p and "UTF-8" in p for p in report["problems"])


# ---------------------------------------------------------------------------- exo bag
def test_exo_bag_info_and_recover(tmp_path, capsys):
    from exo_tools import cli

    path = tmp_path / "run"
    write_sample_bag(path, n=40)
    assert cli.main(["bag", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["message_count"] == sum(t["count"] for t in info["topics"].values())
    assert info["topics"]["/joint_states"] == {
        "type": "sensor_msgs/msg/JointState", "count": 40, "span_s": pytest.approx(0.0195),
        "rate_hz": pytest.approx(2000.0, rel=0.01), "qos": "reliable, keep_last 100, volatile",
        "offered_qos_profiles": [bag.standard_topics()["/joint_states"].qos.to_rosbag2()],
        "type_hash": type_hash("sensor_msgs/msg/JointState")}
    assert info["metadata_version"] == 9 and info["duration_s"] == pytest.approx(39 * DT / 1e9)
    assert cli.main(["bag", "info", str(path)]) == 0
    human = capsys.readouterr().out
    assert "/controller_state:" in human and "exo_msgs/msg/ControllerState" in human

    broken = tmp_path / "broken"
    broken.mkdir()
    data = (path / "run_0.mcap").read_bytes()
    (broken / "broken_0.mcap").write_bytes(data[: len(data) - 5000])
    assert cli.main(["bag", "info", str(broken)]) == 2
    assert "exo bag recover" in capsys.readouterr().err
    assert cli.main(["bag", "recover", str(broken), str(tmp_path / "fixed"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["message_count"] > 0 and rep["topics"]["/joint_states"] > 0 and rep["lost"]
    check_with_both_readers(tmp_path / "fixed")
    assert cli.main(["bag", "recover", str(broken), str(tmp_path / "fixed")]) == 2
    assert "already exists" in capsys.readouterr().err


def test_qos_round_trip_and_older_forms():
    q = bag.Qos(reliability="best_effort", durability="transient_local", depth=7, deadline_ns=1_500_000_000)
    assert bag.Qos.from_rosbag2(q.to_rosbag2()) == q
    v8 = {"history": 1, "depth": 5, "reliability": 2, "durability": 1, "deadline": {"sec": 0, "nsec": 0},
          "lifespan": {"sec": 2147483647, "nsec": 4294967295}, "liveliness": 1,
          "liveliness_lease_duration": {"sec": 0, "nsec": 0}, "avoid_ros_namespace_conventions": False}
    assert bag.Qos.from_rosbag2(v8) == bag.Qos(reliability="best_effort", durability="transient_local", depth=5)


def test_a_finished_mcap_file_is_not_written_again(tmp_path):
    """finish() twice leaves the file as the first left it, and a record written after it
    fails instead of reaching whatever file now has the closed descriptor's number."""
    from exo_tools.bag_mcap import McapFile, McapWriter

    path = tmp_path / "x.mcap"
    w = McapWriter(path, chunk_size=1024, chunk_interval_s=0.25)
    w.finish()
    data = path.read_bytes()
    w.finish()
    assert path.read_bytes() == data
    with open(tmp_path / "other", "wb"):   # likely to get the freed descriptor number
        with pytest.raises(OSError):
            w.add_metadata("late", {"k": "v"})
    assert (tmp_path / "other").read_bytes() == b""
    assert McapFile(path).metadata == {}
