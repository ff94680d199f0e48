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

from .common import ControllerBase, Fault, Gains, InlineUpdate, is_finite_number, saturation_lines, validate_gains

__all__ = ["ProxySlidingModeController"]


class ProxySlidingModeController(ControllerBase):
    """Exact discrete-time PSMC for one joint (MODEL.md §1.7).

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

    __slots__ = (
        # coefficients of the closed form, recomputed by set_gains
        "_c_sigma", "_c_da", "_h_over_T", "_g_tau", "_g_da", "_g_a",
        # state
        "_a", "_da", "_q_prev", "_qr_prev",
    )

    def __init__(self, K: float, B: float, L: float, H: float, F: float,
                 T: float) -> None:
        self._init_common(T)
        self._a = 0.0
        self._da = 0.0
        self._q_prev = 0.0
        self._qr_prev = 0.0
        self._apply_gains(validate_gains(K, B, L, H, F))

    # ------------------------------------------------------------------ gains
    def _apply_gains(self, g: Gains) -> None:
        T = self._T
        K, B, L, H, F = g
        den = B + K * T + L * T * T  # > 0: validate_gains forbids K=B=L=0
        self._gains = g
        self._c_sigma = den / (H + T)
        self._c_da = (K * H - B + L * H * T) / (H + T)
        self._L = L
        self._F = F
        self._h_over_T = H / T
        self._g_tau = T / den
        self._g_da = B / den
        self._g_a = L * T / den

    def _scale_integral(self, factor: float) -> None:
        self._a *= factor

    # ------------------------------------------------------------------ reset
    def reset(self, q_meas_rad: float, q_ref_rad: float | None = None,
              output_bar: float = 0.0) -> float:
        """Restart the controller at the measured position.

        Puts the proxy on the object (∇a = 0) and sets a = u0/L so that the
        integral term produces ``output_bar`` (clipped to ±F): with
        q_ref = q_meas the next update outputs exactly that value (bumpless
        start).  The previous samples of the backward differences are set to
        (q_meas, q_ref), so the first update has no derivative kick.  Clears
        the fault.

        Args:
            q_meas_rad: measured joint angle (rad).
            q_ref_rad: reference at the reset (rad); default q_meas.
            output_bar: output to continue from (bar), e.g. the command that
                is currently applied.  With L = 0 there is no integral state
                to hold it and the start is from 0 bar.

        Returns:
            The integral part of the output after the reset, L·a (bar).

        Raises:
            ValueError: if an argument is not a finite number.
        """
        q, qr, u0 = self._reset_args(q_meas_rad, q_ref_rad, output_bar)
        L = self._L
        self._a = u0 / L if L > 0.0 else 0.0
        self._da = 0.0
        self._q_prev = q
        self._qr_prev = qr
        self._initialised = True
        self._missed = 0
        self._err = qr - q
        self._sigma = qr - q
        self._proxy = q
        self._out = L * self._a
        self._sat = False
        self._fault = Fault.OK
        return self._out

    # ----------------------------------------------------------------- update
    def update(self, q_ref_rad: float, q_meas_rad: float) -> float:
        """One control sample: return ΔP (bar) to hold for the next T.

        Args:
            q_ref_rad: reference angle q_ref(k) (rad).
            q_meas_rad: measured angle q(k) (rad).

        Returns:
            τ(k) ∈ [−F, F] bar; 0.0 if an input is bad (see :attr:`fault`).
        """
        if not is_finite_number(q_meas_rad):
            return self._reject(Fault.BAD_MEASUREMENT)
        if not is_finite_number(q_ref_rad):
            return self._reject(Fault.BAD_REFERENCE)
        q = float(q_meas_rad)
        qr = float(q_ref_rad)
        if not self._initialised:
            self.reset(q, qr, 0.0)
        q_prev = self._q_prev
        qr_prev = self._qr_prev
        if self._missed:
            # Differences over the gap left by rejected samples (see module
            # docstring): interpolated previous sample, no derivative kick.
            n = self._missed + 1
            q_prev = q - (q - q_prev) / n
            qr_prev = qr - (qr - qr_prev) / n
            self._missed = 0

        e = qr - q
        sigma = e + self._h_over_T * ((qr - qr_prev) - (q - q_prev))
        a = self._a
        da = self._da
        tau = self._c_sigma * sigma + self._c_da * da + self._L * a
        F = self._F
        if tau >= F:
            tau = F
            sat = True
        elif tau <= -F:
            tau = -F
            sat = True
        else:
            sat = False
        # The saturated tau drives the proxy: this is what prevents windup.
        da = self._g_tau * tau + self._g_da * da - self._g_a * a
        self._da = da
        self._a = a + self._T * da

        self._q_prev = q
        self._qr_prev = qr
        self._out = tau
        self._err = e
        self._sigma = sigma
        self._proxy = q + da
        self._sat = sat
        self._fault = Fault.OK
        return tau

    # ------------------------------------------------------- generated code
    def inline_source(self, j: str, q: str, qr: str, out: str) -> InlineUpdate:
        """:meth:`reset` ``(q, qr, 0.0)`` and :meth:`update` ``(qr, q)`` for finite inputs as
        source lines, with the same float operations in the same order (the fused offline
        loop of ``exo_tools.simulate``; test/test_fast_loop.py checks it bit for bit).

        ``q``/``qr`` name the measured/reference angle (rad); the update sets ``out`` (ΔP,
        bar) and ``px_<j>``, ``sg_<j>``, ``st_<j>`` (proxy position, σ, saturated).  All
        other names end in ``_<j>``.  The gains are those of now.
        """
        L = self._L
        c = {f"HOT_{j}": self._h_over_T, f"CS_{j}": self._c_sigma, f"CDA_{j}": self._c_da,
             f"L_{j}": L, f"F_{j}": self._F, f"NF_{j}": -self._F, f"GT_{j}": self._g_tau,
             f"GDA_{j}": self._g_da, f"GA_{j}": self._g_a, f"T_{j}": self._T,
             f"A0_{j}": 0.0 / L if L > 0.0 else 0.0,   # reset: a = u0/L with u0 = 0
             f"PX0_{j}": self._proxy, f"SG0_{j}": self._sigma, f"ST0_{j}": self._sat}
        init = [f"px_{j} = PX0_{j}; sg_{j} = SG0_{j}; st_{j} = ST0_{j}"]
        reset = [f"a_{j} = A0_{j}; da_{j} = 0.0; qp_{j} = {q}; qrp_{j} = {qr}"]
        update = [
            f"e_{j} = {qr} - {q}",
            f"sg_{j} = e_{j} + HOT_{j}*(({qr} - qrp_{j}) - ({q} - qp_{j}))",
            f"{out} = CS_{j}*sg_{j} + CDA_{j}*da_{j} + L_{j}*a_{j}",
            *saturation_lines(out, j),
            f"da_{j} = GT_{j}*{out} + GDA_{j}*da_{j} - GA_{j}*a_{j}",   # the saturated τ: no windup
            f"a_{j} = a_{j} + T_{j}*da_{j}",
            f"qp_{j} = {q}; qrp_{j} = {qr}",
            f"px_{j} = {q} + da_{j}",
        ]
        return InlineUpdate(c, init, reset, update)

    @property
    def proxy_offset_rad(self) -> float:
        """∇a = proxy − object (rad)."""
        return self._da

    @property
    def integral_rad_s(self) -> float:
        """A = ∫(proxy − object) dt (rad·s); L·a is the integral term."""
        return self._a

    def __repr__(self) -> str:
        g = self._gains
        return (f"ProxySlidingModeController(K={g.K}, B={g.B}, L={g.L}, "
                f"H={g.H}, F={g.F}, T={self._T})")

