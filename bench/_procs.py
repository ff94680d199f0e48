"""Process handling shared by the benchmarks (they run as scripts, so this sits beside them)."""
from __future__ import annotations

import os
import signal
import subprocess


def stop_group(proc: subprocess.Popen, timeout_s: float = 15.0) -> int:
    """Stop a child started with ``start_new_session=True`` and its whole process group:
    SIGINT (nodes finish their bags and free Fast DDS's shared memory), then SIGTERM after
    ``timeout_s``, then SIGKILL after 5 s more. Returns its exit status."""
    if proc.poll() is None:
        for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, None)):
            os.killpg(proc.pid, sig)
            try:
                proc.wait(wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
    return proc.returncode
