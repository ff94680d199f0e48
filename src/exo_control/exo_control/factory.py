"""Build joint controllers by name, from plain numbers: ``make_controller(kind, K, B, L, H, F,
T)`` with kind in :data:`KINDS`, the config's ``controller.type`` choices (psmc, pid, and
pid_antiwindup: the PID with conditional integration). The controllers of a loaded config:
``exo_control.control_loop.control_loop_from_config``.
"""

from __future__ import annotations

from exo_rig.config import CONTROLLER_TYPES as KINDS

from .pid import PIDController
from .psmc import ProxySlidingModeController

__all__ = ["KINDS", "GAIN_KEYS", "make_controller"]

#: config key → constructor argument
GAIN_KEYS = {
    "K_bar_per_rad": "K",
    "B_bar_s_per_rad": "B",
    "L_bar_per_rad_s": "L",
    "H_s": "H",
    "F_bar": "F",
}

Controller = ProxySlidingModeController | PIDController


def make_controller(kind: str, K: float, B: float, L: float, H: float,
                    F: float, T: float) -> Controller:
    """Return a new controller of ``kind`` (see :data:`KINDS`).

    Units: K bar/rad, B bar·s/rad, L bar/(rad·s), H s, F bar, T s.

    Raises:
        ValueError: unknown kind or invalid gains.
    """
    if kind == "psmc":
        return ProxySlidingModeController(K, B, L, H, F, T)
    if kind == "pid":
        return PIDController(K, B, L, H, F, T, anti_windup=False)
    if kind == "pid_antiwindup":
        return PIDController(K, B, L, H, F, T, anti_windup=True)
    raise ValueError(
        f"unknown controller kind {kind!r}; expected one of {', '.join(KINDS)}")
