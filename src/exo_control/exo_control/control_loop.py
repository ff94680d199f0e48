"""The joint-space control law of one tick, shared by the controller node and the offline
closed loop (`exo simulate`, docs/API_exo_control_loop.md): one controller per joint (PSMC or
PID, :mod:`exo_control.factory`) and the rules around them:

* before ``control_start_s`` ΔP = 0 (mode ``WAITING``), as in the paper's experiment;
* the first tick at or after the start, and the first after any safe hold, resets every
  controller on the measured leg (proxy on the object, output 0 bar), so that a large error
  is closed slowly and without overshoot (PSMC);
* a NaN or infinite measurement or reference never reaches the output: that joint's ΔP is
  0 bar for the tick and the mode says ``SAFE_BAD_INPUT``;
* :meth:`hold_safe` outputs ΔP = 0 for the caller's reasons and re-arms the reset.

Units: angles rad, time s, ΔP bar (positive = flexing). Plain floats on the per-tick path.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from enum import IntEnum

from .common import SAFE_OUTPUT_BAR, Fault, is_finite_number
from .factory import GAIN_KEYS, make_controller


class Mode(IntEnum):
    """Controller modes; the values are those of exo_msgs/msg/ControllerState MODE_*."""

    INACTIVE = 0
    TRACKING = 1
    SAFE_STALE_FEEDBACK = 2
    SAFE_STALE_REFERENCE = 3
    SAFE_BAD_INPUT = 4
    WAITING = 5


class ControlLoop:
    """``kind``: one of factory.KINDS; ``gains``: per joint (in joint order), the config keys
    of factory.GAIN_KEYS; ``sample_time_s`` T [s]; ``control_start_s`` [s] (module docstring)."""

    def __init__(self, kind: str, gains: Mapping[str, Mapping[str, float]],
                 sample_time_s: float, control_start_s: float = 0.0):
        self.joint_names: tuple[str, ...] = tuple(gains)
        self.sample_time_s = float(sample_time_s)
        self.control_start_s = float(control_start_s)
        self._gains = {j: {key: float(g[key]) for key in GAIN_KEYS} for j, g in gains.items()}
        self.set_kind(kind)
        self.mode = Mode.WAITING
        self._safe = (SAFE_OUTPUT_BAR,) * len(self.joint_names)
        self.delta_p_bar = list(self._safe)

    # ---------------------------------------------------------------- per tick
    def before_start(self, t_s: float) -> bool:
        """Whether the sample at t_s (s) comes before ``control_start_s`` (output 0 bar).
        Half a sample of tolerance: t_s comes from integer nanosecond stamps or k*T."""
        return t_s + 0.5 * self.sample_time_s < self.control_start_s

    def compute(self, t_s: float, q_meas_rad: Sequence[float], q_ref_rad: Sequence[float]) -> list[float]:
        """ΔP per joint (bar) for the sample at time t_s, to hold until the next sample: the
        loop's own output list (reused every tick; copy it to keep it)."""
        out = self.delta_p_bar
        if self.before_start(t_s):
            self.mode = Mode.WAITING
            self._armed = False
            out[:] = self._safe   # in place: the caller may hold the list
            return out
        if not self._armed:
            if all(map(is_finite_number, q_meas_rad)) and all(map(is_finite_number, q_ref_rad)):
                for ctrl, q, qr in zip(self.controllers, q_meas_rad, q_ref_rad):
                    ctrl.reset(q, qr, 0.0)
                self._armed = True
        i = 0
        for update in self._updates:
            out[i] = update(q_ref_rad[i], q_meas_rad[i])
            i += 1
        # Fast finiteness test of all inputs (NaN and inf propagate through the sum); only
        # when it fails (or the inputs are not numbers) ask each controller for its fault.
        try:
            total = sum(q_meas_rad) + sum(q_ref_rad)
            all_finite = total - total == 0.0
        except TypeError:
            all_finite = False
        self.mode = Mode.TRACKING
        if not all_finite and any(ctrl.fault is not Fault.OK for ctrl in self.controllers):
            self.mode = Mode.SAFE_BAD_INPUT
        return out

    def hold_safe(self, mode: Mode) -> list[float]:
        """Output ΔP = 0 on every joint for `mode` and reset on the next valid tick."""
        self.mode = Mode(mode)
        self._armed = False
        out = self.delta_p_bar
        out[:] = self._safe
        return out

    # ---------------------------------------------------------- run-time changes
    def set_gains(self, joint: str, **values: float) -> None:
        """Change gains of one joint by config key (K_bar_per_rad=50.0); ValueError: none."""
        if unknown := set(values) - set(GAIN_KEYS):
            raise ValueError(f"unknown gain(s) {sorted(unknown)}; expected {list(GAIN_KEYS)}")
        values = {key: float(v) for key, v in values.items()}
        self.controllers[self.joint_names.index(joint)].set_gains(
            **{GAIN_KEYS[key]: v for key, v in values.items()})
        self._gains[joint].update(values)

    def set_kind(self, kind: str) -> None:
        """Switch the control law (ValueError for a kind not in KINDS), reset on the next tick."""
        self.controllers = [make_controller(kind, *(self._gains[j][key] for key in GAIN_KEYS),
                                            self.sample_time_s) for j in self.joint_names]
        self.kind = kind
        self._updates = [ctrl.update for ctrl in self.controllers]  # bound once: per-tick path
        self._armed = False  # False: reset the controllers on the next valid tick


def control_loop_from_config(controller_section, control_start_s: float) -> ControlLoop:
    """Build a ControlLoop from the ``controller`` section of a loaded config (exo_rig.config)."""
    joints = controller_section.joints
    gains = {j: {key: getattr(getattr(joints, j), key) for key in GAIN_KEYS} for j in vars(joints)}
    return ControlLoop(controller_section.type, gains, controller_section.sample_time_s,
                       control_start_s)
