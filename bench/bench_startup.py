"""Start-up cost of the compiled physics: the plant node and an `exo simulate` call, with a
cold numba cache (a fresh, empty cache directory: the first process after a change of the
compiled modules, or on a new machine) and a warm one (the cache that cold run filled).

    python bench/bench_startup.py [--baseline SRC] [--domain 28] [--repeats 3]

- plant node: wall time from starting ``python -m exo_sim.plant_node`` (config/nodes.yaml,
  the default config) to the first /joint_states sample received by this process, and the
  CPU time the node process had used by then (robust to other load on the machine);
- ``exo simulate --duration 1 --json``: wall and CPU time of the whole command.

``--baseline SRC``: the same for a source tree of another commit (PYTHONPATH at its
packages; it has no cache, so it is measured once per repeat).  ROS: loopback only, domain
``--domain`` (never 0).  Prints medians.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from _procs import stop_group

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("exo_rig", "exo_sim", "exo_control", "exo_tools")


def _env(src: str, cache: str, domain: int) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               EXO_NUMBA_CACHE_DIR=cache)
    if src:
        env["PYTHONPATH"] = os.pathsep.join(
            [os.path.join(src, "src", p) for p in PACKAGES if os.path.isdir(os.path.join(src, "src", p))]
            + [env.get("PYTHONPATH", "")])
    return env


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_first_sample_s(src: str, cache: str, domain: int, timeout_s: float = 600.0) -> tuple:
    """(wall s, CPU s of the node) from starting the plant node to its first /joint_states
    sample here."""
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    root = src or ROOT
    config = os.path.join(root, "config", "default.yaml")
    got, cpu = [], []
    node = rclpy.create_node("bench_startup_probe")

    def first(msg):
        if not got:
            got.append(time.perf_counter())
            cpu.append(_cpu_s(proc.pid))
    node.create_subscription(JointState, "joint_states", first, QoSProfile(depth=10))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "exo_sim.plant_node", "--ros-args", "--params-file",
                             os.path.join(root, "config", "nodes.yaml"), "-p", f"config_file:={config}"],
                            env=_env(src, cache, domain), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while not got and time.perf_counter() - t0 < timeout_s and proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        stop_group(proc, 20.0)
        node.destroy_node()
    if not got:
        raise SystemExit(f"bench_startup: no sample from the plant node of {src or 'this checkout'}")
    return got[0] - t0, cpu[0]


def simulate_s(src: str, cache: str, domain: int) -> tuple:
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "exo_tools.cli", "simulate", "--duration", "1", "--json"],
                   env=_env(src, cache, domain), check=True, capture_output=True, cwd=src or ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter() - t0, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="SRC")
    ap.add_argument("--domain", type=int, default=28)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    if args.domain == 0:
        raise SystemExit("bench_startup: --domain must not be 0")
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    import rclpy
    rclpy.init()
    rows = {k: [] for k in ("node cold", "node warm", "simulate cold", "simulate warm",
                            "baseline node", "baseline simulate")}
    try:
        for _ in range(args.repeats):
            for what, fn in (("node", node_first_sample_s), ("simulate", simulate_s)):
                cache = tempfile.mkdtemp(prefix="exo_numba_")
                try:
                    rows[f"{what} cold"].append(fn("", cache, args.domain))
                    rows[f"{what} warm"].append(fn("", cache, args.domain))
                finally:
                    shutil.rmtree(cache, ignore_errors=True)
                if args.baseline:
                    rows[f"baseline {what}"].append(fn(os.path.abspath(args.baseline), tempfile.gettempdir(),
                                                       args.domain))
    finally:
        rclpy.shutdown()
    print(f"start-up (median of {args.repeats}; cold = empty numba cache, warm = filled), wall s / CPU s:")
    for name, values in rows.items():
        if values:
            wall, cpu = statistics.median(v[0] for v in values), statistics.median(v[1] for v in values)
            print(f"  {name:20s} {wall:7.2f} wall  {cpu:6.2f} CPU   "
                  f"(all: {', '.join(f'{v[0]:.2f}/{v[1]:.2f}' for v in values)})")
    print("  target: the plant node's first sample <= 3 s with a warm cache")


if __name__ == "__main__":
    main()
