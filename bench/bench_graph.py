#!/usr/bin/env python3
"""Benchmark of the rig's node graph in real time, beside a bare rclpy publisher loop.

One run, two parts, both recorded by the project's recorder (exo_tools.recorder_node), so
the figures come from the same bag files a real run leaves:

1. baseline: a bare rclpy publisher (own loop on absolute CLOCK_MONOTONIC deadlines)
   sending sensor_msgs/JointState at 2 kHz, nothing else;
2. the graph: plant (realtime), controller, reference and recorder, as scripts/run_rig.sh
   starts them, for the paper's 30 s experiment.

Reported: JointState rate (median of 1 s windows) and period p50/p99/max, as sent (the
publisher's source timestamps) and as received (the recorder's receive times); command
round trip p50/p99 (JointState sent by the plant -> its ValveCommand received, for the same
stamp); ticks with a fresh command (the plant stepped with the command computed from the
previous sample, from the plant's own counters); CPU per node (% of one core) and the CPU steal
of the virtual machine (host time taken from it: no priority inside helps); tracking RMS
from the bag against offline runs (`exo simulate`'s loop) of the same config with a loop
delay of 0 and 1 tick. Targets: median JointState rate >= 1990 Hz, >= 95 % fresh ticks.

usage: python bench/bench_graph.py [--duration 30] [--baseline 10] [--domain N]
                                   [--priority P] [--out DIR] [--json FILE] [--strict]
The nodes run with config/nodes.yaml, as scripts/run_rig.sh runs them (SCHED_FIFO for plant
and controller where permitted, recorder and reference under `chrt -f 40`); --priority P
overrides their realtime_priority (0 = normal scheduling for all four), --plant-param /
--controller-param add parameters. --strict exits 1 when a
target is missed. Discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), in a
ROS domain of the benchmark's own (default 77, never 0).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from _procs import stop_group

ROOT = Path(__file__).resolve().parents[1]
TARGET_RATE_HZ = 1990.0
TARGET_FRESH_PCT = 95.0

BARE_PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from sensor_msgs.msg import JointState
    from exo_rig.contract import set_stamp
    from exo_rig.nodes import sleep_until_ns
    from exo_rig.qos import stream_qos
    rclpy.init()
    node = rclpy.create_node("bare_publisher")
    pub = node.create_publisher(JointState, "joint_states", stream_qos())
    msg = JointState()
    msg.name = ["hip", "knee"]
    deadline = time.monotonic_ns() + 20 * 10**9
    while pub.get_subscription_count() < 1 and time.monotonic_ns() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)
    offset = time.time_ns() - time.monotonic_ns()
    t = time.monotonic_ns()
    end = t + int(float(sys.argv[1]) * 1e9)
    while rclpy.ok() and t < end:
        t += 500_000
        sleep_until_ns(t)
        set_stamp(msg.header.stamp, t + offset)
        msg.position = [0.1, 0.2]
        msg.velocity = [0.0, 0.0]
        msg.effort = [0.0, 0.0]
        pub.publish(msg)
    time.sleep(0.5)
""")


def cpu_seconds(pid: int) -> float:
    """Utime + stime of a process (all its threads) in seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_times() -> tuple:
    """(steal, total) jiffies of all CPUs since boot, from /proc/stat. Steal is time the
    hypervisor ran something else while this virtual machine wanted the CPU: no scheduling
    policy inside the machine protects the 2 kHz loop from it, so the report states it."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    steal = fields[7] if len(fields) > 7 else 0
    return steal, sum(fields[:8])


class Node:
    def __init__(self, name: str, args: list, env: dict, log_dir: Path):
        self.name = name
        self.log = log_dir / f"{name}.log"
        with open(self.log, "w") as out:
            self.proc = subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT,
                                         start_new_session=True, cwd=ROOT)
        self.cpu0 = self.t0 = None

    def mark(self) -> None:
        self.cpu0, self.t0 = cpu_seconds(self.proc.pid), time.monotonic()

    def cpu_pct(self) -> float:
        return 100.0 * (cpu_seconds(self.proc.pid) - self.cpu0) / (time.monotonic() - self.t0)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 15.0) -> int:
        return stop_group(self.proc, timeout)


def extra(assignments) -> list:
    """-p NAME:=VALUE for each NAME:=VALUE given on the command line."""
    return [x for a in assignments or () for x in ("-p", a)]


def module(name: str, *ros_args: str) -> list:
    return [sys.executable, "-m", name, "--ros-args", *ros_args]


def percentiles(values, qs=(50, 99, 100)):
    import numpy as np
    if len(values) == 0:
        return [float("nan")] * len(qs)
    return [float(x) for x in np.percentile(values, qs)]


def stream_figures(t_ns) -> dict:
    """Rate (median of 1 s windows) and period percentiles of a sorted time series [ns]."""
    import numpy as np
    t = np.asarray(t_ns, dtype=np.int64)
    if t.size < 3:
        return {"messages": int(t.size)}
    period_ms = np.diff(t) / 1e6
    edges = np.arange(t[0], t[-1], 1_000_000_000)
    counts = np.histogram(t, bins=edges)[0] if edges.size > 2 else np.array([t.size])
    p50, p99, pmax = percentiles(period_ms)
    return {"messages": int(t.size), "rate_median_hz": float(np.median(counts)),
            "rate_mean_hz": float((t.size - 1) / ((t[-1] - t[0]) / 1e9)),
            "period_p50_ms": p50, "period_p99_ms": p99, "period_max_ms": pmax}


def plant_statuses(path: Path):
    """The plant's /diagnostics from the bag: (its last 'valve commands' and 'loop' key/values
    merged by status, and the per-second 'valve commands' key/values)."""
    from exo_tools import bag
    last, seconds = {}, []
    with bag.BagReader(path) as reader:
        if "/diagnostics" not in reader.topics:
            return last, seconds
        for m in reader.messages(["/diagnostics"]):
            for status in m.message.status:
                if status.name.startswith("/plant:"):
                    values = {kv.key: kv.value for kv in status.values}
                    kind = status.name.split(": ", 1)[1]
                    last[kind] = values
                    if kind == "valve commands":
                        seconds.append(values)
    return last, seconds


def analyse_graph(path: Path, config: str, plant_counters: dict, plant_seconds: list) -> dict:
    import numpy as np

    from exo_rig.config import load_config
    from exo_tools import bag
    from exo_tools.metrics import tracking_metrics
    from exo_tools.simulate import run_closed_loop

    js = bag.read_joint_states(path)
    vc = bag.read_valve_commands(path)
    cs = bag.read_controller_state(path)
    sent = stream_figures(np.sort(js.publish_time_ns))
    received = stream_figures(np.sort(js.log_time_ns))
    # answer latency: JointState sent by the plant -> the ValveCommand answering it sent by
    # the controller (both source timestamps, so the recorder's own delays do not count);
    # the full round trip back into the plant comes from the plant's /diagnostics.
    sent_at = dict(zip(js.t_ns.tolist(), js.publish_time_ns.tolist()))
    answer = [(p - sent_at[t]) / 1e6 for t, p in zip(vc.t_ns.tolist(), vc.publish_time_ns.tolist())
              if t in sent_at]
    a50, a99, amax = percentiles(answer)
    answered = len(set(vc.t_ns.tolist()) & set(sent_at)) / max(1, len(sent_at))
    rt50 = [float(v["round_trip_p50_ms"]) for v in plant_seconds if "round_trip_p50_ms" in v]
    rt99 = [float(v["round_trip_p99_ms"]) for v in plant_seconds if "round_trip_p99_ms" in v]

    cfg = load_config(config)
    t0 = js.t_ns.min()
    t = (cs.t_ns - t0) / 1e9
    start = cfg.experiment.metric_start_s
    graph = tracking_metrics(t, cs.reference, cs.position, cs.delta_p, cs.saturated,
                             t_start_s=start)
    duration = float((js.t_ns.max() - t0) / 1e9)
    offline = {}
    for delay in (0, 1):
        r = run_closed_loop(cfg, duration_s=duration, loop_delay_ticks=delay)
        offline[delay] = tracking_metrics(r.t_s, r.q_ref_rad, r.q_rad, r.delta_p_applied_bar,
                                          r.saturated, t_start_s=start)
    commands = plant_counters.get("valve commands", {})
    fresh = float(commands.get("ticks_fresh_command_pct", "nan"))
    same = 0 if fresh >= 50.0 else 1
    return {
        "joint_states_sent": sent, "joint_states_received": received,
        "answer_latency_ms": {"p50": a50, "p99": a99, "max": amax,
                              "answered_fraction": answered},
        "round_trip_ms": {"p50_median_of_seconds": float(np.median(rt50)) if rt50 else None,
                          "p99_median_of_seconds": float(np.median(rt99)) if rt99 else None,
                          "p99_worst_second": max(rt99) if rt99 else None},
        "fresh_command_pct": fresh,
        "plant": {**plant_counters.get("loop", {}), **commands},
        "tracking_rms_deg": {
            "graph": {j: graph[j]["rms_error_deg"] for j in ("hip", "knee")},
            "offline_delay_0": {j: offline[0][j]["rms_error_deg"] for j in ("hip", "knee")},
            "offline_delay_1": {j: offline[1][j]["rms_error_deg"] for j in ("hip", "knee")},
            "same_delay_ticks": same,
            "graph_minus_offline_same_delay": {
                j: graph[j]["rms_error_deg"] - offline[same][j]["rms_error_deg"]
                for j in ("hip", "knee")},
            "window_start_s": start,
        },
    }


def run(args) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = str(args.domain or 77)   # its own, not the shell's: `make run` may be running
    if domain == "0":
        sys.exit("bench_graph: ROS domain 0 is shared with other processes here; use 1-101")
    env["ROS_DOMAIN_ID"] = domain
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                           "AMENT_PREFIX_PATH")})
    from exo_rig.nodes import default_config_file
    config = args.config or default_config_file()
    out = Path(args.out or ROOT / "runs" / time.strftime("bench_graph_%Y%m%d_%H%M%S"))
    out.mkdir(parents=True, exist_ok=False)
    logs = out / "logs"
    logs.mkdir()
    report = {"domain": int(domain), "config": config, "cpus": os.cpu_count(),
              "loadavg_before": os.getloadavg(), "priority": args.priority,
              "plant_params": args.plant_param or [],
              "controller_params": args.controller_param or []}

    # 1. baseline: a bare publisher loop, recorded the same way
    print(f"[bench] baseline: bare rclpy publisher loop, {args.baseline:g} s", file=sys.stderr)
    rec = Node("baseline_recorder", module("exo_tools.recorder_node", "-p",
               f"output:={out / 'baseline'}", "-p", "topics:=[/joint_states]"), env, logs)
    pub = Node("bare_publisher", [sys.executable, "-c", BARE_PUBLISHER, str(args.baseline)],
               env, logs)
    time.sleep(2.0)
    pub.mark()
    cpu = None
    while pub.alive():
        time.sleep(0.2)
        if time.monotonic() - pub.t0 > 0.8 * args.baseline and cpu is None:
            cpu = pub.cpu_pct()
    rec.stop()
    from exo_tools import bag
    base = bag.read_joint_states(out / "baseline")
    report["baseline"] = {"joint_states_sent": stream_figures(sorted(base.publish_time_ns)),
                          "joint_states_received": stream_figures(sorted(base.log_time_ns)),
                          "cpu_pct": {"bare_publisher": cpu}}

    # 2. the graph, as run_rig.sh starts it
    print(f"[bench] graph: plant, controller, reference, recorder; {args.duration:g} s",
          file=sys.stderr)
    params = ["--params-file", str(ROOT / "config" / "nodes.yaml"), "-p", f"config_file:={config}"]
    prio = [] if args.priority is None else ["-p", f"realtime_priority:={args.priority}"]
    # As run_rig.sh: with the control nodes on SCHED_FIFO, recorder and reference below them
    helper = ["chrt", "-f", "40"] if args.priority != 0 and subprocess.run(
        ["chrt", "-f", "40", "true"], capture_output=True).returncode == 0 else []
    report["helpers_chrt"] = " ".join(helper)
    nodes = [
        Node("recorder", helper + module("exo_tools.recorder_node", "-p",
                                         f"output:={out / 'graph'}"), env, logs),
        Node("reference", helper + module("exo_tools.reference_node", *params), env, logs),
        Node("controller", module("exo_control.controller_node", *params, *prio,
                                  *extra(args.controller_param)), env, logs),
        Node("plant", module("exo_sim.plant_node", *params, *prio, "-p",
                             f"duration_s:={args.duration}", "-p", "wait_for_subscribers:=3",
                             *extra(args.plant_param)), env, logs),
    ]
    plant = nodes[-1]
    started = time.monotonic()
    steal0 = cpu_times()
    marked = False
    cpu = {}
    died = None
    while plant.alive():
        time.sleep(0.2)
        for n in nodes:
            if not n.alive() and n is not plant:
                died = n.name
        if died:
            break
        if not marked and time.monotonic() - started > 4.0:
            for n in nodes:
                n.mark()
            marked = True
        if marked and "plant" not in cpu and time.monotonic() - plant.t0 > 0.8 * args.duration:
            cpu = {n.name: n.cpu_pct() for n in nodes}
    steal1 = cpu_times()
    report["cpu_steal_pct"] = 100.0 * (steal1[0] - steal0[0]) / max(1, steal1[1] - steal0[1])
    codes = {n.name: n.stop() for n in reversed(nodes)}
    report["exit_status"] = codes
    if died or codes["plant"] != 0:
        tail = (logs / f"{died or 'plant'}.log").read_text()[-2000:]
        raise SystemExit(f"bench_graph: {died or 'plant'} died (see {logs}):\n{tail}")
    counters, seconds = plant_statuses(out / "graph")
    report["graph"] = analyse_graph(out / "graph", config, counters, seconds)
    report["graph"]["cpu_pct"] = cpu
    report["loadavg_after"] = os.getloadavg()
    report["bags"] = {"baseline": str(out / "baseline"), "graph": str(out / "graph")}
    g = report["graph"]
    report["targets"] = {
        "joint_state_rate_median_hz": {"target": TARGET_RATE_HZ,
                                        "value": g["joint_states_received"].get("rate_median_hz"),
                                        "met": g["joint_states_received"].get("rate_median_hz", 0)
                                        >= TARGET_RATE_HZ},
        "fresh_command_pct": {"target": TARGET_FRESH_PCT, "value": g["fresh_command_pct"],
                              "met": g["fresh_command_pct"] >= TARGET_FRESH_PCT},
    }
    return report


def print_report(r: dict) -> None:
    def line(label, figures):
        return (f"  {label:28s} {figures.get('rate_median_hz', float('nan')):7.1f} Hz median  "
                f"period p50 {figures.get('period_p50_ms', float('nan')):.3f} / p99 "
                f"{figures.get('period_p99_ms', float('nan')):.3f} / max "
                f"{figures.get('period_max_ms', float('nan')):.3f} ms")
    b, g = r["baseline"], r["graph"]
    print(f"bench_graph: {r['cpus']} CPUs, load {r['loadavg_before'][0]:.2f} before, domain "
          f"{r['domain']}, realtime priority "
          f"{'as config/nodes.yaml' if r['priority'] is None else r['priority'] or 'off'}"
          + (f", plant {' '.join(r['plant_params'])}" if r['plant_params'] else ""))
    print("baseline (bare rclpy publisher loop, JointState 2 kHz):")
    print(line("sent", b["joint_states_sent"]))
    print(line("received", b["joint_states_received"]))
    print(f"  CPU bare publisher          {b['cpu_pct']['bare_publisher']:.0f} %")
    print("graph (plant, controller, reference, recorder; 30 s experiment, real time):")
    print(line("JointState sent", g["joint_states_sent"]))
    print(line("JointState received", g["joint_states_received"]))
    an, rt = g["answer_latency_ms"], g["round_trip_ms"]
    print(f"  answer latency (JS sent -> its command sent)  p50 {an['p50']:.3f} ms  p99 "
          f"{an['p99']:.3f} ms  max {an['max']:.3f} ms; answered {100 * an['answered_fraction']:.2f} %")
    print(f"  command round trip (plant: JS sent -> command received)  p50 "
          f"{rt['p50_median_of_seconds']:.3f} ms  p99 {rt['p99_median_of_seconds']:.3f} ms "
          f"(median of 1 s windows; worst second p99 {rt['p99_worst_second']:.3f} ms)")
    print(f"  ticks with a fresh command  {g['fresh_command_pct']:.2f} %  (plant: overruns "
          f"{g['plant'].get('overruns')}, resyncs {g['plant'].get('resyncs')}, safe-state entries "
          f"{g['plant'].get('safe_state_entries')}, late commands {g['plant'].get('commands_late')})")
    print("  CPU per node                " + ", ".join(f"{k} {v:.0f} %" for k, v in
                                                     g["cpu_pct"].items()))
    print(f"  CPU steal (hypervisor)      {r['cpu_steal_pct']:.1f} % of the machine's CPU time "
          "during the graph run")
    tr = g["tracking_rms_deg"]
    print(f"  tracking RMS from {tr['window_start_s']:g} s     graph hip {tr['graph']['hip']:.4f} "
          f"knee {tr['graph']['knee']:.4f} deg; offline delay 0: {tr['offline_delay_0']['hip']:.4f}"
          f" / {tr['offline_delay_0']['knee']:.4f}; delay 1: {tr['offline_delay_1']['hip']:.4f} / "
          f"{tr['offline_delay_1']['knee']:.4f}")
    for name, t in r["targets"].items():
        print(f"  target {name}: {t['value']:.2f} (>= {t['target']:g}) "
              f"{'met' if t['met'] else 'MISSED'}")
    print(f"bags: {r['bags']['baseline']}, {r['bags']['graph']}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=30.0, help="graph run [s] (default 30)")
    p.add_argument("--baseline", type=float, default=10.0, help="baseline run [s] (default 10)")
    p.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (1-101; default 77)")
    p.add_argument("--priority", type=int, default=None,
                   help="SCHED_FIFO priority of plant and controller (0 = normal scheduling; "
                        "default: config/nodes.yaml's realtime_priority)")
    p.add_argument("--config", help="experiment config (default: installed default.yaml)")
    p.add_argument("--out", help="directory for bags and logs (default runs/bench_graph_<time>)")
    p.add_argument("--plant-param", action="append", metavar="NAME:=VALUE",
                   help="extra plant parameter (repeatable), e.g. diagnostics_decimation:=10")
    p.add_argument("--controller-param", action="append", metavar="NAME:=VALUE",
                   help="extra controller parameter (repeatable)")
    p.add_argument("--json", help="write the report as JSON to this file")
    p.add_argument("--strict", action="store_true", help="exit 1 when a target is missed")
    args = p.parse_args()
    report = run(args)
    print_report(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=str))
    missed = [k for k, t in report["targets"].items() if not t["met"]]
    return 1 if (args.strict and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
