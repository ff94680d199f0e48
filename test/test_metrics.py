"""exo_tools.metrics: tracking metrics and trajectory comparisons on signals with known answers."""
import json
import math

import numpy as np
import pytest

from exo_tools.metrics import compare_trajectories, phase_lag, tracking_metrics, window_mask

DT = 0.0005


def grid(t0=0.0, t1=20.0):
    return t0 + DT * np.arange(int(round((t1 - t0) / DT)))


def test_tracking_metrics_known_values():
    t = grid(0.0, 10.0)
    ref = np.column_stack((np.zeros_like(t), np.zeros_like(t)))
    err_h = np.radians(0.5) * np.sin(2 * np.pi * t)          # RMS 0.5/√2 deg, max 0.5 deg
    err_k = np.where(t < 5.0, np.radians(10.0), np.radians(0.2))  # large only before 5 s
    q = ref - np.column_stack((err_h, err_k))
    dp = np.column_stack((np.where(t < 5.0, 3.0, 1.5 * np.cos(t)), np.full_like(t, -2.5)))
    sat = np.column_stack((t < 5.0, np.zeros_like(t, dtype=bool)))
    sat[t >= 9.0, 1] = True                                   # 1 s of 5 s in the window
    m = tracking_metrics(t, ref, q, dp, sat, t_start_s=5.0)
    assert m["hip"]["rms_error_deg"] == pytest.approx(0.5 / math.sqrt(2), rel=1e-6)
    assert m["hip"]["max_error_deg"] == pytest.approx(0.5, rel=1e-6)
    assert m["hip"]["mean_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["knee"]["rms_error_deg"] == pytest.approx(0.2, rel=1e-12)   # the 10° part is outside
    assert m["knee"]["mean_error_deg"] == pytest.approx(0.2, rel=1e-12)  # sign: e = ref − q > 0
    assert m["hip"]["max_abs_delta_p_bar"] == pytest.approx(1.5, rel=1e-3)
    assert m["knee"]["max_abs_delta_p_bar"] == 2.5
    assert m["hip"]["saturated_fraction"] == 0.0
    assert m["knee"]["saturated_fraction"] == pytest.approx(0.2, abs=1e-3)
    assert m["hip"]["samples"] == np.count_nonzero(t >= 5.0)
    json.dumps(m, allow_nan=False)


def test_window_is_half_open_and_tolerates_tick_rounding():
    t = 3 * 0.1 + DT * np.arange(10)     # 0.30000000000000004 ...
    assert window_mask(t, 0.3).all()
    assert window_mask(t, None, 0.3 + 2 * DT).sum() == 2
    with pytest.raises(ValueError, match="no samples"):
        tracking_metrics(t, t, t, t_start_s=5.0, joints=("hip",))


def test_tracking_metrics_optional_inputs_and_shapes():
    t = grid(0.0, 1.0)
    q = np.column_stack((t, t))
    m = tracking_metrics(t, q, q)
    assert m["hip"]["rms_error_deg"] == 0.0
    assert m["hip"]["max_abs_delta_p_bar"] is None and m["hip"]["saturated_fraction"] is None
    with pytest.raises(ValueError):
        tracking_metrics(t, q, q[:-1])
    with pytest.raises(ValueError):
        tracking_metrics(t, q[:, :1], q[:, :1])            # one column, two joint names


@pytest.mark.parametrize("lag", [0.0, 0.00017, 0.0123, -0.0371, 0.25])
def test_phase_lag_sub_sample(lag):
    # 20.3 s: not a whole number of periods (a plain cross-correlation would be biased)
    t = grid(0.0, 20.3)
    a = np.sin(2 * np.pi * t / 4.0)
    b = 0.8 * np.sin(2 * np.pi * (t - lag) / 4.0) + 0.3      # other gain and offset
    assert phase_lag(t, a, b, max_lag_s=1.0) == pytest.approx(lag, abs=1e-9)
    assert phase_lag(t, b, a, max_lag_s=1.0) == pytest.approx(-lag, abs=1e-9)


def test_phase_lag_of_identical_and_short_non_periodic_records():
    t = grid(10.0, 12.0)                        # 2 s of a gait-like, non-periodic signal
    a = np.sin(2.1 * t) + 0.4 * np.sin(5.3 * t + 1.0) + 0.05 * t * t
    assert phase_lag(t, a, a, max_lag_s=1.0) == pytest.approx(0.0, abs=1e-12)
    lag = 0.0042
    b = np.sin(2.1 * (t - lag)) + 0.4 * np.sin(5.3 * (t - lag) + 1.0) + 0.05 * (t - lag) ** 2
    assert phase_lag(t, a, b, max_lag_s=1.0) == pytest.approx(lag, abs=1e-6)   # 0.2 % of a sample


def test_phase_lag_periodic_picks_the_peak_nearest_zero():
    t = grid(0.0, 30.0)
    a = np.sin(2 * np.pi * t / 4.0)
    b = np.sin(2 * np.pi * (t - 0.3) / 4.0)
    assert phase_lag(t, a, b) == pytest.approx(0.3, abs=1e-6)   # search ±7.5 s spans 3 peaks


def test_phase_lag_broadband_and_degenerate():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(5000)
    t = np.arange(5000) * 0.001
    assert phase_lag(t, x, np.roll(x, 7)) == pytest.approx(0.007, abs=2e-5)
    assert math.isnan(phase_lag(t, np.ones(5000), x))
    with pytest.raises(ValueError, match="uniformly"):
        phase_lag(np.sort(rng.random(100)), x[:100], x[:100])


def test_compare_trajectories():
    t = grid(10.0, 30.0)
    a = np.column_stack((np.radians(20 - 25 * np.cos(2 * np.pi * (t - 5) / 4)),
                         np.radians(37.5 - 32.5 * np.cos(2 * np.pi * (t - 5) / 4))))
    b = np.column_stack((np.radians(20 - 25 * np.cos(2 * np.pi * (t - 5 - 0.02) / 4)),
                         a[:, 1] + np.radians(0.5)))
    c = compare_trajectories(t, a, b)
    assert c["hip"]["phase_lag_s"] == pytest.approx(0.02, abs=1e-7)
    assert c["hip"]["correlation"] == pytest.approx(math.cos(2 * math.pi * 0.02 / 4), rel=1e-4)
    assert c["hip"]["amplitude_ratio"] == pytest.approx(1.0, rel=1e-3)
    # hip: 25° · 2 sin(πτ/T) peak difference
    assert c["hip"]["max_error_deg"] == pytest.approx(50 * math.sin(math.pi * 0.02 / 4), rel=1e-3)
    assert c["knee"]["mean_error_deg"] == pytest.approx(0.5, rel=1e-9)
    assert c["knee"]["rms_error_deg"] == pytest.approx(0.5, rel=1e-9)
    assert c["knee"]["phase_lag_s"] == pytest.approx(0.0, abs=1e-7)
    assert c["knee"]["correlation"] == pytest.approx(1.0, abs=1e-12)
    flat = compare_trajectories(t, a, np.zeros_like(a))
    assert flat["hip"]["correlation"] is None and flat["hip"]["phase_lag_s"] is None
    json.dumps(flat, allow_nan=False)   # JSON-safe (the replay tool prints these)
