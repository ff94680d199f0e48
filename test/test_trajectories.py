"""Tests of exo_tools.trajectories."""

import math

import numpy as np
import pytest

from exo_rig.config import ConfigError, default_config_path, load_config, with_overrides
from exo_tools.trajectories import (
    CsvTrajectory,
    GaitTrajectory,
    RampTrajectory,
    SinusoidTrajectory,
    StepTrajectory,
    TrajectorySample,
    load_gait_data,
    make_reference,
    make_trajectory,
    read_trajectory_csv,
    write_trajectory_csv,
)

DEG = math.pi / 180.0
CFG = load_config(default_config_path("default.yaml"))


def reference(**overrides):
    """The trajectory of the default config with ``reference.*`` overrides."""
    return make_trajectory(with_overrides(CFG, {f"reference.{k}": v for k, v in overrides.items()}).reference)


def window(tr, t0_s, n, dt_s):
    """(t, q (n, 2)) sampled at t0 + i dt."""
    t = t0_s + dt_s * np.arange(n)
    return t, np.array([tr.sample(ti).q_rad for ti in t.tolist()])


def num_derivative_check(traj, times, h=1e-5, tol_v=1e-6, tol_a=1e-4):
    """Central differences of q and dq against dq and ddq."""
    for t in times:
        (qp, dqp, _) = traj.sample(t + h)
        (qm, dqm, _) = traj.sample(t - h)
        _, dq, ddq = traj.sample(t)
        for j in range(2):
            assert (qp[j] - qm[j]) / (2 * h) == pytest.approx(dq[j], abs=tol_v), (t, j)
            assert (dqp[j] - dqm[j]) / (2 * h) == pytest.approx(ddq[j], abs=tol_a), (t, j)


# --------------------------------------------------------------------------
# sinusoid
# --------------------------------------------------------------------------
def test_sinusoid_paper_values():
    tr = make_reference(CFG)
    q, dq, ddq = tr.sample(0.0)  # before start: held at c − A
    assert q == pytest.approx((-5 * DEG, 5 * DEG)) and dq == (0.0, 0.0) and ddq == (0.0, 0.0)
    q, dq, _ = tr.sample(5.0)
    assert q == pytest.approx((-5 * DEG, 5 * DEG)) and dq == pytest.approx((0.0, 0.0))
    q, dq, ddq = tr.sample(7.0)  # half period: maximum
    assert q == pytest.approx((45 * DEG, 70 * DEG))
    assert ddq == pytest.approx((-25 * DEG * (math.pi / 2) ** 2, -32.5 * DEG * (math.pi / 2) ** 2))
    q, dq, _ = tr.sample(6.0)  # quarter period: centre, max velocity A ω
    assert q == pytest.approx((20 * DEG, 37.5 * DEG))
    assert dq == pytest.approx((25 * DEG * math.pi / 2, 32.5 * DEG * math.pi / 2))
    assert isinstance(tr.sample(6.0), TrajectorySample)


def test_sinusoid_derivatives_numerically():
    tr = make_reference(CFG)
    num_derivative_check(tr, np.linspace(5.1, 20.0, 37))


def test_sinusoid_from_config_layout():
    tr = reference(**{"sinusoid.period_s": 2.0, "sinusoid.start_s": 1.0,
                      "sinusoid.hip.center_deg": 10.0, "sinusoid.hip.amplitude_deg": 5.0,
                      "step.time_s": 3.0})  # inactive block: ignored
    q, _, _ = tr.sample(2.0)
    assert q == pytest.approx((15 * DEG, 70 * DEG))


# --------------------------------------------------------------------------
# clamping
# --------------------------------------------------------------------------
def test_clamping_sets_derivatives_to_zero():
    tr = SinusoidTrajectory(center_rad=(0.0, 0.0), amplitude_rad=(2.0, 1.0), period_s=4.0,
                            start_time_s=5.0, joint_limits_rad=((-1.0, 1.0), (-1.5, 1.5)))
    q, dq, ddq = tr.sample(5.0 + 1.0)  # hip: −2 cos(π/2) … mid: not clamped
    assert abs(q[0]) < 1.0 and dq[0] != 0.0
    q, dq, ddq = tr.sample(5.0 + 2.0)  # hip would be +2 rad
    assert q[0] == 1.0 and dq[0] == 0.0 and ddq[0] == 0.0
    assert q[1] == pytest.approx(1.0) and ddq[1] != 0.0  # knee inside its limits
    q, dq, ddq = tr.sample(0.0)  # before start: −2 → clamped to −1
    assert q[0] == -1.0


def test_default_limits_are_half_pi():
    tr = StepTrajectory(from_rad=(0.0, 0.0), to_rad=(3.0, -3.0), step_time_s=1.0)
    q, _, _ = tr.sample(2.0)
    assert q == (math.pi / 2, -math.pi / 2)


def test_limits_via_factory():
    cfg = with_overrides(CFG, {"model.joint_limits.hip.lower_deg": -30, "model.joint_limits.hip.upper_deg": 30,
                               "model.joint_limits.knee.lower_deg": 0, "model.joint_limits.knee.upper_deg": 60})
    tr = make_reference(cfg)
    q, dq, _ = tr.sample(7.0)
    assert q == pytest.approx((30 * DEG, 60 * DEG)) and dq == (0.0, 0.0)
    with pytest.raises(ConfigError, match="joint_limits.hip.upper_deg"):
        with_overrides(CFG, {"model.joint_limits.hip.lower_deg": 10, "model.joint_limits.hip.upper_deg": -10})


# --------------------------------------------------------------------------
# step, ramp
# --------------------------------------------------------------------------
def test_step():
    tr = reference(type="step", **{"step.time_s": 2.0})
    assert tr.sample(1.999).q_rad == pytest.approx((10 * DEG, 20 * DEG))
    s = tr.sample(2.0)
    assert s.q_rad == pytest.approx((40 * DEG, 65 * DEG)) and s.dq_rad_s == (0.0, 0.0)


def test_ramp():
    tr = RampTrajectory(from_rad=(0.0, 1.0), to_rad=(1.0, 0.0), start_time_s=1.0, end_time_s=3.0)
    assert tr.sample(0.5) == ((0.0, 1.0), (0.0, 0.0), (0.0, 0.0))
    q, dq, ddq = tr.sample(2.0)
    assert q == pytest.approx((0.5, 0.5)) and dq == pytest.approx((0.5, -0.5)) and ddq == (0.0, 0.0)
    assert tr.sample(3.5) == ((1.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    num_derivative_check(tr, [1.5, 2.0, 2.5])
    with pytest.raises(ValueError, match="end_s|end_time_s"):
        reference(type="ramp", **{"ramp.start_s": 2.0, "ramp.end_s": 1.0})


# --------------------------------------------------------------------------
# gait
# --------------------------------------------------------------------------
def test_gait_data_means():
    d = load_gait_data()
    assert set(d) == {"VerySlow", "Slow", "Free", "Fast", "VeryFast"}
    free = d["Free"]
    assert len(free.cycle_percent) == 51
    assert free.hip_deg.min() == pytest.approx(-5.8, abs=0.1)
    assert free.cycle_percent[free.hip_deg.argmin()] == 52
    assert free.hip_deg.max() == pytest.approx(36.7, abs=0.1)
    assert free.cycle_percent[free.hip_deg.argmax()] == 90
    assert free.knee_deg.min() == pytest.approx(4.0, abs=0.1)
    assert free.knee_deg.max() == pytest.approx(59.1, abs=0.1)
    assert free.cycle_percent[free.knee_deg.argmax()] == 72


def test_gait_trajectory_range_and_period():
    tr = GaitTrajectory(speed="Free", cycle_time_s=1.0, start_time_s=0.0)
    _, q = window(tr, 0.0, 10000, 1e-4)  # one cycle
    qmin = np.degrees(q.min(axis=0))
    qmax = np.degrees(q.max(axis=0))
    assert qmin[0] == pytest.approx(-5.8, abs=0.3) and qmax[0] == pytest.approx(36.7, abs=0.3)
    assert qmin[1] == pytest.approx(4.0, abs=0.3) and qmax[1] == pytest.approx(59.1, abs=0.3)
    # periodic: position, velocity and acceleration repeat
    for t in (0.123, 0.5, 0.77):
        a, b = tr.sample(t), tr.sample(t + 3.0)
        for x, y in zip(a, b):
            assert x == pytest.approx(y, abs=1e-9)
    # reproduces the data points (72 % knee peak), cycle time scales the time axis
    slow = GaitTrajectory(speed="Free", cycle_time_s=4.0, start_time_s=0.0)
    assert math.degrees(slow.sample(0.72 * 4.0).q_rad[1]) == pytest.approx(59.1317, abs=1e-6)
    assert slow.sample(0.72 * 4.0).dq_rad_s[1] == pytest.approx(
        tr.sample(0.72).dq_rad_s[1] / 4.0, rel=1e-9)


def test_gait_continuity_and_derivatives():
    tr = GaitTrajectory(speed="Fast", cycle_time_s=1.2, start_time_s=0.0)
    # sample between the spline knots (every 0.024 s): the third derivative
    # jumps at the knots, which biases the central difference of dq there
    times = 0.011 + 0.024 * np.arange(100)
    num_derivative_check(tr, times, tol_v=1e-5, tol_a=1e-4)
    # across the cycle wrap (0 %/100 %) and across spline knots, no jumps
    eps = 1e-9
    for t in (1.2, 2.4, 0.024, 0.6):
        a, b = tr.sample(t - eps), tr.sample(t + eps)
        for x, y in zip(a, b):
            assert x == pytest.approx(y, abs=1e-5)


def test_gait_start_hold_and_blend():
    tr = GaitTrajectory(speed="Slow", cycle_time_s=2.0, start_time_s=5.0, blend_time_s=1.0,
                        initial_rad=(-5.0 * DEG, 5.0 * DEG))
    assert tr.sample(1.0) == ((-5 * DEG, 5 * DEG), (0.0, 0.0), (0.0, 0.0))
    # continuous at the start and at the end of the blend (q, dq, ddq)
    for t in (5.0, 6.0):
        a, b = tr.sample(t - 1e-9), tr.sample(t + 1e-9)
        for x, y in zip(a, b):
            assert x == pytest.approx(y, abs=1e-6)
    num_derivative_check(tr, np.linspace(5.05, 5.95, 19), tol_v=1e-5, tol_a=1e-3)
    plain = GaitTrajectory(speed="Slow", cycle_time_s=2.0, start_time_s=5.0)
    assert tr.sample(6.5).q_rad == pytest.approx(plain.sample(6.5).q_rad)
    # without an initial posture, the gait posture at the start is held
    assert plain.sample(0.0).q_rad == pytest.approx(plain.sample(5.0).q_rad)


def test_gait_bad_speed():
    with pytest.raises(ValueError, match="speed"):
        reference(type="gait", **{"gait.speed": "Jogging"})
    with pytest.raises(ValueError, match="speed"):
        GaitTrajectory(speed="Jogging", cycle_time_s=1.0, start_time_s=0.0)
    tr = reference(type="gait", **{"gait.speed": "Slow", "gait.cycle_time_s": 2.0})
    assert tr.sample(6.0) == GaitTrajectory(speed="Slow", cycle_time_s=2.0, start_time_s=5.0).sample(6.0)


# --------------------------------------------------------------------------
# csv
# --------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    src = reference(**{"sinusoid.start_s": 0.0, "sinusoid.period_s": 2.0})
    wt, wq = window(src, 0.0, 401, 0.01)
    path = tmp_path / "ref.csv"
    write_trajectory_csv(path, wt, wq[:, 0], wq[:, 1], comment="test\nround trip")
    t, h, k = read_trajectory_csv(path)
    np.testing.assert_array_equal(t, wt)
    np.testing.assert_array_equal(h, wq[:, 0])
    np.testing.assert_array_equal(k, wq[:, 1])
    # playback reproduces the source, exactly at the samples, closely between
    lin = reference(type="csv", **{"csv.path": str(path)})
    cub = CsvTrajectory(path, "cubic")
    for ti in (0.0, 0.5, 1.23, 3.99):
        assert lin.sample(ti).q_rad == pytest.approx(src.sample(ti).q_rad, abs=1e-12)
    for ti in np.linspace(0.1, 3.9, 50):
        s = src.sample(ti)
        assert lin.sample(ti).q_rad == pytest.approx(s.q_rad, abs=2e-4)
        assert cub.sample(ti).q_rad == pytest.approx(s.q_rad, abs=1e-6)
        assert cub.sample(ti).dq_rad_s == pytest.approx(s.dq_rad_s, abs=1e-4)
    num_derivative_check(cub, np.linspace(0.105, 3.9, 20), tol_v=1e-6, tol_a=1e-2)


def test_csv_degrees_and_hold_outside(tmp_path):
    path = tmp_path / "deg.csv"
    path.write_text("# comment\n\ntime_s , knee_deg,hip_deg,extra\n"
                    "0.0,10,20,x\n1.0,30,40,y\n")
    tr = CsvTrajectory(path, start_time_s=2.0)
    assert tr.sample(0.0) == ((20 * DEG, 10 * DEG), (0.0, 0.0), (0.0, 0.0))
    q, dq, _ = tr.sample(2.5)
    assert q == pytest.approx((30 * DEG, 20 * DEG)) and dq == pytest.approx((20 * DEG, 20 * DEG))
    assert tr.sample(10.0).q_rad == pytest.approx((40 * DEG, 30 * DEG))


@pytest.mark.parametrize("text, match", [
    ("", "no header"),
    ("hip_rad,knee_rad\n0,0\n", "missing column 'time_s'"),
    ("time_s,knee_rad\n0,0\n1,1\n", "hip_rad.*neither"),
    ("time_s,hip_rad,hip_deg,knee_rad\n0,0,0,0\n1,1,1,1\n", "hip_rad.*both"),
    ("time_s,hip_rad,knee_rad\n0,0,0\n1,abc,0\n", "line 3: column 'hip_rad'.*'abc'"),
    ("time_s,hip_rad,knee_rad\n0,0,0\n1,0\n", "line 3: 2 fields"),
    ("time_s,hip_rad,knee_rad\n0,0,0\n# c\n0,1,1\n", "line 4: column 'time_s'.*increase"),
    ("time_s,hip_rad,knee_rad\n0,0,0\n1,0,nan\n", "line 3: column 'knee_rad'.*not finite"),
    ("time_s,hip_rad,knee_rad\n0,0,0\n", "at least 2"),
    ("time_s,hip_rad,knee_rad,time_s\n0,0,0,0\n", "duplicate"),
])
def test_csv_malformed(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as exc:
        read_trajectory_csv(path)
    assert "bad.csv" in str(exc.value)
    with pytest.raises(ValueError, match="reference.csv.*bad.csv"):
        reference(type="csv", **{"csv.path": str(path)})


def test_csv_missing_file(tmp_path):
    with pytest.raises(ValueError, match="reference.csv.path: file not found: .*nope.csv"):
        reference(type="csv", **{"csv.path": str(tmp_path / "nope.csv")})


# --------------------------------------------------------------------------
# factory
# --------------------------------------------------------------------------
def test_the_config_is_the_one_schema():
    """Bad reference settings are the config loader's errors; what it accepts builds."""
    with pytest.raises(ConfigError, match="reference.type"):
        reference(type="spiral")
    with pytest.raises(ConfigError, match="period_s"):
        reference(**{"sinusoid.period_s": 0.0})
    with pytest.raises(ConfigError, match="csv"):
        reference(type="csv")   # the csv block (its path) is required
    for kind in ("sinusoid", "step", "ramp", "gait"):
        tr = reference(type=kind)
        assert tr.type_name == kind
    with pytest.raises(ValueError, match="a Trajectory"):
        make_reference(CFG, {"type": "step"})
    step = StepTrajectory((0.0, 0.0), (0.1, 0.1), 1.0)
    assert make_reference(CFG, step) is step


def test_samples_are_finite_numbers_only():
    with pytest.raises(ValueError):
        make_reference(CFG).sample(math.nan)
