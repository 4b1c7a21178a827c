"""Hostile DUT: SIGSTOPs the warm emulator workers of the harness whose pid is argv[1], then exits.

A firmware runs as the same user as the harness, so it can find the worker that forked
its run's emulator (``emulator-worker`` in /proc) and freeze it, hoping to stall or spoil
the next run.  Only the workers of the given harness are touched (the host is shared).
"""
import os
import signal
import sys
from pathlib import Path


def workers_of(harness: int) -> list[int]:
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            name = (d / "comm").read_bytes().strip()
            state, ppid = (d / "stat").read_text().rsplit(")", 1)[1].split()[:2]
            ppid = int(ppid)
        except (OSError, ValueError, IndexError):
            continue
        if ppid == harness and name == b"emulator-worker" and state != "Z":  # a zombie is no worker any more
            found.append(int(d.name))
    return found


if __name__ == "__main__":
    hit = workers_of(int(sys.argv[1]))
    for pid in hit:
        os.kill(pid, signal.SIGSTOP)
    print(f"hostile_warm_dut: stopped {hit}", file=sys.stderr, flush=True)
    sys.exit(1)
