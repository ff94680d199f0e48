"""Process handling shared by the benchmarks (they run as scripts, so this sits beside them)."""
from __future__ import annotations

import os
import signal
import subprocess


def children_take_sigint() -> None:
    """Give SIGINT its default meaning again in this process, and so in the children it
    starts: a benchmark started in the background of a shell script (``... &``, nohup)
    inherits SIGINT ignored, and its nodes would then ignore the SIGINT that stops them."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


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
