"""The reference trajectory: ``ros2 run exo_tools reference`` (or
``python -m exo_tools.reference_node``).

Publishes the experiment's reference (the config's ``reference`` section, or the type named
by parameter ``reference_type``) on ``reference`` as trajectory_msgs/JointTrajectory windows,
ahead of time, so that the controller holds the exact sample of every JointState stamp: the
stamps, the window layout, the look-ahead and the epoch (parameter ``time_origin``) are those
of docs/TOPICS.md, "Reference windows". Windows already over when the node starts are skipped.
Sample values are ``trajectory.sample(k·n·Ts)`` (n·Ts = T, the control period), the same floats
as the offline loop evaluates, so lockstep runs equal ``exo simulate``.
"""
from __future__ import annotations

import os
import struct
import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_rig.codec import encode_joint_trajectory
from exo_rig.config import REFERENCE_TYPES, with_overrides
from exo_rig.contract import JOINT_NAMES, JOINT_STATES, NS_PER_S, REFERENCE, seconds_to_ns, stamp_ns
from exo_rig.nodes import apply_realtime_priority, load_experiment_config, run_node
from exo_rig.params import CONFIG_FILE, RECEPTION_PRIORITY, Param, declare_parameters, table
from exo_rig.qos import reference_qos, stream_qos
from exo_tools.trajectories import make_reference

TIME_ORIGINS = ("first_joint_state", "zero", "now")
_STAMP = struct.Struct("<iI")

PARAMETERS = table(
    CONFIG_FILE,
    Param("reference_type", "str", "",
          "trajectory: sinusoid | step | ramp | gait | csv ('' = the config's reference.type); "
          "its parameters come from the config's block of that name",
          choices=("",) + tuple(REFERENCE_TYPES)),
    Param("csv_file", "str", "",
          "CSV file to play (reference_type csv; '' = the config's reference.csv.path)"),
    Param("time_origin", "str", "first_joint_state",
          "experiment epoch: first_joint_state | zero | now", choices=TIME_ORIGINS),
    Param("window_s", "float", 0.5, "[s] length of one window", range=(0.001, 60.0)),
    Param("lead_s", "float", 1.0, "[s] a window is published this long before its start",
          range=(0.0, 3600.0)),
    Param("check_period_s", "float", 0.02,
          "[s, wall] how often the node checks whether a window is due", range=(0.001, 10.0)),
    Param("qos_depth", "int", 10, "history depth of /reference (transient local)",
          range=(1, 10_000)),
    Param("duration_s", "float", 0.0,
          "[s] no windows start at or after this experiment time (0 = publish for ever)",
          range=(0.0, 1e9)),
    RECEPTION_PRIORITY,
)


class ReferenceNode(Node):
    """Publishes reference windows ahead of time (see the module docstring)."""

    def __init__(self, node_name: str = "reference", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = declare_parameters(self, PARAMETERS)
        apply_realtime_priority(self, 0, p["reception_priority"])   # its threads: chrt's
        cfg = load_experiment_config(self, p["config_file"])
        overrides = {}
        if p["reference_type"]:
            overrides["reference.type"] = p["reference_type"]
        if p["csv_file"]:
            overrides["reference.csv.path"] = os.path.abspath(os.path.expanduser(p["csv_file"]))
        if overrides:
            cfg = with_overrides(cfg, overrides)
        self.trajectory = make_reference(cfg)
        self.step_s = float(cfg.integrator.step_s)
        sample_time_s = float(cfg.controller.sample_time_s)
        self.substeps = max(1, int(round(sample_time_s / self.step_s)))
        self.dt_ns = seconds_to_ns(sample_time_s)
        self.window_samples = max(1, int(round(p["window_s"] / sample_time_s)))
        self.window_ns = self.window_samples * self.dt_ns
        self._lead_ns = seconds_to_ns(p["lead_s"])
        self._end_ns = seconds_to_ns(p["duration_s"]) if p["duration_s"] > 0 else None

        self._pub = self.create_publisher(JointTrajectory, REFERENCE, reference_qos(p["qos_depth"]))
        self.epoch_ns: int | None = None
        self.next_window = 0
        self._js_sub = None
        self._ready = {}   # window index -> CDR bytes of the first windows, encoded ahead
        if p["time_origin"] == "first_joint_state":
            # The first windows are due the moment the first sample arrives: encode them now
            # (they do not depend on the epoch but for the header stamp, patched in then).
            self._ready = {m: self._encode(m, 0) for m in range(self._lead_ns // self.window_ns + 1)}
            self._js_sub = self.create_subscription(JointState, JOINT_STATES,
                                                    self._on_joint_state, stream_qos())
        elif p["time_origin"] == "zero":
            self.epoch_ns = 0
        else:
            self.epoch_ns = self.get_clock().now().nanoseconds
        self._timer = self.create_timer(p["check_period_s"], self._publish_due,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"reference {getattr(self.trajectory, 'type_name', 'custom')}: windows of "
            f"{self.window_samples} samples ({p['window_s']:g} s) published {p['lead_s']:g} s "
            f"ahead, epoch: {p['time_origin']}")
        self._publish_due()

    def _on_joint_state(self, msg: JointState) -> None:
        if self.epoch_ns is None:
            self.epoch_ns = stamp_ns(msg.header.stamp)
            stamp = _STAMP.pack(*divmod(self.epoch_ns, NS_PER_S))   # header.stamp, at byte 4
            self._ready = {m: data[:4] + stamp + data[4 + _STAMP.size:] for m, data in self._ready.items()}
            self.get_logger().info(f"epoch = first joint_states stamp, {self.epoch_ns / 1e9:.6f} s")
            self._publish_due()

    def _publish_due(self) -> None:
        if self.epoch_ns is None:
            return
        if self._js_sub is not None:
            self.destroy_subscription(self._js_sub)  # only the epoch was needed
            self._js_sub = None
        now_exp = self.get_clock().now().nanoseconds - self.epoch_ns
        if now_exp > (self.next_window + 1) * self.window_ns:
            # Windows wholly in the past are of no use to anyone: start at the current one.
            self.next_window = now_exp // self.window_ns
        start = self.next_window * self.window_ns
        while start - self._lead_ns <= now_exp and (self._end_ns is None or start < self._end_ns):
            m = self.next_window
            self._pub.publish(self._ready.pop(m, None) or self._encode(m, self.epoch_ns))
            self.next_window += 1
            start += self.window_ns

    def _encode(self, m: int, epoch_ns: int) -> bytes:
        """Window m as the CDR bytes of a JointTrajectory (header.stamp = the epoch)."""
        ks = range(m * self.window_samples, (m + 1) * self.window_samples)
        pos, vel, acc = zip(*(self.trajectory.sample(k * self.substeps * self.step_s) for k in ks))
        times = [k * self.dt_ns for k in ks]
        return encode_joint_trajectory(epoch_ns, JOINT_NAMES, times, pos, vel, acc)


def main(args=None) -> None:
    sys.exit(run_node(ReferenceNode, args))


if __name__ == "__main__":
    main()
