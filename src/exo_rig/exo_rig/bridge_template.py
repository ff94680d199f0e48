"""The hardware bridge template, ``ros2 run exo_rig bridge_template``: a node that honours
docs/BRIDGE_CONTRACT.md over a small driver interface (``exo_rig.bridge_driver.Driver``), so
that a rig engineer writes only the driver; what it does around the driver is the contract's
section "From the template to your own driver".
"""
from __future__ import annotations

import importlib
import sys
import threading
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from exo_msgs.msg import PlantDiagnostics, ValveCommand
from exo_rig.bridge_driver import Driver, DriverFault
from exo_rig.codec import flat_layout
from exo_rig.command_gate import DEFAULT_COMMAND_TIMEOUT_S, MAX_COMMAND_TIMEOUT_S, CommandGate
from exo_rig.contract import JOINT_STATES, NS_PER_S, PLANT_DIAGNOSTICS, VALVE_COMMAND, seconds_to_ns
from exo_rig.nodes import (
    WARN,
    Throttled,
    apply_realtime_priority,
    command_diagnostics,
    diagnostic_status,
    diagnostics_timer,
    percentiles,
    run_node,
    sleep_until_ns,
    start_loop_thread,
)
from exo_rig.params import (
    DIAGNOSTICS_PERIOD_S,
    INPUT_RELIABILITY,
    QOS_DEPTH,
    REALTIME_PRIORITY,
    RECEPTION_PRIORITY,
    Param,
    ParameterError,
    declare_parameters,
    table,
)
from exo_rig.qos import loop_input_qos, stream_qos

SIMULATED_DRIVER = "exo_rig.bridge_driver:SimulatedDriver"

PARAMETERS = table(
    Param("driver", "str", SIMULATED_DRIVER,
          "the hardware driver, module:Class (a subclass of exo_rig.bridge_driver.Driver)"),
    Param("sample_time_s", "float", 0.0005, "[s] sample period T of joint_states",
          range=(1e-4, 0.1)),
    Param("command_timeout_s", "float", DEFAULT_COMMAND_TIMEOUT_S,
          "[s] a held command older than this (its stamp vs. the sample) puts the valves in "
          "the safe state (delta_p = 0: P0a, P0b)", range=(1e-4, MAX_COMMAND_TIMEOUT_S)),
    Param("delta_p_limit_bar", "float[]", [-1.0],
          "[bar] per joint: |delta_p| above this is clipped (and counted); negative = "
          "min(P0a, P0b) of the driver, so no muscle pressure goes negative",
          range=(-1.0, 100.0)),
    Param("diagnostics_decimation", "int", 1,
          "publish plant_diagnostics every N samples (0 = never)", range=(0, 1_000_000)),
    Param("max_catchup_ticks", "int", 20,
          "when the loop is this many periods late, skip the lost samples (stamps jump by "
          "whole periods) instead of catching up in a burst", range=(1, 1_000_000)),
    DIAGNOSTICS_PERIOD_S,
    QOS_DEPTH,
    INPUT_RELIABILITY,
    REALTIME_PRIORITY,
    RECEPTION_PRIORITY,
)


def load_driver(spec: str) -> Driver:
    """An instance of the driver class named ``module:Class``."""
    module_name, _, class_name = spec.partition(":")
    if not module_name or not class_name:
        raise ParameterError(f"parameter driver must read module:Class, got {spec!r}")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise ParameterError(f"parameter driver: cannot load {spec}: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise ParameterError(f"parameter driver: {spec} is not a exo_rig.bridge_driver.Driver")
    return cls()


class BridgeNode(Node):
    """The bridge; ``run()`` is its loop (the main thread, while an executor spins the
    node in a second one)."""

    def __init__(self, node_name: str = "bridge", driver: Driver = None, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._warn = Throttled(self.get_logger())
        p = declare_parameters(self, PARAMETERS)
        self.driver = driver if driver is not None else load_driver(p["driver"])
        self.joint_names = tuple(self.driver.joint_names)
        n = len(self.joint_names)
        self.p0 = [tuple(x) for x in self.driver.nominal_pressure_bar]
        if len(self.p0) != n:
            raise ValueError(f"driver: {len(self.p0)} nominal pressure pairs for {n} joints")
        limits = list(p["delta_p_limit_bar"])
        if limits == [-1.0]:
            limits = [min(a, b) for a, b in self.p0]
        apply_realtime_priority(self, p["realtime_priority"], p["reception_priority"])
        self.gate = CommandGate(self.joint_names, limits, p["command_timeout_s"])
        self.dt_ns = seconds_to_ns(p["sample_time_s"])
        self.decimation = p["diagnostics_decimation"]
        self.max_catchup_ticks = p["max_catchup_ticks"]

        qos = stream_qos(p["qos_depth"])
        self._js_pub = self.create_publisher(JointState, JOINT_STATES, qos)
        self._pd_pub = self.create_publisher(PlantDiagnostics, PLANT_DIAGNOSTICS, qos)
        self.create_subscription(ValveCommand, VALVE_COMMAND, self._on_command,
                                 loop_input_qos(p["input_reliability"], p["qos_depth"]), raw=True)
        self.create_service(Trigger, "~/reset", self._on_reset)
        diagnostics_timer(self, p["diagnostics_period_s"], self._statuses)
        self._js_layout = flat_layout("sensor_msgs/msg/JointState", self.joint_names)
        self._pd_layout = flat_layout("exo_msgs/msg/PlantDiagnostics", self.joint_names)
        self._zeros = (0.0,) * n
        self._stop = threading.Event()
        self.newest_ns = -1            # stamp of the newest published sample
        self.faulted = False
        self.counts = {"samples": 0, "skipped_samples": 0, "driver_faults": 0, "overruns": 0}
        self._periods: list = []
        self._status_last = (time.monotonic_ns(), 0)
        self.get_logger().info(
            f"bridge on {type(self.driver).__name__}: joints {list(self.joint_names)}, sample "
            f"{self.dt_ns / 1e6:g} ms, command timeout {self.gate.command_timeout_s * 1e3:g} "
            f"ms, delta_p limit {list(self.gate.limits)} bar")

    # ------------------------------------------------------------------ executor thread

    def _on_command(self, data: bytes) -> None:
        verdict = self.gate.offer_cdr(data, self.newest_ns)
        if verdict.reason or verdict.clipped:
            self.gate.warn_verdict(verdict, self._warn)

    def _on_reset(self, request, response):
        message = self.driver.reset()
        response.success = message is not None
        response.message = message or "this rig has no reset"
        return response

    # ------------------------------------------------------------------ the loop

    def stop(self) -> None:
        self._stop.set()

    def _apply(self, dp) -> None:
        """Write ΔP to the valves (P0a + ΔP, P0b − ΔP); a fault is the safe state."""
        try:
            self.driver.write([a + x for (a, _), x in zip(self.p0, dp)],
                              [b - x for (_, b), x in zip(self.p0, dp)])
        except DriverFault as exc:
            self._fault(f"valves: {exc}")

    def _fault(self, what: str) -> None:
        self.counts["driver_faults"] += 1
        self.faulted = True
        self.gate.reset()       # the applied command is uncertain: start again from P0
        self._warn("fault", f"driver fault ({what}): safe state")

    def run(self) -> None:
        """Sample, publish, apply the selected ΔP; until shut down."""
        driver, gate, dt = self.driver, self.gate, self.dt_ns
        driver.open()
        start_loop_thread(dt)
        self._apply(self._zeros)
        deadline = time.monotonic_ns() + dt
        offset = self.get_clock().now().nanoseconds - time.monotonic_ns()
        stamp = deadline + offset
        stamp -= stamp % dt             # stamps on an even grid of ROS time
        applied, was_safe = self._zeros, True
        last_sent = 0
        max_late = self.max_catchup_ticks * dt
        try:
            while not self._stop.is_set() and self.context.ok():
                sleep_until_ns(deadline)
                late = time.monotonic_ns() - deadline
                if late > max_late:     # a stall: no burst of stale samples
                    skipped = late // dt
                    deadline += skipped * dt
                    stamp += skipped * dt
                    self.counts["skipped_samples"] += skipped
                    self._warn("stall", f"loop {late / 1e6:.1f} ms late: {skipped} samples "
                                        "skipped")
                try:
                    reading = driver.read()
                    self.faulted = False
                except DriverFault as exc:
                    reading = None
                    self._fault(f"encoders: {exc}")
                if reading is not None:
                    self.newest_ns = stamp   # before publishing: a quick answer is no future
                    self._js_pub.publish(self._js_layout.encode(
                        stamp, reading.position_rad, reading.velocity_rad_s,
                        reading.effort_n_m or self._zeros))
                    now = time.monotonic_ns()
                    if last_sent:
                        self._periods.append(now - last_sent)
                    last_sent = now
                    if now - deadline > dt:
                        self.counts["overruns"] += 1
                    if self.decimation and self.counts["samples"] % self.decimation == 0:
                        pressures = driver.measured_pressures() or ((), ())
                        self._pd_pub.publish(self._pd_layout.encode(
                            stamp, applied, pressures[0] or self._zeros,
                            pressures[1] or self._zeros, self._zeros, self._zeros,
                            reading.effort_n_m or self._zeros, self._zeros, was_safe))
                    self.counts["samples"] += 1
                # the ΔP held over the step from this sample to the next
                # (after a fault the gate holds nothing: select gives the safe state)
                dp = gate.select(stamp)
                applied = self._zeros if self.faulted else dp
                safe = self.faulted or gate.safe_state
                if safe != was_safe:
                    gate.warn_transition(self._warn, stamp, entered=safe)
                was_safe = safe
                self._apply(applied)
                deadline += dt
                stamp += dt
        finally:
            try:
                self._apply(self._zeros)
            finally:
                driver.close()

    # ------------------------------------------------------------------ /diagnostics

    def _statuses(self) -> list:
        now = time.monotonic_ns()
        last_time, last_samples = self._status_last
        samples = self.counts["samples"]
        self._status_last = (now, samples)
        rate = (samples - last_samples) / ((now - last_time) / NS_PER_S) if now > last_time else 0.0
        periods, self._periods = self._periods, []
        p50, p99, pmax = percentiles(periods, (50, 99, 100))
        level, text, values = command_diagnostics(self.gate, self.gate.safe_state or self.faulted,
                                                  f"commands applied, {rate:.0f} Hz")
        values.update({"rate_hz": rate, "period_p50_ms": p50 / 1e6, "period_p99_ms": p99 / 1e6,
                       "period_max_ms": pmax / 1e6, **self.counts})
        if self.faulted:
            level, text = WARN, "driver fault: safe state"
        return [diagnostic_status(f"{self.get_fully_qualified_name()}: bridge",
                                  type(self.driver).__name__, level, text, values)]


def main(args=None) -> None:
    sys.exit(run_node(BridgeNode, args, own_loop=True))


if __name__ == "__main__":
    main()
