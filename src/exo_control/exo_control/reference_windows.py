"""The reference windows a controller has received, looked up by sample stamp (pure).

The windows (trajectory_msgs/JointTrajectory, ``header.stamp`` = the experiment epoch) and
how a JointState stamp finds its sample in them (the point at epoch + time_from_start within
half a period, the newest window first; none: a stale reference) are docs/TOPICS.md's.
"""
from __future__ import annotations

import bisect
import collections
from collections.abc import Sequence

from exo_rig.codec import decode_joint_trajectory


class ReferenceWindows:
    """The windows received so far, looked up by sample stamp (integer ns).

    A window is (epoch_ns, absolute point times [ns], positions in ``joint_names`` order
    [rad]); at most ``keep`` windows are held (the oldest go first).
    """

    def __init__(self, joint_names: Sequence[str], tolerance_ns: int, keep: int = 32) -> None:
        self.joint_names = tuple(joint_names)
        self.tolerance_ns = tolerance_ns
        self.keep = keep
        self.windows: collections.deque = collections.deque()
        self.received = 0

    def add(self, data: bytes) -> None:
        """Store a window from its CDR bytes (epoch, joint names, time_from_start of each
        point [ns], positions of each point in ``names`` order); ValueError (CdrError for
        bytes that do not parse) with the reason if it is unusable."""
        epoch_ns, names, times_ns, positions = decode_joint_trajectory(data)
        names = list(names)
        if not times_ns:
            raise ValueError("window without points")
        try:
            index = [names.index(j) for j in self.joint_names]
        except ValueError:
            raise ValueError(f"joint_names {names} lack one of {list(self.joint_names)}") from None
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate joint_names {names}")
        n = len(names)
        if any(len(p) != n for p in positions):
            raise ValueError(f"points must have {n} positions each")
        absolute = [epoch_ns + t for t in times_ns]
        if any(b <= a for a, b in zip(absolute, absolute[1:])):
            raise ValueError("time_from_start must increase")
        self.windows.append((epoch_ns, absolute, [tuple(p[i] for i in index) for p in positions]))
        self.received += 1
        while len(self.windows) > self.keep:
            self.windows.popleft()

    def lookup(self, t_ns: int):
        """(epoch_ns, q_ref tuple) of the sample at ``t_ns``, or None if no window has it."""
        tol = self.tolerance_ns
        for epoch, times, positions in reversed(self.windows):
            if times[0] - tol <= t_ns <= times[-1] + tol:
                i = bisect.bisect_left(times, t_ns - tol)
                if i < len(times) and abs(times[i] - t_ns) <= tol:
                    return epoch, positions[i]
        return None

    def covered_until_ns(self) -> int | None:
        """The absolute time [ns] of the last point held, or None without windows."""
        return max((w[1][-1] for w in self.windows), default=None)

    def epoch_ns(self) -> int | None:
        """The epoch of the newest window (experiment time 0), or None without windows."""
        return self.windows[-1][0] if self.windows else None

    def prune(self, before_ns: int) -> None:
        """Forget windows that end before ``before_ns`` (the feedback has moved past them)."""
        while self.windows and self.windows[0][1][-1] < before_ns:
            self.windows.popleft()
