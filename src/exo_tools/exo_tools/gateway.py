"""The rig seen from the user's ROS domain: topics relayed out, service calls forwarded in.

Why the rig runs on a domain of its own (docs/REALTIME.md, cause 1): with Fast DDS's
shared-memory transport, the first message a participant sends to a newly discovered
participant opens that participant's shared-memory port and checks its health, and that
check can sleep 333 ms (up to 1 s when the newcomer is starved of CPU) while holding the
lock every send of the participant takes. rclpy's ``publish`` keeps the GIL while it waits.
So every ``ros2`` command, monitor or probe that joins the domain of a 2 kHz node can
freeze that node's loop for a third of a second. Nodes on a loop domain that only the
rig's own processes join never meet a newcomer after start-up.

The recorder is the one process on both domains (it receives every stream anyway). With
``relay_domain_id`` it creates a second rclpy context on that domain and:

- republishes each message it records (raw CDR bytes, the QoS the publishers offered),
  from a node of the publisher's name, so ``ros2 topic echo/hz /joint_states`` and
  ``exo monitor`` work there as on a single domain;
- answers every service of the rig's nodes there (parameters, lifecycle, ``~/reset``) by
  forwarding the call to the node on the loop domain and returning its response, so
  ``ros2 param get/set``, ``ros2 lifecycle get/set`` and ``ros2 service call`` work there.

A wait inside the middleware then stalls the recorder's relay, never a loop: the loop
writers keep ``writer_depth`` samples for it (config/nodes.yaml), so nothing recorded is
lost. The relay is one way: a message published on the user's domain does not reach
the loop (drive the plant from outside on a single domain, as the conformance suite does).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

from exo_rig.nodes import Throttled, spin_in_thread

#: [s] how long a forwarded call waits for the node on the loop domain
FORWARD_TIMEOUT_S = 2.0
#: a service every rclpy node of Jazzy answers itself (the mirror node too): not forwarded
OWN_SERVICE_SUFFIX = "/get_type_description"


def import_interface(type_name: str):
    """``pkg/msg/Type`` or ``pkg/srv/Type`` -> the rosidl Python class."""
    import importlib
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ImportError(f"not an interface type name: {type_name}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


def full_node_name(name: str, namespace: str) -> str:
    """``/namespace/name`` of a node the graph reports as (name, namespace)."""
    return (namespace.rstrip("/") + "/" + name) if namespace not in ("", "/") else "/" + name


class Gateway:
    """The user's domain side of a node on the loop domain (``loop_node``).

    Call :meth:`relay` for each topic to show, :meth:`discover` now and then (it mirrors the
    services of nodes that appeared on the loop domain), :meth:`close` at the end.
    """

    def __init__(self, loop_node: Node, domain_id: int,
                 forward_timeout_s: float = FORWARD_TIMEOUT_S) -> None:
        from rclpy.signals import SignalHandlerOptions
        self.loop_node = loop_node
        self.domain_id = int(domain_id)
        self.forward_timeout_s = forward_timeout_s
        self._log = loop_node.get_logger()
        self._warn = Throttled(self._log, 5.0)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self._mirrors: dict[str, Node] = {}
        self._services: dict[str, Any] = {}  # forwarded service name -> (service, client)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        # SingleThreadedExecutor, not the EventsExecutor: a forwarded call blocks its
        # callback until the loop domain answers (completed by the loop node's executor)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self._thread = spin_in_thread(self.executor, self.context, self._stop, name="gateway")
        self.forwarded_calls = 0
        self.failed_calls = 0

    def mirror(self, full_name: str) -> Node:
        """The node named ``full_name`` on the user's domain (made on first use)."""
        with self._lock:
            node = self._mirrors.get(full_name)
            if node is None:
                namespace, _, name = full_name.rpartition("/")
                node = Node(name, namespace=namespace or "/", context=self.context,
                            start_parameter_services=False, enable_rosout=False)
                self._mirrors[full_name] = node
                self.executor.add_node(node)
            return node

    def relay(self, topic: str, msg_type: Any, qos: QoSProfile,
              publisher_node: str) -> Callable[[bytes], None]:
        """A publisher of ``topic`` on the user's domain, on the mirror of
        ``publisher_node``; returns its ``publish`` (takes the serialised message)."""
        publisher = self.mirror(publisher_node).create_publisher(msg_type, topic, qos)
        return publisher.publish

    def discover(self) -> None:
        """Mirror the services of every node on the loop domain not mirrored yet."""
        if self._stop.is_set():
            return
        node = self.loop_node
        for name, namespace in node.get_node_names_and_namespaces():
            full = full_node_name(name, namespace)
            try:
                services = node.get_service_names_and_types_by_node(name, namespace)
            except Exception:  # noqa: BLE001 - the node left between the two queries
                continue
            for service, types in services:
                if service in self._services or not types or service.endswith(OWN_SERVICE_SUFFIX):
                    continue
                try:
                    srv_type = import_interface(types[0])
                except (ImportError, AttributeError) as err:
                    self._warn(f"import:{service}", f"{service}: cannot import {types[0]} "
                                       f"({err}); not forwarded")
                    self._services[service] = None
                    continue
                client = node.create_client(srv_type, service)
                server = self.mirror(full).create_service(
                    srv_type, service, self._forwarder(service, client))
                self._services[service] = (server, client)

    def _forwarder(self, service: str, client) -> Callable[[Any, Any], Any]:
        def forward(request: Any, response: Any) -> Any:
            done = threading.Event()
            future = client.call_async(request)
            future.add_done_callback(lambda _f: done.set())
            if done.wait(self.forward_timeout_s) and future.result() is not None:
                self.forwarded_calls += 1
                return future.result()
            client.remove_pending_request(future)
            self.failed_calls += 1
            self._warn(f"call:{service}", f"{service}: no answer from the loop domain "
                               f"within {self.forward_timeout_s:g} s; an empty response was sent")
            return response
        return forward

    def close(self) -> None:
        """Destroy the mirror nodes and shut the user's domain context down (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self.executor.wake()
        self._thread.join(timeout=2.0)
        for node in list(self._mirrors.values()):
            self.executor.remove_node(node)
            node.destroy_node()
        self._mirrors.clear()
        self.executor.shutdown(timeout_sec=1.0)
        self.context.try_shutdown()
