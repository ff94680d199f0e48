"""Build joint controllers by name (:data:`KINDS`, the config's ``controller.type`` choices)
from plain numbers; those of a loaded config: ``control_loop.control_loop_from_config``.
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


def make_controller(kind: str, K: float, B: float, L: float, H: float,
                    F: float, T: float) -> ProxySlidingModeController | PIDController:
    """A new controller of ``kind`` (K bar/rad, B bar·s/rad, L bar/(rad·s), H s, F bar, T s);
    ValueError for an unknown kind or invalid gains."""
    if kind == "psmc":
        return ProxySlidingModeController(K, B, L, H, F, T)
    if kind in ("pid", "pid_antiwindup"):
        return PIDController(K, B, L, H, F, T, anti_windup=kind == "pid_antiwindup")
    raise ValueError(
        f"unknown controller kind {kind!r}; expected one of {', '.join(KINDS)}")
