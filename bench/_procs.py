"""Process handling shared by the benchmarks (they run as scripts, so this sits beside them)
and by the tests that start scripts (test/conftest.py puts this folder on their path): SIGINT
for children, stopping a process group, and a process's own children read from /proc."""
from __future__ import annotations

import os
import signal
import subprocess
import time


def children_take_sigint() -> None:
    """Give SIGINT its default meaning again in this process, and so in the children it
    starts: a benchmark or test run started in the background (``... &``, nohup)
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


# ----------------------------------------------------------------------------- /proc


def children(pid: int) -> list:
    """PIDs of the living (not zombie) children of ``pid``."""
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                kids.append(int(entry))
    return kids


def descendants(pid: int) -> list:
    """PIDs of every living process below ``pid``."""
    out, todo = [], [pid]
    while todo:
        for kid in children(todo.pop()):
            out.append(kid)
            todo.append(kid)
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cleanup(pids) -> None:
    """Stop these processes (one's own children only), SIGINT first, SIGKILL 10 s later:
    what a failed test or run would otherwise leave running (a 600 s rig keeps a core busy
    and its nodes on a domain another run may take)."""
    for sig in (signal.SIGINT, signal.SIGKILL):
        left = [p for p in pids if alive(p)]
        for p in left:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + 10
        while any(alive(p) for p in left) and time.monotonic() < end:
            time.sleep(0.1)
