"""Bags shared by test_validate*.py and test_identify*.py (session fixtures, built once).

* ``default_bag``: 12 s of the default config (nominal plant, PSMC, sinusoid), written by
  exo_tools.simulate.write_bag as `exo simulate --out` does;
* ``rig_bag``: 12 s of config/rig.yaml (valve lag + delay, 4096-count encoder, parameter
  mismatch) with control from 1 s, so that two and a half periods are in the bag;
* ``khz_bag``: 4 s of the default config with the controller at 1 kHz (one JointState and
  one command every 2 plant steps);
* ``short_arrays``: the arrays of a 4 s default run, for hand-made bags (:func:`write_bag_arrays`).
"""
import numpy as np
import pytest

from exo_rig.config import JOINT_NAMES, default_config_path, load_config, with_overrides
from exo_rig.contract import JOINT_NAMES
from exo_tools import bag as bagmod
from exo_tools.simulate import run_closed_loop, write_bag

SHORT_START = {"experiment.control_start_s": 1.0, "reference.sinusoid.start_s": 1.0,
               "experiment.metric_start_s": 5.0, "experiment.duration_s": 12.0}


def test_fixture_module_is_importable():
    assert callable(write_bag_arrays)


def write_bag_arrays(path, t_s, q, dq, dp, *, js_keep=None, cmd_keep=None, velocity=True,
                     js_type=None, cmd_type=None, topics=("/joint_states", "/valve_command"),
                     names=JOINT_NAMES, cmd_names=None, t0_ns=1_700_000_000_000_000_000,
                     extra_commands=None):
    """A bag of /joint_states + /valve_command from arrays (stamps = t0 + t_s, log = stamp).
    ``js_keep``/``cmd_keep``: boolean masks of the messages to write (gaps);
    ``extra_commands``: {k: [valve_command_msg, ...]} written just before command k."""
    n = len(t_s)
    js_keep = np.ones(n, bool) if js_keep is None else js_keep
    cmd_keep = np.ones(n, bool) if cmd_keep is None else cmd_keep
    cmd_names = names if cmd_names is None else cmd_names
    with bagmod.BagWriter(path) as w:
        if "/joint_states" in topics:
            w.add_topic("/joint_states", js_type)
        if "/valve_command" in topics:
            w.add_topic("/valve_command", cmd_type)
        for k in range(n):
            ts = t0_ns + int(round(t_s[k] * 1e9))
            order = [JOINT_NAMES.index(j) if j in JOINT_NAMES else i for i, j in enumerate(names)]
            if "/joint_states" in topics and js_keep[k]:
                if js_type in (None, "sensor_msgs/msg/JointState"):
                    msg = bagmod.joint_state_msg(ts, names, [q[k][i] for i in order],
                                                 [dq[k][i] for i in order] if velocity else ())
                else:
                    msg = bagmod.valve_command_msg(ts, names, [q[k][i] for i in order])
                w.write("/joint_states", msg, ts)
            for extra in (extra_commands or {}).get(k, ()):
                w.write("/valve_command", extra, ts)
            if "/valve_command" in topics and cmd_keep[k]:
                order_c = [JOINT_NAMES.index(j) if j in JOINT_NAMES else i
                           for i, j in enumerate(cmd_names)]
                if cmd_type in (None, "exo_msgs/msg/ValveCommand"):
                    msg = bagmod.valve_command_msg(ts, cmd_names, [dp[k][i] for i in order_c])
                else:
                    msg = bagmod.joint_state_msg(ts, cmd_names, [dp[k][i] for i in order_c])
                w.write("/valve_command", msg, ts)
    return path


@pytest.fixture(scope="session")
def default_config():
    return load_config(default_config_path("default.yaml"))


@pytest.fixture(scope="session")
def rig_config():
    return load_config(default_config_path("rig.yaml"))


@pytest.fixture(scope="session")
def default_bag(tmp_path_factory, default_config):
    result = run_closed_loop(default_config, duration_s=12.0)
    path = tmp_path_factory.mktemp("bags") / "default12"
    write_bag(result, path)
    return path


@pytest.fixture(scope="session")
def rig_bag(tmp_path_factory, rig_config):
    cfg = with_overrides(rig_config, SHORT_START)
    result = run_closed_loop(cfg)
    path = tmp_path_factory.mktemp("bags") / "rig12"
    write_bag(result, path)
    return path


@pytest.fixture(scope="session")
def khz_bag(tmp_path_factory, default_config):
    cfg = with_overrides(default_config, {"controller.sample_time_s": 0.001, **SHORT_START})
    result = run_closed_loop(cfg, duration_s=4.0)
    path = tmp_path_factory.mktemp("bags") / "khz4"
    write_bag(result, path)
    return path


@pytest.fixture(scope="session")
def short_arrays(default_config):
    cfg = with_overrides(default_config, SHORT_START)
    r = run_closed_loop(cfg, duration_s=4.0)
    return r.t_s, r.q_meas_rad, r.dq_rad_s, r.delta_p_applied_bar
