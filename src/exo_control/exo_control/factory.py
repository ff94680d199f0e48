"""Build joint controllers by name, from plain numbers or a plain dict.

``make_controller(kind, K, B, L, H, F, T)`` with kind in :data:`KINDS`:

* ``"psmc"``           → :class:`exo_control.psmc.ProxySlidingModeController`
* ``"pid"``            → :class:`exo_control.pid.PIDController` (no anti-windup)
* ``"pid_antiwindup"`` → :class:`exo_control.pid.PIDController` with
  conditional integration

``make_controllers(section)`` takes the ``controller`` section of the
configuration as a plain dict (keys ``type``, ``sample_time_s`` and
``joints.<joint>.{K_bar_per_rad, B_bar_s_per_rad, L_bar_per_rad_s, H_s,
F_bar}``) and returns one controller per joint.  It does not read files; the
one loader of ``config/*.yaml`` is ``exo_rig.config``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Union

from .pid import PIDController
from .psmc import ProxySlidingModeController

__all__ = ["KINDS", "GAIN_KEYS", "make_controller", "make_controllers"]

KINDS = ("psmc", "pid", "pid_antiwindup")

#: config key → constructor argument
GAIN_KEYS = {
    "K_bar_per_rad": "K",
    "B_bar_s_per_rad": "B",
    "L_bar_per_rad_s": "L",
    "H_s": "H",
    "F_bar": "F",
}

Controller = Union[ProxySlidingModeController, PIDController]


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


def make_controllers(section: Mapping,
                     joints: tuple[str, ...] = ("hip", "knee")
                     ) -> dict[str, Controller]:
    """One controller per joint from the ``controller`` config section.

    Args:
        section: plain mapping with ``type``, ``sample_time_s`` and
            ``joints: {<joint>: {K_bar_per_rad, B_bar_s_per_rad,
            L_bar_per_rad_s, H_s, F_bar}}``.  Other keys are ignored (they
            belong to the node).
        joints: joints to build, in order.

    Raises:
        ValueError: missing key (named by its dotted path) or invalid value.
    """
    if not isinstance(section, Mapping):
        raise ValueError("controller section must be a mapping")
    for key in ("type", "sample_time_s", "joints"):
        if key not in section:
            raise ValueError(f"controller.{key} is missing")
    per_joint = section["joints"]
    if not isinstance(per_joint, Mapping):
        raise ValueError("controller.joints must be a mapping")
    out: dict[str, Controller] = {}
    for joint in joints:
        if joint not in per_joint or not isinstance(per_joint[joint], Mapping):
            raise ValueError(f"controller.joints.{joint} is missing")
        g = per_joint[joint]
        args = {}
        for key, arg in GAIN_KEYS.items():
            if key not in g:
                raise ValueError(f"controller.joints.{joint}.{key} is missing")
            args[arg] = g[key]
        try:
            out[joint] = make_controller(section["type"], T=section["sample_time_s"],
                                         **args)
        except ValueError as exc:
            raise ValueError(f"controller.joints.{joint}: {exc}") from None
    return out
