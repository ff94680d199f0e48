"""The shared per-tick control rules: start time, reset on arming, bad input, safe hold."""
import math

import pytest

from exo_control.control_loop import ControlLoop, Mode

GAINS = {
    "hip": {"K_bar_per_rad": 60.0, "B_bar_s_per_rad": 2.0, "L_bar_per_rad_s": 300.0, "H_s": 0.2, "F_bar": 3.0},
    "knee": {"K_bar_per_rad": 60.0, "B_bar_s_per_rad": 2.0, "L_bar_per_rad_s": 300.0, "H_s": 0.2, "F_bar": 4.0},
}
T = 0.0005


def make(kind="psmc", start=1.0):
    return ControlLoop(kind, GAINS, T, start)


def test_zero_output_before_start_then_tracking():
    loop = make()
    assert loop.compute(0.5, (0.0, 0.0), (0.2, 0.3)) == [0.0, 0.0]
    assert loop.mode is Mode.WAITING
    dp = list(loop.compute(1.0, (0.0, 0.0), (0.2, 0.3)))
    assert loop.mode is Mode.TRACKING
    assert dp[0] > 0.0 and dp[1] > 0.0  # positive error, flexing output


def test_start_tolerates_rounding_of_the_tick_time():
    loop = make(start=5.0)
    k = 10000
    loop.compute(k * T - 1e-12, (0.0, 0.0), (0.1, 0.1))
    assert loop.mode is Mode.TRACKING


def test_bad_input_never_reaches_the_output():
    loop = make(start=0.0)
    loop.compute(0.0, (0.0, 0.0), (0.1, 0.1))
    for bad in (math.nan, math.inf, -math.inf):
        dp = loop.compute(T, (bad, 0.0), (0.1, 0.1))
        assert dp[0] == 0.0 and math.isfinite(dp[1])
        assert loop.mode is Mode.SAFE_BAD_INPUT
        dp = loop.compute(T, (0.0, 0.0), (0.1, bad))
        assert dp[1] == 0.0
    loop.compute(2 * T, (0.0, 0.0), (0.1, 0.1))
    assert loop.mode is Mode.TRACKING


def test_safe_hold_resets_on_the_leg_when_data_returns():
    loop = make(start=0.0)
    for k in range(2000):  # wind up some integral state on a stuck leg
        loop.compute(k * T, (0.0, 0.0), (0.5, 0.5))
    assert loop.controllers[0].integral_rad_s != 0.0
    assert loop.hold_safe(Mode.SAFE_STALE_FEEDBACK) == [0.0, 0.0]
    assert loop.mode is Mode.SAFE_STALE_FEEDBACK
    # Data returns with the leg already at the reference: reset means no stored push.
    dp = loop.compute(2000 * T, (0.5, 0.5), (0.5, 0.5))
    assert dp == [0.0, 0.0]
    assert loop.controllers[0].proxy_position_rad == pytest.approx(0.5)


def test_gain_change_is_validated_and_atomic():
    loop = make()
    with pytest.raises(ValueError):
        loop.set_gains("hip", K_bar_per_rad=-1.0)
    assert loop.controllers[0].gains.K == 60.0
    with pytest.raises(ValueError):
        loop.set_gains("hip", Q=1.0)
    loop.set_gains("knee", F_bar=3.5)
    assert loop.controllers[1].gains.F == 3.5
    loop.set_kind("pid")  # the new controllers take the gains as changed, the refused ones not
    assert loop.controllers[0].gains.K == 60.0 and loop.controllers[1].gains.F == 3.5


def test_kind_switch_keeps_joints_and_rejects_unknown():
    loop = make()
    loop.set_kind("pid")
    assert loop.kind == "pid" and len(loop.controllers) == 2
    with pytest.raises(ValueError):
        loop.set_kind("bang_bang")
