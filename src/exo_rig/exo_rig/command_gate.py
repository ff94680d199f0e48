"""The command gate: what a rig does with the ValveCommands it receives (pure, no rclpy).

The one implementation of the acceptance rules, clipping, newest-wins and command timeout of
docs/BRIDGE_CONTRACT.md ("Valve commands", "Safe state"). The held command is one tuple,
replaced whole: :meth:`CommandGate.offer` runs in the executor thread,
:meth:`CommandGate.select` in the loop.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from exo_rig.codec import CdrError, decode_stamped_arrays
from exo_rig.contract import seconds_to_ns

REJECT_UNDECODABLE = "undecodable"
REJECT_NAMES = "bad_names"
REJECT_LENGTH = "bad_length"
REJECT_NON_FINITE = "non_finite"
REJECT_FUTURE = "future_stamp"
REJECT_STALE = "stale_stamp"
#: Reasons a command is rejected (keys ``rejected_<reason>`` of /diagnostics).
REJECT_REASONS = (REJECT_NON_FINITE, REJECT_NAMES, REJECT_LENGTH, REJECT_FUTURE, REJECT_STALE,
                  REJECT_UNDECODABLE)

#: The plant's command timeout [s]; the contract allows at most MAX_COMMAND_TIMEOUT_S.
DEFAULT_COMMAND_TIMEOUT_S = 0.02
MAX_COMMAND_TIMEOUT_S = 0.05


def default_delta_p_limits(nominal_pressure_bar, joint_names: Sequence[str]) -> list:
    """min(P0a, P0b) per joint [bar]: the largest |ΔP| for which no muscle pressure goes
    negative (``nominal_pressure_bar.<joint>.a/.b``, as exo_rig.config holds them)."""
    return [min(getattr(nominal_pressure_bar, j).a, getattr(nominal_pressure_bar, j).b)
            for j in joint_names]


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    reason: str = ""       # a REJECT_* when rejected
    detail: str = ""       # for the warning
    clipped: bool = False
    late: bool = False     # accepted, but its sample has been stepped past already
    repeat: bool = False   # the held command's stamp again: ignored


_REPEAT = Verdict(False, repeat=True)


class CommandGate:
    """The acceptance rules, the held command and the timeout rule of one rig.

    ``joint_names``: the rig's joint order (values are held in it); ``delta_p_limit_bar``:
    one clip limit per joint [bar], >= 0; ``command_timeout_s``: > 0.
    """

    def __init__(self, joint_names: Sequence[str], delta_p_limit_bar: Sequence[float],
                 command_timeout_s: float = DEFAULT_COMMAND_TIMEOUT_S) -> None:
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        limits = [float(x) for x in delta_p_limit_bar]
        if len(limits) != n or not all(math.isfinite(x) and x >= 0.0 for x in limits):
            raise ValueError(f"delta_p_limit_bar must be {n} finite values >= 0 bar, "
                             f"got {list(delta_p_limit_bar)}")
        if not (math.isfinite(command_timeout_s) and command_timeout_s > 0.0):
            raise ValueError(f"command timeout must be > 0 s, got {command_timeout_s!r}")
        self.limits = tuple(limits)
        self.command_timeout_s = float(command_timeout_s)
        self.timeout_ns = seconds_to_ns(command_timeout_s)
        self._names = list(self.joint_names)
        self._known = frozenset(self.joint_names)
        self._zeros = (0.0,) * n
        self.held: tuple | None = None   # (stamp_ns, ΔP per joint in gate order)
        self.safe_state = True
        self.counts = {"received": 0, "accepted": 0, "rejected": 0, "clipped": 0, "late": 0,
                       "repeated": 0, "safe_state_entries": 0}
        self.rejected = {reason: 0 for reason in REJECT_REASONS}

    # ------------------------------------------------------------------ acceptance

    def _reject(self, reason: str, detail: str) -> Verdict:
        self.counts["rejected"] += 1
        self.rejected[reason] += 1
        return Verdict(False, reason, detail)

    def offer_cdr(self, data: bytes, newest_sample_ns: int) -> Verdict:
        """:meth:`offer` for the CDR bytes of a ValveCommand (a raw subscription's)."""
        try:
            t_ns, names, (dp, pa, pb) = decode_stamped_arrays(data)
        except CdrError as exc:
            self.counts["received"] += 1
            return self._reject(REJECT_UNDECODABLE, str(exc))
        return self.offer(t_ns, names, dp, pa, pb, newest_sample_ns)

    def offer(self, stamp_ns: int, names: Sequence[str], delta_p: Sequence[float],
              pressure_a: Sequence[float] = (), pressure_b: Sequence[float] = (),
              newest_sample_ns: int | None = None) -> Verdict:
        """Judge one command against the newest sample published so far (stamp [ns]; None: no
        future-stamp check) and hold it if accepted; a repeat of the held stamp is ignored."""
        self.counts["received"] += 1
        n = len(self.joint_names)
        if len(names) != n or set(names) != self._known:
            return self._reject(REJECT_NAMES, f"name={list(names)}, expected {self._names}")
        if len(delta_p) != n or len(pressure_a) not in (0, n) or len(pressure_b) not in (0, n):
            return self._reject(REJECT_LENGTH, f"{n} joints but delta_p/pressure_a/pressure_b "
                                f"have {len(delta_p)}/{len(pressure_a)}/{len(pressure_b)}")
        if not all(map(math.isfinite, (*delta_p, *pressure_a, *pressure_b))):
            return self._reject(REJECT_NON_FINITE, f"delta_p={list(delta_p)}")
        if newest_sample_ns is not None and stamp_ns > newest_sample_ns:
            return self._reject(REJECT_FUTURE, f"stamp {stamp_ns} ns after the newest sample "
                                               f"{newest_sample_ns} ns")
        held = self.held
        if held is not None and stamp_ns <= held[0]:
            if stamp_ns == held[0]:
                self.counts["repeated"] += 1
                return _REPEAT
            return self._reject(REJECT_STALE, f"stamp {stamp_ns} ns older than the held "
                                              f"command's {held[0]} ns")
        if newest_sample_ns is not None and stamp_ns + self.timeout_ns < newest_sample_ns:
            return self._reject(REJECT_STALE, f"stamp {stamp_ns} ns more than the command "
                                f"timeout ({self.command_timeout_s * 1e3:g} ms) before the "
                                f"newest sample {newest_sample_ns} ns")
        # names are a permutation of the gate's joints: ΔP in the gate's order, clipped
        ordered = tuple(delta_p if names == self._names
                        else (delta_p[names.index(name)] for name in self.joint_names))
        values = tuple(min(max(x, -lim), lim) for x, lim in zip(ordered, self.limits))
        clipped = values != ordered
        if clipped:
            self.counts["clipped"] += 1
        late = newest_sample_ns is not None and stamp_ns < newest_sample_ns
        if late:
            self.counts["late"] += 1
        self.counts["accepted"] += 1
        self.held = (stamp_ns, values)
        return Verdict(True, clipped=clipped, late=late,
                       detail=f"delta_p={list(delta_p)} clipped to +-{list(self.limits)} bar"
                       if clipped else "")

    # ------------------------------------------------------------------ timeout

    def expiry_ns(self, stamp_ns: int) -> int:
        """The last sample stamp to which a command stamped ``stamp_ns`` still applies."""
        return stamp_ns + self.timeout_ns

    def select(self, sample_ns: int) -> tuple:
        """ΔP per joint for the step that starts from the sample stamped ``sample_ns``: the
        held command while it is within the timeout, else the safe state (zeros). Updates
        ``safe_state`` and counts the entries into it."""
        held = self.held
        if held is not None and sample_ns <= held[0] + self.timeout_ns:
            self.safe_state = False
            return held[1]
        if not self.safe_state:
            self.safe_state = True
            self.counts["safe_state_entries"] += 1
        return self._zeros

    def reset(self) -> None:
        """Forget the held command (the safe state until the next one)."""
        self.held = None

    # ------------------------------------------------------------------ a node's log lines

    def warn_verdict(self, verdict: Verdict, warn) -> None:
        """Warn of a rejected or clipped command through ``warn(key, text)`` (a throttled
        logger, exo_rig.nodes.Throttled); call it only for such a verdict."""
        if verdict.reason:
            warn("rejected", f"rejected valve_command ({verdict.reason}: {verdict.detail}); "
                             f"{self.counts['rejected']} rejected so far")
        elif verdict.clipped:
            warn("clipped", f"clipped valve_command {verdict.detail}; "
                            f"{self.counts['clipped']} clipped so far")

    def warn_transition(self, warn, sample_ns: int, entered: bool) -> None:
        """Log, through the throttled ``warn``, that the rig ``entered`` the safe state at the
        sample ``sample_ns`` (else: left it). Throttled: after a stall the state may flip
        every few ticks, and a log line costs the loop more than a tick's budget."""
        if entered:
            held = self.held

            def text() -> str:   # formatted only when the throttle lets the line through
                age = "none" if held is None else f"{(sample_ns - held[0]) / 1e6:.1f} ms old"
                return (f"safe state (newest valve command: {age}, timeout "
                        f"{self.command_timeout_s * 1e3:g} ms): delta_p = 0, valves at the nominal "
                        f"pressures; {self.counts['safe_state_entries']} entries so far")
            warn("safe_state", text)
        else:
            warn("leave_safe", "valve commands present: leaving the safe state", level="info")
