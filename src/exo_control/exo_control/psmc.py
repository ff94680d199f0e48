"""Proxy-based sliding mode control (PSMC), exact discrete-time form.

Kikuuwe, Yasukouchi, Fujimoto, Yamamoto, "Proxy-based sliding mode control:
a safer extension of PID position control", IEEE T-RO 26(4), 2010; the
continuous law is eq. 14–17 of Cao et al. 2018.  This module implements the
backward-Euler closed form of MODEL.md §1.7 for ONE joint, in plain Python
floats (no numpy on the per-tick path, no rclpy).

Units and signs
---------------
* q_ref, q_meas in rad; output ΔP in bar; sample time T in s.
* error ``e = q_ref − q_meas``.  A positive ΔP inflates the flexor muscle and
  deflates the extensor, i.e. it is a flexing (positive) torque, so a
  positive error gives a positive output.
* gains: K bar/rad, B bar·s/rad, L bar/(rad·s), H s, F bar (see
  :mod:`exo_control.common`).

The law
-------
A virtual "proxy" is coupled to the joint ("object") by a PID coupling and is
driven towards the sliding surface by an ideal relay of amplitude F.  With
``a = ∫(x_proxy − x) dt`` and ∇ the backward difference divided by T, the
pair ``τ = K∇a + B∇²a + L a``,  ``τ ∈ F·Sgn(σ − ∇a − H∇²a)`` has the exact
per-sample solution (k = current sample)::

    σ(k)  = e(k) + H [(q_ref(k) − q_ref(k−1)) − (q(k) − q(k−1))] / T
    τ*(k) = (B + KT + LT²)/(H + T) · σ(k)
            + (KH − B + LHT)/(H + T) · ∇a(k−1) + L a(k−1)
    τ(k)  = F sat(τ*(k)/F)                      ← the output ΔP, held (ZOH)
    ∇a(k) = [T τ(k) + B ∇a(k−1) − L T a(k−1)] / (B + KT + LT²)
    a(k)  = a(k−1) + T ∇a(k)

Sign convention of the proxy: ``∇a = x_proxy − x_object``, so the proxy
position is ``proxy_position_rad = q_meas + ∇a(k)`` (rad) and ``a`` (rad·s) is
the integral of that offset.  While the output is not saturated the proxy
sits on the sliding surface; with zero initial error it then sits exactly on
q_ref and the PSMC equals the PID of :mod:`exo_control.pid`.

No windup: it is the saturated τ(k), not τ*(k), that updates ∇a and a, so
``L·a`` can never be driven beyond what the bounded output needs.  After a
large error the joint returns along σ = e + H ė = 0, i.e. exponentially with
time constant H and without overshoot.

Start and reset
---------------
:meth:`ProxySlidingModeController.reset` puts the proxy on the object
(∇a = 0) and sets ``a = u0/L`` so that the integral term already delivers the
output ``u0``; the previous samples used by the backward differences are set
to the reset values (no derivative kick on the first update).  An update
before any reset performs an implicit ``reset(q_meas, q_ref, 0.0)`` first.

Bad inputs
----------
A NaN/±inf/non-numeric measurement or reference never reaches the output:
:meth:`update` returns 0.0 bar (:data:`exo_control.common.SAFE_OUTPUT_BAR`),
leaves the controller state untouched and sets :attr:`fault` to
``Fault.BAD_MEASUREMENT`` (checked first) or ``Fault.BAD_REFERENCE``.  The
next valid update clears the fault.  Because the skipped samples carry no
information, the first valid update after n bad ones takes its backward
differences over the n + 1 sample gap (the previous sample is replaced by the
linear interpolation between the last valid sample and the current one), so
a joint that moved during the gap gives no derivative kick.  After a long
fault, call :meth:`reset` instead.
"""

from __future__ import annotations

from .common import ControllerBase, Gains, integral_for_output, saturate, validate_gains

__all__ = ["ProxySlidingModeController", "psmc_coefficients", "psmc_update", "psmc_reset"]


# ---------------------------------------------------------------------------
# The law: plain functions of floats (the controller node runs them as Python; the
# offline loop compiles these same functions, see exo_sim.jit.compile_plain).
# ---------------------------------------------------------------------------

def psmc_coefficients(g: Gains, T: float) -> tuple:
    """Coefficients of the closed form for gains g = (K, B, L, H, F) and sample time T:
    (c_σ, c_∇a, L, F, H/T, g_τ, g_∇a, g_a, T) with c_σ = (B + KT + LT²)/(H + T),
    c_∇a = (KH − B + LHT)/(H + T), g_τ = T/den, g_∇a = B/den, g_a = LT/den, den = B + KT + LT²
    (> 0: validate_gains forbids K = B = L = 0)."""
    K, B, L, H, F = g
    den = B + K * T + L * T * T
    return (den / (H + T), (K * H - B + L * H * T) / (H + T), L, F, H / T,
            T / den, B / den, L * T / den, T)


def psmc_reset(c, q: float, qr: float, u0: float) -> tuple:
    """Memory after a reset on the object: proxy on the object (∇a = 0), a = u0/L, previous
    samples (q, q_ref); returns (memory, integral part of the output L·a)."""
    L = c[2]
    a = integral_for_output(u0, L)
    return (q, qr, a, 0.0), L * a


def psmc_update(c, q: float, qr: float, mem, gap: int) -> tuple:
    """One sample of the closed form (module docstring) from memory mem = (q(k−1),
    q_ref(k−1), a(k−1), ∇a(k−1)); ``gap`` = samples since the last valid one (1 normally: a
    longer gap takes the differences from the interpolated previous sample, no kick).

    Returns (τ(k) [bar], saturated, e [rad], σ [rad], proxy position q + ∇a(k) [rad], memory)."""
    c_sigma, c_da, L, F, h_over_T = c[0], c[1], c[2], c[3], c[4]
    g_tau, g_da, g_a, T = c[5], c[6], c[7], c[8]
    q_prev, qr_prev, a, da = mem[0], mem[1], mem[2], mem[3]
    if gap > 1:
        q_prev = q - (q - q_prev) / gap
        qr_prev = qr - (qr - qr_prev) / gap
    e = qr - q
    sigma = e + h_over_T * ((qr - qr_prev) - (q - q_prev))
    tau, sat = saturate(c_sigma * sigma + c_da * da + L * a, F)
    # the saturated τ drives the proxy: this is what prevents windup
    da = g_tau * tau + g_da * da - g_a * a
    return tau, sat, e, sigma, q + da, (q, qr, a + T * da, da)


class ProxySlidingModeController(ControllerBase):
    """Exact discrete-time PSMC for one joint (module docstring).

    Args:
        K: proportional gain, bar/rad (≥ 0).
        B: derivative gain, bar·s/rad (≥ 0).
        L: integral gain, bar/(rad·s) (≥ 0).
        H: sliding time constant λ, s (> 0).
        F: output bound, bar (> 0); |output| ≤ F.
        T: sample time, s (> 0); fixed for the controller's life.

    Raises:
        ValueError: for an invalid gain or sample time (reason in message).

    Readable state (after the last update): :attr:`output_bar`,
    :attr:`error_rad`, :attr:`proxy_position_rad`,
    :attr:`sliding_variable_rad`, :attr:`saturated`, :attr:`fault`,
    :attr:`integral_rad_s` (a), :attr:`proxy_offset_rad` (∇a); all of them
    at once with :meth:`state`.
    """

    kind = "psmc"
    __slots__ = ()
    _integral_index = 2   # a in the memory (q(k−1), q_ref(k−1), a, ∇a)
    _offset_index = 3     # ∇a
    _coefficients = staticmethod(psmc_coefficients)
    _law_reset = staticmethod(psmc_reset)
    _law_update = staticmethod(psmc_update)

    def __init__(self, K: float, B: float, L: float, H: float, F: float,
                 T: float) -> None:
        self._init_common(T)
        self._apply_gains(validate_gains(K, B, L, H, F))
