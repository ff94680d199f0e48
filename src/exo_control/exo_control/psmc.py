"""Proxy-based sliding mode control (PSMC) of one joint, in exact discrete-time form.

Plain Python floats (no numpy on the per-tick path, no rclpy): the backward-Euler closed form
(Kikuuwe et al., IEEE T-RO 26(4), 2010) of eq. 14–17 of Cao et al. 2018, written out per
sample in docs/MODEL.md §1.7; the class around it: docs/API_exo_control_tools.md. Units and
signs as in :mod:`exo_control.common`; ``∇a = x_proxy − x_object`` (rad), ``a = ∫∇a dt``
(rad·s), so ``proxy_position_rad = q_meas + ∇a``. No windup: the saturated τ(k), not τ*(k),
updates ∇a and a; after a large error the joint returns along σ = e + H ė = 0 (time constant
H, no overshoot).
"""

from __future__ import annotations

from .common import ControllerBase, Gains, integral_for_output, saturate

__all__ = ["ProxySlidingModeController", "psmc_coefficients", "psmc_update", "psmc_reset"]


# The law: plain functions of floats, as those of exo_control.common.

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
    """One sample of the closed form (docs/MODEL.md §1.7) from memory mem = (q(k−1),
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
    """Exact discrete-time PSMC for one joint (module docstring), ``(K, B, L, H, F, T)`` as
    :class:`~exo_control.common.ControllerBase` says (H: the sliding time constant λ; T fixed
    for the controller's life); :attr:`integral_rad_s` = a, :attr:`proxy_offset_rad` = ∇a.
    """

    kind = "psmc"
    __slots__ = ()
    _integral_index = 2   # a in the memory (q(k−1), q_ref(k−1), a, ∇a)
    _offset_index = 3     # ∇a
    _coefficients = staticmethod(psmc_coefficients)
    _law_reset = staticmethod(psmc_reset)
    _law_update = staticmethod(psmc_update)
