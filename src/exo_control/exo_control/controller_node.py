"""The joint controller: ``ros2 run exo_control controller`` (or ``python -m
exo_control.controller_node``).

A managed (lifecycle) node around :class:`exo_control.control_loop.ControlLoop`, which the
offline loop (``exo simulate``) steps too, knowing only the topic contract (docs/TOPICS.md):
each ``joint_states`` sample is answered at once with a ``valve_command`` of its stamp and a
``controller_state``. Safe output (ΔP = 0, and a reset so that the leg is picked up slowly
and without overshoot when data returns): feedback older than ``feedback_timeout_s``
(realtime) or a gap longer than that, a sample no reference window covers (lockstep holds it
until its window arrives), NaN/Inf or malformed feedback. Gains, P0, ``controller_type`` and
``control_start_s`` change at run time (``ros2 param set``); invalid values are refused.
"""
from __future__ import annotations

import collections
import math
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_control.common import validate_gains
from exo_control.control_loop import ControlLoop, Mode
from exo_control.factory import GAIN_KEYS, KINDS
from exo_control.reference_windows import ReferenceWindows
from exo_msgs.msg import ControllerState, ValveCommand
from exo_rig.codec import CdrError, decode_stamped_arrays, flat_layout
from exo_rig.contract import (
    CONTROLLER_STATE,
    JOINT_NAMES,
    JOINT_STATES,
    NS_PER_S,
    REFERENCE,
    VALVE_COMMAND,
    seconds_to_ns,
)
from exo_rig.nodes import (
    OK,
    WARN,
    Throttled,
    apply_realtime_priority,
    diagnostic_status,
    diagnostics_timer,
    load_experiment_config,
    percentiles,
    run_node,
)
from exo_rig.params import (
    CONFIG_FILE,
    DIAGNOSTICS_PERIOD_S,
    INPUT_RELIABILITY,
    LOOP_MODE,
    QOS_DEPTH,
    REALTIME_PRIORITY,
    RECEPTION_PRIORITY,
    WRITER_DEPTH,
    Param,
    declare_parameters,
    table,
)
from exo_rig.qos import loop_input_qos, reference_qos, stream_qos

NAN = math.nan
#: the counters /diagnostics reports under their own names
_COUNTED = ("commands", "stale_feedback", "feedback_gaps", "bad_feedback", "stale_reference",
            "out_of_order_samples", "repeated_samples", "held_for_reference", "reference_rejected",
            "undecodable_feedback")

# parameter suffix -> (unit, description, range)
GAIN_PARAMS = {
    "K_bar_per_rad": ("bar/rad", "proportional gain K (paper kp)", (0.0, 1e5)),
    "B_bar_s_per_rad": ("bar*s/rad", "derivative gain B (paper kd)", (0.0, 1e5)),
    "L_bar_per_rad_s": ("bar/(rad*s)", "integral gain L (paper ki)", (0.0, 1e7)),
    "H_s": ("s", "sliding-surface time constant H (paper lambda); PSMC resumes along "
                 "e + H de/dt = 0", (1e-6, 100.0)),
    "F_bar": ("bar", "output bound F, |delta_p| <= F <= min(P0a, P0b)", (1e-6, 100.0)),
}
P0_PARAMS = {
    "P0a_bar": "nominal pressure of muscle a (flexor); pressure_a = P0a + delta_p",
    "P0b_bar": "nominal pressure of muscle b (extensor); pressure_b = P0b - delta_p",
}


def parameter_table(cfg) -> tuple:
    """The controller's parameters; gains, P0, control start and law default to ``cfg``."""
    rows = [
        CONFIG_FILE,
        LOOP_MODE.with_default("realtime"),
        REALTIME_PRIORITY,
        RECEPTION_PRIORITY,
        Param("autostart", "bool", True, "configure and activate at start-up"),
        Param("feedback_timeout_s", "float", 0.02,
              "[s] joint_states older than this (realtime: receive time vs. stamp), or a gap "
              "between samples longer than this, is stale feedback: delta_p = 0 and reset",
              range=(0.0, 10.0)),
        Param("lockstep_reference_wait_s", "float", 5.0,
              "[s, wall] lockstep: a held sample whose reference has not arrived after this "
              "is answered as a stale reference", range=(0.0, 1e6)),
        QOS_DEPTH.with_default(1),
        INPUT_RELIABILITY,
        WRITER_DEPTH,
        Param("state_decimation", "int", 1,
              "realtime: publish controller_state for every N-th answered sample (1 = every "
              "one; valve_command always answers every sample); lockstep publishes every one",
              range=(1, 1_000_000)),
        DIAGNOSTICS_PERIOD_S,
        Param("sample_time_s", "float", float(cfg.controller.sample_time_s),
              "[s] controller sample time T (the JointState period); default from the config",
              range=(1e-6, 10.0)),
        Param("controller_type", "str", cfg.controller.type,
              "control law: psmc | pid | pid_antiwindup", read_only=False, choices=KINDS),
        Param("control_start_s", "float", float(cfg.experiment.control_start_s),
              "[s] experiment time (since the reference epoch) from which control is on; "
              "delta_p = 0 (mode WAITING) before", range=(0.0, 1e9), read_only=False),
    ]
    for joint in JOINT_NAMES:
        g = getattr(cfg.controller.joints, joint)
        for key, (unit, text, rng) in GAIN_PARAMS.items():
            rows.append(Param(f"{joint}.{key}", "float", float(getattr(g, key)),
                              f"[{unit}] {joint}: {text}", range=rng, read_only=False))
        p0 = getattr(cfg.model.nominal_pressure_bar, joint)
        for (key, text), value in zip(P0_PARAMS.items(), (p0.a, p0.b)):
            rows.append(Param(f"{joint}.{key}", "float", float(value), f"[bar] {joint}: {text}",
                              range=(0.0, 100.0), read_only=False))
    return table(rows)


class ControllerNode(LifecycleNode):
    """The controller as a managed node (see the module docstring)."""

    def __init__(self, node_name: str = "controller", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._warn = Throttled(self.get_logger())
        cfg = load_experiment_config(self, declare_parameters(self, (CONFIG_FILE,))["config_file"])
        self.joint_names = JOINT_NAMES
        p = declare_parameters(self, [r for r in parameter_table(cfg) if r is not CONFIG_FILE])
        # every parameter but the per-joint ones, an attribute of its name
        vars(self).update({name: value for name, value in p.items() if "." not in name})
        self.realtime_priority = apply_realtime_priority(
            self, p["realtime_priority"], p["reception_priority"], self.mode == "realtime")
        # Lockstep publishes every controller_state (its bag must equal exo simulate's).
        self.state_decimation = p["state_decimation"] if self.mode == "realtime" else 1
        self._values, self.gains, self.p0 = self._proposed(p, ())
        if problem := self._check(self.gains, self.p0):
            raise ValueError(f"invalid controller parameters: {problem}")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._timeout_ns = seconds_to_ns(self.feedback_timeout_s)
        self.loop: ControlLoop | None = None
        self.references = ReferenceWindows(self.joint_names, seconds_to_ns(self.sample_time_s) // 2)
        self.active = False
        self._pending: collections.deque = collections.deque()  # lockstep: (msg, wall time)
        self.counts = collections.Counter()
        self._compute_us: list = []
        self._last_stamp = -1
        self._last_receive = None
        self._last_command = None   # CDR bytes of the last ValveCommand (for repeats)
        self._status_pub, self._publish_status = diagnostics_timer(
            self, self.diagnostics_period_s, self._statuses)
        self._cmd_pub = self._state_pub = None
        self._js_sub = self._ref_sub = self._pending_timer = None
        if self.autostart:
            self.trigger_configure()
            self.trigger_activate()

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _check(gains, p0) -> str:
        """'' if the gains and P0 of every joint are valid together, else the reason (each
        value's type, finiteness, range and choices: the parameter table, exo_rig.params)."""
        for (joint, g), (pa, pb) in zip(gains.items(), p0):
            try:
                validate_gains(*(g[key] for key in GAIN_KEYS))
            except ValueError as exc:
                return f"{joint}: {exc}"
            for name, value in (("P0a_bar", pa), ("P0b_bar", pb)):
                if not (math.isfinite(value) and value > 0.0):
                    return f"{joint}.{name} must be a finite pressure > 0 bar, got {value!r}"
            if g["F_bar"] > min(pa, pb):
                return (f"{joint}.F_bar = {g['F_bar']:g} bar is above P0 = min(P0a, P0b) = "
                        f"{min(pa, pb):g} bar: a muscle pressure would go negative")
        return ""

    def _proposed(self, values, params):
        """(every parameter's value, gains per joint, (P0a, P0b) per joint in joint order)
        once ``params`` are applied to ``values``."""
        values = {**values, **{p.name: p.value for p in params}}
        gains = {j: {key: values[f"{j}.{key}"] for key in GAIN_PARAMS} for j in self.joint_names}
        p0 = [tuple(values[f"{j}.{key}"] for key in P0_PARAMS) for j in self.joint_names]
        return values, gains, p0

    def _on_set_parameters(self, params) -> SetParametersResult:
        if problem := self._check(*self._proposed(self._values, params)[1:]):
            self.get_logger().warning(f"refused parameter change: {problem}")
            return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params) -> None:
        old_kind, old_gains = self.controller_type, self.gains
        self._values, self.gains, self.p0 = self._proposed(self._values, params)
        self.controller_type = self._values["controller_type"]
        self.control_start_s = float(self._values["control_start_s"])
        loop = self.loop
        if loop is None:
            return  # applied at configure
        loop.control_start_s = self.control_start_s
        if self.controller_type != old_kind:
            self.loop = self._make_loop()  # new law, picks the leg up from where it is
            self.get_logger().info(f"controller type now {self.controller_type}")
            return
        for joint in self.joint_names:
            if self.gains[joint] != old_gains[joint]:
                loop.set_gains(joint, **self.gains[joint])
                self.get_logger().info(f"{joint} gains now {self.gains[joint]}")

    def _make_loop(self) -> ControlLoop:
        return ControlLoop(self.controller_type, self.gains, self.sample_time_s, self.control_start_s)

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self, state) -> TransitionCallbackReturn:
        self.loop = self._make_loop()
        kept = stream_qos(max(self.qos_depth, self.writer_depth))
        self._cmd_pub = self.create_lifecycle_publisher(ValveCommand, VALVE_COMMAND, kept)
        self._state_pub = self.create_lifecycle_publisher(ControllerState, CONTROLLER_STATE,
                                                          kept)
        # Depth 1 in real time: a sample the loop could not take in time is replaced by the
        # newest, so a late controller answers the newest sample, never a queue of old ones.
        self._js_sub = self.create_subscription(
            JointState, JOINT_STATES, self._on_joint_state,
            loop_input_qos(self.input_reliability, self.qos_depth, self.mode == "lockstep"),
            raw=True)
        self._ref_sub = self.create_subscription(JointTrajectory, REFERENCE,
                                                 self._on_reference, reference_qos(), raw=True)
        # Held samples (lockstep: until their window arrives; realtime: only before the
        # first window, at start-up) are answered as a stale reference after a while.
        self._pending_timer = self.create_timer(
            0.01 if self.mode == "realtime" else 0.05, self._check_pending,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        # The streams are published as CDR bytes written into fixed layouts (exo_rig.codec).
        self._vc_layout = flat_layout("exo_msgs/msg/ValveCommand", self.joint_names)
        self._cs_layouts = {}
        self._zeros = (0.0,) * len(self.joint_names)
        self._falses = (False,) * len(self.joint_names)
        self._names_cache = (None, None)
        self.get_logger().info(
            f"configured: {self.controller_type}, T = {self.sample_time_s * 1e3:g} ms, control "
            f"from {self.control_start_s:g} s, {self.mode}, feedback timeout "
            f"{self.feedback_timeout_s * 1e3:g} ms")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.loop.hold_safe(Mode.WAITING)  # reset on the first sample
        self._last_stamp = -1
        self.active = True
        self.get_logger().info("active")
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.active = False
        self._pending.clear()
        self.get_logger().info("inactive: no commands are sent (the plant goes to its safe "
                               "state after its command timeout)")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._destroy_io()
        self.loop = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.active = False
        self._destroy_io()
        return TransitionCallbackReturn.SUCCESS

    def _destroy_io(self) -> None:
        for name, destroy in (("_js_sub", self.destroy_subscription), ("_ref_sub", self.destroy_subscription),
                              ("_pending_timer", self.destroy_timer),
                              ("_cmd_pub", self.destroy_lifecycle_publisher),
                              ("_state_pub", self.destroy_lifecycle_publisher)):
            if getattr(self, name) is not None:
                destroy(getattr(self, name))
                setattr(self, name, None)

    # ------------------------------------------------------------------ inputs

    def _on_reference(self, data: bytes) -> None:
        try:
            self.references.add(data)
        except (CdrError, ValueError) as exc:
            self.counts["reference_rejected"] += 1
            self._warn("reference_rejected", f"rejected reference window: {exc}")
            return
        # lockstep: answer the held samples, in order, as far as the windows reach
        while self._pending and self.references.lookup(self._pending[0][0][0]):
            self._handle(self._pending.popleft()[0])

    def _check_pending(self) -> None:
        """Answer samples held too long as a stale reference (lockstep: after
        lockstep_reference_wait_s; realtime, at start-up: after feedback_timeout_s)."""
        limit = self.feedback_timeout_s if self.mode == "realtime" else self.lockstep_reference_wait_s
        now = time.monotonic()
        while self._pending and now - self._pending[0][1] > limit:
            sample, _ = self._pending.popleft()
            self._warn("reference_wait", f"{self.mode}: no reference window for t = "
                                         f"{sample[0] / 1e9:.4f} s after {limit:g} s (is the "
                                         "reference node running?): safe output")
            self._answer(sample[0], self._positions(sample), None, stale_reference=True)

    def _on_joint_state(self, data: bytes) -> None:
        """joint_states, taken raw: the fields are read straight from the CDR bytes
        (rclpy's conversion to a JointState object costs more than the control law)."""
        if not self.active:
            self.counts["joint_states_inactive"] += 1
            return
        try:
            t_ns, names, arrays = decode_stamped_arrays(data)
        except CdrError as exc:
            self.counts["undecodable_feedback"] += 1
            self._warn("undecodable", f"undecodable joint_states ignored: {exc}")
            return
        sample = (t_ns, names, arrays[0])
        if self._pending:
            self._pending.append((sample, time.monotonic()))
            return
        try:
            self._handle(sample)
        except Exception:  # noqa: BLE001
            if self.context.ok():
                raise
            # SIGINT arrived while answering: the publishers are gone, a normal stop

    def _positions(self, sample):
        """Positions in controller joint order; NaN for a missing joint or bad message."""
        _, names, pos = sample
        cached_names, index = self._names_cache
        if names != cached_names:
            try:   # every joint, each name once
                index = ([names.index(j) for j in self.joint_names]
                         if len(set(names)) == len(names) else None)
            except ValueError:
                index = None
            self._names_cache = (names, index)
        if index is None or len(pos) != len(names):
            self.counts["bad_feedback"] += 1
            self._warn("bad_feedback", f"malformed joint_states (name={names}, "
                                       f"{len(pos)} positions): safe output")
            return (NAN,) * len(self.joint_names)
        return tuple(pos[i] for i in index)

    def _handle(self, sample) -> None:
        t_ns = sample[0]
        last = self._last_stamp
        if t_ns <= last:
            if t_ns == last and self._last_command is not None:
                # A repeat of the sample just answered (lockstep re-publishes while it waits).
                self.counts["repeated_samples"] += 1
                self._cmd_pub.publish(self._last_command)
            else:
                self.counts["out_of_order_samples"] += 1
            return
        q = self._positions(sample)
        if last >= 0 and t_ns - last > self._timeout_ns:
            # A gap in the feedback: the leg moved on without us. Start again from where it
            # is now (reset on this sample).
            self.loop.hold_safe(Mode.SAFE_STALE_FEEDBACK)
            self.counts["feedback_gaps"] += 1
        stale_feedback = False
        if self.mode == "realtime":
            # Stamps are wall-clock ROS time in realtime; time.time_ns() is that clock
            # without the two objects per tick that Clock.now() creates.
            age = time.time_ns() - t_ns
            if age > self._timeout_ns:
                stale_feedback = True
                self.counts["stale_feedback"] += 1
                self._warn("stale_feedback",
                           f"stale joint_states ({age / 1e6:.1f} ms old): safe output")
        ref = self.references.lookup(t_ns)
        # Before its first window (start-up: the reference takes its epoch from the first
        # sample) a realtime sample is held too, for at most feedback_timeout_s.
        if ref is None and (self.mode == "lockstep" or not self.references.received):
            self._pending.append((sample, time.monotonic()))
            self.counts["held_for_reference"] += 1
            return
        self._answer(t_ns, q, ref, stale_feedback=stale_feedback, stale_reference=ref is None)

    def _answer(self, t_ns: int, q, ref, stale_feedback: bool = False,
                stale_reference: bool = False) -> None:
        t0 = time.perf_counter()
        loop = self.loop
        self._last_stamp = t_ns
        self._last_receive = time.monotonic()
        if stale_feedback:
            dp = loop.hold_safe(Mode.SAFE_STALE_FEEDBACK)
            q_ref = ref[1] if ref is not None else (NAN,) * len(q)
        elif stale_reference:
            self.counts["stale_reference"] += 1
            self._warn("stale_reference", f"no reference for t = {t_ns / 1e9:.4f} s: safe output")
            dp = loop.hold_safe(Mode.SAFE_STALE_REFERENCE)
            q_ref = (NAN,) * len(q)
        else:
            epoch, q_ref = ref
            dp = loop.compute((t_ns - epoch) / NS_PER_S, q, q_ref)
        p0 = self.p0
        cmd = self._vc_layout.encode(t_ns, dp, [pa + x for (pa, _), x in zip(p0, dp)],
                                     [pb - x for (_, pb), x in zip(p0, dp)])
        self._cmd_pub.publish(cmd)
        self._last_command = cmd
        counts = self.counts
        counts["commands"] += 1
        counts[loop.mode] += 1
        if counts["commands"] % self.state_decimation == 0:
            self._publish_state(t_ns, loop, q, q_ref, dp)
        self._compute_us.append((time.perf_counter() - t0) * 1e6)
        if self.counts["commands"] % 1000 == 0:
            self.references.prune(t_ns - NS_PER_S)

    def _publish_state(self, t_ns: int, loop: ControlLoop, q, q_ref, dp) -> None:
        layout = self._cs_layouts.get(loop.kind)
        if layout is None:
            layout = self._cs_layouts[loop.kind] = flat_layout(
                "exo_msgs/msg/ControllerState", self.joint_names, controller_type=loop.kind)
        mode = loop.mode
        if mode == Mode.TRACKING or mode == Mode.SAFE_BAD_INPUT:
            ctrls = loop.controllers
            proxy = [c.proxy_position_rad for c in ctrls]
            sigma = [c.sliding_variable_rad for c in ctrls]
            saturated = [bool(c.saturated) for c in ctrls]
        else:
            proxy, sigma, saturated = q, self._zeros, self._falses
        self._state_pub.publish(layout.encode(
            t_ns, int(mode), q_ref, q, [r - x for r, x in zip(q_ref, q)], proxy, sigma,
            saturated, dp))

    # ------------------------------------------------------------------ /diagnostics

    def _statuses(self) -> list:
        c = self.counts
        times, self._compute_us = self._compute_us, []
        p50, p99, pmax = percentiles(times, (50, 99, 100))
        state = self._state_machine.current_state[1]
        loop = self.loop
        mode = loop.mode.name if (loop is not None and self.active) else "INACTIVE"
        age = (time.monotonic() - self._last_receive) if self._last_receive else None
        covered = self.references.covered_until_ns()
        epoch = self.references.epoch_ns()
        now_ns = self.get_clock().now().nanoseconds
        values = {
            "lifecycle_state": state, "mode": mode, "loop": self.mode,
            "controller_type": self.controller_type,
            "compute_p50_us": p50, "compute_p99_us": p99, "compute_max_us": pmax,
            "feedback_age_s": age if age is not None else "",
            **{key: c[key] for key in _COUNTED},
            "held_now": len(self._pending), "reference_windows": self.references.received,
            # experiment time up to which the reference is held, and how far ahead of now
            "reference_covered_until_s": (covered - epoch) / 1e9 if covered is not None else "",
            "reference_ahead_s": (covered - now_ns) / 1e9 if covered is not None else "",
            "ticks_tracking": c[Mode.TRACKING], "ticks_waiting": c[Mode.WAITING],
            "ticks_safe": c[Mode.SAFE_STALE_FEEDBACK] + c[Mode.SAFE_STALE_REFERENCE]
            + c[Mode.SAFE_BAD_INPUT],
        }
        if not self.active:
            level, text = WARN, f"not active ({state}): no commands"
        elif age is None or age > max(1.0, self.feedback_timeout_s):
            level, text = WARN, "no joint_states"
        elif mode in ("TRACKING", "WAITING"):
            level, text = OK, mode.lower()
        else:
            level, text = WARN, f"safe output: {mode.lower()}"
        return [diagnostic_status(f"{self.get_fully_qualified_name()}: control", "exo_control",
                                  level, text, values)]


def main(args=None) -> None:
    sys.exit(run_node(ControllerNode, args))


if __name__ == "__main__":
    main()
