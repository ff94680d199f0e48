"""Lockstep: the paper's 30 s experiment through the node graph (plant, controller and
reference as child processes, started as run_rig.sh starts them) equals the offline closed
loop (`exo simulate`, exo_tools.simulate.run_closed_loop) of the same config on every
sample: joint angles to 1e-9 rad (in fact bit for bit), commands and controller modes."""
import os
import time

import numpy as np
from conformance.harness import BIG_DEPTH, DT_NS, NodeProcess, executor, probe_node  # noqa: F401 (fixtures)  # noqa: F401 (fixtures)
from ros_fixtures import spin_until, wait_for_publishers
from sensor_msgs.msg import JointState

from exo_msgs.msg import ControllerState, ValveCommand
from exo_rig.contract import stamp_ns
from exo_rig.nodes import default_config_file
from exo_rig.qos import stream_qos
from exo_tools.simulate import run_closed_loop

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMS = os.path.join(ROOT, "config", "nodes.yaml")
DURATION_S = 30.0


def collect(node, msg_type, topic, fields):
    """(stamp -> list of the field tuples received for it (repeats kept), the subscription)."""
    store = {}

    def callback(msg):
        store.setdefault(stamp_ns(msg.header.stamp), []).append(
            tuple(tuple(getattr(msg, f)) if f != "mode" else msg.mode for f in fields))
    return store, node.create_subscription(msg_type, topic, callback, stream_qos(BIG_DEPTH))


def missing(store, n):
    """What of samples 0 … n a store lacks, said briefly (for a failure message)."""
    gaps = [k for k in range(n + 1) if k * DT_NS not in store]
    return f"{len(gaps)} missing" + (f" (first {gaps[:3]}, last {gaps[-1]})" if gaps else "")


def unique(store, what):
    """One value per stamp: repeats (lockstep re-publishing) must be identical."""
    out = {}
    for t, values in store.items():
        assert all(v == values[0] for v in values), f"{what} at {t} ns repeated differently"
        out[t] = values[0]
    return out


def test_lockstep_graph_equals_the_offline_loop(probe_node, executor, tmp_path):
    config = default_config_file()
    n = int(round(DURATION_S / 0.0005))
    js, js_sub = collect(probe_node, JointState, "joint_states",
                         ("position", "velocity", "effort"))
    vc, vc_sub = collect(probe_node, ValveCommand, "valve_command", ("delta_p",))
    cs, cs_sub = collect(probe_node, ControllerState, "controller_state", ("mode",))
    # The offline run first: while it ran, this single-threaded probe would not spin, fall
    # behind the graph, and lose the samples still unacknowledged when the plant exits.
    offline = run_closed_loop(config, duration_s=DURATION_S)
    common = ("--params-file", PARAMS, "-p", f"config_file:={config}")
    procs = [
        NodeProcess.module("exo_tools.reference_node", *common, "-p", "use_sim_time:=true",
                           "-p", "time_origin:=zero", log_dir=str(tmp_path)),
        NodeProcess.module("exo_control.controller_node", *common, "-p", "use_sim_time:=true",
                           "-p", "mode:=lockstep", "-p", f"qos_depth:={BIG_DEPTH}",
                           log_dir=str(tmp_path)),
    ]
    wall = time.monotonic()
    try:
        # The plant starts only once this probe hears the controller: the first commands
        # must not go out before the probe's subscriptions are matched (volatile topics).
        wait_for_publishers(executor, vc_sub, timeout_s=60)
        wait_for_publishers(executor, cs_sub, timeout_s=60)
        # wait_for_subscribers: the controller and this probe (the reference node runs on
        # /clock here); start_delay_s: time for the matching to finish on both sides.
        plant = NodeProcess.module(
            "exo_sim.plant_node", *common, "-p", "mode:=lockstep",
            "-p", f"duration_s:={DURATION_S}", "-p", "wait_for_subscribers:=2",
            "-p", "start_delay_s:=0.5", "-p", f"qos_depth:={BIG_DEPTH}",
            # this probe decodes three 2 kHz streams and can be seconds behind on a busy
            # machine: the plant waits for its acknowledgements before it exits
            "-p", "final_ack_timeout_s:=120.0", log_dir=str(tmp_path))
        procs.append(plant)
        wait_for_publishers(executor, js_sub, timeout_s=60)
        complete = lambda: len(js) > n and len(vc) > n and len(cs) > n  # noqa: E731
        spin_until(executor, lambda: complete() or not plant.alive(), 600, "the lockstep run")
        assert plant.wait(30) == 0, f"plant failed:\n{plant.log()}"
        spin_until(executor, lambda: complete() or not procs[1].alive(), 60,
                   lambda: "every sample, command and controller state "
                   f"(joint_states {missing(js, n)}, valve_command {missing(vc, n)}, "
                   f"controller_state {missing(cs, n)})")
        assert complete(), f"controller died:\n{procs[1].log()}"
    finally:
        codes = {p.name: p.stop() for p in procs}
    wall = time.monotonic() - wall
    for p in procs[:-1]:
        assert codes[p.name] == 0, f"{p.name} exit status {codes[p.name]}:\n{p.log()}"

    samples = unique(js, "joint_states")
    commands = unique(vc, "valve_command")
    modes = unique(cs, "controller_state")
    assert sorted(samples) == [k * DT_NS for k in range(n + 1)], "samples 0 … N, on the grid"
    assert sorted(commands) == sorted(samples) and sorted(modes) == sorted(samples)

    q = np.array([samples[k * DT_NS][0] for k in range(n)])
    dp = np.array([commands[k * DT_NS][0] for k in range(n)])
    mode = np.array([modes[k * DT_NS][0] for k in range(n)])
    error = np.abs(q - offline.q_meas_rad).max()
    print(f"lockstep {DURATION_S:g} s ({n} samples) in {wall:.1f} s wall: "
          f"max |q_graph - q_offline| = {error:.3g} rad, "
          f"max |dp_graph - dp_offline| = {np.abs(dp - offline.delta_p_applied_bar).max():.3g} bar")
    assert error <= 1e-9
    np.testing.assert_array_equal(q, offline.q_meas_rad)             # in fact bit for bit
    np.testing.assert_array_equal(dp, offline.delta_p_applied_bar)
    np.testing.assert_array_equal(mode, offline.mode)
    final = samples[n * DT_NS]
    assert final[0] == tuple(offline.final_state[:2]) and final[1] == tuple(offline.final_state[2:])
    effort = np.array([samples[k * DT_NS][2] for k in range(0, n, 997)])
    np.testing.assert_array_equal(effort, offline.effort_n_m[::997])
