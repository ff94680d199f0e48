"""The fused loop of exo_tools.simulate (the fast path of run_closed_loop) against the
general path (the Plant and ControlLoop objects tick by tick, what the ROS nodes run):
every recorded array must be equal bit for bit (dtype, shape and bytes, so -0.0 ≠ 0.0),
for every shipped config and the options that change the generated code.

Runs are cut to 6 s (control starts at 5 s) except the full default run; each case runs
both paths (about 20 s of CPU in all)."""
import glob
import math
import os

import numpy as np
import pytest

from exo_rig.config import default_config_path, load_config, with_overrides
from exo_sim.plant import PlantDiverged
from exo_tools.simulate import SimulationResult, run_closed_loop
from exo_tools.trajectories import ConstantTrajectory, SinusoidTrajectory, StepTrajectory

CONFIG_DIR = os.path.dirname(default_config_path("default.yaml"))
VARIANTS = sorted(glob.glob(os.path.join(CONFIG_DIR, "variants", "*.yaml")))
SHORT = 6.0

ARRAYS = [name for name, f in SimulationResult.__dataclass_fields__.items()
          if f.type in ("np.ndarray", np.ndarray)]


def load(name="default.yaml", **over):
    cfg = load_config(os.path.join(CONFIG_DIR, name))
    return with_overrides(cfg, over) if over else cfg


def assert_same(fast: SimulationResult, general: SimulationResult):
    assert fast.fast_path and not general.fast_path
    assert len(ARRAYS) == 14   # t_s ... mode: all of the per-tick record
    for name in ARRAYS:
        a, b = getattr(fast, name), getattr(general, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        rows = np.flatnonzero((a != b).reshape(a.shape[0], -1).any(axis=1))
        assert a.tobytes() == b.tobytes(), f"{name} differs, first rows {rows[:5]}"
    assert fast.final_state == general.final_state
    for name in ("controller_type", "reference_type", "rig_active", "loop_delay_ticks", "step_s",
                 "sample_time_s"):
        assert getattr(fast, name) == getattr(general, name), name


def both(cfg, **kwargs):
    fast = run_closed_loop(cfg, fast=True, **kwargs)
    general = run_closed_loop(cfg, fast=False, **kwargs)
    assert_same(fast, general)
    return fast


def test_default_full_run():
    r = both(load())
    assert r.n_ticks == 60000 and r.controller_type == "psmc" and r.reference_type == "sinusoid"


CASES = {
    "rig": (lambda: load("rig.yaml"), {}),
    "pid": (load, {"controller": "pid"}),
    "pid_antiwindup_step": (load, {"controller": "pid_antiwindup", "reference": "step"}),
    "step": (load, {"reference": "step"}),
    "ramp": (load, {"reference": "ramp"}),
    "gait (sampled up front)": (load, {"reference": "gait"}),
    "delay 1": (load, {"loop_delay_ticks": 1}),
    "delay 3, control every 3 ticks": (lambda: load(**{"controller.sample_time_s": 0.0015}),
                                       {"loop_delay_ticks": 3}),
    "rig, delay 2, control every 2 ticks": (lambda: load("rig.yaml", **{"controller.sample_time_s": 0.001}),
                                            {"loop_delay_ticks": 2}),
    "rig, encoder noise, no transport delay": (
        lambda: load("rig.yaml", **{"rig.encoder.noise_std_rad": 1e-4,
                                    "rig.valve.transport_delay_s": 0.0}), {}),
    "rig, no valve lag, switch damping, pressure clip": (
        lambda: load("rig.yaml", **{"rig.valve.time_constant_s": 0.0, "model.damping": "switch",
                                    "model.pressure_clip_bar": [0.5, 7.5]}), {}),
    "sie": (lambda: load(**{"integrator.method": "sie"}), {}),
    "printed tau1 sign, pressure clip": (
        lambda: load(**{"model.tau1_sign": "paper", "model.pressure_clip_bar": [0.5, 7.0]}), {}),
    "rig, sie": (lambda: load("rig.yaml", **{"integrator.method": "sie"}), {}),
    "rig forced off": (lambda: load("rig.yaml"), {"rig": False}),
    "t0 and start posture": (load, {"t0_s": 3.0, "initial_position_rad": (0.1, 0.2)}),
    "control from 0, never waiting": (lambda: load(**{"experiment.control_start_s": 0.0}), {}),
    "control never on": (lambda: load(**{"experiment.control_start_s": 30.0}), {}),
    "joint limits clamp the reference": (
        lambda: load(**{"model.joint_limits.hip.upper_deg": 30.0,
                        "model.joint_limits.knee.upper_deg": 50.0}), {}),
    "constant reference": (load, {"reference": ConstantTrajectory((math.radians(30.0), 0.0))}),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_cases(name):
    make, kwargs = CASES[name]
    both(make(), **{"duration_s": SHORT, **kwargs})


@pytest.mark.parametrize("path", VARIANTS, ids=[os.path.basename(p)[:-5] for p in VARIANTS])
def test_every_variant(path):
    assert len(VARIANTS) >= 14
    both(load_config(path), duration_s=SHORT)


def test_progress_is_reported_alike():
    calls = {True: [], False: []}
    for fast in (True, False):
        run_closed_loop(load(), duration_s=1.0, fast=fast, progress=calls[fast].append)
    assert calls[True] == calls[False] and calls[True][-1] == 1.0 and len(calls[True]) == 20


def test_trajectory_objects():
    both(load(), duration_s=2.0, reference=StepTrajectory((0.0, 0.0), (0.1, 0.1), 0.1))

    class Shifted(SinusoidTrajectory):   # a subclass with its own law: sampled, not inlined
        def _eval(self, t):
            return super()._eval(t + 0.25)

    tr = Shifted(start_time_s=0.5)
    assert tr.inline_source("t") is None and SinusoidTrajectory().inline_source("t") is not None
    r = both(load(), duration_s=2.0, reference=tr)
    assert r.q_ref_rad[1000, 0] == tr.sample(0.5).q_rad[0]


def test_cases_the_fast_path_leaves_to_the_objects():
    cfg = load()
    assert not run_closed_loop(cfg, duration_s=0.5, diagnostics_decimation=1).fast_path

    class Bad(SinusoidTrajectory):   # a NaN reference: the ControlLoop's safe-output rules apply
        def _eval(self, t):
            q = super()._eval(t)
            return (math.nan,) + q[1:] if t > 0.2 else q

    r = run_closed_loop(with_overrides(cfg, {"experiment.control_start_s": 0.0}), duration_s=0.5,
                        reference=Bad(start_time_s=0.0))
    assert not r.fast_path and (r.mode[r.t_s > 0.2] == 4).all()   # SAFE_BAD_INPUT


def test_divergence_is_reported_alike():
    cfg = load("paper_literal.yaml")
    errors = []
    for fast in (True, False):
        with pytest.raises(PlantDiverged) as exc:
            run_closed_loop(cfg, duration_s=1.0, fast=fast)
        errors.append(str(exc.value))
    assert errors[0] == errors[1] and errors[0].startswith("plant state diverged in the step from t = ")
