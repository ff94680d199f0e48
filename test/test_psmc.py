"""Tests of exo_control.psmc (and the PSMC/PID equivalence).

The reference for the closed form is an independent implicit solver written
here: it evaluates the two implicit relations of the discrete PSMC
(MODEL.md §1.7)

    τ = K∇a + B∇²a + L a ,    τ ∈ F·Sgn(σ − ∇a − H∇²a)

numerically for each of the three Sgn modes and keeps the consistent one.
"""

import math
import random

import pytest

from exo_control.common import ControllerState, Fault
from exo_control.factory import make_controller
from exo_control.pid import PIDController
from exo_control.psmc import ProxySlidingModeController

DEG = math.pi / 180.0
T = 0.0005
GAINS = dict(K=60.0, B=2.0, L=300.0, H=0.2, F=3.0)  # MODEL.md §4, hip


def psmc(**kw):
    g = dict(GAINS, T=T)
    g.update(kw)
    return ProxySlidingModeController(**g)


# --------------------------------------------------------------------------
# independent implicit solver
# --------------------------------------------------------------------------
class ImplicitPSMC:
    """Enumerates the Sgn modes; a(k) is the unknown of each mode."""

    def __init__(self, K, B, L, H, F, T):
        self.K, self.B, self.L, self.H, self.F, self.T = K, B, L, H, F, T
        self.a = 0.0
        self.da = 0.0
        self.e_prev = None
        self.modes_found = []

    def _relations(self, a_k, sigma):
        T = self.T
        da = (a_k - self.a) / T
        dda = (da - self.da) / T
        tau = self.K * da + self.B * dda + self.L * a_k
        s = sigma - da - self.H * dda
        return tau, s, da

    def _solve_linear(self, fun, target, sigma):
        # fun is affine in a_k: find a_k with fun(a_k) = target from 2 points
        f0 = fun(*self._relations(0.0, sigma))
        f1 = fun(*self._relations(1.0, sigma))
        return (target - f0) / (f1 - f0)

    def step(self, e):
        if self.e_prev is None:
            self.e_prev = e
        sigma = e + self.H * (e - self.e_prev) / self.T
        self.e_prev = e
        candidates = []
        # mode 0: on the surface, |τ| <= F
        a_k = self._solve_linear(lambda tau, s, da: s, 0.0, sigma)
        tau, s, da = self._relations(a_k, sigma)
        if abs(tau) <= self.F * (1 + 1e-12):
            candidates.append((0, a_k, tau, da))
        # modes ±: τ = ±F, surface variable of the same sign
        for sign in (1.0, -1.0):
            a_k = self._solve_linear(lambda tau, s, da: tau, sign * self.F, sigma)
            tau, s, da = self._relations(a_k, sigma)
            if sign * s >= -1e-12 * max(1.0, abs(sigma)):
                candidates.append((sign, a_k, tau, da))
        assert candidates, "no consistent Sgn mode"
        # At a mode boundary two candidates coincide; otherwise exactly one.
        if len(candidates) > 1:
            taus = [c[2] for c in candidates]
            assert max(taus) - min(taus) < 1e-9
        mode, a_k, tau, da = candidates[0]
        self.modes_found.append(mode)
        self.a, self.da = a_k, da
        return tau


def random_signals(rng, n, jumpy):
    """(q_ref, q_meas) sequences: a random-walk reference and a measurement
    that follows it with a slowly decaying random offset; with ``jumpy``
    the reference and the offset jump now and then, so that all three Sgn
    modes (both saturations and the surface) occur."""
    qr = rng.uniform(-1, 1)
    d = 0.0
    out = []
    for _ in range(n):
        qr += rng.gauss(0.0, 0.002)
        d = 0.995 * d + rng.gauss(0.0, 0.0005)
        if jumpy and rng.random() < 0.005:
            qr += rng.uniform(-0.5, 0.5)
        if jumpy and rng.random() < 0.005:
            d += rng.uniform(-0.3, 0.3)
        out.append((qr, qr - d))
    return out


@pytest.mark.parametrize("seed", range(12))
def test_closed_form_equals_implicit_enumeration(seed):
    rng = random.Random(seed)
    K = rng.uniform(0.0, 200.0)
    B = rng.uniform(0.0, 10.0)
    L = rng.choice([0.0, rng.uniform(0.0, 1000.0)])
    H = rng.uniform(0.01, 1.0)
    F = rng.uniform(0.5, 5.0)
    Ts = rng.choice([1e-4, 5e-4, 2e-3, 1e-2])
    ctrl = ProxySlidingModeController(K, B, L, H, F, Ts)
    ref = ImplicitPSMC(K, B, L, H, F, Ts)
    sig = random_signals(rng, 3000, jumpy=True)
    ctrl.reset(sig[0][1], sig[0][0])
    ref.e_prev = sig[0][0] - sig[0][1]
    worst = 0.0
    for qr, q in sig:
        u = ctrl.update(qr, q)
        u_ref = ref.step(qr - q)
        worst = max(worst, abs(u - u_ref), abs(ctrl.integral_rad_s - ref.a) * max(L, 1.0),
                    abs(ctrl.proxy_offset_rad - ref.da) * max(K, 1.0))
        assert abs(u) <= F
    assert worst < 1e-9
    # the random inputs exercise all three modes
    assert {0, 1.0, -1.0} <= set(ref.modes_found)


@pytest.mark.parametrize("seed", range(4))
def test_closed_form_satisfies_implicit_relations(seed):
    """Check the controller's own outputs against the two relations."""
    rng = random.Random(100 + seed)
    K, B, L, H, F = 60.0, 2.0, 300.0, 0.2, 3.0
    ctrl = ProxySlidingModeController(K, B, L, H, F, T)
    sig = random_signals(rng, 4000, jumpy=True)
    ctrl.reset(sig[0][1], sig[0][0])
    a_prev, da_prev, e_prev = ctrl.integral_rad_s, ctrl.proxy_offset_rad, sig[0][0] - sig[0][1]
    n_sat = 0
    for qr, q in sig:
        tau = ctrl.update(qr, q)
        e = qr - q
        sigma = e + H * (e - e_prev) / T
        assert ctrl.sliding_variable_rad == pytest.approx(sigma, abs=1e-9)
        a, da = ctrl.integral_rad_s, ctrl.proxy_offset_rad
        assert da == pytest.approx((a - a_prev) / T, abs=1e-9)
        dda = (da - da_prev) / T
        assert tau == pytest.approx(K * da + B * dda + L * a, abs=1e-8)
        s = sigma - da - H * dda
        if abs(tau) < F:
            assert abs(s) < 1e-9
        else:
            n_sat += 1
            assert s * tau >= -1e-9
        assert ctrl.proxy_position_rad == pytest.approx(q + da, abs=1e-15)
        assert ctrl.saturated == (abs(tau) >= F)
        a_prev, da_prev, e_prev = a, da, e
    assert n_sat > 100


def test_huge_F_with_zero_initial_error_equals_pid():
    p = make_controller("psmc", 60.0, 2.0, 300.0, 0.2, 1e12, T)
    q = make_controller("pid", 60.0, 2.0, 300.0, 0.2, 1e12, T)
    p.reset(0.1, 0.1)
    q.reset(0.1, 0.1)
    worst = 0.0
    for k in range(20000):
        t = k * T
        qr = 0.1 + 0.5 * math.sin(3.0 * t)
        qm = 0.1 + 0.4 * math.sin(3.0 * t - 0.2)
        worst = max(worst, abs(p.update(qr, qm) - q.update(qr, qm)))
    assert worst < 1e-10  # observed ~1.4e-12 bar


def test_unsaturated_psmc_equals_pid_with_finite_F():
    """Small errors never reach F = 3 bar: PSMC and clipped PID coincide."""
    p = psmc()
    q = make_controller("pid", **GAINS, T=T)
    p.reset(0.0)
    q.reset(0.0)
    for k in range(10000):
        qr = 0.002 * math.sin(2.0 * k * T)
        u = p.update(qr, 0.0)
        assert abs(u) < 3.0
        assert u == pytest.approx(q.update(qr, 0.0), abs=1e-10)


def test_sign_convention_positive_error_gives_positive_output():
    c = psmc()
    c.reset(0.0)
    assert c.update(0.1, 0.0) > 0.0
    assert c.error_rad == pytest.approx(0.1)
    c.reset(0.0)
    assert c.update(-0.1, 0.0) < 0.0


# --------------------------------------------------------------------------
# reset / bumpless start
# --------------------------------------------------------------------------
def test_reset_bumpless_from_given_output():
    c = psmc()
    assert c.reset(0.3, 0.3, output_bar=1.7) == pytest.approx(1.7)
    assert c.proxy_offset_rad == 0.0
    assert c.integral_rad_s == pytest.approx(1.7 / 300.0)
    for _ in range(100):
        assert c.update(0.3, 0.3) == pytest.approx(1.7, abs=1e-12)
    assert not c.saturated


def test_reset_clips_output_to_F_and_L_zero_starts_from_zero():
    c = psmc()
    assert c.reset(0.0, output_bar=10.0) == pytest.approx(3.0)
    assert c.update(0.0, 0.0) == pytest.approx(3.0)
    c0 = psmc(L=0.0)
    assert c0.reset(0.0, output_bar=2.0) == 0.0
    assert c0.update(0.0, 0.0) == 0.0


def test_reset_with_error_has_no_derivative_kick():
    c = psmc()
    c.reset(0.0, 0.1)  # q_ref = 0.1 rad ahead of the joint
    u = c.update(0.1, 0.0)
    # σ = e (no H·∇e term): τ* = (B + KT + LT²)/(H + T) · e
    expected = (2.0 + 60.0 * T + 300.0 * T * T) / (0.2 + T) * 0.1
    assert u == pytest.approx(expected, rel=1e-12)
    assert c.sliding_variable_rad == pytest.approx(0.1)


def test_first_update_without_reset_is_an_implicit_reset():
    a = psmc()
    b = psmc()
    b.reset(0.2, 0.25, 0.0)
    assert a.update(0.25, 0.2) == b.update(0.25, 0.2)


def test_reset_rejects_non_finite():
    c = psmc()
    for args in [(math.nan,), (0.0, math.inf), (0.0, 0.0, math.nan)]:
        with pytest.raises(ValueError):
            c.reset(*args)


# --------------------------------------------------------------------------
# no windup
# --------------------------------------------------------------------------
def _windup_scenario(ctrl):
    """10 s blocked joint with 1 rad error (saturated), then the reference
    ramps down to 0.05 rad below the joint within 1 s and stays there.
    Returns the time the output first drops below +F and the output 1 s
    after the end of the ramp."""
    ctrl.reset(0.0, 1.0)
    t = 0.0
    for _ in range(int(10.0 / T)):
        ctrl.update(1.0, 0.0)
        t += T
    assert ctrl.saturated and ctrl.output_bar == pytest.approx(3.0)
    t_leave = None
    n_ramp = int(1.0 / T)
    for k in range(n_ramp + int(1.0 / T)):
        qr = 1.0 - 1.05 * min(1.0, (k + 1) / n_ramp)
        u = ctrl.update(qr, 0.0)
        if t_leave is None and u < 3.0:
            t_leave = (k + 1) * T
    return t_leave, u


def test_psmc_leaves_saturation_as_soon_as_error_allows():
    c = psmc()
    t_leave, u_end = _windup_scenario(c)
    # The bounded integral (L·a ≤ F) lets the output drop while the error is
    # still positive (σ = e + H ė < 0 from e < 0.21 rad on): t < 1 s.
    assert t_leave is not None and t_leave < 0.85
    assert u_end < 0.0  # and it swings to the other side for the (blocked) error


def test_pid_without_antiwindup_stays_saturated():
    c = make_controller("pid", **GAINS, T=T)
    t_leave, u_end = _windup_scenario(c)
    assert t_leave is None          # still clipped 1 s after the error reversed
    assert u_end == pytest.approx(3.0)
    assert c.integral_rad_s > 9.0   # ≈ 10 rad·s of wound-up integral


def test_pid_antiwindup_leaves_saturation_early():
    c = make_controller("pid_antiwindup", **GAINS, T=T)
    t_leave, u_end = _windup_scenario(c)
    assert t_leave is not None and t_leave < 1.0
    assert u_end < 0.0


# --------------------------------------------------------------------------
# closed loop on a tiny independent test plant
# --------------------------------------------------------------------------
def closed_loop_step(ctrl, q0=10 * DEG, q1=40 * DEG, t_end=5.0):
    """Linear 1-DOF joint J q̈ = c ΔP − k q − b q̇ (the default hip pair
    linearised at |sin θ| = 0.5: c = 42 N·m/bar, k = 128 N·m/rad,
    b = 18 N·m·s/rad, J = 1 kg·m²), RK4 with ZOH, T = 0.5 ms; starts at rest
    at q0 holding its static pressure; the reference steps to q1."""
    J, c, k, b = 1.0, 42.0, 128.0, 18.0
    q, v = q0, 0.0
    ctrl.reset(q, q, k * q0 / c)
    qs = []
    for _ in range(int(t_end / T)):
        u = ctrl.update(q1, q)

        def f(q_, v_, u=u):
            return v_, (c * u - k * q_ - b * v_) / J
        k1 = f(q, v)
        k2 = f(q + 0.5 * T * k1[0], v + 0.5 * T * k1[1])
        k3 = f(q + 0.5 * T * k2[0], v + 0.5 * T * k2[1])
        k4 = f(q + T * k3[0], v + T * k3[1])
        q += T / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += T / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        qs.append(q)
    overshoot = max(qs) - q1
    settle = 0.0
    for i in range(len(qs) - 1, -1, -1):
        if abs(qs[i] - q1) > 0.5 * DEG:
            settle = (i + 1) * T
            break
    return overshoot, settle


def test_large_step_psmc_no_overshoot_pid_overshoots():
    ov_psmc, ts_psmc = closed_loop_step(psmc())
    ov_pid, _ = closed_loop_step(make_controller("pid", **GAINS, T=T))
    ov_aw, _ = closed_loop_step(make_controller("pid_antiwindup", **GAINS, T=T))
    assert ov_psmc < 0.01 * DEG
    assert ov_pid > 5.0 * DEG       # windup at the ±F clip (observed 9.8°)
    assert ov_aw < ov_pid
    assert 0.5 < ts_psmc < 1.2      # observed 0.85 s (MODEL.md §5: 0.85 s)


@pytest.mark.parametrize("H", [0.1, 0.2, 0.5])
def test_recovery_time_constant_is_H(H):
    """On the sliding surface e + H ė = 0: e decays as exp(−t/H), so the
    0.5° settling from a 30° error takes about H ln(60)."""
    ov, ts = closed_loop_step(psmc(H=H))
    assert ov < 0.01 * DEG
    assert ts == pytest.approx(H * math.log(30.0 / 0.5), rel=0.25)


# --------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------
@pytest.mark.parametrize("bad, word", [
    (dict(K=-1.0), "K"), (dict(B=-0.1), "B"), (dict(L=-5.0), "L"),
    (dict(H=0.0), "H"), (dict(H=-0.2), "H"), (dict(F=0.0), "F"),
    (dict(F=-3.0), "F"), (dict(K=math.nan), "K"), (dict(B=math.inf), "B"),
    (dict(L=-math.inf), "L"), (dict(F="3"), "F"), (dict(H=None), None),
    (dict(K=0.0, B=0.0, L=0.0), "all be zero"),
])
def test_set_gains_validation(bad, word):
    c = psmc()
    c.reset(0.0)
    before = c.gains
    if word is None:  # None means "keep": not an error
        c.set_gains(**bad)
        assert c.gains == before
        return
    with pytest.raises(ValueError, match=word):
        c.set_gains(**bad)
    assert c.gains == before  # nothing changed
    with pytest.raises(ValueError):
        ProxySlidingModeController(**dict(GAINS, T=T, **bad))


@pytest.mark.parametrize("Ts", [0.0, -1e-3, math.nan, math.inf])
def test_bad_sample_time(Ts):
    with pytest.raises(ValueError, match="T"):
        ProxySlidingModeController(**GAINS, T=Ts)


def test_set_gains_runtime_change_and_bumpless_integral():
    c = psmc()
    c.reset(0.0, 0.0, output_bar=1.5)
    c.update(0.0, 0.0)
    c.set_gains(L=150.0)  # L·a is kept
    assert c.update(0.0, 0.0) == pytest.approx(1.5, abs=1e-12)
    c.set_gains(K=80.0, F=1.0)
    assert c.gains.K == 80.0 and c.gains.F == 1.0
    assert c.update(0.0, 0.0) == pytest.approx(1.0)  # new bound acts at once
    assert c.saturated


# --------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["psmc", "pid", "pid_antiwindup"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None, "x"])
def test_bad_inputs_give_zero_and_keep_state(kind, bad):
    c = make_controller(kind, **GAINS, T=T)
    c.reset(0.1, 0.2, output_bar=1.0)
    for k in range(50):
        c.update(0.2 + 0.001 * k, 0.1)
    snap = c.state()
    internal = (c.integral_rad_s, c.proxy_offset_rad)
    assert c.update(0.25, bad) == 0.0
    assert c.fault is Fault.BAD_MEASUREMENT and c.fault == "bad_measurement"
    assert c.output_bar == 0.0
    assert (c.integral_rad_s, c.proxy_offset_rad) == internal
    assert c.error_rad == snap.error_rad
    assert c.sliding_variable_rad == snap.sliding_variable_rad
    assert c.update(bad, 0.1) == 0.0
    assert c.fault is Fault.BAD_REFERENCE
    assert c.update(bad, bad) == 0.0
    assert c.fault is Fault.BAD_MEASUREMENT  # measurement is checked first
    assert (c.integral_rad_s, c.proxy_offset_rad) == internal
    # recovery: the next valid sample clears the fault
    u = c.update(0.25, 0.1)
    assert c.fault is Fault.OK and math.isfinite(u)


def test_recovery_after_dropouts_has_no_derivative_kick():
    """Moving joint, 3 samples lost: the output after the gap stays close to
    a controller that saw every sample (differences over the gap)."""
    a = psmc()
    b = psmc()
    a.reset(0.0, 0.0)
    b.reset(0.0, 0.0)
    worst = 0.0
    for k in range(2000):
        t = k * T
        qr = 0.3 * math.sin(2.0 * t)
        qm = 0.3 * math.sin(2.0 * t - 0.05)
        ub = b.update(qr, qm)
        if 1000 <= k < 1003:
            assert a.update(qr, math.nan) == 0.0
            continue
        ua = a.update(qr, qm)
        if k >= 1003:
            worst = max(worst, abs(ua - ub))
    assert worst < 0.02  # bar; a naive difference would kick by ≈ 0.5 bar


def test_state_snapshot():
    c = psmc()
    c.reset(0.0, 0.0)
    c.update(0.5, 0.0)
    s = c.state()
    assert isinstance(s, ControllerState)
    assert s.output_bar == c.output_bar and s.saturated == c.saturated
    assert s.proxy_position_rad == c.proxy_position_rad
    assert s.fault == "ok"
    assert c.kind == "psmc"


# --------------------------------------------------------------------------
# factory
# --------------------------------------------------------------------------
def test_factory_kinds_and_errors():
    assert isinstance(make_controller("psmc", **GAINS, T=T), ProxySlidingModeController)
    p = make_controller("pid", **GAINS, T=T)
    # the last coefficient is the law's anti-windup switch
    assert isinstance(p, PIDController) and p.coefficients[-1] == 0.0 and p.kind == "pid"
    aw = make_controller("pid_antiwindup", **GAINS, T=T)
    assert aw.coefficients[-1] == 1.0 and aw.kind == "pid_antiwindup"
    with pytest.raises(ValueError, match="unknown controller kind"):
        make_controller("lqr", **GAINS, T=T)
