"""Start-up cost of the compiled physics: the plant node and an `exo simulate` call, with a
cold numba cache (a fresh, empty cache directory: the first process after a change of the
compiled modules, or on a new machine) and a warm one (the cache that cold run filled).

    python bench/bench_startup.py [--baseline SRC] [--domain 28] [--repeats 3]

- plant node: wall time from starting ``python -m exo_sim.plant_node`` (config/nodes.yaml,
  the default config) to the first /joint_states sample received by this process;
- ``exo simulate --duration 1 --json``: wall time of the whole command.

``--baseline SRC``: the same for a source tree of another commit (PYTHONPATH at its
packages; it has no cache, so it is measured once per repeat).  ROS: loopback only, domain
``--domain`` (never 0).  Prints medians.
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time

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


def node_first_sample_s(src: str, cache: str, domain: int, timeout_s: float = 300.0) -> float:
    """Seconds from starting the plant node to its first /joint_states sample here."""
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    root = src or ROOT
    config = os.path.join(root, "config", "default.yaml")
    got = []
    node = rclpy.create_node("bench_startup_probe")
    node.create_subscription(JointState, "joint_states", lambda m: got.append(time.perf_counter()),
                             QoSProfile(depth=10))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "exo_sim.plant_node", "--ros-args", "--params-file",
                             os.path.join(root, "config", "nodes.yaml"), "-p", f"config_file:={config}"],
                            env=_env(src, cache, domain), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while not got and time.perf_counter() - t0 < timeout_s and proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        node.destroy_node()
    if not got:
        raise SystemExit(f"bench_startup: no sample from the plant node of {src or 'this checkout'}")
    return got[0] - t0


def simulate_s(src: str, cache: str, domain: int) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "exo_tools.cli", "simulate", "--duration", "1", "--json"],
                   env=_env(src, cache, domain), check=True, capture_output=True, cwd=src or ROOT)
    return time.perf_counter() - t0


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
    print(f"start-up, wall s (median of {args.repeats}; cold = empty numba cache, warm = filled):")
    for name, values in rows.items():
        if values:
            print(f"  {name:20s} {statistics.median(values):7.2f}   (all: {', '.join(f'{v:.2f}' for v in values)})")
    print("  target: the plant node's first sample <= 3 s with a warm cache")


if __name__ == "__main__":
    main()
