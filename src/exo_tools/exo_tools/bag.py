"""The project's one bag library (no rclpy): rosbag2 bags (ROS 2 Jazzy, MCAP storage) as
`ros2 bag record -s mcap` writes them. Layout and recovery: docs/BAGS.md; API:
docs/API_exo_tools_bag.md. Messages are encoded exactly by the codec the nodes publish with
(exo_rig.codec: flat types, reference windows) or rosbags' typestore (bag_schema), decoded
from the bag's embedded schema (mcap_ros2), and loaded by numpy for the flat types (bag_cdr).
"""
from __future__ import annotations

import functools
import os
import shutil
import threading
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass, make_dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from exo_rig import codec
from exo_rig.codec import NS_PER_S, CdrError, FlatType, encode_joint_trajectory, flat_type
from exo_rig.contract import TOPICS, TopicQos, absolute_name

from .bag_cdr import columns as flat_columns
from .bag_mcap import McapFile, McapFormatError, McapTruncatedError, McapWriter, message_fields, scan
from .bag_schema import SchemaError, encoder, flat_kinds, message_definition, normalize_type_name, type_hash

__all__ = [
    "BagError", "Qos", "TopicSpec", "TopicInfo", "standard_topics", "BagWriter", "BagReader",
    "BagMessage", "recover", "RecoveryReport", "read_joint_states", "read_valve_commands",
    "read_controller_state", "read_plant_diagnostics", "JointStates", "ValveCommands",
    "ControllerStates", "PlantDiagnosticsArrays", "joint_state_msg", "valve_command_msg",
    "controller_state_msg", "plant_diagnostics_msg", "joint_trajectory_msg",
    "diagnostic_array_msg", "message_definition", "type_hash", "ns_to_stamp", "stamp_to_ns",
    "DEFAULT_CHUNK_SIZE", "DEFAULT_CHUNK_INTERVAL_S", "METADATA_VERSION",
]

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_CHUNK_INTERVAL_S = 0.25
LIBRARY = "exo_tools.bag/0.1 (rosbag2_storage_mcap compatible)"
_INFINITE = (9223372036, 854775807)            # RMW_DURATION_INFINITE as rosbag2 writes it
_FOXY_INFINITES = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF), (9223372036, 854775807)}


class BagError(Exception):
    """A problem with a bag: the message says what is wrong and, where it helps, what to do."""


# ---------------------------------------------------------------------------- QoS
_POLICIES = {
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"},
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "liveliness": {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
                   4: "unknown", 5: "best_available"},
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def _duration_to_yaml(ns: int | None) -> dict[str, int]:
    sec, nsec = _INFINITE if ns is None else divmod(int(ns), NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def _duration_from_yaml(d: Any) -> int | None:
    if not isinstance(d, Mapping):
        return None
    sec, nsec = int(d.get("sec", 0)), int(d.get("nsec", 0))
    if (sec, nsec) in _FOXY_INFINITES or sec >= _INFINITE[0] or (sec == 0 and nsec == 0):
        return None
    return sec * NS_PER_S + nsec


def _policy(value: Any, table: dict[int, str], default: str) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        return table.get(value, "unknown")
    return value.lower() if isinstance(value, str) and value else default


@dataclass(frozen=True)
class Qos(TopicQos):
    """A QoS profile as rosbag2 stores it: the contract's policies (TopicQos) and the rest
    (durations in ns, None = infinite). A topic outside the contract defaults to depth 10."""

    depth: int = 10
    liveliness: str = "automatic"
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness_lease_duration_ns: int | None = None
    avoid_ros_namespace_conventions: bool = False

    def to_rosbag2(self) -> dict[str, Any]:
        """The rosbag2 metadata-version-9 mapping (policy names as strings)."""
        return {
            "history": self.history,
            "depth": int(self.depth),
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _duration_to_yaml(self.deadline_ns),
            "lifespan": _duration_to_yaml(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration_to_yaml(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_rosbag2(cls, d: Mapping[str, Any]) -> Qos:
        """From a rosbag2 QoS mapping: version 9 (strings) or 8 and older (integers); a policy
        the mapping lacks gets the field's default."""
        return cls(**{k: _policy(d.get(k), table, getattr(cls, k)) for k, table in _POLICIES.items()},
                   **{f"{k}_ns": _duration_from_yaml(d.get(k)) for k in _DURATIONS},
                   depth=int(d.get("depth", 0) or 0),
                   avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)))

    def describe(self) -> str:
        """Short text, e.g. "reliable, keep_last 100, volatile"."""
        hist = f"keep_last {self.depth}" if self.history == "keep_last" else self.history
        return f"{self.reliability}, {hist}, {self.durability}"


_load_yaml = functools.partial(yaml.load, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def _dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def _serialized_metadata(records: Mapping[str, Mapping[str, str]]) -> dict | None:
    """The rosbag2 metadata in an MCAP file's `rosbag2` metadata record (None without one)."""
    try:
        loaded = _load_yaml(records.get("rosbag2", {}).get("serialized_metadata") or "")
    except yaml.YAMLError:
        return None
    return loaded if isinstance(loaded, dict) else None


def qos_list_from_yaml(text: Any) -> list[Qos]:
    """Parse `offered_qos_profiles` (YAML text or an already loaded list; empty: [])."""
    try:
        items = _load_yaml(text) if isinstance(text, str) else text
    except yaml.YAMLError as err:
        raise BagError(f"offered_qos_profiles is not YAML: {err}") from None
    return [Qos.from_rosbag2(i) for i in items if isinstance(i, Mapping)] if isinstance(items, list) else []


@dataclass(frozen=True)
class TopicSpec:
    """Type and QoS of a topic of the rig graph."""

    type_name: str
    qos: Qos


# The topic contract (exo_rig.contract.TOPICS) with absolute names, as the bag stores it.
_STANDARD = {absolute_name(t.name): TopicSpec(t.type_name, Qos(**asdict(t.qos)))
             for t in TOPICS.values()}


def standard_topics() -> dict[str, TopicSpec]:
    """The topic contract of docs/TOPICS.md: {topic: TopicSpec(type_name, qos)} (a copy)."""
    return dict(_STANDARD)


# ---------------------------------------------------------------------------- messages
def ns_to_stamp(t_ns: int) -> dict[str, int]:
    """Integer nanoseconds -> {"sec", "nanosec"} (builtin_interfaces/Time)."""
    t_ns = int(t_ns)
    return {"sec": t_ns // NS_PER_S, "nanosec": t_ns % NS_PER_S}


def _get(msg: Any, name: str) -> Any:
    return msg[name] if isinstance(msg, Mapping) else getattr(msg, name)


def stamp_to_ns(stamp: Any) -> int:
    """A Time (dict or object with sec/nanosec) -> integer nanoseconds."""
    return int(_get(stamp, "sec")) * NS_PER_S + int(_get(stamp, "nanosec"))


def _header(stamp_ns: int, frame_id: str = "") -> dict[str, Any]:
    return {"stamp": ns_to_stamp(stamp_ns), "frame_id": frame_id}


def _floats(values: Iterable[float] | None) -> list[float]:
    return [] if values is None else [float(v) for v in values]


def joint_state_msg(stamp_ns: int, names: Sequence[str], position: Sequence[float],
                    velocity: Sequence[float] = (), effort: Sequence[float] = (),
                    frame_id: str = "") -> dict[str, Any]:
    """sensor_msgs/JointState as a dict (position rad, velocity rad/s, effort N·m)."""
    return {"header": _header(stamp_ns, frame_id), "name": list(names), "position": _floats(position),
            "velocity": _floats(velocity), "effort": _floats(effort)}


def valve_command_msg(stamp_ns: int, names: Sequence[str], delta_p: Sequence[float],
                      pressure_a: Sequence[float] = (), pressure_b: Sequence[float] = (),
                      frame_id: str = "") -> dict[str, Any]:
    """exo_msgs/ValveCommand as a dict (bar)."""
    return {"header": _header(stamp_ns, frame_id), "name": list(names), "delta_p": _floats(delta_p),
            "pressure_a": _floats(pressure_a), "pressure_b": _floats(pressure_b)}


def controller_state_msg(stamp_ns: int, names: Sequence[str], controller_type: str, mode: int,
                         reference: Sequence[float], position: Sequence[float], error: Sequence[float],
                         proxy_position: Sequence[float], sliding_variable: Sequence[float],
                         saturated: Sequence[bool], delta_p: Sequence[float],
                         frame_id: str = "") -> dict[str, Any]:
    """exo_msgs/ControllerState as a dict."""
    return {"header": _header(stamp_ns, frame_id), "controller_type": str(controller_type),
            "mode": int(mode), "name": list(names), "reference": _floats(reference),
            "position": _floats(position), "error": _floats(error),
            "proxy_position": _floats(proxy_position), "sliding_variable": _floats(sliding_variable),
            "saturated": [bool(s) for s in saturated], "delta_p": _floats(delta_p)}


def plant_diagnostics_msg(stamp_ns: int, names: Sequence[str], delta_p_applied: Sequence[float],
                          pressure_a: Sequence[float], pressure_b: Sequence[float],
                          force_a: Sequence[float], force_b: Sequence[float],
                          actuator_torque: Sequence[float], stop_torque: Sequence[float],
                          safe_state: bool, frame_id: str = "") -> dict[str, Any]:
    """exo_msgs/PlantDiagnostics as a dict."""
    return {"header": _header(stamp_ns, frame_id), "name": list(names),
            "delta_p_applied": _floats(delta_p_applied), "pressure_a": _floats(pressure_a),
            "pressure_b": _floats(pressure_b), "force_a": _floats(force_a), "force_b": _floats(force_b),
            "actuator_torque": _floats(actuator_torque), "stop_torque": _floats(stop_torque),
            "safe_state": bool(safe_state)}


def joint_trajectory_msg(stamp_ns: int, joint_names: Sequence[str], positions: Sequence[Sequence[float]],
                         velocities: Sequence[Sequence[float]] | None = None,
                         accelerations: Sequence[Sequence[float]] | None = None,
                         dt_s: float = 0.0005, times_s: Sequence[float] | None = None,
                         frame_id: str = "") -> dict[str, Any]:
    """trajectory_msgs/JointTrajectory (a reference window) as a dict: positions/velocities/
    accelerations one row per point (K x J), point i at times_s[i] (else i * dt_s) from start."""
    points = []
    for i, row in enumerate(positions):
        t = float(times_s[i]) if times_s is not None else i * float(dt_s)
        points.append({
            "positions": _floats(row),
            "velocities": _floats(velocities[i]) if velocities is not None else [],
            "accelerations": _floats(accelerations[i]) if accelerations is not None else [],
            "effort": [],
            "time_from_start": ns_to_stamp(round(t * 1e9)),
        })
    return {"header": _header(stamp_ns, frame_id), "joint_names": list(joint_names), "points": points}


def diagnostic_array_msg(stamp_ns: int, statuses: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """diagnostic_msgs/DiagnosticArray as a dict. Each status: {"name", "level" (0 OK, 1 WARN,
    2 ERROR, 3 STALE), "message", "hardware_id", "values": {key: value}}."""
    return {"header": _header(stamp_ns), "status": [
        {"level": int(s.get("level", 0)), "name": str(s.get("name", "")),
         "message": str(s.get("message", "")), "hardware_id": str(s.get("hardware_id", "")),
         "values": [{"key": str(k), "value": str(v)} for k, v in dict(s.get("values", {})).items()]}
        for s in statuses]}


_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"


def _trajectory_encoder(general):
    """JointTrajectory through the codec the reference node publishes with; points that
    carry efforts (which the rig never sends) through the general encoder."""
    def encode(msg: Any) -> bytes:
        try:
            points = _get(msg, "points")
            if any(len(_get(p, "effort")) for p in points):
                return general(msg)
            header = _get(msg, "header")
            return encode_joint_trajectory(
                stamp_to_ns(_get(header, "stamp")), [str(n) for n in _get(msg, "joint_names")],
                [stamp_to_ns(_get(p, "time_from_start")) for p in points],
                [_get(p, "positions") for p in points], [_get(p, "velocities") for p in points],
                [_get(p, "accelerations") for p in points], str(_get(header, "frame_id")))
        except (KeyError, AttributeError) as err:
            raise CdrError(f"{_TRAJECTORY}: message lacks field {err}") from None
        except (TypeError, ValueError) as err:
            raise CdrError(f"{_TRAJECTORY}: bad field value: {err}") from None
    return encode


class _Closing(AbstractContextManager):
    """``with`` support: ``close()`` on leaving the block (also on an exception)."""

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _flat_layout(type_name: str, definition: str) -> FlatType | None:
    """The codec's FlatType of a type if ``definition`` (schema text) is the one the codec
    knows, else None; SchemaError for a definition that does not parse."""
    ft = flat_type(type_name)
    return ft if ft is not None and flat_kinds(type_name, definition) == ft.fields else None


# ---------------------------------------------------------------------------- writer
@dataclass
class _TopicState:
    type_name: str
    qos: list[Qos]
    type_hash: str
    channel_id: int
    encode: Any


class BagWriter(_Closing):
    """Write a rosbag2-compatible bag, thread-safe. The file is written as it goes (closed
    chunks are on disk); `close()` adds the summary, the `rosbag2` record and metadata.yaml."""

    def __init__(self, path: str | os.PathLike, *, overwrite: bool = False,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, chunk_interval_s: float = DEFAULT_CHUNK_INTERVAL_S,
                 custom_data: Mapping[str, str] | None = None):
        self.path = Path(path)
        if self.path.suffix == ".mcap":
            raise BagError(f"{self.path}: give the bag directory to write, not an .mcap file name")
        if self.path.exists():
            if not self.path.is_dir():
                raise BagError(f"{self.path} exists and is not a directory; choose another output path")
            if any(self.path.iterdir()):
                if not overwrite:
                    raise BagError(f"{self.path} already exists (a bag or other files); refusing to "
                                   f"overwrite it: choose another output path or pass overwrite=True "
                                   f"(--overwrite)")
                if not all(e.is_file() and (e.name == "metadata.yaml"
                                            or e.name.endswith((".mcap", ".mcap.tmp")))
                           for e in self.path.iterdir()):   # only a bag's files are deleted
                    raise BagError(f"{self.path} holds files that are not a bag's; not deleting it "
                                   f"even with overwrite")
                shutil.rmtree(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._lock = threading.RLock()
        self._mcap = McapWriter(self.mcap_path, profile="ros2", library=LIBRARY,
                                chunk_size=chunk_size, chunk_interval_s=chunk_interval_s)
        self._schemas: dict[str, tuple[int, Any]] = {}   # type -> (schema id, encoder)
        self._topics: dict[str, _TopicState] = {}
        self.closed = False
        self._summary: dict[str, Any] | None = None

    # -- topics
    def add_topic(self, name: str, type_name: str | None = None,
                  qos: Qos | Sequence[Qos] | None = None, *, definition: str | None = None,
                  type_hash_: str | None = None) -> None:
        """Declare a topic before writing to it. type_name and qos default to standard_topics(),
        `definition` (schema text) and `type_hash_` to the ament index (give them to copy a topic
        from another bag). The same topic again: a no-op; with another type, a BagError."""
        with self._lock:
            self._check_open()
            spec = _STANDARD.get(name)
            if type_name is None:
                if spec is None:
                    raise BagError(f"topic {name!r} is not a standard topic of the rig; give its type")
                type_name = spec.type_name
            try:
                type_name = normalize_type_name(type_name)
            except SchemaError as err:
                raise BagError(str(err)) from None
            if name in self._topics:
                if self._topics[name].type_name != type_name:
                    raise BagError(f"topic {name!r} is already in the bag with type "
                                   f"{self._topics[name].type_name}, not {type_name}")
                return
            if qos is None:
                qos = spec.qos if spec is not None and spec.type_name == type_name else Qos()
            profiles = [qos] if isinstance(qos, Qos) else list(qos)
            if definition is None:
                try:
                    definition = message_definition(type_name)
                except SchemaError as err:
                    raise BagError(f"topic {name!r}: {err}") from None
            thash = type_hash(type_name) if type_hash_ is None else type_hash_
            if type_name not in self._schemas:
                try:
                    ft = _flat_layout(type_name, definition)
                    encode = ft.encode if ft is not None else encoder(type_name, definition)
                except SchemaError as err:
                    raise BagError(f"cannot parse the definition of {type_name}: {err}") from None
                if type_name == _TRAJECTORY:
                    encode = _trajectory_encoder(encode)
                sid = self._mcap.add_schema(type_name, "ros2msg", definition.encode("utf-8"))
                self._schemas[type_name] = sid, encode
            sid, encode = self._schemas[type_name]
            meta = {"offered_qos_profiles": _dump_yaml([q.to_rosbag2() for q in profiles]).strip(),
                    "topic_type_hash": thash}
            cid = self._mcap.add_channel(name, "cdr", sid, meta)
            self._topics[name] = _TopicState(type_name, profiles, thash, cid, encode)

    def add_standard_topics(self, names: Iterable[str] | None = None) -> None:
        """Add topics of the rig's contract (all of them when names is None)."""
        for name in (names if names is not None else _STANDARD):
            self.add_topic(name)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        c = self._mcap.statistics.channel_message_counts
        return {n: c.get(t.channel_id, 0) for n, t in self._topics.items()}

    # -- messages
    def _check_open(self) -> None:
        if self.closed:
            raise BagError(f"bag {self.path} is closed")

    def write_raw(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
                  sequence: int = 0) -> None:
        """Append CDR bytes (as a raw subscription delivers them) to a topic."""
        with self._lock:
            self._check_open()
            state = self._topics.get(topic)
            if state is None:
                raise BagError(f"topic {topic!r} was not added to bag {self.path} (add_topic first)")
            self._mcap.add_message(state.channel_id, int(log_time_ns),
                                   int(log_time_ns if publish_time_ns is None else publish_time_ns),
                                   data, sequence)
            self._mcap.flush_if_due()

    def encode(self, topic: str, message: Any) -> bytes:
        """The CDR bytes of a message for a topic's type."""
        state = self._topics.get(topic)
        if state is None:
            raise BagError(f"topic {topic!r} was not added to bag {self.path} (add_topic first)")
        try:
            return state.encode(message)
        except CdrError as err:
            raise BagError(f"{topic}: {err}") from None
        except Exception as err:  # noqa: BLE001 - the typestore's errors for a bad message
            raise BagError(f"{topic}: cannot encode the message as {state.type_name}: {err}") from None

    def write(self, topic: str, message: Any, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Encode a message (dict or object with the fields) and append it to a topic."""
        self.write_raw(topic, self.encode(topic, message), log_time_ns, publish_time_ns)

    def flush(self) -> None:
        """Close the open chunk: everything written so far is then in the file."""
        with self._lock:
            if not self.closed:
                self._mcap.flush()

    def flush_if_due(self) -> None:
        """Close the open chunk if it has been open for chunk_interval_s (call from a timer)."""
        with self._lock:
            if not self.closed:
                self._mcap.flush_if_due()

    # -- closing
    def _metadata(self) -> dict[str, Any]:
        st = self._mcap.statistics   # (times 0 without messages; the chunks are closed)
        start, duration = st.message_start_time, st.message_end_time - st.message_start_time
        counts = st.channel_message_counts
        rel = self.mcap_path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": int(duration)},
            "starting_time": {"nanoseconds_since_epoch": int(start)},
            "message_count": int(st.message_count),
            "topics_with_message_count": [
                {"topic_metadata": {"name": name, "type": t.type_name, "serialization_format": "cdr",
                                    "offered_qos_profiles": [q.to_rosbag2() for q in t.qos],
                                    "type_description_hash": t.type_hash},
                 "message_count": int(counts.get(t.channel_id, 0))}
                for name, t in self._topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [rel],
            "files": [{"path": rel, "starting_time": {"nanoseconds_since_epoch": int(start)},
                       "duration": {"nanoseconds": int(duration)}, "message_count": int(st.message_count)}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> dict[str, Any]:
        """Finish the bag (idempotent): summary, `rosbag2` metadata record, metadata.yaml.
        Returns {"path", "message_count", "topics": {topic: count}, "duration_ns", "start_ns"}."""
        with self._lock:
            if self.closed:
                return dict(self._summary or {})
            self._mcap.flush()
            meta = self._metadata()
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(meta)})
            self._mcap.finish()
            tmp = self.path / "metadata.yaml.tmp"
            tmp.write_text(_dump_yaml({"rosbag2_bagfile_information": meta}), encoding="utf-8")
            os.replace(tmp, self.path / "metadata.yaml")
            self.closed = True
            self._summary = {
                "path": str(self.path), "message_count": meta["message_count"], "topics": self.counts,
                "duration_ns": meta["duration"]["nanoseconds"],
                "start_ns": meta["starting_time"]["nanoseconds_since_epoch"],
            }
            return dict(self._summary)


# ---------------------------------------------------------------------------- reader
@dataclass(frozen=True)
class TopicInfo:
    """A topic of a bag."""

    name: str
    type_name: str
    count: int
    qos: list[Qos]
    type_hash: str
    serialization_format: str = "cdr"


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    message: Any


class BagReader(_Closing):
    """Read a bag directory (metadata.yaml + .mcap) or a bare .mcap file."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.metadata: dict[str, Any] | None = None
        if not self.path.exists():
            raise BagError(f"no such bag: {self.path}")
        files = self._files_of_dir() if self.path.is_dir() else [self.path]
        self._files: list[McapFile] = []
        try:
            for f in files:
                self._files.append(self._open(f))
        except BagError:
            self.close()
            raise
        self.mcap_path = files[0]
        if self.metadata is None:
            self.metadata = _serialized_metadata(self._files[0].metadata)
        listed = (self.metadata or {}).get("topics_with_message_count") or []   # QoS/hash a channel lacks
        meta_topics = {tm.get("name"): tm for tm in (t.get("topic_metadata", {}) for t in listed)}
        self.topics: dict[str, TopicInfo] = {}
        self._channels: list[tuple[McapFile, dict[str, list[int]]]] = []
        for mf in self._files:
            by_topic: dict[str, list[int]] = {}
            counts = mf.statistics.channel_message_counts if mf.statistics else {}
            for cid, ch in sorted(mf.channels.items()):
                type_name = getattr(mf.schemas.get(ch.schema_id), "name", "")
                by_topic.setdefault(ch.topic, []).append(cid)
                listed_topic = meta_topics.get(ch.topic, {})
                qos = (qos_list_from_yaml(ch.metadata.get("offered_qos_profiles", ""))
                       or qos_list_from_yaml(listed_topic.get("offered_qos_profiles")))
                thash = ch.metadata.get("topic_type_hash") or listed_topic.get("type_description_hash", "")
                count = int(counts.get(cid, 0))
                if (prev := self.topics.get(ch.topic)) is not None:   # the topic in an earlier file
                    type_name, count, qos, thash = (prev.type_name, prev.count + count,
                                                    prev.qos or qos, prev.type_hash or thash)
                self.topics[ch.topic] = TopicInfo(ch.topic, type_name, count, qos, thash, ch.message_encoding)
            self._channels.append((mf, by_topic))
        self.message_count = sum(t.count for t in self.topics.values())
        stats = [mf.statistics for mf in self._files if mf.statistics and mf.statistics.message_count]
        self.start_ns = min((st.message_start_time for st in stats), default=0)
        self.end_ns = max((st.message_end_time for st in stats), default=0)
        self.duration_ns = self.end_ns - self.start_ns
        self._decoders: dict[int, Any] = {}
        self._layouts: dict[str, FlatType | None] = {}

    def _files_of_dir(self) -> list[Path]:
        meta_path = self.path / "metadata.yaml"
        if meta_path.is_file():
            try:
                data = _load_yaml(meta_path.read_text(encoding="utf-8"))
                info = data["rosbag2_bagfile_information"]
                rel = list(info.get("relative_file_paths") or [f["path"] for f in info.get("files", [])])
            except (yaml.YAMLError, KeyError, TypeError, OSError) as err:
                raise BagError(f"{meta_path} is not rosbag2 metadata ({' '.join(str(err).split())}); "
                               f"not a bag") from None
            self.metadata = info
            if info.get("storage_identifier", "mcap") != "mcap":
                raise BagError(f"{self.path} uses storage {info.get('storage_identifier')!r}; "
                               f"only MCAP bags are supported")
            if info.get("compression_mode"):
                raise BagError(f"{self.path} uses rosbag2 {info.get('compression_mode')} compression "
                               f"({info.get('compression_format')}); decompress it with "
                               f"`ros2 bag convert` first")
            files = [self.path / r for r in rel]
            missing = [str(f) for f in files if not f.is_file()]
            if not files or missing:
                raise BagError(f"bag {self.path}: file(s) {missing or rel} listed in metadata.yaml are missing")
            return files
        files = sorted(self.path.glob("*.mcap"))
        if not files:
            raise BagError(f"{self.path} is not a bag: it has no metadata.yaml and no .mcap file")
        return files

    def _open(self, f: Path) -> McapFile:
        try:
            mf = McapFile(f)
        except McapTruncatedError:
            no_meta = self.path.is_dir() and not (self.path / "metadata.yaml").exists()
            why = ("it has no metadata.yaml and its MCAP file has no summary" if no_meta
                   else f"{f.name} has no MCAP summary/footer")
            raise BagError(f"bag {self.path} is truncated: {why} (the recorder was probably killed "
                           f"before it could close the bag); run `exo bag recover {self.path} <new bag>` "
                           "to rebuild a readable bag from it") from None
        except McapFormatError as err:
            raise BagError(f"{f} is not a bag: {err}") from None
        if mf.profile not in ("ros2", ""):
            mf.close()
            raise BagError(f"{f} is an MCAP file of profile {mf.profile!r}, not a ROS 2 bag")
        return mf

    def topic(self, name: str, type_name: str | None = None) -> TopicInfo:
        """The topic `name`; BagError if it is missing or (type_name given) of another type."""
        info = self.topics.get(name)
        if info is None:
            have = ", ".join(f"{n} ({t.type_name})" for n, t in sorted(self.topics.items())) or "none"
            raise BagError(f"bag {self.path} has no topic {name!r} (topics: {have})")
        if type_name is not None and info.type_name != normalize_type_name(type_name):
            raise BagError(f"bag {self.path}: topic {name!r} has type {info.type_name}, not "
                           f"{normalize_type_name(type_name)} (a foreign type; remap or pick another topic)")
        return info

    def summary(self) -> dict[str, Any]:
        """JSON-ready description: path, files, duration, counts, topics with types and QoS."""
        return {
            "path": str(self.path),
            "files": [str(mf.path) for mf in self._files],
            "storage": "mcap",
            "metadata_version": (self.metadata or {}).get("version"),
            "ros_distro": (self.metadata or {}).get("ros_distro"),
            "message_count": self.message_count,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_ns / 1e9,
            "topics": [{"name": t.name, "type": t.type_name, "count": t.count,
                        "qos": [q.to_rosbag2() for q in t.qos], "type_hash": t.type_hash,
                        "serialization_format": t.serialization_format}
                       for t in sorted(self.topics.values(), key=lambda t: t.name)],
        }

    def topic_span_ns(self, name: str) -> tuple[int, int] | None:
        """(first, last) log time [ns] of the messages on topic ``name``; None without any.
        A topic's rate is (count - 1) / (last - first): over its own span, not the bag's."""
        logs = [log for _mf, _buf, log, *_ in self._locations([name]) if log.size]
        return (min(int(log[0]) for log in logs), max(int(log[-1]) for log in logs)) if logs else None

    # -- messages
    def _locations(self, topics: Iterable[str] | None):
        """Per file: (file, buffer, log, pub, data offsets, data lengths, channel ids) in log-time order."""
        names = list(self.topics) if topics is None else list(topics)
        for n in names:
            self.topic(n)
        out = []
        for mf, by_topic in self._channels:
            cids = {c for n in names for c in by_topic.get(n, [])}
            if not cids:
                continue
            buf, offs, chans = mf.message_locations(cids)
            log, pub, _seq, doffs, dlens = message_fields(buf, offs)
            order = np.argsort(log, kind="stable")
            out.append((mf, buf, log[order], pub[order], doffs[order], dlens[order], chans[order]))
        return out

    def _decoder(self, mf: McapFile, cid: int):
        key = (id(mf), cid)
        if key not in self._decoders:
            from mcap_ros2.decoder import DecoderFactory

            ch = mf.channels[cid]
            s = mf.schemas.get(ch.schema_id)
            if s is None:
                raise BagError(f"bag {self.path}: topic {ch.topic} has no schema; cannot decode")
            try:
                dec = DecoderFactory().decoder_for("cdr", s)
            except Exception as err:
                raise BagError(f"bag {self.path}: cannot parse the schema of {s.name}: {err}") from None
            if dec is None:
                raise BagError(f"bag {self.path}: topic {ch.topic} is not CDR with a ros2msg schema")
            self._decoders[key] = dec
        return self._decoders[key]

    def messages(self, topics: Iterable[str] | None = None, *, raw: bool = False) -> Iterator[BagMessage]:
        """Messages of `topics` (all when None) in log-time order, decoded from the bag's schema
        by mcap_ros2 (attribute access), or as CDR bytes with raw=True."""
        for mf, buf, *arrays in self._locations(topics):
            log, pub, doffs, dlens, chans = (a.tolist() for a in arrays)
            for i, (cid, o, n) in enumerate(zip(chans, doffs, dlens)):
                msg = bytes(buf[o:o + n])
                topic = mf.channels[cid].topic
                if not raw:
                    decode = self._decoder(mf, cid)
                    try:
                        msg = decode(msg)
                    except Exception as err:
                        raise BagError(f"bag {self.path}: message {i} on {topic} does not decode as "
                                       f"{self.topics[topic].type_name}: {err}") from None
                yield BagMessage(topic, log[i], pub[i], msg)

    def _layout(self, topic: str) -> FlatType:
        info = self.topic(topic)
        if info.type_name not in self._layouts:
            schemas = [s for mf, by_topic in self._channels for cid in by_topic.get(topic, [])
                       if (s := mf.schemas.get(mf.channels[cid].schema_id)) is not None]
            if not schemas:
                raise BagError(f"bag {self.path}: topic {topic} has no schema")
            try:
                self._layouts[info.type_name] = _flat_layout(info.type_name, schemas[0].data.decode("utf-8"))
            except SchemaError as err:
                raise BagError(f"bag {self.path}: cannot parse the schema of {info.type_name}: {err}") from None
        layout = self._layouts[info.type_name]
        if layout is None:
            raise BagError(f"{info.type_name} (topic {topic}) is not one of the rig's flat types "
                           f"(or its definition in the bag differs); use messages()")
        return layout

    def columns(self, topic: str) -> dict[str, Any]:
        """All messages of a flat-typed topic as {field ("stamp_ns", "frame_id", "position", ...):
        column} plus "log_time_ns" and "publish_time_ns" (int64), in log-time order (column
        shapes: bag_cdr.columns)."""
        layout = self._layout(topic)
        z = np.zeros(0, np.int64)
        located = self._locations([topic]) or [(None, b"", z, z, z, z, None)]   # none: empty columns
        parts = []
        for _mf, buf, log, pub, doffs, dlens, _chans in located:
            try:
                cols = flat_columns(layout, buf, doffs, dlens)
            except CdrError as err:
                raise BagError(f"bag {self.path}: topic {topic}: {err}") from None
            cols["log_time_ns"] = log
            cols["publish_time_ns"] = pub
            parts.append(cols)
        if len(parts) == 1:
            return parts[0]
        out = {}
        for key in parts[0]:
            vals = [p[key] for p in parts]
            if all(isinstance(v, np.ndarray) for v in vals) and len({v.shape[1:] for v in vals}) == 1:
                out[key] = np.concatenate(vals)
            else:
                out[key] = [x for v in vals for x in v]
        return out

    def close(self) -> None:
        for mf in getattr(self, "_files", []):
            mf.close()


# ---------------------------------------------------------------------------- fast loaders
@dataclass(frozen=True)
class _Stamped:
    """A topic's messages as arrays, in log-time order: the header stamps ``t_ns``, receive
    and send times [ns] (int64), the joint ``names`` (the column order of the N x J arrays),
    then one array per field of the message (docs/API_exo_tools_bag.md lists them)."""

    t_ns: np.ndarray
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    names: tuple[str, ...]

    @property
    def t_s(self) -> np.ndarray:
        """Header stamps in s from the first one."""
        return (self.t_ns - (self.t_ns[0] if len(self.t_ns) else 0)) / 1e9

    def __len__(self) -> int:
        return len(self.t_ns)


def _arrays_class(class_name: str, type_name: str) -> type:
    """The loader's result type of a flat message type: one field per message field after
    the header and the names (float64[] and bool[] -> (N, J), uint8 and bool -> (N,),
    string -> the tuple of its distinct values)."""
    fields = [(name, tuple if kind == codec.STRING else np.ndarray)
              for name, kind in codec.FLAT_TYPES[type_name] if kind not in (codec.HEADER, codec.STRINGS)]
    cls = make_dataclass(class_name, fields, bases=(_Stamped,), namespace={"type_name": type_name},
                         frozen=True)
    cls.__module__ = __name__
    return cls


JointStates = _arrays_class("JointStates", "sensor_msgs/msg/JointState")
ValveCommands = _arrays_class("ValveCommands", "exo_msgs/msg/ValveCommand")
ControllerStates = _arrays_class("ControllerStates", "exo_msgs/msg/ControllerState")
PlantDiagnosticsArrays = _arrays_class("PlantDiagnosticsArrays", "exo_msgs/msg/PlantDiagnostics")


def _names_and_order(topic: str, name_col: list) -> tuple[tuple[str, ...], list[int | None] | None]:
    """First message's names, and per row a permutation (None = same order) or None if all same."""
    if not name_col:
        return (), None
    first = tuple(name_col[0])
    perms = None
    for i, names in enumerate(name_col):
        if names is name_col[0] or names == first:
            continue
        if sorted(names) != sorted(first):
            raise BagError(f"topic {topic}: message {i} has joints {list(names)}, the first message "
                           f"{list(first)}")
        if perms is None:
            perms = [None] * len(name_col)
        perms[i] = [names.index(n) for n in first]
    return first, perms


def _joint_matrix(topic: str, field_name: str, col: Any, width: int, perms,
                  dtype=np.float64, fill=np.nan) -> np.ndarray:
    """A per-joint column -> (N, J); empty arrays -> fill; rows reordered by name."""
    if isinstance(col, np.ndarray) and col.ndim == 2 and perms is None and col.shape[1] in (width, 0):
        return col.astype(dtype, copy=False) if col.shape[1] else np.full((len(col), width), fill, dtype)
    out = np.full((len(col), width), fill, dtype=dtype)
    for i, row in enumerate(col):
        k = len(row)
        if k == 0:
            continue
        if k != width:
            raise BagError(f"topic {topic}: message {i} has {k} {field_name} values for {width} joints")
        row = np.asarray(row, dtype=dtype)
        out[i] = row if perms is None or perms[i] is None else row[perms[i]]
    return out


def _read_arrays(bag: BagReader | str | os.PathLike, topic: str, cls: type):
    """All messages of ``topic`` (of type ``cls.type_name``) as a ``cls``: per-joint arrays
    in the order of the first message's names (NaN / False where a message had an empty
    array)."""
    with nullcontext(bag) if isinstance(bag, BagReader) else BagReader(bag) as reader:
        reader.topic(topic, cls.type_name)
        cols = reader.columns(topic)
        names, perms = _names_and_order(topic, cols["name"])
        out: dict[str, Any] = {"t_ns": cols["stamp_ns"], "log_time_ns": cols["log_time_ns"],
                               "publish_time_ns": cols["publish_time_ns"], "names": names}
        for name, kind in codec.FLAT_TYPES[cls.type_name]:
            if kind == codec.DOUBLES:
                out[name] = _joint_matrix(topic, name, cols[name], len(names), perms)
            elif kind == codec.BOOLS:
                out[name] = _joint_matrix(topic, name, cols[name], len(names), perms, dtype=bool, fill=False)
            elif kind in (codec.U8, codec.BOOL):
                out[name] = np.asarray(cols[name], dtype=np.uint8 if kind == codec.U8 else bool)
            elif kind == codec.STRING:
                out[name] = tuple(dict.fromkeys(cols[name]))
        return cls(**out)


def read_joint_states(bag: BagReader | str | os.PathLike, topic: str = "/joint_states") -> JointStates:
    """All sensor_msgs/JointState of a topic as numpy arrays (see JointStates)."""
    return _read_arrays(bag, topic, JointStates)


def read_valve_commands(bag: BagReader | str | os.PathLike, topic: str = "/valve_command") -> ValveCommands:
    """All exo_msgs/ValveCommand of a topic as numpy arrays (see ValveCommands)."""
    return _read_arrays(bag, topic, ValveCommands)


def read_controller_state(bag: BagReader | str | os.PathLike,
                          topic: str = "/controller_state") -> ControllerStates:
    """All exo_msgs/ControllerState of a topic as numpy arrays (see ControllerStates)."""
    return _read_arrays(bag, topic, ControllerStates)


def read_plant_diagnostics(bag: BagReader | str | os.PathLike,
                           topic: str = "/plant_diagnostics") -> PlantDiagnosticsArrays:
    """All exo_msgs/PlantDiagnostics of a topic as numpy arrays (see PlantDiagnosticsArrays)."""
    return _read_arrays(bag, topic, PlantDiagnosticsArrays)


# ---------------------------------------------------------------------------- recovery
class RecoveryReport(dict):
    """What `recover` did (a JSON-ready dict; see recover)."""


def recover(broken_path: str | os.PathLike, out_path: str | os.PathLike, *,
            overwrite: bool = False) -> RecoveryReport:
    """Rebuild a readable bag at `out_path` from what a killed recorder left at `broken_path`
    (a bag directory, metadata.yaml may be missing, or an .mcap file, perhaps without summary
    and footer or cut inside a record): what is kept and lost, docs/BAGS.md (Recovery)."""
    src = Path(broken_path)
    out = Path(out_path)
    if out.resolve() == src.resolve():
        raise BagError("recover writes a new bag: give an output path other than the broken bag")
    if not src.exists():
        raise BagError(f"no such bag or file: {src}")
    files = sorted(src.glob("*.mcap")) if src.is_dir() else [src]
    if not files:
        raise BagError(f"{src} holds no .mcap file: nothing to recover")
    results = []
    for f in files:
        try:
            results.append((f, scan(f.read_bytes())))
        except McapFormatError as err:
            raise BagError(f"{f} is not an MCAP file ({err}); nothing to recover") from None
        except OSError as err:
            raise BagError(f"cannot read {f}: {err.strerror}") from None
    if not any(r.channels for _, r in results):
        raise BagError(f"{src}: no channel (topic) record survived; nothing to recover")
    metas = [m for _, r in results if (m := _serialized_metadata(r.metadata)) is not None]
    custom = metas[-1].get("custom_data") if metas else None
    skipped: list[str] = []
    with BagWriter(out, overwrite=overwrite, custom_data=custom or None) as writer:
        for _f, r in results:
            topic_of: dict[int, str] = {}
            for cid, ch in sorted(r.channels.items()):
                schema = r.schemas.get(ch.schema_id)
                if schema is None:
                    skipped.append(f"{ch.topic}: its schema record was lost")
                    continue
                try:
                    definition = schema.data.decode("utf-8")
                except UnicodeDecodeError:
                    skipped.append(f"{ch.topic}: its schema record ({schema.name}) is not UTF-8 text")
                    continue
                writer.add_topic(ch.topic, schema.name,
                                 qos_list_from_yaml(ch.metadata.get("offered_qos_profiles", "")) or None,
                                 definition=definition,
                                 type_hash_=ch.metadata.get("topic_type_hash", ""))
                topic_of[cid] = ch.topic
            fields = (a.tolist() for a in message_fields(r.buf, r.message_offsets))
            for cid, log, pub, seq, o, n in zip(r.message_channels.tolist(), *fields):
                if cid in topic_of:
                    writer.write_raw(topic_of[cid], r.buf[o:o + n], log, pub, seq)
        summary = writer.close()
    last_times = [int(r.message_log_times.max()) for _, r in results if len(r.message_log_times)]
    unread = sum(r.bytes_total - r.bytes_read for _, r in results)
    complete = all(r.complete for _, r in results)
    problems = [f"{f.name}: {r.problem}" for f, r in results if r.problem]
    if complete and not problems:
        lost = "nothing: the source was a complete MCAP file"
    else:
        lost = ("the messages the recorder still held in memory when it stopped (its open chunk: "
                f"at most {DEFAULT_CHUNK_INTERVAL_S} s or {DEFAULT_CHUNK_SIZE // 1024} KiB with the "
                "default settings) were never written")
        if unread:
            lost += f"; {unread} trailing bytes were an incomplete record"
    return RecoveryReport(
        source=str(src), output=str(out), complete_source=complete,
        topics=summary["topics"], message_count=summary["message_count"],
        start_ns=summary["start_ns"], end_ns=summary["start_ns"] + summary["duration_ns"],
        duration_s=summary["duration_ns"] / 1e9,
        last_message_ns=max(last_times) if last_times else None,
        chunks_recovered=sum(r.chunks_complete for _, r in results),
        partial_chunk_messages=sum(r.messages_from_partial for _, r in results),
        bad_chunks=sum(r.bad_chunks for _, r in results),
        bytes_total=sum(r.bytes_total for _, r in results), bytes_unreadable=unread,
        problems=problems + skipped, lost=lost)

