"""Benchmark of the live recorder: three 2 kHz topics from another process.

    python bench/bench_recorder.py [--duration 20] [--rate 2000] [--json] [--keep DIR]

A publisher process sends sensor_msgs/JointState, exo_msgs/ValveCommand and
exo_msgs/ControllerState (the rig's sizes: 2 joints) at --rate each, on absolute
deadlines, with header stamps t0 + k * period (k = sequence number). The recorder node
(`python -m exo_tools.recorder_node`) records them in a third process. At the end the
recorder gets SIGINT and the bag is read back with the fast loaders. Printed:

- messages/s received by the recorder (per topic and total) and the publisher's rate,
- lost messages per topic (sequence numbers from the stamps) and duplicates,
- the recorder's CPU use while the publisher ran (from /proc/<pid>/stat; 100 % = 1 core),
- the time to load a 30 s bag's joint states and valve commands with the fast path
  (read_joint_states + read_valve_commands; the recorded bag when --duration >= 30,
  else a 30 s bag written offline with BagWriter), target < 1 s.

The issue asks for a 60 s figure: run with --duration 60. Discovery stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in ROS domain 88 (override with --domain).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

TOPICS = ["/joint_states", "/valve_command", "/controller_state"]
T0_NS = 1_000_000_000_000  # stamps: T0 + k * period


def publisher_main(rate: float, duration: float) -> int:
    """The publisher process: waits for the recorder, publishes, prints JSON lines."""
    import rclpy
    from sensor_msgs.msg import JointState

    from exo_msgs.msg import ControllerState, ValveCommand

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pubs = [node.create_publisher(t, n, 100) for t, n in
            ((JointState, TOPICS[0]), (ValveCommand, TOPICS[1]), (ControllerState, TOPICS[2]))]
    deadline = time.monotonic() + 60
    while any(p.get_subscription_count() < 1 for p in pubs):
        if time.monotonic() > deadline:
            print(json.dumps({"error": "the recorder did not subscribe within 60 s"}), flush=True)
            return 1
        time.sleep(0.02)
    js, vc, cs = JointState(), ValveCommand(), ControllerState()
    js.name = vc.name = cs.name = ["hip", "knee"]
    cs.controller_type = "psmc"
    cs.mode = 1
    period_ns = int(round(1e9 / rate))
    n = int(round(duration * rate))
    print(json.dumps({"event": "start", "t": time.monotonic()}), flush=True)
    start = time.monotonic()
    t_next = start
    for k in range(n):
        stamp = T0_NS + k * period_ns
        sec, nsec = divmod(stamp, 1_000_000_000)
        a = (k % 1000) * 1e-3
        for m in (js, vc, cs):
            m.header.stamp.sec = sec
            m.header.stamp.nanosec = nsec
        js.position = [a, -a]
        js.velocity = [0.1, 0.2]
        js.effort = [1.5, -0.5]
        vc.delta_p = [a, -a]
        vc.pressure_a = [2.5 + a, 2.5 - a]
        vc.pressure_b = [2.5 - a, 2.5 + a]
        cs.reference = [a, 0.0]
        cs.position = [a, -a]
        cs.error = [0.0, a]
        cs.proxy_position = [a, 0.0]
        cs.sliding_variable = [0.0, 0.0]
        cs.saturated = [False, k % 2 == 0]
        cs.delta_p = [a, -a]
        pubs[0].publish(js)
        pubs[1].publish(vc)
        pubs[2].publish(cs)
        t_next += 1.0 / rate
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    end = time.monotonic()
    print(json.dumps({"event": "end", "t": end, "sent": n, "elapsed_s": end - start,
                      "rate_hz": n / (end - start)}), flush=True)
    time.sleep(1.0)  # let the reliable writers deliver the last samples
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _load_time(path: Path) -> float:
    from exo_tools import bag

    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        js = bag.read_joint_states(path)
        vc = bag.read_valve_commands(path)
        best = min(best, time.perf_counter() - t0)
        assert len(js) and len(vc)
    return best


def _synthetic_30s_bag(path: Path) -> None:
    from exo_tools import bag

    with bag.BagWriter(path) as w:
        w.add_standard_topics(TOPICS)
        for k in range(60_000):
            t = T0_NS + k * 500_000
            w.write(TOPICS[0], bag.joint_state_msg(t, ("hip", "knee"), (k * 1e-5, 0.0), (0.1, 0.2), (1.5, -0.5)), t)
            w.write(TOPICS[1], bag.valve_command_msg(t, ("hip", "knee"), (0.1, -0.1), (2.6, 2.4), (2.4, 2.6)), t)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of publishing (default 20)")
    parser.add_argument("--rate", type=float, default=2000.0, help="messages/s per topic (default 2000)")
    parser.add_argument("--domain", type=int, default=None, help="ROS domain (default 88)")
    parser.add_argument("--keep", type=Path, default=None, help="write the bag here and keep it")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:  # the child: the domain its parent chose, in the environment
        return publisher_main(args.rate, args.duration)
    # its own domain, not the shell's (`make run` may be running there); never 0
    domain = str(88 if args.domain is None else args.domain)
    if domain == "0":
        sys.exit("bench_recorder: ROS domain 0 is shared with other processes here; use 1-101")
    os.environ["ROS_DOMAIN_ID"] = domain

    from exo_tools import bag

    tmp = tempfile.TemporaryDirectory(prefix="bench_recorder_")
    out = args.keep if args.keep is not None else Path(tmp.name) / "bench"
    env = dict(os.environ)
    recorder = subprocess.Popen(
        [sys.executable, "-m", "exo_tools.recorder_node", "--ros-args", "-p", f"output:={out}",
         "-p", f"topics:=[{','.join(TOPICS)}]", "-p", "discovery_period_s:=0.2"],
        env=env, stderr=subprocess.PIPE, text=True)
    publisher = subprocess.Popen([sys.executable, __file__, "--publisher", "--rate", str(args.rate),
                                  "--duration", str(args.duration)], env=env, stdout=subprocess.PIPE, text=True)
    events = {}
    try:
        for line in publisher.stdout:
            ev = json.loads(line)
            if "error" in ev:
                raise SystemExit(f"bench_recorder: {ev['error']}")
            events[ev["event"]] = ev
            if ev["event"] == "start":
                cpu0, wall0 = _cpu_s(recorder.pid), time.monotonic()
            elif ev["event"] == "end":
                cpu1, wall1 = _cpu_s(recorder.pid), time.monotonic()
        publisher.wait(60)
    finally:
        if publisher.poll() is None:
            publisher.send_signal(signal.SIGINT)
            publisher.wait(10)
        recorder.send_signal(signal.SIGINT)
        try:
            _, err = recorder.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            recorder.kill()
            _, err = recorder.communicate()
    if recorder.returncode != 0:
        sys.stderr.write(err)
        raise SystemExit(f"bench_recorder: the recorder exited with {recorder.returncode}")
    end = events["end"]
    sent = end["sent"]
    period_ns = int(round(1e9 / args.rate))
    results = {"duration_s": args.duration, "rate_hz_per_topic": args.rate, "publisher_rate_hz": end["rate_hz"],
               "publisher_elapsed_s": end["elapsed_s"], "sent_per_topic": sent, "topics": {}}
    loaders = {TOPICS[0]: bag.read_joint_states, TOPICS[1]: bag.read_valve_commands,
               TOPICS[2]: bag.read_controller_state}
    import numpy as np

    total = 0
    for topic, load in loaders.items():
        arrays = load(out, topic)
        seq = (arrays.t_ns - T0_NS) // period_ns
        uniq = np.unique(seq)
        lost = sent - int(np.count_nonzero((uniq >= 0) & (uniq < sent)))
        total += len(seq)
        lat = (arrays.log_time_ns - arrays.publish_time_ns) / 1e6
        results["topics"][topic] = {"received": int(len(seq)), "lost": lost, "duplicates": int(len(seq) - len(uniq)),
                                    "received_per_s": len(seq) / end["elapsed_s"],
                                    "latency_ms_p50": float(np.percentile(lat, 50)) if len(lat) else None,
                                    "latency_ms_p99": float(np.percentile(lat, 99)) if len(lat) else None}
    results["received_per_s_total"] = total / end["elapsed_s"]
    results["lost_total"] = sum(t["lost"] for t in results["topics"].values())
    results["recorder_cpu_percent"] = 100.0 * (cpu1 - cpu0) / (wall1 - wall0)
    results["bag_mb"] = sum(f.stat().st_size for f in Path(out).iterdir()) / 1e6
    if args.duration >= 30:
        results["load_30s_bag_source"] = "the recorded bag"
        results["load_bag_s"] = _load_time(out)
    else:
        synth = Path(tmp.name) / "synthetic_30s"
        _synthetic_30s_bag(synth)
        results["load_30s_bag_source"] = "a 30 s bag written offline (60 000 JointState + 60 000 ValveCommand)"
        results["load_bag_s"] = _load_time(synth)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"recorder benchmark: {len(TOPICS)} topics x {args.rate:.0f} Hz for {args.duration:.0f} s "
              f"(publisher achieved {end['rate_hz']:.0f} Hz per topic)")
        for topic, r in results["topics"].items():
            print(f"  {topic:18s} received {r['received']:7d} ({r['received_per_s']:7.0f}/s)  lost {r['lost']}  "
                  f"duplicates {r['duplicates']}  latency p50 {r['latency_ms_p50']:.3f} ms "
                  f"p99 {r['latency_ms_p99']:.3f} ms")
        print(f"  total received {results['received_per_s_total']:.0f} messages/s, lost {results['lost_total']}")
        print(f"  recorder CPU {results['recorder_cpu_percent']:.1f} % of one core; bag {results['bag_mb']:.1f} MB")
        print(f"  load joint states + valve commands of {results['load_30s_bag_source']}: "
              f"{results['load_bag_s'] * 1e3:.0f} ms (target < 1000 ms)")
    tmp.cleanup()
    return 0 if results["lost_total"] == 0 and results["load_bag_s"] < 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
