"""A wake-up canary on the DUT's CPU: could that CPU serve a wake-up at the DUT's priority just then?

Some of what a host takes from a DUT shows in no run-queue figure: a virtual CPU the hypervisor has
descheduled (steal), a wake-up IPI that waits for it, an interrupt storm.  The DUT then sits idle with its
frame on the way, and its miss looks like its own.  The canary is a tiny process (no imports beyond the
standard library) pinned to the DUT's CPUs one SCHED_FIFO priority above the DUT (so a DUT that computes
does not delay it, and it costs the DUT about 1 % of a CPU): it sleeps to a grid of :data:`PERIOD_NS` on
CLOCK_MONOTONIC, as cyclictest does, and writes every wake-up later than :data:`LATE_NS` (planned time and
lateness, ns) to a pipe.  :mod:`plant_emulator.starvation` counts a miss as the host's when a canary
wake-up at least half a period late overlaps its window: the CPU the DUT needed did not answer.

It ends with its parent (``PR_SET_PDEATHSIG``) and at :meth:`WakeupCanary.stop`.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys

__all__ = ["WakeupCanary", "PERIOD_NS", "LATE_NS"]

#: the canary's wake-up grid
PERIOD_NS = 500_000
#: wake-ups at least this late are reported
LATE_NS = 200_000
_RECORD = struct.Struct("<qq")

_CODE = r"""
import ctypes, os, struct, sys, time
cpus, policy, prio, period, late_ns = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
try:
    ctypes.CDLL(None).prctl(1, 9, 0, 0, 0)
except Exception:
    pass
parent = os.getppid()
os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
if policy == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
os.set_blocking(1, False)
pack, clock, sleep, write = struct.Struct("<qq").pack, time.perf_counter_ns, time.sleep, os.write
nxt = clock() + period
while os.getppid() == parent:
    now = clock()
    if nxt > now:
        sleep((nxt - now) * 1e-9)
        now = clock()
    if now - nxt >= late_ns:
        try:
            write(1, pack(nxt, now - nxt))
        except OSError:
            pass
    nxt += period
    if nxt < now:
        nxt = now + period
"""


class WakeupCanary:
    """The canary process for a DUT on ``cpus`` at ``policy`` (``fifo`` with the DUT's priority, or ``other``)."""

    def __init__(self, cpus: set[int], fifo_priority: int | None) -> None:
        self.cpus = sorted(cpus)
        self.fifo_priority = fifo_priority
        self.proc: subprocess.Popen | None = None
        self.late: list[tuple[int, int]] = []
        self.problem: str | None = None

    def start(self) -> bool:
        policy = "fifo" if self.fifo_priority is not None else "other"
        prio = min(98, (self.fifo_priority or 0) + 1)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-S", "-c", _CODE, ",".join(map(str, self.cpus)), policy, str(prio),
                 str(PERIOD_NS), str(LATE_NS)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL, close_fds=True)
        except OSError as err:
            self.problem = f"wake-up canary not started: {err}"
            return False
        os.set_blocking(self.proc.stdout.fileno(), False)
        return True

    def collect(self) -> None:
        """Read what the canary reported so far (never blocks)."""
        if self.proc is None or self.proc.stdout is None:
            return
        data = b""
        while True:
            try:
                chunk = os.read(self.proc.stdout.fileno(), 65536)
            except BlockingIOError:
                break
            except OSError:
                break
            if not chunk:
                break
            data += chunk
        usable = len(data) - len(data) % _RECORD.size
        self.late.extend(_RECORD.iter_unpack(data[:usable]))

    def stop(self) -> None:
        """Collect, then end the canary; safe twice."""
        if self.proc is None:
            return
        self.collect()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()
        self.proc = None

    def late_during(self, t0_ns: int, t1_ns: int, at_least_ns: int) -> int:
        """The largest canary lateness >= ``at_least_ns`` whose late interval overlaps ``[t0_ns, t1_ns]`` (0: none)."""
        worst = 0
        for planned, late in self.late:
            if late >= at_least_ns and planned <= t1_ns and planned + late >= t0_ns:
                worst = max(worst, late)
        return worst
