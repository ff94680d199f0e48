"""The rig seen from the user's ROS domain: topics relayed out, service calls forwarded in.

Why the rig's nodes run on a loop domain that only they join, and why the gateway is a
process of its own: docs/REALTIME.md, cause 1. Started and fed over a pipe by the recorder
(``relay_domain_id``), it republishes on the user's domain every message the recorder
records (raw CDR, the publishers' QoS, from a node of the publisher's name) and answers
every service of the rig's nodes by passing the request to the recorder, which calls the
node on the loop domain. The recorder never waits for it (a queue and a writer thread). One
way only: nothing published on the user's domain reaches the loop.

Frames on the pipes: ``kind`` (1 byte), ``ident`` (u32), payload length (u32), payload.
recorder → gateway: ``T`` declare topic ``ident`` (JSON), ``D`` a message of topic
``ident``, ``S`` declare service ``ident`` (JSON), ``A`` the response to call ``ident``;
gateway → recorder: ``R`` call ``ident``: service id (u32) + the serialised request.
"""
from __future__ import annotations

import collections
import contextlib
import importlib
import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions

from exo_rig.contract import TopicQos
from exo_rig.nodes import Throttled, close_executor, spin_in_thread
from exo_rig.qos import profile

HEADER = struct.Struct("<cII")
SERVICE_ID = struct.Struct("<I")
#: [s] how long a forwarded call waits for the node on the loop domain (generous: beside
#: a real-time rig, processes at normal priority may wait seconds for a core)
FORWARD_TIMEOUT_S = 10.0
#: frames the recorder keeps for a gateway that fell behind (about 10 s of the rig's
#: streams); past that the newest messages are not relayed (counted in ``relay_dropped``)
MAX_QUEUED_FRAMES = 50_000
#: [s] how often the recorder's writer thread hands the queued frames to the gateway
WRITE_PERIOD_S = 0.005
#: a service every rclpy node of Jazzy answers itself (the mirror node too): not forwarded
OWN_SERVICE_SUFFIX = "/get_type_description"


def import_interface(type_name: str):
    """``pkg/msg/Type`` or ``pkg/srv/Type`` -> the rosidl Python class."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ImportError(f"not an interface type name: {type_name}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


def full_node_name(name: str, namespace: str) -> str:
    """``/namespace/name`` of a node the graph reports as (name, namespace)."""
    return f"{namespace.rstrip('/')}/{name}"


def frame(kind: bytes, ident: int, payload: bytes) -> bytes:
    return HEADER.pack(kind, ident, len(payload)) + payload


def read_frames(stream) -> Any:
    """Yield (kind, ident, payload) from a binary stream until it ends."""
    while len(head := stream.read(HEADER.size)) == HEADER.size:
        kind, ident, size = HEADER.unpack(head)
        payload = stream.read(size)
        if len(payload) < size:
            return
        yield kind, ident, payload


# ----------------------------------------------------------------------------- recorder side


class GatewayLink:
    """The recorder's end: starts the gateway on ``domain_id`` and feeds it.

    Call :meth:`relay_topic` once per recorded topic (returns the function that relays one
    message), :meth:`mirror_services` now and then and :meth:`start_calls` often, both from
    the recorder's executor, :meth:`close` at the end. Nothing here waits on the gateway:
    frames go through a bounded queue to a writer thread. Of the messages relayed,
    ``relayed`` counts those written to the gateway's pipe, ``relay_dropped`` those left out
    because it fell behind, ``undelivered`` those it never got because it ended on its own.
    """

    def __init__(self, loop_node, domain_id: int):
        self.loop_node = loop_node
        self.domain_id = int(domain_id)
        self._log = loop_node.get_logger()
        self._warn = Throttled(self._log, 5.0)
        self.proc = subprocess.Popen([sys.executable, "-m", "exo_tools.gateway"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     env=dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id)))
        self._queue: collections.deque = collections.deque()
        self._closing = False   # close() was called: the writer sends what is queued, then ends
        self._stopped = False   # nothing more is queued: closing, or the gateway ended
        self._unsent: list = []   # the frames of a write that failed
        self.relayed = self.relay_dropped = self.undelivered = 0
        self.forwarded_calls = self.failed_calls = 0
        self._topic_idents = itertools.count()
        self._seen_services: set[str] = set()   # declared, or not forwardable
        self._by_ident: list = []               # service ident -> (name, client, srv type)
        self._calls: collections.deque = collections.deque()   # (call id, service ident, request)
        self._writer = threading.Thread(target=self._write_loop, name="gateway-writer", daemon=True)
        self._reader = threading.Thread(target=self._read_loop, name="gateway-reader", daemon=True)
        self._writer.start()
        self._reader.start()

    # -- the pipe
    def _send(self, data: bytes, droppable: bool = False) -> None:
        # No lock and no wake-up per message (the 2 kHz streams pass here): deque appends
        # are atomic, and the writer thread drains the queue every WRITE_PERIOD_S.
        if self._stopped:
            if droppable:
                self.undelivered += 1
            return
        if droppable:
            if len(self._queue) >= MAX_QUEUED_FRAMES:
                self.relay_dropped += 1
                return
            self.relayed += 1
        self._queue.append(data)

    def _write_loop(self) -> None:
        out, queue = self.proc.stdin, self._queue
        while queue or not self._closing:
            if not queue:
                time.sleep(WRITE_PERIOD_S)
                continue
            batch = [queue.popleft() for _ in range(min(len(queue), 512))]
            try:
                out.write(b"".join(batch))   # blocks (without the GIL) while the gateway is behind
                out.flush()
            except (OSError, ValueError):   # the gateway ended
                self._unsent = batch
                break
        with contextlib.suppress(OSError):
            out.close()

    def _read_loop(self) -> None:
        for kind, ident, payload in read_frames(self.proc.stdout):
            if kind == b"R" and len(payload) >= SERVICE_ID.size:
                (service_ident,) = SERVICE_ID.unpack_from(payload)
                self._calls.append((ident, service_ident, payload[SERVICE_ID.size:]))
        if not self._closing:   # its end of the pipe closed: the gateway process ended
            self._stopped = True
            self._log.warning(f"gateway: the process (pid {self.proc.pid}) ended with status "
                              f"{self.proc.wait()} before the recorder closed it; the rig is no "
                              f"longer shown on domain {self.domain_id}")

    # -- topics
    def relay_topic(self, topic: str, type_name: str, qos, publisher_node: str) -> Callable[[bytes], None]:
        """Declare ``topic`` to the gateway; returns the function relaying one serialised
        message (drops it, counted, if the gateway is more than MAX_QUEUED_FRAMES behind)."""
        ident = next(self._topic_idents)
        spec = {"topic": topic, "type": type_name, "node": publisher_node,
                "reliability": qos.reliability.name.lower(), "durability": qos.durability.name.lower(),
                "depth": int(qos.depth)}
        self._send(frame(b"T", ident, json.dumps(spec).encode()))
        send = self._send

        def relay(data: bytes) -> None:
            send(frame(b"D", ident, data), True)
        return relay

    # -- services
    def mirror_services(self) -> None:
        """Declare to the gateway the services of loop-domain nodes not declared yet, each
        with a client on the loop domain (made from the recorder's executor, which then
        delivers its responses)."""
        if self._stopped:
            return
        node = self.loop_node
        for name, namespace in node.get_node_names_and_namespaces():
            try:
                services = node.get_service_names_and_types_by_node(name, namespace)
            except Exception:  # noqa: BLE001 - the node left between the two queries
                continue
            for service, types in services:
                if service in self._seen_services or not types or service.endswith(OWN_SERVICE_SUFFIX):
                    continue
                self._seen_services.add(service)
                try:
                    srv_type = import_interface(types[0])
                except (ImportError, AttributeError) as err:
                    self._warn(f"import:{service}", f"{service}: cannot import {types[0]} ({err}); "
                               "not forwarded")
                    continue
                ident = len(self._by_ident)
                client = node.create_client(srv_type, service)
                self._by_ident.append((service, client, srv_type))
                spec = {"service": service, "type": types[0], "node": full_node_name(name, namespace)}
                self._send(frame(b"S", ident, json.dumps(spec).encode()))

    def start_calls(self) -> None:
        """Call the loop-domain services for the requests the gateway passed in (from the
        recorder's executor, which then delivers the responses)."""
        while self._calls:
            call, service_ident, data = self._calls.popleft()
            service, client, srv_type = self._by_ident[service_ident]
            try:
                request = deserialize_message(data, srv_type.Request)
            except Exception:  # noqa: BLE001 - a frame we cannot read: answer empty
                self._answer(call, srv_type, None)
                continue
            if not client.service_is_ready():
                self._warn(f"call:{service}", f"{service}: not available on the loop domain")
                self._answer(call, srv_type, None)
                continue
            client.call_async(request).add_done_callback(
                lambda f, call=call, srv_type=srv_type: self._answer(call, srv_type, f.result()))

    def _answer(self, call: int, srv_type, response) -> None:
        """Pass the response to call ``call`` to the gateway (None: the call failed, an empty one)."""
        if response is None:
            self.failed_calls += 1
            response = srv_type.Response()
        else:
            self.forwarded_calls += 1
        self._send(frame(b"A", call, serialize_message(response)))

    def close(self) -> None:
        """Close the pipe (the gateway then leaves the user's domain), wait for it and log the
        counts: the messages still queued, or in a write that failed, were not delivered."""
        if self._closing:
            return
        self._closing = self._stopped = True
        self._writer.join(timeout=5.0)
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            self.proc.wait(timeout=5.0)
        for thread in (self._writer, self._reader):
            thread.join(timeout=2.0)
        lost = sum(f.startswith(b"D") for f in itertools.chain(self._unsent, self._queue))
        self.relayed -= lost
        self.undelivered += lost
        undelivered = f"{self.undelivered} not delivered (it ended), " if self.undelivered else ""
        self._log.info(f"gateway: {self.relayed} messages relayed, {self.relay_dropped} dropped (it "
                       f"fell behind), {undelivered}{self.forwarded_calls} calls forwarded, "
                       f"{self.failed_calls} failed")


# ----------------------------------------------------------------------------- gateway process


class _Gateway:
    """The process on the user's domain: publishers and services on mirror nodes."""

    def __init__(self) -> None:
        self.executor = SingleThreadedExecutor()
        self.mirrors: dict[str, Any] = {}
        self.publishers: dict[int, Any] = {}
        # call id -> [event, response bytes]; no lock: each dict operation is atomic, and
        # calls come one at a time (a single-threaded executor), answers from read()
        self.waiting: dict[int, list] = {}
        self.call_ids = itertools.count()
        self.out = sys.stdout.buffer

    def mirror(self, full_name: str):
        node = self.mirrors.get(full_name)
        if node is None:
            namespace, _, name = full_name.rpartition("/")
            node = rclpy.create_node(name, namespace=namespace or "/",
                                     start_parameter_services=False, enable_rosout=False)
            self.mirrors[full_name] = node
            self.executor.add_node(node)
        return node

    def _forwarder(self, service_ident: int, srv_type) -> Callable[[Any, Any], Any]:
        def forward(request: Any, response: Any) -> Any:
            call, event = next(self.call_ids), threading.Event()
            self.waiting[call] = [event, None]
            self.out.write(frame(b"R", call, SERVICE_ID.pack(service_ident) + serialize_message(request)))
            self.out.flush()
            answered = event.wait(FORWARD_TIMEOUT_S)
            _, reply = self.waiting.pop(call)
            if not answered or reply is None:
                print(f"gateway: no answer from the loop domain within {FORWARD_TIMEOUT_S:g} s: "
                      "an empty response was sent", file=sys.stderr, flush=True)
                return response
            return deserialize_message(reply, srv_type.Response)
        return forward

    def answer(self, call: int, data: bytes) -> None:
        slot = self.waiting.get(call)
        if slot is not None:
            slot[1] = data
            slot[0].set()

    def read(self) -> None:
        """Apply the recorder's frames until its pipe closes."""
        for kind, ident, payload in read_frames(sys.stdin.buffer):
            if kind == b"D":
                publisher = self.publishers.get(ident)
                if publisher is not None:
                    publisher.publish(payload)
            elif kind == b"A":
                self.answer(ident, payload)
            elif kind in (b"T", b"S"):
                spec = json.loads(payload)
                try:
                    interface = import_interface(spec["type"])
                    node = self.mirror(spec["node"])
                    if kind == b"T":
                        qos = profile(TopicQos(spec["reliability"], spec["durability"], "keep_last",
                                               spec["depth"]))
                        self.publishers[ident] = node.create_publisher(interface, spec["topic"], qos)
                    else:
                        node.create_service(interface, spec["service"],
                                            self._forwarder(ident, interface))
                except Exception as err:  # noqa: BLE001 - one bad declaration, not the gateway
                    print(f"gateway: {spec}: not shown ({type(err).__name__}: {err})",
                          file=sys.stderr, flush=True)


def main() -> int:
    """``python -m exo_tools.gateway``: started by the recorder, not by hand."""
    if len(sys.argv) > 1 or sys.stdin.isatty():   # by hand it would wait on the terminal
        print("exo_tools.gateway takes no options: the recorder starts it (parameter "
              "relay_domain_id) and feeds it over a pipe", file=sys.stderr)
        return 2
    # the recorder stops it by closing the pipe; Ctrl-C reaches the whole process group
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Not real-time: the recorder may run on SCHED_FIFO, and the gateway must only ever
    # take what the rig leaves, like any other tool (its threads, made after this, inherit it).
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    gateway = _Gateway()
    stop = threading.Event()
    thread = spin_in_thread(gateway.executor, stop=stop, name="gateway")
    try:
        gateway.read()
    finally:
        stop.set()
        close_executor(gateway.executor, thread, *gateway.mirrors.values())
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
