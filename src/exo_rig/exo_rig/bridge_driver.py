"""The driver interface of the hardware bridge template, and its simulated driver (pure).

A rig engineer writes one class (read the encoders, write the two valve pressures of each
joint); the bridge node, ``exo_rig.bridge_template``, does everything else the contract asks
(docs/BRIDGE_CONTRACT.md, "From the template to your own driver"). Sign convention: muscle a
is the flexor, b the extensor; ΔP > 0 inflates a and deflates b (pressure_a = P0a + ΔP,
pressure_b = P0b − ΔP), driving the joint towards flexion. Angles in rad (anatomical: hip
flexion from the downward vertical, knee flexion; flexion positive), velocities rad/s,
torques N·m, pressures bar.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import NamedTuple

from exo_rig.contract import JOINT_NAMES, NS_PER_S


class DriverFault(RuntimeError):
    """The hardware cannot be read or written: the applied command is uncertain, so the
    bridge goes to the safe state (and reports it) until the driver works again."""


class Reading(NamedTuple):
    """One encoder sample, per joint in the driver's joint order."""

    position_rad: Sequence[float]
    velocity_rad_s: Sequence[float]
    effort_n_m: Sequence[float] = ()     # actuator torque; empty if the rig cannot measure it


class Driver:
    """What a rig's hardware must offer the bridge. Subclass it and override the methods.

    ``joint_names``: the joints in the order of every sequence given or returned.
    ``nominal_pressure_bar``: (P0a, P0b) per joint: the safe state holds these pressures
    (both muscles in tension, no net torque); the default clip limit is min(P0a, P0b).
    """

    joint_names: Sequence[str] = JOINT_NAMES
    nominal_pressure_bar: Sequence[Sequence[float]] = ((4.0, 4.0), (4.0, 4.0))

    def open(self) -> None:
        """Connect to the hardware (called once before the first sample)."""

    def read(self) -> Reading:
        """Read the encoders now. Raise DriverFault if they cannot be read."""
        raise NotImplementedError

    def write(self, pressure_a_bar: Sequence[float], pressure_b_bar: Sequence[float]) -> None:
        """Set the valve pressures of both muscles of every joint [bar]. Raise DriverFault
        if the valves cannot be set."""
        raise NotImplementedError

    def measured_pressures(self) -> tuple | None:
        """(pressure_a, pressure_b) per joint as measured [bar], or None if not measured."""
        return None

    def reset(self) -> str | None:
        """Bring the rig to a defined state, if it can (the reset service); returns what it
        did, or None if this rig has no such thing."""
        return None

    def close(self) -> None:
        """Leave the hardware in the safe state and disconnect (called once at the end)."""


class SimulatedDriver(Driver):
    """The template's leg without hardware (what it is for: docs/BRIDGE_CONTRACT.md, "From the
    template to your own driver"): per joint J q'' = k_t ΔP − b q' − k q, between end stops
    at ±π/2, with ΔP = ((pa − P0a) − (pb − P0b)) / 2, integrated semi-implicitly in 0.1 ms
    steps over the wall-clock time between two reads."""

    inertia_kg_m2 = 0.1
    damping_n_m_s_per_rad = 1.0
    stiffness_n_m_per_rad = 5.0
    torque_n_m_per_bar = 10.0
    stop_rad = math.pi / 2
    step_ns = 100_000

    def __init__(self) -> None:
        n = len(self.joint_names)
        self.q = [0.0] * n
        self.dq = [0.0] * n
        self._dp = [0.0] * n
        self._pressures = tuple(list(p) for p in zip(*self.nominal_pressure_bar))
        self.t_ns: int | None = None   # CLOCK_MONOTONIC time of the state [ns]

    def advance_to(self, now_ns: int) -> None:
        """Integrate the leg up to ``now_ns`` (CLOCK_MONOTONIC) with the pressures held."""
        if self.t_ns is None:
            self.t_ns = now_ns
            return
        h = self.step_ns / NS_PER_S
        j, b, k, kt = (self.inertia_kg_m2, self.damping_n_m_s_per_rad,
                       self.stiffness_n_m_per_rad, self.torque_n_m_per_bar)
        stop = self.stop_rad
        q, dq, dp = self.q, self.dq, self._dp
        while self.t_ns + self.step_ns <= now_ns:
            self.t_ns += self.step_ns
            for i in range(len(q)):
                dq[i] += h * (kt * dp[i] - b * dq[i] - k * q[i]) / j
                q[i] += h * dq[i]
                if q[i] > stop or q[i] < -stop:   # an end stop: the joint stops there
                    q[i] = stop if q[i] > 0 else -stop
                    dq[i] = 0.0

    def read(self) -> Reading:
        self.advance_to(time.monotonic_ns())
        return Reading(tuple(self.q), tuple(self.dq),
                       tuple(self.torque_n_m_per_bar * x for x in self._dp))

    def write(self, pressure_a_bar: Sequence[float], pressure_b_bar: Sequence[float]) -> None:
        self.advance_to(time.monotonic_ns())
        self._pressures = (list(pressure_a_bar), list(pressure_b_bar))
        self._dp = [((pa - p0[0]) - (pb - p0[1])) / 2.0 for pa, pb, p0 in
                    zip(pressure_a_bar, pressure_b_bar, self.nominal_pressure_bar)]

    def measured_pressures(self) -> tuple:
        return self._pressures

    def reset(self) -> str:
        self.q, self.dq = [0.0] * len(self.q), [0.0] * len(self.q)
        return "simulated leg back at rest at 0 rad"
