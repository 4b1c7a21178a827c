"""CPU hogs for tests that load or starve the machine on purpose: busy processes, always stopped.

Each hog is a ``python -c`` busy loop that ends by itself when its parent (the test) is gone, so even a
killed test leaves none behind.  ``cpu`` pins every hog to that CPU, ``nice`` sets its weight (negative:
more than a normal process; root only), and ``trigger`` holds it idle until that file exists (so that it
starves a run from a chosen step, not its start-up) and bounds its spinning to 60 s.
"""

from __future__ import annotations

import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

HOG = """
import os, sys, time
cpu, nice, trigger = sys.argv[1], int(sys.argv[2]), sys.argv[3]
if cpu != "-":
    os.sched_setaffinity(0, {int(cpu)})
if nice:
    os.setpriority(os.PRIO_PROCESS, 0, nice)
parent, t0 = os.getppid(), time.monotonic()
if trigger != "-":
    while not os.path.exists(trigger) and os.getppid() == parent and time.monotonic() - t0 < 120:
        time.sleep(0.001)
t1 = time.monotonic()
while os.getppid() == parent and (trigger == "-" or time.monotonic() - t1 < 60):
    pass
"""


@contextmanager
def cpu_hogs(n: int, cpu: int | None = None, nice: int = 0, trigger: Path | None = None):
    """``n`` busy processes for the duration of the block; always stopped."""
    argv = [sys.executable, "-c", HOG, "-" if cpu is None else str(cpu), str(nice),
            "-" if trigger is None else str(trigger)]
    procs = [subprocess.Popen(argv) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
