"""Discrete PID baselines for one joint, with and without anti-windup (plain floats, no rclpy).

The PSMC's interface (docs/API_exo_control_tools.md: also the σ and the proxy the PID reports);
the law (docs/MODEL.md §1.7, Kikuuwe's comparison baseline), units and signs as in
:mod:`exo_control.common`::

    e(k) = q_ref(k) − q_meas(k) [rad],  I(k) = I(k−1) + T e(k) [rad·s]
    u(k) = F sat((K e(k) + B (e(k) − e(k−1))/T + L I(k)) / F) [bar]

``pid`` winds up while the output is clipped (the overshoot the PSMC avoids);
``pid_antiwindup`` skips the increment T e(k) when the output would be saturated with it and
it has the sign of the saturation, which limits the overshoot after a large step but does
not remove it.
"""

from __future__ import annotations

from .common import ControllerBase, Gains, integral_for_output, saturate

__all__ = ["PIDController", "pid_coefficients", "pid_update", "pid_reset"]


# The law: plain functions of floats, as those of exo_control.common.

def pid_coefficients(g: Gains, T: float, anti_windup: bool = False) -> tuple:
    """(K, B/T, L, F, H/T, T, anti-windup 1.0/0.0) for gains g = (K, B, L, H, F), sample time T."""
    return (g.K, g.B / T, g.L, g.F, g.H / T, T, 1.0 if anti_windup else 0.0)


def pid_reset(c, q: float, qr: float, u0: float) -> tuple:
    """Memory after a reset: I = u0/L, e(k−1) = q_ref − q; returns (memory, L·I)."""
    L = c[2]
    integral = integral_for_output(u0, L)
    return (qr - q, integral, 0.0, 0.0), L * integral


def pid_update(c, q: float, qr: float, mem, gap: int) -> tuple:
    """One sample of the law (module docstring) from memory mem = (e(k−1), I(k−1), 0, 0);
    ``gap`` = samples since the last valid one (the difference is taken over it, no kick).

    Returns (u(k) [bar], saturated, e [rad], σ = e + H∇e [rad], proxy = q [rad], memory)."""
    K, B_over_T, L, F, H_over_T, T, anti_windup = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    e_prev, integral = mem[0], mem[1]
    e = qr - q
    de = e - e_prev
    if gap > 1:
        de /= gap
    integral_new = integral + T * e
    pd = K * e + B_over_T * de
    u = pd + L * integral_new
    if anti_windup != 0.0 and ((u > F and e > 0.0) or (u < -F and e < 0.0)):
        # conditional integration: this increment would only push the output further into
        # the bound, so it is not integrated
        u = pd + L * integral
    else:
        integral = integral_new
    out, sat = saturate(u, F)
    return out, sat, e, e + H_over_T * de, q, (e, integral, 0.0, 0.0)


class PIDController(ControllerBase):
    """Clipped discrete PID (module docstring): gains and T as
    :class:`~exo_control.common.ControllerBase` says (H only for the reported σ);
    ``anti_windup`` False = Kikuuwe's baseline, True = conditional integration."""

    __slots__ = ("_anti_windup", "kind")
    _integral_index = 1   # I in the memory (e(k−1), I, 0, 0)
    _offset_index = None  # no proxy
    _law_reset = staticmethod(pid_reset)
    _law_update = staticmethod(pid_update)

    def __init__(self, K: float, B: float, L: float, H: float, F: float,
                 T: float, anti_windup: bool = False) -> None:
        self._anti_windup = bool(anti_windup)
        self.kind = "pid_antiwindup" if anti_windup else "pid"
        super().__init__(K, B, L, H, F, T)

    def _coefficients(self, g: Gains, T: float) -> tuple:
        return pid_coefficients(g, T, self._anti_windup)
