"""The offline closed loop (exo_tools.simulate) against MODEL.md §5 and against an
independent per-tick loop written here from the stepping rule.

The 30 s runs take about a second each; the default run is shared by the module."""
import math

import numpy as np
import pytest

from exo_control.control_loop import Mode, control_loop_from_config
from exo_rig.config import default_config_path, load_config, with_overrides
from exo_sim.plant import Plant
from exo_tools.metrics import result_metrics
from exo_tools.simulate import SimulationResult, model_replay, recompute_diagnostics, run_closed_loop
from exo_tools.trajectories import StepTrajectory, make_trajectory

CONFIG_DIR = default_config_path("default.yaml").rsplit("/", 1)[0]
DEG = math.pi / 180.0
STEP_TO_DEG = np.array([40.0, 65.0])


def variant(name):
    return f"{CONFIG_DIR}/variants/{name}.yaml"


@pytest.fixture(scope="module")
def default_cfg():
    return load_config(default_config_path("default.yaml"))


@pytest.fixture(scope="module")
def default_run(default_cfg) -> SimulationResult:
    return run_closed_loop(default_cfg)


@pytest.fixture(scope="module")
def default_metrics(default_run):
    return result_metrics(default_run)


# --------------------------------------------------------------------------- MODEL.md §5

def test_default_reproduces_model_md_tracking(default_metrics):
    hip, knee = default_metrics["hip"], default_metrics["knee"]
    assert hip["rms_error_deg"] == pytest.approx(0.31, abs=0.03)
    assert knee["rms_error_deg"] == pytest.approx(0.36, abs=0.03)
    assert hip["max_error_deg"] == pytest.approx(0.67, abs=0.05)
    assert knee["max_error_deg"] == pytest.approx(0.51, abs=0.05)
    assert hip["max_abs_delta_p_bar"] == pytest.approx(2.56, abs=0.05)
    assert knee["max_abs_delta_p_bar"] == pytest.approx(3.80, abs=0.05)
    assert hip["saturated_fraction"] == 0.0 and knee["saturated_fraction"] == 0.0


def test_default_start_up_and_bounds(default_run):
    r = default_run
    m = result_metrics(r, t_start_s=5.0)
    assert m["hip"]["rms_error_deg"] == pytest.approx(0.92, abs=0.05)
    assert m["knee"]["rms_error_deg"] == pytest.approx(0.49, abs=0.05)
    assert m["hip"]["saturated_fraction"] == pytest.approx(0.02, abs=0.01)   # start-up near θ = 0
    dp = np.abs(r.delta_p_applied_bar)
    assert dp[:, 0].max() <= 3.0 and dp[:, 1].max() <= 4.0                  # all the time
    assert not r.saturated[r.t_s >= 10.0].any()


def test_muscles_stay_in_tension(default_run):
    d = recompute_diagnostics(default_run, decimation=4)     # 2 ms is plenty for a minimum
    m = d.t_s >= 10.0
    mins = [d.force_a_n[m, 0].min(), d.force_b_n[m, 0].min(), d.force_a_n[m, 1].min(), d.force_b_n[m, 1].min()]
    assert mins == pytest.approx([100.0, 45.0, 235.0, 198.0], abs=2.0)   # MODEL.md §5


def test_record_layout(default_run, default_cfg):
    r = default_run
    n = 60000
    assert r.n_ticks == n and r.duration_s == pytest.approx(30.0)
    assert np.array_equal(r.t_s, 0.0005 * np.arange(n))
    for a in (r.q_rad, r.dq_rad_s, r.q_meas_rad, r.q_ref_rad, r.dq_ref_rad_s, r.ddq_ref_rad_s2,
              r.delta_p_applied_bar, r.delta_p_computed_bar, r.proxy_position_rad,
              r.sliding_variable_rad, r.saturated):
        assert a.shape == (n, 2)
    assert r.mode.shape == (n,) and r.control_tick.all()
    # at rest at the reference start, passive until 5 s (MODEL.md §0)
    assert r.q_rad[0] == pytest.approx(np.radians([-5.0, 5.0]), abs=1e-15)
    assert np.all(r.dq_rad_s[0] == 0.0)
    before = r.t_s < 5.0
    assert np.all(r.delta_p_applied_bar[before] == 0.0)
    assert np.all(r.mode[before] == Mode.WAITING) and np.all(r.mode[~before] == Mode.TRACKING)
    assert np.any(np.abs(r.q_rad[before] - r.q_rad[0]) > 0.05)     # the hanging leg swings
    # no rig: the controller sees the true angle and its command is applied at once
    assert np.array_equal(r.q_meas_rad, r.q_rad)
    assert np.array_equal(r.delta_p_applied_bar, r.delta_p_computed_bar)
    # the reference is the trajectory sampled at t_k
    tr = make_trajectory(default_cfg.reference)
    for k in (0, 12345, 59999):
        (q, dq, ddq) = tr.sample(r.t_s[k])
        assert tuple(r.q_ref_rad[k]) == q and tuple(r.dq_ref_rad_s[k]) == dq
        assert tuple(r.ddq_ref_rad_s2[k]) == ddq
    # the saturation flag is the output at the bound F
    F = np.array([3.0, 4.0])
    assert np.array_equal(r.saturated, np.abs(r.delta_p_computed_bar) >= F)
    assert np.all(np.isfinite(r.proxy_position_rad)) and np.all(np.isfinite(r.sliding_variable_rad))


# --------------------------------------------------------------------------- variants

@pytest.mark.parametrize("name, hip_rms, knee_rms, tol, sat", [
    ("const_arm", 0.29, 0.37, 0.03, None),
    ("paper_convention", 29.6, 0.33, 0.3, (0.85, 0.0)),    # hip stuck below 0°
    ("m2_23kg", 2.26, 0.60, 0.05, (0.33, 0.11)),
])
def test_variants_of_model_md(name, hip_rms, knee_rms, tol, sat):
    r = run_closed_loop(variant(name))
    m = result_metrics(r)
    assert m["hip"]["rms_error_deg"] == pytest.approx(hip_rms, abs=tol)
    assert m["knee"]["rms_error_deg"] == pytest.approx(knee_rms, abs=max(0.03, tol / 10))
    if sat is not None:
        assert m["hip"]["saturated_fraction"] == pytest.approx(sat[0], abs=0.02)
        assert m["knee"]["saturated_fraction"] == pytest.approx(sat[1], abs=0.02)
    if name == "paper_convention":
        assert np.degrees(r.q_rad[r.t_s >= 10.0, 0]).max() < 0.0


def test_pid_equals_psmc_after_the_start_up(default_run, default_cfg):
    pid = run_closed_loop(default_cfg, controller="pid")
    assert pid.controller_type == "pid"
    late = default_run.t_s >= 10.0
    assert np.degrees(np.abs(pid.q_rad[late] - default_run.q_rad[late])).max() < 1e-4
    assert np.abs(pid.delta_p_applied_bar[late] - default_run.delta_p_applied_bar[late]).max() < 1e-5
    early = (default_run.t_s >= 5.0) & (default_run.t_s < 6.0)   # not identical while saturated
    assert np.degrees(np.abs(pid.q_rad[early] - default_run.q_rad[early])).max() > 0.5


# --------------------------------------------------------------------------- step test

def step_config(controller, H=None):
    """MODEL.md §5 step test: at rest at the step's from-posture (10°, 20°), control on from
    t = 0 (holding the from-posture), step to (40°, 65°) at 5 s.  (config/variants/step_test*.yaml
    leave control_start_s at 5 s, which lets the leg fall for 5 s first: that does not give
    MODEL.md's numbers.)"""
    over = {"controller.type": controller, "experiment.control_start_s": 0.0}
    if H is not None:
        over["controller.joints.hip.H_s"] = H
        over["controller.joints.knee.H_s"] = H
    return with_overrides(load_config(variant("step_test")), over)


def step_response(r, t_step=5.0, band_deg=0.5):
    m = r.t_s >= t_step
    q = np.degrees(r.q_rad[m])
    t = r.t_s[m] - t_step
    overshoot = np.maximum(q.max(axis=0) - STEP_TO_DEG, 0.0)
    settle = []
    for j in range(2):
        out = np.flatnonzero(np.abs(q[:, j] - STEP_TO_DEG[j]) > band_deg)
        settle.append(t[out[-1] + 1] if out.size else 0.0)
    return overshoot, np.array(settle), q


@pytest.fixture(scope="module")
def psmc_step():
    return run_closed_loop(step_config("psmc"), duration_s=9.0)


def test_step_psmc_no_overshoot(psmc_step):
    r = psmc_step
    assert np.degrees(r.q_rad[r.t_s.searchsorted(5.0)]) == pytest.approx([10.0, 20.0], abs=0.01)
    overshoot, settle, q = step_response(r)
    assert overshoot.max() < 0.05
    assert settle == pytest.approx([0.85, 0.92], abs=0.05)
    assert r.saturated[r.t_s.searchsorted(5.0)].all()             # a large error: at the bound
    # overdamped resuming motion: never above the target, no reversal once near it
    assert np.all(np.diff(q[q.shape[0] // 4:, 0]) >= -1e-6)


def test_step_clipped_pid_overshoots():
    overshoot, settle, _ = step_response(run_closed_loop(step_config("pid"), duration_s=9.0))
    assert overshoot == pytest.approx([11.1, 8.5], abs=0.3)       # windup at the ±F clip
    assert settle == pytest.approx([0.93, 1.11], abs=0.05)


def test_large_error_recovery_scales_with_H(psmc_step):
    settle = {0.2: step_response(psmc_step)[1]}
    for H in (0.1, 0.5):
        overshoot, settle[H], _ = step_response(run_closed_loop(step_config("psmc", H), duration_s=8.5))
        assert overshoot.max() < 0.05
    assert settle[0.1][0] == pytest.approx(0.48, abs=0.05)         # MODEL.md §4 (hip)
    assert settle[0.5][0] == pytest.approx(2.1, abs=0.1)
    for j in range(2):
        assert settle[0.1][j] < settle[0.2][j] < settle[0.5][j]
        assert 3.0 < settle[0.5][j] / settle[0.1][j] < 6.0         # roughly ∝ H (5×)


# --------------------------------------------------------------------------- replay, diagnostics

def test_replay_of_the_recorded_command_is_exact(default_run):
    rep = model_replay(default_run)
    assert np.array_equal(rep.t_s, default_run.t_s)
    assert np.max(np.abs(rep.q_rad - default_run.q_rad)) == 0.0
    assert np.max(np.abs(rep.dq_rad_s - default_run.dq_rad_s)) == 0.0


def test_diagnostics_on_demand_equal_the_re_run():
    cfg = quick_config()
    plain = run_closed_loop(cfg)
    a = plain.diagnostics                      # computed on first access, every row
    assert np.array_equal(a.index, np.arange(plain.n_ticks))
    b = recompute_diagnostics(plain)
    for field in ("delta_p_bar", "pressure_a_bar", "pressure_b_bar", "force_a_n", "force_b_n",
                  "effort_n_m", "stop_torque_n_m", "alpha"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    # row k: the state at t_k with the command of the step before (as the live plant publishes)
    assert np.all(a.delta_p_bar[0] == 0.0)
    assert np.array_equal(a.delta_p_bar[1:], plain.delta_p_applied_bar[:-1])
    assert np.array_equal(a.pressure_a_bar[1:], 4.0 + plain.delta_p_applied_bar[:-1])
    assert np.array_equal(plain.effort_n_m, a.effort_n_m)
    dec = recompute_diagnostics(plain, decimation=7)
    assert np.array_equal(dec.index, np.arange(0, plain.n_ticks, 7))
    for field in ("force_a_n", "effort_n_m", "alpha"):
        assert np.array_equal(getattr(dec, field), getattr(a, field)[::7]), field


# --------------------------------------------------------------------------- stepping rule

def quick_config(**extra):
    """Control and motion from 0.2 s, so that short runs exercise tracking."""
    over = {"experiment.control_start_s": 0.2, "reference.sinusoid.start_s": 0.2,
            "experiment.duration_s": 1.5, "experiment.metric_start_s": 0.5}
    over.update(extra)
    return with_overrides(load_config(default_config_path("default.yaml")), over)


def manual_loop(cfg, delay=0, rig=None):
    """The stepping rule of the brief, written out plainly (independent of simulate.py)."""
    plant = Plant(cfg, rig=rig)
    plant.reset()
    jl = cfg.model.joint_limits
    traj = make_trajectory(cfg.reference, ((jl.hip.lower_rad, jl.hip.upper_rad),
                                           (jl.knee.lower_rad, jl.knee.upper_rad)))
    loop = control_loop_from_config(cfg.controller, cfg.experiment.control_start_s)
    h = plant.step_s
    every = round(cfg.controller.sample_time_s / h)
    n = round(cfg.experiment.duration_s / h)
    q, qm, computed, applied = [], [], [], []
    u = (0.0, 0.0)
    for k in range(n):
        t = k * h
        q.append(plant.q)
        meas = plant.measured_position()
        qm.append(meas)
        if k % every == 0:
            u = tuple(loop.compute(t, meas, traj.sample(t).q_rad))
        computed.append(u)
        a = computed[k - delay] if k >= delay else (0.0, 0.0)
        applied.append(a)
        plant.step(*a)
    return np.array(q), np.array(qm), np.array(computed), np.array(applied), plant.state


@pytest.mark.parametrize("delay, sample_time, rig", [(0, 0.0005, None), (3, 0.0005, None),
                                                      (0, 0.0015, None), (2, 0.001, True),
                                                      (1, 0.0005, "noisy")])
def test_stepping_rule_matches_an_independent_loop(delay, sample_time, rig):
    """The compiled offline loop steps exactly what the nodes' objects (Plant, ControlLoop,
    the trajectory's sample) compute tick by tick, rig extensions included."""
    cfg = quick_config(**{"controller.sample_time_s": sample_time})
    if rig:
        cfg = with_overrides(load_config(f"{CONFIG_DIR}/rig.yaml"), {
            "experiment.control_start_s": 0.2, "reference.sinusoid.start_s": 0.2,
            "experiment.duration_s": 1.5, "experiment.metric_start_s": 0.5,
            "controller.sample_time_s": sample_time})
    if rig == "noisy":   # encoder noise drawn per tick, switched damping, PID with anti-windup
        cfg = with_overrides(cfg, {"rig.encoder.noise_std_rad": 0.002, "rig.encoder.seed": 5,
                                   "model.damping": "switch", "controller.type": "pid_antiwindup"})
        rig = True
    r = run_closed_loop(cfg, loop_delay_ticks=delay, rig=rig)
    assert r.fast_path
    q, qm, computed, applied, final = manual_loop(cfg, delay, rig)
    assert np.array_equal(r.q_rad, q)
    assert np.array_equal(r.q_meas_rad, qm)
    assert np.array_equal(r.delta_p_computed_bar, computed)
    assert np.array_equal(r.delta_p_applied_bar, applied)
    assert r.final_state == final
    # the object path of run_closed_loop (fast=False) records the same run
    slow = run_closed_loop(cfg, loop_delay_ticks=delay, rig=rig, fast=False)
    assert not slow.fast_path and slow.final_state == final
    for name in ("t_s", "q_rad", "dq_rad_s", "q_meas_rad", "q_ref_rad", "delta_p_computed_bar",
                 "delta_p_applied_bar", "control_tick", "proxy_position_rad",
                 "sliding_variable_rad", "saturated", "mode"):
        assert np.array_equal(getattr(slow, name), getattr(r, name), equal_nan=True), name
    every = round(sample_time / 0.0005)
    assert r.sample_time_s == pytest.approx(sample_time)
    assert np.array_equal(r.control_tick, np.arange(r.n_ticks) % every == 0)
    if delay:
        assert np.all(r.delta_p_applied_bar[:delay] == 0.0)
        assert np.array_equal(r.delta_p_applied_bar[delay:], r.delta_p_computed_bar[:-delay])
    if every > 1:   # held between control ticks
        dp = r.delta_p_computed_bar
        assert np.array_equal(dp[1::every], dp[0::every][:dp[1::every].shape[0]])
        assert np.abs(dp).max() > 0.1
    if rig:
        res = math.radians(360.0 / 4096)
        assert np.allclose(np.round(r.q_meas_rad / res) * res, r.q_meas_rad, atol=1e-15, rtol=0)
        assert not np.array_equal(r.q_meas_rad, r.q_rad)
        assert r.rig_active


def test_rig_replay_through_the_nominal_model_differs():
    cfg = with_overrides(load_config(f"{CONFIG_DIR}/rig.yaml"), {"experiment.duration_s": 8.0,
                                                                  "experiment.metric_start_s": 6.0})
    r = run_closed_loop(cfg)
    rep = model_replay(r)                       # nominal model, as the paper did
    diff = np.degrees(np.abs(rep.q_rad - r.q_rad))[r.t_s >= 6.0]
    assert diff.max() > 0.5
    same = model_replay(r, rig=True, measured_start=False)   # the rig's own model: exact
    assert np.array_equal(same.q_rad, r.q_rad)


# --------------------------------------------------------------------------- overrides, errors

def test_overrides_of_controller_reference_and_duration(default_cfg):
    start = with_overrides(default_cfg, {"experiment.initial_position_deg.hip": 5.0,
                                         "experiment.initial_position_deg.knee": 15.0})
    r = run_closed_loop(start, controller="pid_antiwindup", duration_s=0.25, reference="step")
    assert r.controller_type == "pid_antiwindup" and r.reference_type == "step"
    assert r.config.reference.type == "step"
    assert r.q_ref_rad[0] == pytest.approx(np.radians([10.0, 20.0]))
    assert tuple(r.q_rad[0]) == (math.radians(5.0), math.radians(15.0))
    ramp = with_overrides(default_cfg, {"reference.type": "ramp", "reference.ramp.start_s": 0.0,
                                        "reference.ramp.end_s": 1.0, "reference.ramp.hip.from_deg": 0,
                                        "reference.ramp.hip.to_deg": 10, "reference.ramp.knee.from_deg": 0,
                                        "reference.ramp.knee.to_deg": 20})
    r = run_closed_loop(ramp, duration_s=0.5)
    assert r.reference_type == "ramp" and r.q_ref_rad[-1, 1] == pytest.approx(math.radians(20 * 0.4995))
    tr = StepTrajectory((0.0, 0.0), (0.1, 0.1), 0.1)
    r = run_closed_loop(default_cfg, duration_s=0.2, reference=tr)
    assert r.q_ref_rad[-1, 0] == 0.1
    r = run_closed_loop(default_config_path("default.yaml"), duration_s=0.01)   # a path works too
    assert r.n_ticks == 20


@pytest.mark.parametrize("kwargs, match", [
    ({"controller": "lqr"}, "unknown controller"),
    ({"duration_s": -1.0}, "duration"),
    ({"duration_s": math.nan}, "duration"),
    ({"loop_delay_ticks": -1}, "loop_delay_ticks"),
    ({"loop_delay_ticks": 1.5}, "loop_delay_ticks"),
    ({"reference": "spline"}, "reference"),
])
def test_bad_arguments(default_cfg, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_closed_loop(default_cfg, **kwargs)
