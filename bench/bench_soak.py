#!/usr/bin/env python3
"""Soak benchmark: the rig's node graph for N minutes with ROS participants coming and going,
judged against the bare rclpy floor measured before and after it in the same run.

Parts, in order:

1. floor (before): a bare rclpy ping-pong. A deadline loop publishes a JointState (CDR bytes,
   as the plant does) every 0.5 ms on ``joint_states`` and waits on a ``threading.Event``
   for its echo (the EventsExecutor spins in a second thread, as in the plant); an echo node
   (named ``controller``) answers each sample at once on ``valve_command``. Same scheduling
   as plant and controller in the graph.
2. the graph as ``make run`` starts it (``scripts/run_rig.sh``: recorder, reference,
   controller, plant) for ``--minutes``.
3. floor (after), as 1.

During all three a probe starts a new ROS participant every ``--probe-period`` seconds: it
subscribes to ``/joint_states``, takes one message, reads the ``controller_type`` parameter of
``/controller`` and leaves (what ``ros2 topic echo --once`` and ``ros2 param get`` do).
``--cpu-hog`` adds one CPU-bound process at normal priority beside every part.

Printed and checked (from the graph's bag and the nodes' own counters):
- JointState rate (stamps in the bag) >= 1999 Hz;
- every sample the plant published and every command the controller published is in the bag;
- no gap in /joint_states or /valve_command stamps longer than max(20 ms, the floor's worst
  lateness + 10 ms);
- no safe-state entry unless the floor itself stalled past the 20 ms command timeout;
- ticks with a fresh command >= 97 % or within 2 points of the floor's share;
- CPU per node and in total <= 1.0 core; plant + controller <= 1.5 x the floor (loop + echo);
- RSS growth per node (from 30 s after the start to the end) <= 5 MiB;
- CPU steal of the machine (time the hypervisor gave to others) in each part, reported.

usage: python bench/bench_soak.py [--minutes 10] [--floor-s 30] [--cpu-hog] [--domain N]
                                  [--probe-period 5] [--no-probe] [--no-rt] [--out DIR]
                                  [--json FILE] [--strict]
Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a ROS domain of
the benchmark's own (default 19, never 0). --strict exits 1 when a check fails.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from _procs import children, stop_group

ROOT = Path(__file__).resolve().parents[1]
DT_NS = 500_000
COMMAND_TIMEOUT_MS = 20.0
PLANT_PRIORITY, CONTROLLER_PRIORITY = 50, 48   # as config/nodes.yaml


# ----------------------------------------------------------------------------- /proc


def cpu_seconds(pid: int) -> float:
    """Utime + stime of a process (all its threads) [s]."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def cpu_times() -> tuple:
    """(steal, total) jiffies of all CPUs since boot (/proc/stat)."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_pct(before: tuple, after: tuple) -> float:
    return 100.0 * (after[0] - before[0]) / max(1, after[1] - before[1])


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


class Watched:
    """CPU and RSS of one process, sampled once a second."""

    def __init__(self, name: str, pid: int) -> None:
        self.name, self.pid = name, pid
        self.samples = []   # (monotonic s, cpu s, rss MiB)

    def sample(self) -> None:
        try:
            self.samples.append((time.monotonic(), cpu_seconds(self.pid), rss_mib(self.pid)))
        except OSError:
            pass

    def figures(self, warmup_s: float) -> dict:
        s = self.samples
        if len(s) < 2:
            return {}
        start = next((x for x in s if x[0] - s[0][0] >= warmup_s), s[0])
        end = s[-1]
        span = max(1e-9, end[0] - start[0])
        return {"cpu_pct": 100.0 * (end[1] - start[1]) / span,
                "rss_start_mib": start[2], "rss_end_mib": end[2],
                "rss_growth_mib": end[2] - start[2], "span_s": span}


# ----------------------------------------------------------------------------- child roles


def ros_setup() -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    assert os.environ.get("ROS_DOMAIN_ID", "0") != "0"


def set_fifo(priority: int) -> None:
    if priority > 0:
        try:
            for tid in os.listdir("/proc/self/task"):
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass


def role_floor_loop(seconds: float, priority: int) -> None:
    """The floor's loop side: one JointState every 0.5 ms on absolute deadlines, waits for
    its echo; prints its figures as JSON."""
    import rclpy
    from sensor_msgs.msg import JointState

    from exo_msgs.msg import ValveCommand
    from exo_rig.codec import flat_layout
    from exo_rig.contract import JOINT_NAMES
    from exo_rig.nodes import close_executor, make_executor, sleep_until_ns, spin_in_thread
    from exo_rig.qos import loop_input_qos, stream_qos
    ros_setup()
    rclpy.init()
    node = rclpy.create_node("floor_loop")
    set_fifo(priority)
    pub = node.create_publisher(JointState, "joint_states", stream_qos())
    event = threading.Event()
    echo = [-1, 0]   # stamp of the newest echo, its receive time

    def on_echo(data: bytes) -> None:
        echo[0] = int.from_bytes(data[4:8], "little", signed=True) * 10**9 + \
            int.from_bytes(data[8:12], "little")
        echo[1] = time.monotonic_ns()
        event.set()

    # The same input QoS as the plant's and the controller's (best effort), so that the
    # floor and the graph differ only by the work the graph does.
    node.create_subscription(ValveCommand, "valve_command", on_echo,
                             loop_input_qos("best_effort", 100), raw=True)
    executor = make_executor()
    executor.add_node(node)
    stop = threading.Event()
    thread = spin_in_thread(executor, stop=stop)
    layout = flat_layout("sensor_msgs/msg/JointState", JOINT_NAMES)
    give_up = time.monotonic() + 30.0
    while (pub.get_subscription_count() < 1 or node.count_publishers("valve_command") < 1) \
            and time.monotonic() < give_up:
        time.sleep(0.01)
    time.sleep(0.5)
    sys.setswitchinterval(min(sys.getswitchinterval(), 1e-4))  # as the plant
    offset = time.time_ns() - time.monotonic_ns()
    deadline = time.monotonic_ns() + DT_NS
    end = deadline + int(seconds * 1e9)
    ticks = fresh = 0
    lateness, trips = [], []
    worst_late = 0
    while rclpy.ok() and deadline < end:
        sleep_until_ns(deadline)
        now = time.monotonic_ns()
        late = now - deadline
        worst_late = max(worst_late, late)
        if late > 20 * DT_NS:   # a stall: skip the lost periods, as the plant does
            deadline += (late // DT_NS) * DT_NS
        stamp = deadline + offset
        event.clear()
        pub.publish(layout.encode(stamp, (0.1, 0.2), (0.0, 0.0), (0.0, 0.0)))
        sent = time.monotonic_ns()
        lateness.append(sent - deadline)
        ticks += 1
        nxt = deadline + DT_NS
        while echo[0] < stamp:
            remaining = nxt - time.monotonic_ns()
            if remaining <= 0 or not event.wait(remaining / 1e9):
                break
            event.clear()
        if echo[0] >= stamp:
            fresh += 1
            trips.append(echo[1] - sent)
        deadline = nxt
    stop.set()
    lateness.sort()
    trips.sort()

    def q(v, p):
        return v[min(len(v) - 1, int(p / 100 * len(v)))] / 1e6 if v else float("nan")

    print(json.dumps({"ticks": ticks, "fresh_pct": 100.0 * fresh / max(1, ticks),
                      "worst_lateness_ms": worst_late / 1e6,
                      "lateness_p50_ms": q(lateness, 50), "lateness_p99_ms": q(lateness, 99),
                      "round_trip_p50_ms": q(trips, 50), "round_trip_p99_ms": q(trips, 99),
                      "stalls_over_20ms": sum(1 for x in lateness if x > 20e6)}), flush=True)
    # the executor's thread joined before the interpreter ends (else: "terminate called
    # without an active exception", an abort after the result)
    close_executor(executor, thread, node)
    rclpy.try_shutdown()


def role_floor_echo(priority: int) -> None:
    """The floor's echo side: answers each JointState at once (named ``controller``, with a
    ``controller_type`` parameter, so that the probe does the same against it as against the
    graph)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from exo_msgs.msg import ValveCommand
    from exo_rig.nodes import spin
    from exo_rig.qos import loop_input_qos, stream_qos
    ros_setup()
    rclpy.init()
    node = rclpy.create_node("controller")
    node.declare_parameter("controller_type", "echo")
    set_fifo(priority)
    pub = node.create_publisher(ValveCommand, "valve_command", stream_qos())
    node.create_subscription(JointState, "joint_states", pub.publish,
                             loop_input_qos("best_effort", 1), raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    spin(executor)
    rclpy.try_shutdown()


def role_probe(timeout_s: float) -> None:
    """A short-lived participant: one /joint_states message, one controller parameter."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from exo_rig.qos import stream_qos
    ros_setup()
    t0 = time.monotonic()
    rclpy.init()
    node = rclpy.create_node(f"probe_{os.getpid()}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    got = []
    node.create_subscription(JointState, "/joint_states", got.append, stream_qos(10))
    client = node.create_client(GetParameters, "/controller/get_parameters")
    deadline = time.monotonic() + timeout_s
    while not got and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    t_msg = time.monotonic()
    value = None
    if client.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())):
        future = client.call_async(GetParameters.Request(names=["controller_type"]))
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if future.done() and future.result() is not None and future.result().values:
            value = future.result().values[0].string_value
    print(json.dumps({"message": bool(got), "message_s": t_msg - t0, "parameter": value,
                      "total_s": time.monotonic() - t0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def role_hog() -> None:
    signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
    x = 0
    while True:
        x += 1


# ----------------------------------------------------------------------------- orchestration


class Child:
    def __init__(self, name: str, args: list, env: dict, log: Path, capture: bool = False):
        self.name = name
        self.log = log
        self._out = open(log, "w")  # noqa: SIM115 - open for the child's lifetime, closed in stop()
        self.proc = subprocess.Popen(args, env=env, cwd=ROOT, start_new_session=True,
                                     stdout=subprocess.PIPE if capture else self._out,
                                     stderr=self._out, text=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 15.0) -> int:
        code = stop_group(self.proc, timeout)
        self._out.close()
        return code


def me(*args: str) -> list:
    return [sys.executable, str(Path(__file__).resolve()), *args]


PROBE_LIMIT_S = 30.0


class Prober(threading.Thread):
    """Starts a probe every ``period_s`` (each one on its own, however long the previous one
    takes) until stopped; keeps their results with their start times. A probe still running
    ``PROBE_LIMIT_S`` after its start is ended and counted as failed: starved probes at normal
    priority beside the real-time graph otherwise pile up (91 alive at once, load 110, in one
    10-minute soak), and a newcomer then meets dozens of participants on the user's domain."""

    def __init__(self, env: dict, period_s: float, logs: Path) -> None:
        super().__init__(daemon=True)
        self.env, self.period_s, self.logs = env, period_s, logs
        self.results = []
        self._halt = threading.Event()
        self._running = []   # (start unix s, Popen)

    def _collect(self, wait: bool, grace_s: float = 10.0) -> None:
        """Read the finished probes (with ``wait``: all of them, killing those still running
        ``grace_s`` from now: a probe can hang in its participant's teardown after it has
        printed its result, and a starved one may never get that far)."""
        give_up = time.monotonic() + grace_s
        for item in list(self._running):
            started, proc = item
            overdue = time.time() - started > PROBE_LIMIT_S
            if proc.poll() is None and not wait and not overdue:
                continue
            ended = proc.poll() is None and overdue and not wait
            timeout = max(0.1, give_up - time.monotonic())
            if ended:
                proc.send_signal(signal.SIGINT)   # SIGINT first: a killed participant leaves
                timeout = 2.0                     # its shared-memory files behind
            try:
                out, err = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            if ended:
                err += f"\nended: still running {PROBE_LIMIT_S:.0f} s after its start"
            try:
                result = json.loads(out.strip().splitlines()[-1])
            except (ValueError, IndexError):
                result = {"message": False, "parameter": None, "error": err[-300:]}
            result["started_unix_s"] = started
            self.results.append(result)
            self._running.remove(item)

    def run(self) -> None:
        while not self._halt.wait(self.period_s):
            proc = subprocess.Popen(me("--role", "probe"), env=self.env, text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            self._running.append((time.time(), proc))
            self._collect(wait=False)

    def stop(self) -> list:
        self._halt.set()
        self.join(timeout=10)
        self._collect(wait=True)
        return sorted(self.results, key=lambda r: r["started_unix_s"])


def probe_figures(results: list) -> dict:
    ok = [r for r in results if r.get("message") and r.get("parameter")]
    totals = sorted(r["total_s"] for r in results if "total_s" in r)
    return {"probes": len(results), "succeeded": len(ok),
            "total_s_median": totals[len(totals) // 2] if totals else None,
            "total_s_max": totals[-1] if totals else None, "each": results}


def run_floor(label: str, args, env: dict, logs: Path) -> dict:
    prio_loop = 0 if args.no_rt else PLANT_PRIORITY
    prio_echo = 0 if args.no_rt else CONTROLLER_PRIORITY
    print(f"[soak] floor ({label}): bare ping-pong, {args.floor_s:g} s", file=sys.stderr)
    echo = Child("floor_echo", me("--role", "floor-echo", "--priority", str(prio_echo)), env,
                 logs / f"floor_{label}_echo.log")
    loop = Child("floor_loop", me("--role", "floor-loop", "--priority", str(prio_loop),
                                  "--seconds", str(args.floor_s)), env,
                 logs / f"floor_{label}_loop.log", capture=True)
    prober = Prober(env, args.probe_period, logs) if not args.no_probe else None
    watched = [Watched("loop", loop.proc.pid), Watched("echo", echo.proc.pid)]
    steal0 = cpu_times()
    started = False
    while loop.alive():
        time.sleep(1.0)
        for w in watched:
            w.sample()
        if not started and prober is not None:
            prober.start()
            started = True
    steal1 = cpu_times()
    out = loop.proc.stdout.read()
    loop.stop()
    echo.stop()
    probes = prober.stop() if prober is not None else []
    try:
        result = json.loads(out.strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise SystemExit(f"bench_soak: the floor loop gave no result (log {loop.log})") from None
    cpu = {w.name: w.figures(3.0).get("cpu_pct", float("nan")) for w in watched}
    result.update({"cpu_pct": cpu, "cpu_steal_pct": steal_pct(steal0, steal1),
                   "probes": probe_figures(probes)})
    return result


def node_pids(rig_pid: int, names=("recorder", "reference", "controller", "plant"),
              timeout_s: float = 30.0) -> dict:
    """PIDs of the rig's nodes (children of run_rig.sh, found by command line)."""
    found = {}
    give_up = time.monotonic() + timeout_s
    keys = {"recorder": "recorder", "reference": "reference", "controller": "controller",
            "plant": "plant"}
    while len(found) < len(names) and time.monotonic() < give_up:
        for pid in children(rig_pid):
            line = cmdline(pid)
            for name in names:
                if name not in found and keys[name] in line.split("--ros-args")[0]:
                    found[name] = pid
        time.sleep(0.2)
    return found


def last_statuses(path: Path) -> dict:
    """The last /diagnostics key/values of each status name in the bag."""
    from exo_tools import bag
    last = {}
    with bag.BagReader(path) as reader:
        if "/diagnostics" not in reader.topics:
            return last
        for m in reader.messages(["/diagnostics"]):
            for status in m.message.status:
                last[status.name] = {kv.key: kv.value for kv in status.values}
    return last


def status_of(statuses: dict, prefix: str) -> dict:
    merged = {}
    for name, values in statuses.items():
        if name.startswith(prefix):
            merged.update(values)
    return merged


def gaps(t_ns) -> dict:
    import numpy as np
    t = np.unique(np.asarray(t_ns, dtype=np.int64))
    if t.size < 2:
        return {"count": int(t.size)}
    d = np.diff(t) / 1e6
    return {"count": int(t.size), "rate_hz": float((t.size - 1) / ((t[-1] - t[0]) / 1e9)),
            "max_gap_ms": float(d.max()), "gaps_over_20ms": int((d > 20.0).sum()),
            "gaps_over_2ms": int((d > 2.0).sum())}


def analyse_graph(bag_path: Path, config: str) -> dict:
    import numpy as np

    from exo_rig.contract import JOINT_NAMES
    from exo_tools import bag
    js = bag.read_joint_states(bag_path)
    vc = bag.read_valve_commands(bag_path)
    cs = bag.read_controller_state(bag_path)
    statuses = last_statuses(bag_path)
    plant = status_of(statuses, "/plant:")
    ctrl = status_of(statuses, "/controller:")
    out = {"joint_states": gaps(js.t_ns), "valve_command": gaps(vc.t_ns),
           "plant": plant, "controller": ctrl}
    # samples the plant published vs. in the bag (the plant's final status is its count)
    published = int(plant.get("samples_published", -1))
    out["joint_states"]["published_by_plant"] = published
    out["joint_states"]["missing_in_bag"] = published - int(js.t_ns.size) if published >= 0 \
        else None
    commands = int(ctrl.get("commands", -1))
    out["valve_command"]["published_by_controller"] = commands
    out["valve_command"]["missing_in_bag"] = commands - int(vc.t_ns.size) if commands >= 0 \
        else None
    if cs.t_ns.size:
        tracking = cs.mode == 1 if cs.mode.size else np.zeros(0, bool)
        err = np.degrees(np.abs(cs.reference - cs.position))
        if tracking.any():
            out["tracking_max_error_deg"] = {j: float(err[tracking, i].max())
                                             for i, j in enumerate(JOINT_NAMES)}
            out["tracking_rms_deg"] = {j: float(np.sqrt(np.mean(err[tracking, i] ** 2)))
                                       for i, j in enumerate(JOINT_NAMES)}
        modes = {int(m): int(n) for m, n in zip(*np.unique(cs.mode, return_counts=True))}
        out["controller_modes"] = modes
    return out


def run_graph(args, env: dict, out: Path, logs: Path) -> dict:
    seconds = args.minutes * 60.0
    print(f"[soak] graph: scripts/run_rig.sh --duration {seconds:g}", file=sys.stderr)
    cmd = ["bash", str(ROOT / "scripts" / "run_rig.sh"), "--duration", f"{seconds:g}",
           "--output", str(out / "graph"), "--no-summary"]
    if args.no_rt:
        cmd.append("--no-rt")
    if args.single_domain:
        cmd += ["--loop-domain", "off"]
    rig = Child("run_rig", cmd, env, logs / "run_rig.log")
    pids = node_pids(rig.proc.pid)
    watched = [Watched(n, p) for n, p in pids.items()]
    prober = Prober(env, args.probe_period, logs) if not args.no_probe else None
    steal0 = cpu_times()
    t0 = time.monotonic()
    if prober is not None:
        prober.start()
    while rig.alive():
        time.sleep(1.0)
        for w in watched:
            w.sample()
    steal1 = cpu_times()
    code = rig.stop()
    probes = prober.stop() if prober is not None else []
    result = {"run_rig_exit": code, "wall_s": time.monotonic() - t0,
              "cpu_steal_pct": steal_pct(steal0, steal1), "probes": probe_figures(probes),
              "nodes": {w.name: w.figures(30.0) for w in watched}}
    if not (out / "graph" / "metadata.yaml").exists():
        raise SystemExit(f"bench_soak: no finished bag (see {logs})")
    from exo_rig.nodes import default_config_file
    result.update(analyse_graph(out / "graph", args.config or default_config_file()))
    return result


def checks(report: dict) -> dict:
    g, floors = report["graph"], [report["floor_before"], report["floor_after"]]
    floor_worst = max(f["worst_lateness_ms"] for f in floors)
    floor_fresh = min(f["fresh_pct"] for f in floors)
    floor_cpu = min(f["cpu_pct"]["loop"] + f["cpu_pct"]["echo"] for f in floors)
    gap_limit = max(20.0, floor_worst + 10.0)
    nodes = g["nodes"]
    plant_ctrl = nodes.get("plant", {}).get("cpu_pct", float("nan")) + \
        nodes.get("controller", {}).get("cpu_pct", float("nan"))
    total = sum(n.get("cpu_pct", 0.0) for n in nodes.values())
    entries = int(g["plant"].get("safe_state_entries", -1))
    fresh = float(g["plant"].get("ticks_fresh_command_pct", "nan"))
    c = {
        "run_rig_exit==0": (g["run_rig_exit"], g["run_rig_exit"] == 0),
        "joint_state_rate_hz>=1999": (g["joint_states"].get("rate_hz", 0),
                                      g["joint_states"].get("rate_hz", 0) >= 1999.0),
        "joint_states_all_in_bag": (g["joint_states"].get("missing_in_bag"),
                                    g["joint_states"].get("missing_in_bag") == 0),
        "valve_command_all_in_bag": (g["valve_command"].get("missing_in_bag"),
                                     g["valve_command"].get("missing_in_bag") == 0),
        f"joint_states_max_gap_ms<={gap_limit:.1f}": (
            g["joint_states"].get("max_gap_ms"), g["joint_states"].get("max_gap_ms", 1e9)
            <= gap_limit),
        f"valve_command_max_gap_ms<={gap_limit:.1f}": (
            g["valve_command"].get("max_gap_ms"), g["valve_command"].get("max_gap_ms", 1e9)
            <= gap_limit),
        "safe_state_entries==0_unless_floor_stalled": (
            entries, entries == 0 or floor_worst > COMMAND_TIMEOUT_MS),
        f"fresh_pct>=97_or_floor-2({floor_fresh - 2:.1f})": (
            fresh, fresh >= 97.0 or fresh >= floor_fresh - 2.0),
        "cpu_per_node<=100%": ({k: round(v.get("cpu_pct", 0), 1) for k, v in nodes.items()},
                               all(v.get("cpu_pct", 0) <= 100.0 for v in nodes.values())),
        "cpu_total<=100%": (total, total <= 100.0),
        f"plant+controller<=1.5xfloor({1.5 * floor_cpu:.0f}%)": (plant_ctrl,
                                                                 plant_ctrl <= 1.5 * floor_cpu),
        "rss_growth_per_node<=5MiB": (
            {k: round(v.get("rss_growth_mib", 0), 2) for k, v in nodes.items()},
            all(v.get("rss_growth_mib", 0) <= 5.0 for v in nodes.values())),
    }
    return {k: {"value": v, "ok": bool(ok)} for k, (v, ok) in c.items()}


def print_report(r: dict) -> None:
    def floor_line(label, f):
        return (f"  floor {label:6s}: fresh {f['fresh_pct']:.2f} %, worst lateness "
                f"{f['worst_lateness_ms']:.1f} ms (p99 {f['lateness_p99_ms']:.3f}), round trip "
                f"p50 {f['round_trip_p50_ms']:.3f} / p99 {f['round_trip_p99_ms']:.3f} ms, CPU "
                f"loop {f['cpu_pct']['loop']:.0f} % + echo {f['cpu_pct']['echo']:.0f} %, steal "
                f"{f['cpu_steal_pct']:.2f} %, probes {f['probes']['succeeded']}/"
                f"{f['probes']['probes']}")
    g = r["graph"]
    print(f"bench_soak: {r['minutes']:g} min, domain {r['domain']}, "
          f"{'CPU hog beside, ' if r['cpu_hog'] else ''}"
          f"{'normal scheduling' if r['no_rt'] else 'real-time as config/nodes.yaml'}, "
          f"{'nodes on that domain' if r['single_domain'] else 'nodes on a loop domain'}, "
          f"load {r['loadavg_before'][0]:.2f} before")
    print(floor_line("before", r["floor_before"]))
    print(floor_line("after", r["floor_after"]))
    js, vc, p = g["joint_states"], g["valve_command"], g["plant"]
    print(f"  graph: JointState {js.get('rate_hz', 0):.2f} Hz, {js.get('count')} in the bag of "
          f"{js.get('published_by_plant')} published, max gap {js.get('max_gap_ms', 0):.2f} ms, "
          f"{js.get('gaps_over_20ms')} gaps > 20 ms")
    print(f"         ValveCommand {vc.get('count')} in the bag of "
          f"{vc.get('published_by_controller')} published, max gap {vc.get('max_gap_ms', 0):.2f} ms")
    print(f"         fresh ticks {p.get('ticks_fresh_command_pct')} %, safe-state entries "
          f"{p.get('safe_state_entries')}, overruns {p.get('overruns')}, resyncs "
          f"{p.get('resyncs')}, periods stepped unpublished {p.get('periods_unpublished', '?')}, "
          f"worst lateness {p.get('loop_lateness_max_ms', '?')} ms")
    print(f"         tracking max error {g.get('tracking_max_error_deg')}, RMS "
          f"{g.get('tracking_rms_deg')} deg")
    print("         CPU / RSS growth: " + ", ".join(
        f"{k} {v.get('cpu_pct', 0):.0f} % / {v.get('rss_growth_mib', 0):+.1f} MiB"
        for k, v in g["nodes"].items()))
    print(f"         CPU steal {g['cpu_steal_pct']:.2f} %, probes {g['probes']['succeeded']}/"
          f"{g['probes']['probes']} (median {g['probes']['total_s_median']} s)")
    for name, c in r["checks"].items():
        print(f"  check {name}: {c['value']} {'ok' if c['ok'] else 'FAILED'}")
    print(f"out: {r['out']}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0, help="graph run [min] (default 10)")
    p.add_argument("--floor-s", type=float, default=30.0,
                   help="each floor measurement [s] (default 30)")
    p.add_argument("--cpu-hog", action="store_true",
                   help="one CPU-bound process at normal priority beside every part")
    p.add_argument("--domain", type=int, default=19, help="ROS_DOMAIN_ID (1-101; default 19)")
    p.add_argument("--probe-period", type=float, default=5.0, help="[s] (default 5)")
    p.add_argument("--no-probe", action="store_true", help="no participants coming and going")
    p.add_argument("--no-rt", action="store_true", help="normal scheduling for every node")
    p.add_argument("--single-domain", action="store_true",
                   help="the rig's nodes on --domain itself, with the probes (run_rig.sh "
                        "--loop-domain off); by default they run on a loop domain and the "
                        "recorder shows them on --domain")
    p.add_argument("--config", help="experiment config (default: the installed default.yaml)")
    p.add_argument("--out", help="directory (default runs/bench_soak_<time>)")
    p.add_argument("--json", help="write the report as JSON to this file")
    p.add_argument("--strict", action="store_true", help="exit 1 when a check fails")
    p.add_argument("--role", choices=("floor-loop", "floor-echo", "probe", "hog"),
                   help=argparse.SUPPRESS)
    p.add_argument("--seconds", type=float, default=30.0, help=argparse.SUPPRESS)
    p.add_argument("--priority", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.role == "floor-loop":
        role_floor_loop(args.seconds, args.priority)
        return 0
    if args.role == "floor-echo":
        role_floor_echo(args.priority)
        return 0
    if args.role == "probe":
        role_probe(20.0)
        return 0
    if args.role == "hog":
        role_hog()
        return 0

    if not 1 <= args.domain <= 101:
        p.error("--domain must be 1-101 (0 is shared with other processes here)")
    try:
        import rclpy  # noqa: F401 - every part of the soak needs it
    except ImportError:
        p.error("rclpy is not importable: run it in the venv (source scripts/env.sh, or "
                ".venv/bin/python bench/bench_soak.py)")
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                           "AMENT_PREFIX_PATH")})
    out = Path(args.out or ROOT / "runs" / time.strftime("bench_soak_%Y%m%d_%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=False)
    logs = out / "logs"
    logs.mkdir()
    report = {"minutes": args.minutes, "domain": args.domain, "cpu_hog": args.cpu_hog,
              "no_rt": args.no_rt, "single_domain": args.single_domain,
              "loadavg_before": os.getloadavg(), "out": str(out)}
    hog = Child("hog", me("--role", "hog"), env, logs / "hog.log") if args.cpu_hog else None
    try:
        report["floor_before"] = run_floor("before", args, env, logs)
        report["graph"] = run_graph(args, env, out, logs)
        report["floor_after"] = run_floor("after", args, env, logs)
    finally:
        if hog is not None:
            hog.stop()
    report["loadavg_after"] = os.getloadavg()
    report["checks"] = checks(report)
    print_report(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=str))
    (out / "report.json").write_text(json.dumps(report, indent=1, default=str))
    return 1 if args.strict and not all(c["ok"] for c in report["checks"].values()) else 0


if __name__ == "__main__":
    sys.exit(main())
