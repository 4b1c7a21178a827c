"""Where the processes of a realtime run run: the DUT's process gets the treatment the emulator's loop gets.

In realtime the emulator pins its loop thread to one CPU at SCHED_FIFO 10 (``plant_emulator.clock``).  The
DUT, whatever it is (the reference firmware, your executable, the shared-library host), is placed by the
harness the same way as soon as its process exists: every thread it has then is moved to the CPUs the
emulator's loop does not use, at SCHED_FIFO :attr:`~hil.spec.DutChoice.dut_rt_priority` (5: the loop
preempts it, nothing at normal priority does); threads and children it starts later inherit both.  Why
this placement (measured; ``docs/timing.md``): on its own CPU the DUT computes while the loop waits, and
its run-queue wait says only what the host took from it, which is what tells a starved DUT from a slow
one (:mod:`plant_emulator.starvation`); on the loop's CPU it would wait for the loop every period.

``dut_realtime = false`` (``--no-dut-realtime``) leaves the process as it was started: for firmware that
sets its own scheduling.  Nothing here raises: each measure that the system refuses (no CAP_SYS_NICE) is
reported as skipped with the reason, and the run goes on.
"""

from __future__ import annotations

import os

from hil_shared.errors import ConfigError

__all__ = ["emulator_cpu", "dut_cpus", "place_process", "check_cpu_list"]


def _allowed() -> list[int]:
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))


def emulator_cpu(cpu: str) -> int | None:
    """The CPU the emulator's loop is pinned to for the run setting ``cpu`` (auto: the last allowed)."""
    if cpu == "none":
        return None
    allowed = _allowed()
    if cpu == "auto":
        return allowed[-1] if len(allowed) > 1 else None
    return int(cpu)


def check_cpu_list(text: str, name: str = "dut_cpu") -> None:
    """``auto``, ``none`` or comma-separated CPU indexes this process may use; ConfigError otherwise."""
    if text in ("auto", "none"):
        return
    allowed = _allowed()
    parts = text.split(",")
    if not all(p.strip().isdigit() and int(p) in allowed for p in parts):
        raise ConfigError(f"{name} = {text!r}: expected auto, none, or CPU indexes this process may use "
                          f"({', '.join(map(str, allowed))}), e.g. 0 or 0,1")


def dut_cpus(dut_cpu: str, loop_cpu: str) -> tuple[set[int] | None, str]:
    """The DUT's CPUs and why: ``auto`` gives the allowed CPUs other than the emulator loop's (all of them
    when that leaves none), ``none`` leaves its affinity alone (None)."""
    if dut_cpu == "none":
        return None, "not requested"
    if dut_cpu != "auto":
        return {int(p) for p in dut_cpu.split(",")}, "dut_cpu"
    allowed = set(_allowed())
    loop = emulator_cpu(loop_cpu)
    others = allowed - ({loop} if loop is not None else set())
    if loop is None or not others:
        return allowed, "the emulator's loop is not pinned or no other CPU is allowed: every allowed CPU"
    return others, f"the CPUs other than the emulator loop's (CPU {loop})"


def place_process(pid: int, cpus: set[int] | None, fifo_priority: int | None) -> dict:
    """Move every thread of process ``pid`` to ``cpus`` at SCHED_FIFO ``fifo_priority`` (None: leave that
    alone); returns ``{"applied": {...}, "skipped": {...}}`` as the emulator reports its own measures."""
    applied: dict = {}
    skipped: dict = {}
    try:
        tids = sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))
    except OSError as err:
        return {"applied": applied, "skipped": {"process": f"/proc/{pid}/task: {err.strerror}"}}
    if cpus is not None:
        try:
            for tid in tids:
                os.sched_setaffinity(tid, cpus)
            applied["cpu_affinity"] = sorted(cpus)
        except OSError as err:
            skipped["cpu_affinity"] = f"{type(err).__name__}: {err}"
    else:
        skipped["cpu_affinity"] = "not requested"
    if fifo_priority is not None:
        try:
            for tid in tids:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(fifo_priority)))
            applied["sched_fifo"] = int(fifo_priority)
        except OSError as err:
            skipped["sched_fifo"] = f"{type(err).__name__}: {err}"
    else:
        skipped["sched_fifo"] = "not requested"
    applied["threads"] = len(tids)
    return {"applied": applied, "skipped": skipped}
