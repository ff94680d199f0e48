"""Discrete PID baselines for one joint, with and without anti-windup.

Pure Python floats on the per-tick path, no rclpy.  Same interface as
:class:`exo_control.psmc.ProxySlidingModeController` (``update``, ``reset``,
``set_gains``, state attributes, fault handling), so the controller node can
swap them; see :func:`exo_control.factory.make_controller`.

The law (MODEL.md §1.7, Kikuuwe's comparison baseline)::

    e(k)   = q_ref(k) − q_meas(k)                         (rad)
    I(k)   = I(k−1) + T e(k)                              (rad·s)
    u*(k)  = K e(k) + B (e(k) − e(k−1))/T + L I(k)        (bar)
    u(k)   = F sat(u*(k)/F)                               (bar, the output)

Units and signs as in :mod:`exo_control.common`: positive ΔP = flexing
torque, positive error = reference ahead of the joint in flexion.  H is not
part of the PID law; it is validated like the PSMC's and used only for the
informational sliding variable σ = e + H ∇e reported in :meth:`state`.

* ``anti_windup=False`` (kind ``"pid"``): the plain clipped PID of the
  paper's comparison.  The integral keeps accumulating while the output is
  clipped (windup), which produces the overshoot that the PSMC avoids.
* ``anti_windup=True`` (kind ``"pid_antiwindup"``): *conditional
  integration* (clamping).  The increment T e(k) is not added when the
  output would be saturated with the increment and the increment has the
  sign of the saturation (it would drive the output further into the
  bound); integration that pulls the output out of saturation is always
  allowed.  No extra tuning parameter.  It limits, but does not remove, the
  overshoot after a large step (the integral still accumulates during the
  unsaturated part of the approach).

The PID has no proxy; as the ControllerState message defines, it reports
``proxy_position_rad = q_meas`` (proxy offset 0).

Reset, start and bad inputs behave as for the PSMC: ``reset`` sets
I = u0/L (bumpless start from ``output_bar``) and e(k−1) = q_ref − q_meas
(no derivative kick); a NaN/±inf input gives 0.0 bar, leaves the state
untouched and sets :attr:`fault`; the first valid update after n rejected
samples takes its difference over the n + 1 sample gap.
"""

from __future__ import annotations

from .common import ControllerBase, Gains, integral_for_output, saturate, validate_gains

__all__ = ["PIDController", "pid_coefficients", "pid_update", "pid_reset"]


# ---------------------------------------------------------------------------
# The law: plain functions of floats (the controller node runs them as Python; the
# offline loop compiles these same functions, see exo_sim.jit.compile_plain).
# ---------------------------------------------------------------------------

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
    """Clipped discrete PID, optionally with conditional-integration
    anti-windup.

    Args:
        K: proportional gain, bar/rad (≥ 0).
        B: derivative gain, bar·s/rad (≥ 0).
        L: integral gain, bar/(rad·s) (≥ 0).
        H: s (> 0); not used by the law, only for the reported σ.
        F: output bound, bar (> 0).
        T: sample time, s (> 0).
        anti_windup: False = no anti-windup (Kikuuwe's baseline),
            True = conditional integration.

    Raises:
        ValueError: for an invalid gain or sample time.
    """

    __slots__ = ("_anti_windup",)
    _integral_index = 1   # I in the memory (e(k−1), I, 0, 0)
    _offset_index = None  # no proxy
    _law_reset = staticmethod(pid_reset)
    _law_update = staticmethod(pid_update)

    def __init__(self, K: float, B: float, L: float, H: float, F: float,
                 T: float, anti_windup: bool = False) -> None:
        self._init_common(T)
        self._anti_windup = bool(anti_windup)
        self._apply_gains(validate_gains(K, B, L, H, F))

    def _coefficients(self, g: Gains, T: float) -> tuple:
        return pid_coefficients(g, T, self._anti_windup)

    @property
    def kind(self) -> str:
        """"pid" or "pid_antiwindup"."""
        return "pid_antiwindup" if self._anti_windup else "pid"

    @property
    def anti_windup(self) -> bool:
        return self._anti_windup

    def _repr_extra(self) -> str:
        return f", anti_windup={self._anti_windup}"
