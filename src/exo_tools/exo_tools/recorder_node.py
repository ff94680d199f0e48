"""Live recorder of the rig graph: `ros2 run exo_tools recorder` (rosbag2-compatible MCAP bag).

Parameters: PARAMETERS below. What it does, docs/BAGS.md "Recording": each topic is
subscribed raw when its first publisher appears, with the type the graph reports and a QoS
matching the publishers' (keep last as many as the Fast DDS profile
config/fastdds_recorder.xml lets a reader hold, which `main` loads); log_time = the
middleware's receive time, publish_time = the publisher's source timestamp.
SIGINT and SIGTERM finalise the bag exactly once; after a SIGKILL, `exo bag recover` rebuilds it.

The recorded topics are not handed to an executor message by message: a thread of the
recorder's own takes what has arrived every `drain_period_s`, in one batch, and writes it.
At 4000 messages a second a callback per message woke the recorder 4000 times a second;
the batches cut its CPU by about 40 % (docs/BAGS.md). Spin the node with an executor that honours
callback groups (rclpy's SingleThreadedExecutor, as `main` does): the streams' group never
runs, so such an executor leaves their messages to the thread.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from exo_rig.contract import RIG_TOPICS
from exo_rig.nodes import DrainedGroup, apply_realtime_priority, default_config_file, drained_subscription
from exo_rig.params import RECEPTION_PRIORITY, Param, declare_parameters, table

from .bag import BagError, BagWriter, Qos, standard_topics
from .gateway import GatewayLink, full_node_name, import_interface

#: the Fast DDS profile the recorder loads (config/, installed beside default.yaml)
READER_PROFILE = "fastdds_recorder.xml"
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: what a Fast DDS data reader keeps at most without a profile, whatever depth is asked for
FAST_DDS_DEFAULT_MAX_SAMPLES = 5000


def reader_history_limit(profile_file: str | None) -> int:
    """How many messages each recorded topic can hold between batches: ``max_samples`` of the
    default data-reader profile in a Fast DDS XML profile file (Fast DDS's 5000 without one).

    The writers' history (writer_depth, 2.5 s at 2 kHz) covers a recorder whose reception
    threads fell behind (unacknowledged samples are repeated); this one covers a recorder
    whose batches stop while its reception threads go on: acknowledged samples wait in the
    reader until taken, the oldest dropped once it is full."""
    if not profile_file:
        return FAST_DDS_DEFAULT_MAX_SAMPLES
    import xml.etree.ElementTree as ET

    def local_name(element) -> str:   # the tag without its XML namespace
        return element.tag.rsplit("}", 1)[-1]
    try:
        root = ET.parse(profile_file).getroot()
    except (OSError, ET.ParseError):
        return FAST_DDS_DEFAULT_MAX_SAMPLES
    reader = next((e for e in root.iter() if local_name(e) == "data_reader"
                   and e.get("is_default_profile") == "true"), None)
    limit = None if reader is None else next(
        (e.text for e in reader.iter() if local_name(e) == "max_samples"), None)
    try:
        return max(1, int(limit))
    except (TypeError, ValueError):
        return FAST_DDS_DEFAULT_MAX_SAMPLES


def use_reader_profile() -> str | None:
    """Point Fast DDS at the shipped reader profile, unless the user chose a profile file;
    call before rclpy.init. Returns the profile file in effect (None: none)."""
    if chosen := os.environ.get(PROFILES_ENV):
        return chosen
    path = os.path.join(os.path.dirname(default_config_file()), READER_PROFILE)
    if not os.path.isfile(path):
        return None
    os.environ[PROFILES_ENV] = path
    return path


PARAMETERS = table(
    Param("output", "str", "", "bag directory to create ('' = runs/recording_<YYYYmmdd_HHMMSS>); "
          "an existing one is never overwritten"),
    Param("topics", "str[]", list(RIG_TOPICS), "topics to record"),
    Param("discovery_period_s", "float", 0.5,
          "[s] how often the graph is searched for publishers of topics not yet recorded",
          range=(0.05, 60.0)),
    Param("drain_period_s", "float", 0.01,
          "[s] how often the recorded topics are taken from the middleware, in one batch",
          range=(0.001, 0.2)),
    Param("chunk_size", "int", 256 * 1024, "[bytes] MCAP chunk size", range=(1024, 1 << 30)),
    Param("chunk_interval_s", "float", 0.25,
          "[s] a chunk is written at least this often (a SIGKILL loses at most about this much)",
          range=(0.001, 3600.0)),
    Param("relay_domain_id", "int", -1,
          "-1, or the ROS domain on which the recorded topics are republished and the rig's "
          "services answered (the rig then runs on the recorder's own domain)", range=(-1, 232)),
    RECEPTION_PRIORITY,
)

def _duration_ns(d: Any) -> int | None:
    ns = int(getattr(d, "nanoseconds", 0))
    return ns if 0 < ns < 9223372036 * 10**9 else None   # not rmw's infinite (2**63 - 1 ns), rosbag2's


def _policy_name(value: Any) -> str:
    return getattr(value, "name", str(value)).lower()


def offered_qos(profile: QoSProfile, topic: str) -> Qos:
    """A publisher's offered QoS (from the graph) as the bag stores it.

    Discovery does not carry history and depth; they come from the topic contract for
    the rig's topics (docs/TOPICS.md), else keep_last 10.
    """
    spec = standard_topics().get(topic)
    history, depth = "keep_last", spec.qos.depth if spec else 10
    if profile.history in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
        history = _policy_name(profile.history)
        if profile.history == HistoryPolicy.KEEP_LAST and profile.depth:
            depth = int(profile.depth)
    liveliness = _policy_name(profile.liveliness)
    return Qos(reliability=_policy_name(profile.reliability), durability=_policy_name(profile.durability),
               history=history, depth=depth,
               liveliness=liveliness if liveliness not in ("unknown", "system_default") else "automatic",
               deadline_ns=_duration_ns(profile.deadline), lifespan_ns=_duration_ns(profile.lifespan),
               liveliness_lease_duration_ns=_duration_ns(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def subscription_qos(profiles: list[QoSProfile], depth: int) -> QoSProfile:
    """A QoS that matches every offered profile and loses nothing the publishers keep."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC)


class Recorder(Node):
    """The recorder node. `close()` finalises the bag (idempotent, thread-safe)."""

    def __init__(self, **node_kwargs: Any):
        super().__init__("recorder", **node_kwargs)
        p = declare_parameters(self, PARAMETERS)
        apply_realtime_priority(self, 0, p["reception_priority"])   # its threads: chrt's
        output = p["output"] or str(Path("runs") / time.strftime("recording_%Y%m%d_%H%M%S"))
        # as deep as the middleware lets a reader hold (the profile main() loads)
        self._subscription_depth = reader_history_limit(os.environ.get(PROFILES_ENV))
        relay_domain = p["relay_domain_id"]
        try:
            if relay_domain == self.context.get_domain_id():
                raise BagError(f"relay_domain_id {relay_domain} is the recorder's own domain: "
                               "the rig's loop domain and the relay domain must differ")
            self.writer = BagWriter(output, chunk_size=p["chunk_size"],
                                    chunk_interval_s=p["chunk_interval_s"])
        except BagError:
            self.destroy_node()
            raise
        self.output = Path(output)
        self.topics = list(p["topics"])
        self._pending = list(self.topics)
        self._subs: dict[str, Subscription] = {}
        self._streams: list[tuple] = []   # (topic, subscription handle, type, relay or None)
        self._streams_group = DrainedGroup()
        self._warned: set[str] = set()
        self._close_lock = threading.Lock()
        self._write_lock = threading.Lock()   # the writer: drain thread, discovery, close
        self._closed = False
        self.summary: dict[str, Any] | None = None
        self.gateway: GatewayLink | None = None
        if relay_domain >= 0:
            self.gateway = GatewayLink(self, relay_domain)
            self._calls_timer = self.create_timer(0.02, self.gateway.start_calls)
            self.get_logger().info(f"relaying the rig from domain {self.context.get_domain_id()} "
                                   f"to domain {relay_domain}")
        self.get_logger().info(f"recording {', '.join(self.topics)} to {self.output.resolve()}; each "
                               f"topic holds up to {self._subscription_depth} messages between "
                               f"batches (Fast DDS profile: {os.environ.get(PROFILES_ENV) or 'none'})")
        self._discovery_timer = self.create_timer(max(p["discovery_period_s"], 0.05), self._discover)
        self._discover()
        self._drain_stop = threading.Event()
        self._drainer = threading.Thread(target=self._drain_loop, args=(p["drain_period_s"],),
                                         name="recorder-drain", daemon=True)
        self._drainer.start()

    # -- graph
    def _discover(self) -> None:
        if self._closed:
            return
        if self.gateway is not None:
            self.gateway.mirror_services()
        for topic in list(self._pending):
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            self._pending.remove(topic)   # recorded from now on, or never
            types = sorted({i.topic_type for i in infos})
            type_name = types[0]
            if len(types) > 1:
                self.get_logger().warning(f"{topic}: publishers of several types {types}; recording {type_name}")
            try:
                msg_type = import_interface(type_name)
            except (ImportError, AttributeError) as err:
                self.get_logger().error(f"{topic}: cannot import type {type_name} ({err}); not recorded")
                continue
            infos = [i for i in infos if i.topic_type == type_name]
            profiles = [i.qos_profile for i in infos]
            try:
                with self._write_lock:
                    self.writer.add_topic(topic, type_name, [offered_qos(p, topic) for p in profiles])
            except BagError as err:
                self.get_logger().error(f"{topic}: {err}; not recorded")
                continue
            qos = subscription_qos(profiles, self._subscription_depth)
            relay = None
            if self.gateway is not None:
                relay = self.gateway.relay_topic(topic, type_name, qos,
                                                 full_node_name(infos[0].node_name, infos[0].node_namespace))
            sub = drained_subscription(self, msg_type, topic, qos, self._streams_group)
            self._subs[topic] = sub
            self._streams.append((topic, sub.handle, msg_type, relay))
            self.get_logger().info(
                f"recording {topic} ({type_name}) from {len(profiles)} publisher(s), subscribed "
                f"{_policy_name(qos.reliability)}/{_policy_name(qos.durability)}")
        for topic, sub in self._subs.items():  # later publishers that the subscription cannot match
            if topic in self._warned or sub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
                self._warned.add(topic)
                self.get_logger().warning(f"{topic}: a best-effort publisher joined after the reliable "
                                          f"subscription was made; its messages are not recorded")

    def drain(self) -> None:
        """Take every message that has arrived on the recorded topics, write it (and relay
        it), and close a chunk that is due."""
        write, now = self.writer.write_raw, time.time_ns
        with self._write_lock:
            if self._closed:
                return
            for topic, handle, msg_type, relay in tuple(self._streams):
                while (item := handle.take_message(msg_type, True)) is not None:
                    data, info = item
                    recv = info.get("received_timestamp") or now()
                    write(topic, data, recv, info.get("source_timestamp") or recv)
                    if relay is not None:
                        relay(data)
            # a chunk open for chunk_interval_s is closed even when traffic stops, so a kill
            # loses little
            self.writer.flush_if_due()

    def _drain_loop(self, period_s: float) -> None:
        while not self._drain_stop.wait(period_s):
            try:
                self.drain()
            except Exception as err:  # noqa: BLE001 - the context is going down
                if not self._closed:
                    self.get_logger().error(f"recording stopped: {err!r}")
                return

    # -- end
    def close(self) -> dict[str, Any]:
        """Stop the subscriptions and finalise the bag; returns the writer's summary."""
        with self._close_lock:
            if self._closed:
                return dict(self.summary or {})
            self._drain_stop.set()
            self._drainer.join(5.0)
            with contextlib.suppress(Exception):   # the context is already shut down
                self.drain()   # what arrived since the last batch
            self._closed = True
            for sub in self._subs.values():
                with contextlib.suppress(Exception):   # the context is already shut down
                    self.destroy_subscription(sub)
            self._subs.clear()
            log = self.get_logger()
            if self.gateway is not None:
                self.gateway.close()
            self.summary = self.writer.close()
            log.info(f"bag closed: {self.output.resolve()} ({self.summary['message_count']} messages, "
                     f"{self.summary['duration_ns'] / 1e9:.3f} s)")
            for topic in self.topics:
                count = self.summary["topics"].get(topic)
                log.info(f"  {topic}: {count} messages" if count is not None else f"  {topic}: no publisher seen")
            return dict(self.summary)


def main(args: list[str] | None = None) -> int:
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.logging import get_logger
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    use_reader_profile()   # before the first participant: Fast DDS reads profiles then
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = Future()

    def on_signal(signum: int, _frame: Any) -> None:
        if not stop.done():
            stop.set_result(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # SingleThreadedExecutor honours callback groups (the recorded topics stay with the
    # drain thread); it wakes only for the timers and the services
    executor = SingleThreadedExecutor()
    node = None
    try:
        try:
            node = Recorder()
        except BagError as err:
            get_logger("recorder").error(str(err))
            return 1
        executor.add_node(node)
        while not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=1.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.close()
            node.destroy_node()
        for s, h in previous.items():
            signal.signal(s, h)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
