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

from .common import ControllerBase, Fault, Gains, InlineUpdate, is_finite_number, saturation_lines, validate_gains

__all__ = ["PIDController"]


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

    __slots__ = ("_K", "_B_over_T", "_H_over_T", "_anti_windup", "_I", "_e_prev")

    def __init__(self, K: float, B: float, L: float, H: float, F: float,
                 T: float, anti_windup: bool = False) -> None:
        self._init_common(T)
        self._anti_windup = bool(anti_windup)
        self._I = 0.0
        self._e_prev = 0.0
        self._apply_gains(validate_gains(K, B, L, H, F))

    @property
    def kind(self) -> str:
        """"pid" or "pid_antiwindup"."""
        return "pid_antiwindup" if self._anti_windup else "pid"

    @property
    def anti_windup(self) -> bool:
        return self._anti_windup

    # ------------------------------------------------------------------ gains
    def _apply_gains(self, g: Gains) -> None:
        self._gains = g
        self._K = g.K
        self._B_over_T = g.B / self._T
        self._L = g.L
        self._F = g.F
        self._H_over_T = g.H / self._T

    def _scale_integral(self, factor: float) -> None:
        self._I *= factor

    # ------------------------------------------------------------------ reset
    def reset(self, q_meas_rad: float, q_ref_rad: float | None = None,
              output_bar: float = 0.0) -> float:
        """Restart: I = u0/L (u0 = ``output_bar`` clipped to ±F; 0 if L = 0),
        e(k−1) = q_ref − q_meas; clears the fault.

        Returns:
            The integral part of the output after the reset, L·I (bar).

        Raises:
            ValueError: if an argument is not a finite number.
        """
        q, qr, u0 = self._reset_args(q_meas_rad, q_ref_rad, output_bar)
        L = self._L
        self._I = u0 / L if L > 0.0 else 0.0
        e = qr - q
        self._e_prev = e
        self._initialised = True
        self._missed = 0
        self._err = e
        self._sigma = e
        self._proxy = q
        self._out = L * self._I
        self._sat = False
        self._fault = Fault.OK
        return self._out

    # ----------------------------------------------------------------- update
    def update(self, q_ref_rad: float, q_meas_rad: float) -> float:
        """One control sample: return ΔP (bar) to hold for the next T.

        Returns 0.0 if an input is bad (see :attr:`fault`).
        """
        if not is_finite_number(q_meas_rad):
            return self._reject(Fault.BAD_MEASUREMENT)
        if not is_finite_number(q_ref_rad):
            return self._reject(Fault.BAD_REFERENCE)
        q = float(q_meas_rad)
        qr = float(q_ref_rad)
        if not self._initialised:
            self.reset(q, qr, 0.0)
        e = qr - q
        de = e - self._e_prev
        if self._missed:
            de /= self._missed + 1  # difference over the gap, no kick
            self._missed = 0
        I_new = self._I + self._T * e
        pd = self._K * e + self._B_over_T * de
        u = pd + self._L * I_new
        F = self._F
        if self._anti_windup and ((u > F and e > 0.0) or (u < -F and e < 0.0)):
            # Conditional integration: this increment would only push the
            # output further into the bound, so it is not integrated.
            u = pd + self._L * self._I
        else:
            self._I = I_new
        if u >= F:
            out = F
            sat = True
        elif u <= -F:
            out = -F
            sat = True
        else:
            out = u
            sat = False
        self._e_prev = e
        self._out = out
        self._err = e
        self._sigma = e + self._H_over_T * de
        self._proxy = q
        self._sat = sat
        self._fault = Fault.OK
        return out

    # ------------------------------------------------------- generated code
    def inline_source(self, j: str, q: str, qr: str, out: str) -> InlineUpdate:
        """:meth:`reset` ``(q, qr, 0.0)`` and :meth:`update` ``(qr, q)`` for finite inputs as
        source lines, with the same float operations in the same order (the fused offline
        loop of ``exo_tools.simulate``; test/test_fast_loop.py checks it bit for bit).

        ``q``/``qr`` name the measured/reference angle (rad); the update sets ``out`` (ΔP,
        bar) and ``px_<j>``, ``sg_<j>``, ``st_<j>`` (proxy position = q, σ, saturated).  All
        other names end in ``_<j>``.  The gains are those of now.
        """
        L = self._L
        c = {f"K_{j}": self._K, f"BOT_{j}": self._B_over_T, f"HOT_{j}": self._H_over_T,
             f"L_{j}": L, f"F_{j}": self._F, f"NF_{j}": -self._F, f"T_{j}": self._T,
             f"I0_{j}": 0.0 / L if L > 0.0 else 0.0,   # reset: I = u0/L with u0 = 0
             f"PX0_{j}": self._proxy, f"SG0_{j}": self._sigma, f"ST0_{j}": self._sat}
        init = [f"px_{j} = PX0_{j}; sg_{j} = SG0_{j}; st_{j} = ST0_{j}"]
        reset = [f"i_{j} = I0_{j}; ep_{j} = {qr} - {q}"]
        update = [
            f"e_{j} = {qr} - {q}",
            f"de_{j} = e_{j} - ep_{j}",
            f"in_{j} = i_{j} + T_{j}*e_{j}",
            f"pd_{j} = K_{j}*e_{j} + BOT_{j}*de_{j}",
            f"{out} = pd_{j} + L_{j}*in_{j}",
        ]
        if self._anti_windup:  # conditional integration
            update += [
                f"if ({out} > F_{j} and e_{j} > 0.0) or ({out} < NF_{j} and e_{j} < 0.0):",
                f"    {out} = pd_{j} + L_{j}*i_{j}",
                "else:",
                f"    i_{j} = in_{j}",
            ]
        else:
            update.append(f"i_{j} = in_{j}")
        update += [
            *saturation_lines(out, j),
            f"ep_{j} = e_{j}",
            f"sg_{j} = e_{j} + HOT_{j}*de_{j}",
            f"px_{j} = {q}",
        ]
        return InlineUpdate(c, init, reset, update)

    @property
    def proxy_offset_rad(self) -> float:
        """Always 0.0: the PID has no proxy."""
        return 0.0

    @property
    def integral_rad_s(self) -> float:
        """I = Σ T e (rad·s); L·I is the integral term."""
        return self._I

    def __repr__(self) -> str:
        g = self._gains
        return (f"PIDController(K={g.K}, B={g.B}, L={g.L}, H={g.H}, "
                f"F={g.F}, T={self._T}, anti_windup={self._anti_windup})")

