"""Tests of exo_control.pid (plain clipped PID and conditional-integration
anti-windup)."""

import math

import pytest

from exo_control.common import Fault
from exo_control.pid import PIDController

T = 0.0005
GAINS = dict(K=60.0, B=2.0, L=300.0, H=0.2, F=3.0)


def pid(anti_windup=False, **kw):
    g = dict(GAINS, T=T)
    g.update(kw)
    return PIDController(**g, anti_windup=anti_windup)


def test_law_matches_hand_computation():
    """U = K e + B (e − e_prev)/T + L Σ T e, unclipped here."""
    c = pid(F=1e9)
    c.reset(0.0, 0.0)
    errors = [0.01, 0.02, 0.015, -0.005, 0.0, 0.03]
    integ = 0.0
    e_prev = 0.0
    for e in errors:
        integ += T * e
        expected = 60.0 * e + 2.0 * (e - e_prev) / T + 300.0 * integ
        assert c.update(e, 0.0) == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert c.error_rad == e
        assert c.sliding_variable_rad == pytest.approx(e + 0.2 * (e - e_prev) / T)
        e_prev = e
    assert c.integral_rad_s == pytest.approx(integ)


def test_output_clipped_and_flagged():
    c = pid()
    c.reset(0.0, 0.0)
    assert c.update(1.0, 0.0) == 3.0 and c.saturated
    c.reset(0.0, 0.0)
    assert c.update(-1.0, 0.0) == -3.0 and c.saturated
    c.reset(0.0, 0.001)
    assert abs(c.update(0.001, 0.0)) < 3.0 and not c.saturated


def test_no_antiwindup_integral_keeps_growing_while_clipped():
    c = pid()
    c.reset(0.0, 1.0)
    for _ in range(2000):
        c.update(1.0, 0.0)
    assert c.integral_rad_s == pytest.approx(2000 * T * 1.0)


def test_conditional_integration_freezes_integral_in_saturation():
    c = pid(anti_windup=True)
    c.reset(0.0, 1.0)
    for _ in range(2000):
        assert c.update(1.0, 0.0) == 3.0
    # K e alone saturates (60 bar), so no increment is ever integrated
    assert c.integral_rad_s == 0.0
    # an increment that pulls the output back out of saturation is integrated
    c.reset(0.0, 0.0, output_bar=3.0)
    i0 = c.integral_rad_s
    c.update(-0.001, 0.0)
    assert c.integral_rad_s < i0


def test_antiwindup_equals_plain_pid_when_unsaturated():
    a = pid(anti_windup=True)
    b = pid()
    a.reset(0.0)
    b.reset(0.0)
    for k in range(5000):
        qr = 0.003 * math.sin(3.0 * k * T)
        assert a.update(qr, 0.0) == b.update(qr, 0.0)


def test_reset_bumpless_and_no_kick():
    c = pid(F=10.0)
    assert c.reset(0.4, 0.4, output_bar=2.2) == pytest.approx(2.2)
    assert c.update(0.4, 0.4) == pytest.approx(2.2, abs=1e-12)
    c.reset(0.0, 0.1)  # error at reset: no derivative kick on the first update
    assert c.update(0.1, 0.0) == pytest.approx(60.0 * 0.1 + 300.0 * T * 0.1)
    assert c.proxy_position_rad == 0.0 and c.proxy_offset_rad == 0.0  # no proxy


def test_first_update_without_reset():
    a = pid()
    b = pid()
    b.reset(0.2, 0.25)
    assert a.update(0.25, 0.2) == b.update(0.25, 0.2)


@pytest.mark.parametrize("bad", [dict(K=-1), dict(H=0.0), dict(F=0.0), dict(L=math.nan)])
def test_set_gains_validation(bad):
    c = pid()
    before = c.gains
    with pytest.raises(ValueError, match=list(bad)[0]):
        c.set_gains(**bad)
    assert c.gains == before


def test_set_gains_bumpless_integral():
    c = pid()
    c.reset(0.0, 0.0, output_bar=1.2)
    c.set_gains(L=600.0)
    assert c.update(0.0, 0.0) == pytest.approx(1.2, abs=1e-12)


def test_bad_input():
    c = pid()
    c.reset(0.0, 0.0, 1.0)
    i0 = c.integral_rad_s
    assert c.update(math.nan, 0.0) == 0.0 and c.fault is Fault.BAD_REFERENCE
    assert c.update(0.0, math.inf) == 0.0 and c.fault is Fault.BAD_MEASUREMENT
    assert c.integral_rad_s == i0
    assert c.update(0.0, 0.0) == pytest.approx(1.0) and c.fault is Fault.OK
