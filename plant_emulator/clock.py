"""The emulator's two clocks, and the real-time measures of a Linux process.

* :class:`PeriodicScheduler` (realtime mode): ticks on the wall clock
  (``time.perf_counter_ns``, CLOCK_MONOTONIC on Linux) at a fixed period.
  Between ticks it *waits on the bus socket* (``select``) until about
  ``spin_ns`` (200 us) before the deadline, calling a drain function whenever
  frames arrive, then spins on the clock for the last stretch.  One thread
  does both, on purpose: a separate receive thread would need GIL hand-offs,
  which cost up to the interpreter's switch interval (milliseconds).  The
  schedule is a fixed grid ``t0 + k * period``: a late tick does not shift
  later deadlines, so lateness never accumulates; ticks that fall behind run
  back to back until the grid is caught up.
* :class:`LockstepClock` (lockstep mode): no wall clock at all.  Step ``k``
  is at simulated time ``k * period``; the emulator advances when the DUT
  has answered.  It only measures the wall time each step took.
* :func:`apply_realtime`: SCHED_FIFO, mlockall, CPU affinity, a garbage
  collector that stays out of the way, a shorter GIL switch interval; each
  applied where the system permits it, each reported (applied or why not),
  and undone by :meth:`RealtimeMeasures.restore`.

This module belongs to the harness kernel and imports nothing above it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

__all__ = ["PeriodicScheduler", "LockstepClock", "RealtimeMeasures", "apply_realtime"]

DEFAULT_SPIN_NS = 200_000


class PeriodicScheduler:
    """Fixed-period wall-clock ticks with bus draining while waiting.

    Parameters
    ----------
    period_ns
        Tick period in nanoseconds.
    spin_ns
        How long before each deadline to stop sleeping/selecting and spin on
        the clock (absorbs the wake-up latency of ``select``/``sleep``).
    wait_readable
        ``f(timeout_s) -> bool``: block until the bus may have a frame or the
        timeout passed (e.g. :meth:`hil_shared.bus.BusEndpoint.wait_readable`).
        None: plain ``time.sleep``.
    drain
        ``f() -> None``: read every frame waiting now, non-blocking.  Called
        whenever ``wait_readable`` says a frame may be there.
    clock
        Nanosecond clock (``time.perf_counter_ns``).

    Usage::

        sched = PeriodicScheduler(1_000_000, wait_readable=ep.wait_readable, drain=drain)
        sched.start()                       # tick 0 is due now
        for k in range(n):
            planned, actual = sched.wait()  # returns at tick k's deadline
            ...work...
    """

    __slots__ = ("period_ns", "spin_ns", "_wait", "_drain", "_clock", "_next", "ticks", "t0_ns")

    def __init__(
        self,
        period_ns: int,
        *,
        spin_ns: int = DEFAULT_SPIN_NS,
        wait_readable: Callable[[float], bool] | None = None,
        drain: Callable[[], None] | None = None,
        clock: Callable[[], int] = time.perf_counter_ns,
    ) -> None:
        if period_ns <= 0:
            raise ValueError(f"PeriodicScheduler: period_ns = {period_ns!r} must be > 0")
        if spin_ns < 0:
            raise ValueError(f"PeriodicScheduler: spin_ns = {spin_ns!r} must be >= 0")
        self.period_ns = int(period_ns)
        self.spin_ns = int(min(spin_ns, period_ns))
        self._wait = wait_readable
        self._drain = drain
        self._clock = clock
        self._next = 0
        self.ticks = 0
        self.t0_ns = 0

    def start(self, t0_ns: int | None = None) -> int:
        """Set tick 0's deadline (now by default); returns it."""
        self.t0_ns = self._clock() if t0_ns is None else int(t0_ns)
        self._next = self.t0_ns
        self.ticks = 0
        return self.t0_ns

    @property
    def next_deadline_ns(self) -> int:
        return self._next

    def wait(self) -> tuple[int, int]:
        """Wait for the next tick's deadline; returns ``(planned_ns, actual_ns)``.

        ``actual_ns - planned_ns`` is the tick's lateness (>= 0).  When the
        deadline has already passed, returns at once (the tick is late).
        """
        clock = self._clock
        deadline = self._next
        guard = deadline - self.spin_ns
        wait, drain = self._wait, self._drain
        now = clock()
        while now < guard:
            timeout_s = (guard - now) * 1e-9
            if wait is not None:
                if wait(timeout_s) and drain is not None:
                    drain()
            else:
                time.sleep(timeout_s)
            now = clock()
        while now < deadline:
            now = clock()
        self._next = deadline + self.period_ns
        self.ticks += 1
        return deadline, now


class LockstepClock:
    """Simulated time only: step ``k`` is at ``k * period``; measures wall time per step."""

    __slots__ = ("period_ns", "t0_ns", "_clock", "ticks")

    def __init__(self, period_ns: int, clock: Callable[[], int] = time.perf_counter_ns) -> None:
        if period_ns <= 0:
            raise ValueError(f"LockstepClock: period_ns = {period_ns!r} must be > 0")
        self.period_ns = int(period_ns)
        self._clock = clock
        self.t0_ns = 0
        self.ticks = 0

    def start(self, t0_ns: int | None = None) -> int:
        self.t0_ns = self._clock() if t0_ns is None else int(t0_ns)
        self.ticks = 0
        return self.t0_ns

    def wait(self) -> tuple[int, int]:
        """Returns ``(simulated_ns, wall_ns)`` of the next step at once (no waiting)."""
        k = self.ticks
        self.ticks = k + 1
        return self.t0_ns + k * self.period_ns, self._clock()


# ---------------------------------------------------------------------------
# Real-time measures

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass
class RealtimeMeasures:
    """What :func:`apply_realtime` did: ``applied`` name -> value, ``skipped`` name -> why."""

    applied: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)
    _undo: list = field(default_factory=list, repr=False)

    def as_dict(self) -> dict:
        return {"applied": dict(self.applied), "skipped": dict(self.skipped)}

    def restore(self) -> None:
        """Undo every applied measure, newest first; safe to call twice."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except Exception:  # noqa: BLE001 - restoring must never raise
                pass

    def __enter__(self) -> "RealtimeMeasures":
        return self

    def __exit__(self, *exc) -> None:
        self.restore()


def _libc():
    name = ctypes.util.find_library("c") or "libc.so.6"
    return ctypes.CDLL(name, use_errno=True)


def apply_realtime(
    *,
    fifo_priority: int | None = 10,
    cpu: int | str | None = "auto",
    lock_memory: bool = True,
    freeze_gc: bool = True,
    switch_interval_s: float | None = 0.0001,
    helper_threads: Sequence[threading.Thread] = (),
    helper_priority: int = 5,
    helper_processes: Sequence[int] = (),
) -> RealtimeMeasures:
    """Apply the real-time measures Linux permits to the *calling thread*/process.

    * ``fifo_priority``: SCHED_FIFO at this (low) priority for the calling
      thread (``os.sched_setscheduler(0, ...)``; on Linux pid 0 is the calling
      thread, so a writer thread started before stays SCHED_OTHER).  None: skip.
    * ``cpu``: pin the calling thread to one CPU (``"auto"`` = the last CPU
      this process may use, when it may use more than one).  None: skip.
    * ``lock_memory``: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` via ctypes.
    * ``freeze_gc``: ``gc.collect(); gc.freeze(); gc.disable()`` so the
      collector never pauses a tick (restored: ``gc.enable(); gc.unfreeze()``).
    * ``switch_interval_s``: ``sys.setswitchinterval``, bounding how long
      another Python thread (the recording writer) can hold the GIL while
      the loop wants it.

    * ``helper_threads``: Python threads of this process that share the GIL
      with the loop (the recording writer).  Each is moved to the loop's CPU
      at SCHED_FIFO ``helper_priority`` (below the loop's): the loop preempts
      it at once, and no ordinary process can preempt it *while it holds the
      GIL* -- on a loaded machine that preemption is what stalls the loop for
      milliseconds.  Measured on 2 shared cores under load: tick lateness p99
      3 ms -> 0.4 ms with recording on.

    * ``helper_processes``: pids of helper processes (the recording writer
      process): moved to the CPUs *other* than the loop's (when there are
      any), so their work never lands on the loop's CPU; they keep their
      (nice) SCHED_OTHER priority, below the loop's FIFO.

    Nothing here raises: each measure that fails lands in ``skipped`` with
    the reason (e.g. ``EPERM`` without CAP_SYS_NICE), and the run goes on.
    """
    m = RealtimeMeasures()

    if freeze_gc:
        was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        m.applied["gc"] = "frozen+disabled"

        def _undo_gc() -> None:
            gc.unfreeze()
            if was_enabled:
                gc.enable()
        m._undo.append(_undo_gc)
    else:
        m.skipped["gc"] = "not requested"

    if switch_interval_s is not None:
        old = sys.getswitchinterval()
        sys.setswitchinterval(switch_interval_s)
        m.applied["switch_interval_s"] = switch_interval_s
        m._undo.append(lambda: sys.setswitchinterval(old))
    else:
        m.skipped["switch_interval_s"] = "not requested"

    if cpu is not None:
        if not hasattr(os, "sched_setaffinity"):
            m.skipped["cpu_affinity"] = "os.sched_setaffinity not available"
        else:
            try:
                allowed = sorted(os.sched_getaffinity(0))
                target = allowed[-1] if cpu == "auto" else int(cpu)
                if cpu == "auto" and len(allowed) < 2:
                    m.skipped["cpu_affinity"] = f"only one CPU allowed ({allowed})"
                else:
                    os.sched_setaffinity(0, {target})
                    m.applied["cpu_affinity"] = [target]
                    m._undo.append(lambda: os.sched_setaffinity(0, set(allowed)))
            except (OSError, ValueError) as err:
                m.skipped["cpu_affinity"] = f"{type(err).__name__}: {err}"
    else:
        m.skipped["cpu_affinity"] = "not requested"

    if lock_memory:
        try:
            libc = _libc()
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                errno = ctypes.get_errno()
                m.skipped["mlockall"] = f"mlockall failed: {os.strerror(errno)} (errno {errno})"
            else:
                m.applied["mlockall"] = "MCL_CURRENT|MCL_FUTURE"
                m._undo.append(lambda: libc.munlockall())
        except (OSError, AttributeError) as err:
            m.skipped["mlockall"] = f"{type(err).__name__}: {err}"
    else:
        m.skipped["mlockall"] = "not requested"

    if fifo_priority is not None:
        if not hasattr(os, "sched_setscheduler"):
            m.skipped["sched_fifo"] = "os.sched_setscheduler not available"
        else:
            try:
                old_policy = os.sched_getscheduler(0)
                old_param = os.sched_getparam(0)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(fifo_priority)))
                m.applied["sched_fifo"] = int(fifo_priority)
                m._undo.append(lambda: os.sched_setscheduler(0, old_policy, old_param))
            except (OSError, ValueError) as err:
                m.skipped["sched_fifo"] = f"{type(err).__name__}: {err}"
    else:
        m.skipped["sched_fifo"] = "not requested"

    if helper_threads:
        done = []
        cpus = m.applied.get("cpu_affinity")
        for t in helper_threads:
            tid = getattr(t, "native_id", None)
            if tid is None or not t.is_alive():
                continue
            entry = {"name": t.name}
            try:
                old_aff = os.sched_getaffinity(tid)
                if cpus:
                    os.sched_setaffinity(tid, set(cpus))
                    entry["cpu"] = list(cpus)
                    m._undo.append(lambda tid=tid, a=old_aff: os.sched_setaffinity(tid, a))
                if fifo_priority is not None and "sched_fifo" in m.applied:
                    old_policy, old_param = os.sched_getscheduler(tid), os.sched_getparam(tid)
                    prio = max(1, min(int(helper_priority), int(fifo_priority) - 1))
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
                    entry["sched_fifo"] = prio
                    m._undo.append(lambda tid=tid, p=old_policy, q=old_param: os.sched_setscheduler(tid, p, q))
                done.append(entry)
            except (OSError, ValueError) as err:
                m.skipped[f"helper_thread {t.name}"] = f"{type(err).__name__}: {err}"
        if done:
            m.applied["helper_threads"] = done
    if helper_processes:
        done = []
        cpus = m.applied.get("cpu_affinity")
        for pid in helper_processes:
            try:
                old_aff = os.sched_getaffinity(pid)
                others = set(old_aff) - set(cpus or ())
                if cpus and others:
                    os.sched_setaffinity(pid, others)
                    m._undo.append(lambda pid=pid, a=old_aff: _set_affinity_quiet(pid, a))
                done.append({"pid": int(pid), "cpus": sorted(others if cpus and others else old_aff),
                             "nice": os.getpriority(os.PRIO_PROCESS, pid)})
            except (OSError, ValueError) as err:
                m.skipped[f"helper_process {pid}"] = f"{type(err).__name__}: {err}"
        if done:
            m.applied["helper_processes"] = done
    return m


def _set_affinity_quiet(pid: int, cpus) -> None:
    try:
        os.sched_setaffinity(pid, cpus)
    except OSError:  # the helper already exited
        pass
