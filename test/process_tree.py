"""A test's own child processes, read from /proc: to find what a script started and to stop
whatever a failed test would otherwise leave running (a 600 s rig keeps a core busy and
its nodes on a domain another test may take)."""
import os
import signal
import time


def children(pid: int) -> list:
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
    """Stop these processes (a test's own children only), SIGINT first, SIGKILL 10 s later."""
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
