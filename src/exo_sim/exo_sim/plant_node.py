"""The simulated rig: ``ros2 run exo_sim plant`` (or ``python -m exo_sim.plant_node``).

It steps the leg model (``exo_sim.plant.Plant``) behind the hardware bridge contract,
docs/BRIDGE_CONTRACT.md (the plant is its reference implementation), with ``~/reset``
(std_srvs/Trigger: the leg back to its initial state at the next sample). Its two loops
(parameter ``mode``) are docs/TOPICS.md's "The two loops": ``realtime``, the main thread on
absolute CLOCK_MONOTONIC deadlines while the executor spins in a second thread; ``lockstep``,
the plant as the clock, deterministic and equal to the offline loop.
"""
from __future__ import annotations

import struct
import sys
import threading
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from exo_msgs.msg import PlantDiagnostics, ValveCommand
from exo_rig.codec import CDR_LE, flat_layout
from exo_rig.command_gate import DEFAULT_COMMAND_TIMEOUT_S, CommandGate, default_delta_p_limits
from exo_rig.contract import (
    CLOCK,
    JOINT_STATES,
    NS_PER_S,
    PLANT_DIAGNOSTICS,
    RIG_TOPICS,
    VALVE_COMMAND,
    seconds_to_ns,
)
from exo_rig.nodes import (
    OK,
    WARN,
    GcPauses,
    Throttled,
    apply_realtime_priority,
    command_diagnostics,
    diagnostic_status,
    diagnostics_timer,
    load_experiment_config,
    percentiles,
    run_node,
    sleep_until_ns,
    start_loop_thread,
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
from exo_rig.qos import loop_input_qos, stream_qos
from exo_sim.plant import Plant

_CLOCK = struct.Struct("<4siI")   # rosgraph_msgs/Clock: builtin_interfaces/Time

#: The plant's parameters (``delta_p_limit_bar`` defaults to min(P0a, P0b) of the config).
PARAMETERS = table(
    CONFIG_FILE,
    LOOP_MODE.with_default("realtime"),
    REALTIME_PRIORITY,
    RECEPTION_PRIORITY,
    Param("command_timeout_s", "float", DEFAULT_COMMAND_TIMEOUT_S,
          "[s] a held command older than this (its stamp vs. the sample a step starts "
          "from) puts the valves in the safe state (delta_p = 0, nominal pressures)",
          range=(1e-6, 10.0)),
    Param("delta_p_limit_bar", "float[]", [0.0],
          "[bar] per joint (hip, knee): |delta_p| above this is clipped (and counted); "
          "default min(P0a, P0b) of the config, so no muscle pressure goes negative",
          range=(0.0, 100.0)),
    Param("diagnostics_decimation", "int", 1,
          "publish plant_diagnostics every N samples (0 = never)", range=(0, 1_000_000)),
    Param("effort_decimation", "int", 1,
          "realtime: joint_states carries effort (actuator torque, a second evaluation of "
          "the muscle model) on every N-th sample and an empty effort on the others "
          "(1 = every sample, 0 = never); lockstep always carries it", range=(0, 1_000_000)),
    DIAGNOSTICS_PERIOD_S,
    QOS_DEPTH,
    INPUT_RELIABILITY,
    WRITER_DEPTH,
    Param("duration_s", "float", 0.0,
          "[s] stop after the sample at this time and exit (0 = run until shut down)",
          range=(0.0, 1e9)),
    Param("wait_for_subscribers", "int", 0,
          "before the first sample, wait until joint_states has this many subscribers "
          "(lockstep also waits for a valve_command publisher)", range=(0, 1000)),
    Param("wait_for_recorder", "str", "",
          "before the first sample, wait until the node of this name (a recorder) "
          "subscribes to every topic of the run (joint_states, valve_command, "
          "controller_state, plant_diagnostics, reference, /diagnostics); '' = do not wait"),
    Param("wait_for_first_command", "bool", False,
          "realtime: after the first sample, wait (at most wait_timeout_s) for the command "
          "that answers it before the next one, so that the controller starts with its "
          "reference (the reference takes its epoch from that sample); the leg is stepped "
          "over the periods waited, unpublished, under the usual command rules"),
    Param("start_delay_s", "float", 0.0,
          "[s, wall] after the peers are there, wait this long before the first sample (so "
          "that a recorder that has just subscribed is ready for the stream)",
          range=(0.0, 60.0)),
    Param("wait_timeout_s", "float", 30.0,
          "[s] give up waiting for subscribers after this and start anyway (0 = wait "
          "forever)", range=(0.0, 1e6)),
    Param("final_ack_timeout_s", "float", 5.0,
          "[s, wall] after duration_s, wait up to this long for every subscriber to "
          "acknowledge the samples before exiting (a slow recorder loses none)",
          range=(0.0, 600.0)),
    Param("lockstep_wait_s", "float", 2.0,
          "[s, wall] lockstep: how long to wait for the command of the last sample before "
          "stepping anyway under the command timeout rules", range=(0.001, 1e6)),
    Param("lockstep_republish_s", "float", 0.1,
          "[s, wall] lockstep: while waiting, re-publish the last sample this often (a node "
          "that joined late gets it)", range=(0.001, 1e6)),
    Param("command_wait_s", "float", 0.0003,
          "[s] realtime: wait up to this long past a deadline for the command that answers "
          "the last sample before stepping with the held one (the simulated rig has no "
          "computational delay, as in the offline loop; a bridge has none of this)",
          range=(0.0, 0.01)),
    Param("max_catchup_ticks", "int", 20,
          "realtime: when the loop is this many periods late, step the leg over the lost "
          "periods without publishing them instead of catching up in a burst of samples "
          "(counted as resyncs)", range=(1, 1_000_000)),
)


class PlantNode(Node):
    """The simulated rig node; ``run()`` is its loop (call it from the main thread while an
    executor spins the node elsewhere)."""

    def __init__(self, node_name: str = "plant", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._warn = Throttled(self.get_logger())
        # The config first: the clip limits default to its nominal pressures.
        config_file = declare_parameters(self, (CONFIG_FILE,))["config_file"]
        self.config = load_experiment_config(self, config_file)
        self.plant = Plant(self.config)
        self.plant.warm_up()   # the first sample goes out on time, not after loading code
        self.joint_names = tuple(self.plant.joint_names)
        limits = default_delta_p_limits(self.plant.model_config.nominal_pressure_bar,
                                        self.joint_names)
        p = declare_parameters(self, [row.with_default(limits)
                                      if row.name == "delta_p_limit_bar" else row
                                      for row in PARAMETERS if row is not CONFIG_FILE])
        vars(self).update(p)   # every parameter, an attribute of its name
        self.realtime_priority = apply_realtime_priority(
            self, p["realtime_priority"], p["reception_priority"], self.mode == "realtime")
        self.delta_p_limit_bar = list(p["delta_p_limit_bar"])
        self.gate = CommandGate(self.joint_names, self.delta_p_limit_bar,
                                self.command_timeout_s)
        # Lockstep always carries effort (its bag must equal exo simulate's).
        self.effort_decimation = p["effort_decimation"] if self.mode == "realtime" else 1

        # Timing: one published sample per control period, integrated in whole model steps.
        sample_s = self.config.controller.sample_time_s
        self.dt_ns = seconds_to_ns(sample_s)
        self.substeps = max(1, int(round(sample_s / self.plant.step_s)))
        self._end_tick = (int(round(self.duration_s * NS_PER_S / self.dt_ns))
                          if self.duration_s > 0.0 else -1)

        kept = stream_qos(max(self.qos_depth, self.writer_depth))
        self._js_pub = self.create_publisher(JointState, JOINT_STATES, kept)
        self._diag_pub = self.create_publisher(PlantDiagnostics, PLANT_DIAGNOSTICS, kept)
        self._clock_pub = (self.create_publisher(ClockMsg, CLOCK, stream_qos(self.qos_depth))
                           if self.mode == "lockstep" else None)
        self._cmd_sub = self.create_subscription(
            ValveCommand, VALVE_COMMAND, self._on_command,
            loop_input_qos(self.input_reliability, self.qos_depth, self.mode == "lockstep"),
            raw=True)
        self._reset_srv = self.create_service(Trigger, "~/reset", self._on_reset)
        self._status_pub, self._publish_status = diagnostics_timer(
            self, self.diagnostics_period_s, self._statuses)

        # The streams are published as CDR bytes written into fixed layouts (exo_rig.codec).
        self._js_layout = flat_layout("sensor_msgs/msg/JointState", self.joint_names)
        self._js_layout_no_effort = flat_layout("sensor_msgs/msg/JointState", self.joint_names, effort=0)
        self._pd_layout = flat_layout("exo_msgs/msg/PlantDiagnostics", self.joint_names)
        self._js_bytes = self._clock_bytes = b""

        # The held command is gate.held: (stamp_ns, ΔP per joint in plant order) or None,
        # replaced whole by the executor thread.
        self._awaited_ns = -1          # stamp whose command the loop waits for
        self._cmd_event = threading.Event()
        self._reset_requested = False
        self._stop = threading.Event()

        # Loop state (main thread).
        self.tick = -1                 # index of the last published sample
        self.stamp_ns = -1             # its stamp
        self.applied = (0.0,) * len(self.joint_names)   # ΔP applied over the last step

        # Counters (read by the diagnostics timer; ints under the GIL).
        self.counts = dict.fromkeys((
            "ticks", "ticks_fresh_command", "ticks_held_command", "ticks_safe", "overruns",
            "resyncs", "resets", "lockstep_timeouts", "ticks_waited_for_command",
            "periods_unpublished", "samples_published"), 0)
        self._late_max_ns = 0            # worst lateness of the loop over the run
        self._publish_max_ns = 0         # longest joint_states publish call over the run
        self._gc: GcPauses | None = None   # installed when the loop starts
        self._publish_times: list = []
        self._round_trips: list = []     # sample published -> its command received [ns]
        self._publish_delays: list = []  # realtime: sample published - its deadline [ns]
        self._published_at = 0
        self._status_last = (time.monotonic_ns(), 0)
        self.get_logger().info(
            f"{self.mode} plant: {len(self.joint_names)} joints, sample {sample_s * 1e3:g} ms "
            f"({self.substeps} x {self.plant.method} step), command timeout "
            f"{self.command_timeout_s * 1e3:g} ms, delta_p limit {self.delta_p_limit_bar} bar")

    # ------------------------------------------------------------------ commands (executor)

    def _on_command(self, data: bytes) -> None:
        """valve_command, taken raw: the gate reads the fields straight from the CDR bytes
        (rclpy's conversion to a message object costs more than the model step)."""
        gate = self.gate
        verdict = gate.offer_cdr(data, self.stamp_ns)
        if verdict.reason or verdict.clipped:
            gate.warn_verdict(verdict, self._warn)
        if not verdict.accepted:
            return
        t_ns = gate.held[0]
        if not verdict.late:
            self._round_trips.append(time.monotonic_ns() - self._published_at)
        if t_ns >= self._awaited_ns >= 0:
            self._cmd_event.set()

    def _on_reset(self, request, response):
        self._reset_requested = True
        q = self.config.experiment.initial_position_deg
        response.success = True
        response.message = (f"leg goes back to its initial state (hip {q.hip:g} deg, knee "
                            f"{q.knee:g} deg, at rest) at the next sample")
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ the loop (main thread)

    def stop(self) -> None:
        """Ask ``run()`` to return (from any thread)."""
        self._stop.set()
        self._cmd_event.set()

    def _running(self) -> bool:
        return not self._stop.is_set() and self.context.ok()

    def run(self) -> None:
        """The plant's loop; returns at shut-down, on ``stop()`` or after ``duration_s``."""
        if not self._wait_for_peers():
            return
        if self.start_delay_s > 0.0:
            self._stop.wait(self.start_delay_s)
        start_loop_thread(self.dt_ns)
        self._gc = GcPauses()
        if self.mode == "lockstep":
            self._run_lockstep()
        else:
            self._run_realtime()
        if not self._done():
            return
        # Reliable delivery repeats lost samples only while the writer exists: before the
        # plant exits, let every subscriber catch up (bounded by final_ack_timeout_s).
        deadline = time.monotonic() + self.final_ack_timeout_s
        for pub in filter(None, (self._js_pub, self._diag_pub, self._clock_pub, self._status_pub)):
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * NS_PER_S))):
                self.get_logger().warning(
                    f"{pub.topic_name}: not every subscriber acknowledged the last samples "
                    f"within {self.final_ack_timeout_s:g} s")

    def _missing_peers(self, need_subs: int, need_cmd: bool) -> list:
        """What the run still waits for before its first sample (empty: nothing)."""
        missing = []
        subs = self._js_pub.get_subscription_count()
        if subs < need_subs:
            missing.append(f"{subs}/{need_subs} joint_states subscribers")
        if need_cmd and self._cmd_sub.get_publisher_count() < 1:
            missing.append("no valve_command publisher (controller not active?)")
        name = self.wait_for_recorder
        unrecorded = [topic for topic in RIG_TOPICS if name and not any(
            info.node_name == name for info in self.get_subscriptions_info_by_topic(topic))]
        if unrecorded:
            missing.append(f"{name} not subscribed to {', '.join(unrecorded)}")
        return missing

    def _wait_for_peers(self) -> bool:
        need_cmd = self.mode == "lockstep" or self.wait_for_first_command
        deadline = time.monotonic() + self.wait_timeout_s if self.wait_timeout_s > 0 else None
        logged = False
        while self._running():
            if not (missing := self._missing_peers(self.wait_for_subscribers, need_cmd)):
                return True
            if deadline is not None and time.monotonic() > deadline:
                self.get_logger().warning(
                    f"starting after {self.wait_timeout_s:g} s without: {'; '.join(missing)}")
                return True
            if not logged:
                self.get_logger().info(
                    f"waiting for {self.wait_for_subscribers} joint_states subscriber(s)"
                    + (" and a valve_command publisher" if need_cmd else "")
                    + (f" and {self.wait_for_recorder} on every topic"
                       if self.wait_for_recorder else ""))
                logged = True
            time.sleep(0.01)
        return False

    def _await_first_command(self, deadline: int) -> int:
        """Realtime start: after the first sample (sent at ``deadline``), wait for the command
        answering it (at most wait_timeout_s), then step the leg over the periods that have
        gone by, unpublished (a start, not a stall: not counted), and send the next sample on
        the grid. Returns that sample's deadline."""
        t0 = self.stamp_ns
        limit = (time.monotonic_ns() + seconds_to_ns(self.wait_timeout_s)
                 if self.wait_timeout_s > 0 else None)
        while self._running():
            cmd = self.gate.held
            if cmd is not None and cmd[0] >= t0:
                break
            if limit is not None and time.monotonic_ns() > limit:
                self.get_logger().warning(
                    f"no valve_command answered the first sample within {self.wait_timeout_s:g} "
                    "s (controller not active, or without its reference?): running on")
                break
            self._cmd_event.wait(0.005)
            self._cmd_event.clear()
        dt = self.dt_ns
        self._step()
        self._prepare_sample(self.stamp_ns + dt)
        behind = max(0, (time.monotonic_ns() - deadline) // dt)
        deadline += dt
        if behind:
            self._step_unpublished(behind, stall=False)
            deadline += behind * dt
        sleep_until_ns(deadline)
        self._send_sample()
        return deadline

    def _choose_command(self):
        """ΔP for the step that starts from the last published sample (ZOH of the newest
        command, or the safe state), with the bookkeeping of the counters."""
        gate = self.gate
        counts = self.counts
        counts["ticks"] += 1
        was_safe = gate.safe_state
        dp = gate.select(self.stamp_ns)   # the timeout rule
        if not gate.safe_state:
            if was_safe:
                gate.warn_transition(self._warn, self.stamp_ns, entered=False)
            if gate.held[0] == self.stamp_ns:
                counts["ticks_fresh_command"] += 1
            else:
                counts["ticks_held_command"] += 1
            return dp
        counts["ticks_safe"] += 1
        if not was_safe:
            gate.warn_transition(self._warn, self.stamp_ns, entered=True)
        return dp

    def _step(self) -> None:
        """Step the model over one sample period (ZOH of the chosen command)."""
        dp = self._choose_command()
        if self._reset_requested:
            self._reset_requested = False
            self.plant.reset()
            self.counts["resets"] += 1
        else:
            plant = self.plant
            plant.step(*dp)
            for _ in range(self.substeps - 1):
                # Sample the encoder at every model step, as the offline loop does, so that
                # encoder noise draws stay in step with it.
                plant.measured_position()
                plant.step(*dp)
        self.applied = dp

    def _step_unpublished(self, periods: int, stall: bool = True) -> None:
        """Step the leg over ``periods`` sample periods after the prepared (unsent) sample under
        the rule of every tick, publishing none of them, then prepare the sample at the end. A
        replay of the bag (ΔP held over the gap) then follows the leg exactly."""
        dt = self.dt_ns
        t_ns = self._next_t_ns
        if self._end_tick >= 0:  # not past the end of the run
            periods = min(periods, max(0, self._end_tick - self.tick - 1))
        if stall:
            self.counts["periods_unpublished"] += periods
        for _ in range(periods):
            self.stamp_ns = t_ns          # the age of the held command counts on unseen samples
            self.tick += 1                # sample indices stay t0 + tick·Ts (duration_s too)
            self._step()
            t_ns += dt
        self._prepare_sample(t_ns)

    def _prepare_sample(self, t_ns: int) -> None:
        """Encode the current state as the sample at ``t_ns``."""
        plant = self.plant
        k = self.tick + 1
        self._next_t_ns = t_ns
        # Forces, pressures and torques are a second evaluation of the muscle model: only
        # for the samples that carry them (effort_decimation, diagnostics_decimation).
        dec, edec = self.diagnostics_decimation, self.effort_decimation
        with_diag = dec > 0 and k % dec == 0
        with_effort = edec > 0 and k % edec == 0
        d = plant.diagnostics() if with_diag or with_effort else None
        if with_effort:
            self._next_js = self._js_layout.encode(t_ns, plant.measured_position(), plant.dq,
                                                   d["effort_n_m"])
        else:
            self._next_js = self._js_layout_no_effort.encode(t_ns, plant.measured_position(),
                                                             plant.dq, ())
        self._next_pd = self._pd_layout.encode(
            t_ns, self.applied, d["pressure_a_bar"], d["pressure_b_bar"], d["force_a_n"],
            d["force_b_n"], d["effort_n_m"], d["stop_torque_n_m"], self.gate.safe_state) \
            if with_diag else None

    def _send_sample(self) -> None:
        t_ns = self._next_t_ns
        self._cmd_event.clear()
        self._awaited_ns = t_ns      # the command the next step waits for
        self.tick += 1
        self.stamp_ns = t_ns
        self.counts["samples_published"] += 1
        if self._clock_pub is not None:
            self._clock_bytes = _CLOCK.pack(CDR_LE, *divmod(t_ns, NS_PER_S))
            self._clock_pub.publish(self._clock_bytes)
        self._js_bytes = self._next_js
        before = time.monotonic_ns()
        self._js_pub.publish(self._js_bytes)
        self._published_at = after = time.monotonic_ns()
        if after - before > self._publish_max_ns:  # noqa: PLR1730 - cheaper than max()
            # The middleware can block a writer (a full history waiting for a reader's
            # acknowledgement): measured, because it stops the loop.
            self._publish_max_ns = after - before
        self._publish_times.append(self._published_at)
        if self._next_pd is not None:
            self._diag_pub.publish(self._next_pd)

    def _done(self) -> bool:
        return 0 <= self._end_tick <= self.tick

    def _run_realtime(self) -> None:
        """docs/TOPICS.md's real-time loop: the model is stepped as soon as the command that
        answers sample k is there, so that only the publication is left for the deadline."""
        dt = self.dt_ns
        deadline = time.monotonic_ns() + dt
        offset = self.get_clock().now().nanoseconds - time.monotonic_ns()
        self._prepare_sample(deadline + offset)
        sleep_until_ns(deadline)
        self._send_sample()
        if self.wait_for_first_command:
            deadline = self._await_first_command(deadline)
        max_late = self.max_catchup_ticks * dt
        wait_ns = seconds_to_ns(self.command_wait_s)
        event, gate = self._cmd_event, self.gate
        while self._running() and not self._done():
            deadline += dt
            # Wait past the deadline only while a controller is answering (in the safe state
            # there is nothing to wait for) and the loop is on time (when it is behind, it
            # catches up first).
            give_up = deadline + (wait_ns if not gate.safe_state
                                  and time.monotonic_ns() < deadline else 0)
            cmd = gate.held
            while cmd is None or cmd[0] < self.stamp_ns:
                remaining = give_up - time.monotonic_ns()
                if remaining <= 0:
                    break
                event.wait(remaining / NS_PER_S)
                event.clear()
                cmd = gate.held
            if cmd is not None and cmd[0] >= self.stamp_ns and \
                    time.monotonic_ns() > deadline:
                self.counts["ticks_waited_for_command"] += 1
            self._step()
            self._prepare_sample(self.stamp_ns + dt)
            sleep_until_ns(deadline)
            late = time.monotonic_ns() - deadline
            if late > self._late_max_ns:  # noqa: PLR1730 - a compare is cheaper than max()
                self._late_max_ns = late
            if late > max_late:
                # Far behind (a stall): no burst of stale samples; the leg moves on over the
                # lost periods unseen, as a physical one would.
                skipped = late // dt
                deadline += skipped * dt
                self._step_unpublished(skipped)
                self.counts["resyncs"] += 1
                self._warn("resync", f"loop {late / 1e6:.1f} ms late: {skipped} periods "
                                     "stepped without publishing")
            self._send_sample()
            delay = self._published_at - deadline
            self._publish_delays.append(delay)
            if delay > dt:
                self.counts["overruns"] += 1   # the sample went out a period late or more
        if self._done():
            sleep_until_ns(deadline + dt)  # let the last command arrive (for the bag)
            self.get_logger().info(f"duration {self.duration_s:g} s reached: stopping")
            self._publish_status()  # the run's final counters, for the bag
            c = self.counts
            self.get_logger().info(
                f"run: {self.tick + 1} samples, {c['ticks_fresh_command']} fresh-command ticks "
                f"({100.0 * c['ticks_fresh_command'] / max(1, c['ticks']):.2f} %), "
                f"{self.gate.counts['safe_state_entries']} safe-state entries, {c['resyncs']} stalls "
                f"({c['periods_unpublished']} periods stepped unpublished), worst lateness "
                f"{self._late_max_ns / 1e6:.1f} ms, {c['overruns']} overruns, longest publish "
                f"{self._publish_max_ns / 1e6:.1f} ms, longest garbage collection "
                f"{self._gc.max_ns / 1e6:.1f} ms ({self._gc.collections} collections)")

    def _run_lockstep(self) -> None:
        wait_ns = seconds_to_ns(self.lockstep_wait_s)
        republish_s = self.lockstep_republish_s
        self._prepare_sample(0)
        self._send_sample()
        while self._running():
            # Wait for the command that answers the last sample.
            give_up = time.monotonic_ns() + wait_ns
            while self._running():
                cmd = self.gate.held
                if cmd is not None and cmd[0] >= self.stamp_ns:
                    break
                if self._cmd_event.wait(republish_s):
                    self._cmd_event.clear()
                    continue
                if time.monotonic_ns() > give_up:
                    self.counts["lockstep_timeouts"] += 1
                    self._warn("lockstep_timeout",
                               f"lockstep: no command for t = {self.stamp_ns / 1e9:.4f} s "
                               f"after {self.lockstep_wait_s:g} s; stepping on")
                    break
                if self._clock_pub is not None:
                    self._clock_pub.publish(self._clock_bytes)
                self._js_pub.publish(self._js_bytes)
            if not self._running() or self._done():
                break
            self._step()   # over one sample period, then the next sample
            self._prepare_sample(self.stamp_ns + self.dt_ns)
            self._send_sample()
        if self._done():
            self.get_logger().info(f"duration {self.duration_s:g} s reached: stopping")

    # ------------------------------------------------------------------ /diagnostics

    def _statuses(self) -> list:
        now = time.monotonic_ns()
        last_time, last_ticks = self._status_last
        ticks = self.tick
        self._status_last = (now, ticks)
        times, self._publish_times = self._publish_times, []
        trips, self._round_trips = self._round_trips, []
        rt50, rt99 = percentiles(trips, (50, 99))
        delays, self._publish_delays = self._publish_delays, []
        d50, d99, dmax = percentiles(delays, (50, 99, 100))
        periods = [(b - a) / 1e6 for a, b in zip(times, times[1:])]
        p50, p99, pmax = percentiles(periods, (50, 99, 100))
        rate = (ticks - last_ticks) / ((now - last_time) / NS_PER_S) if now > last_time else 0.0
        c = self.counts
        loop_values = {
            "mode": self.mode, "sample_time_ms": self.dt_ns / 1e6,
            "rate_hz": rate, "period_p50_ms": p50, "period_p99_ms": p99, "period_max_ms": pmax,
            "publish_delay_p50_ms": d50 / 1e6, "publish_delay_p99_ms": d99 / 1e6,
            "publish_delay_max_ms": dmax / 1e6,
            "samples": ticks + 1,
            **{key: c[key] for key in ("overruns", "resyncs", "periods_unpublished",
                                       "samples_published", "resets", "lockstep_timeouts")},
            "loop_lateness_max_ms": self._late_max_ns / 1e6,
            "publish_max_ms": self._publish_max_ns / 1e6,
            "gc_collections": self._gc.collections if self._gc else 0,
            "gc_pause_max_ms": self._gc.max_ns / 1e6 if self._gc else 0.0,
            "sim_time_s": max(0, self.stamp_ns) / 1e9 if self.mode == "lockstep" else "",
        }
        cmd_level, cmd_msg, cmd_values = command_diagnostics(self.gate, self.gate.safe_state)
        cmd_values.update({
            "delta_p_applied_bar": list(self.applied),
            "round_trip_p50_ms": rt50 / 1e6, "round_trip_p99_ms": rt99 / 1e6,
            "ticks_fresh_command_pct": 100.0 * c["ticks_fresh_command"] / max(1, c["ticks"]),
            **{key: c[key] for key in ("ticks_held_command", "ticks_safe",
                                       "ticks_waited_for_command")},
        })
        name = self.get_fully_qualified_name()
        if ticks < 0:
            loop_level, loop_msg = WARN, "waiting to start"
        elif self.mode == "realtime" and rate < 0.95 * NS_PER_S / self.dt_ns:
            loop_level, loop_msg = WARN, f"loop slow: {rate:.0f} Hz"
        else:
            loop_level, loop_msg = OK, f"{rate:.0f} Hz"
        return [diagnostic_status(f"{name}: loop", "exo_sim", loop_level, loop_msg, loop_values),
                diagnostic_status(f"{name}: valve commands", "exo_sim", cmd_level, cmd_msg,
                                  cmd_values)]


def main(args=None) -> None:
    sys.exit(run_node(PlantNode, args, own_loop=True))


if __name__ == "__main__":
    main()
