"""Running many cells: each cell is one run (:func:`hil.runner.run`), on an executor.

A :class:`~.cells.CellSpec` is a labelled :class:`~hil.spec.RunRequest` (:mod:`.cells`);
:func:`run_cells` hands the cells to an executor (:mod:`.executors`: this
machine's process pool by default, or Dask distributed workers) and returns one
:class:`CellRun` per cell, in order, whatever happened to each (a worker that
crashed becomes an ``error`` cell, it never loses the campaign).  Progress: one
line per finished cell with its outcome and the ETA.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Callable, Sequence

from hil.campaign.cells import CellRun, CellSpec, cell_from_result, dut_text, run_cell
from hil.campaign.executors import Executor, LocalExecutor
from hil.progress import Progress, eta_text

__all__ = ["CellRun", "CellSpec", "cell_from_result", "default_jobs", "dut_text", "run_cell", "run_cells"]


def default_jobs(mode: str) -> int:
    """Runs at a time: 1 in realtime (runs would disturb each other's timing), else min(2, cores).

    A lockstep run keeps about one core busy (emulator and DUT hand each step to
    each other); measurements in docs/campaigns.md.
    """
    if mode == "realtime":
        return 1
    return max(1, min(2, os.cpu_count() or 1))


#: the reason code of a cell the campaign never started (it was stopped first)
NOT_RUN = "not_run"
#: reasons of cells whose outcome says nothing about the firmware: an operator stop, or never started
STOPPED_REASONS = ("operator_stop", NOT_RUN)


def stopped(reason: str | None) -> bool:
    """True for a cell the operator stopped, or one the stopped campaign never started."""
    return isinstance(reason, str) and reason.split(":", 1)[0] in STOPPED_REASONS


def not_run(c: CellSpec) -> CellRun:
    """The row of a cell the stopped campaign never started."""
    return CellRun(c.condition, c.controller, "error", f"{NOT_RUN}: the campaign was stopped (SIGINT/SIGTERM) "
                   f"before this cell started", variant=c.variant, dut=dut_text(c))


def run_cells(cells: Sequence[CellSpec], jobs: int = 1, progress: Progress | None = None,
              runner: Callable[[CellSpec], CellRun] = run_cell, executor: Executor | None = None) -> list[CellRun]:
    """Run the cells on ``executor`` (default: :class:`~.executors.LocalExecutor` with ``jobs``); order kept.

    Whatever the executor, a cell whose worker raised becomes an ``error`` cell and
    progress is one line per finished cell.
    """
    progress = progress or Progress(None)
    executor = executor if executor is not None else LocalExecutor(jobs)
    planned = [c.planned_s for c in cells]
    total_s = sum(planned)
    t0 = time.monotonic()
    done_s = 0.0
    out: list[CellRun | None] = [None] * len(cells)
    counter = iter(range(1, len(cells) + 1))

    def finished(i: int, c: CellRun) -> None:
        nonlocal done_s
        done_s += planned[i]
        k = next(counter)
        state = c.outcome if c.outcome == "pass" else f"{c.outcome.upper()} ({c.reason})"
        label = "" if c.variant is None else f" (variant {c.variant})"
        progress.line(f"[{k}/{len(cells)}] {c.condition} {c.controller}{label}: {state}, "
                      f"paper max {_fmt(c.paper_max_force_error_N)} N, mean {_fmt(c.paper_mean_force_error_N)} N, "
                      f"{c.wall_s:.1f} s wall; elapsed "
                      f"{time.monotonic() - t0:.0f} s, {eta_text(time.monotonic() - t0, done_s, total_s)}")

    if executor.parallel and len(cells) > 1:
        # runs side by side share the cores: the reference DUT waits in select instead of spinning
        cells = [dataclasses.replace(c, request=dataclasses.replace(
            c.request, dut=dataclasses.replace(c.request.dut, dut_poll=False))) if c.request.dut.dut_poll is None
            else c for c in cells]
    outcomes = executor.run(cells, runner)
    throw = False  # a signal that came while the engine itself was busy goes to the executor, which stops
    while True:
        try:
            i, got = outcomes.throw(KeyboardInterrupt) if throw else next(outcomes)
        except StopIteration:
            break
        except KeyboardInterrupt:  # the executor could not wind down: what has not come is not run
            break
        throw = False
        if got is None:  # the campaign was stopped before this cell started
            got = not_run(cells[i])
        elif not isinstance(got, CellRun):
            c = cells[i]
            err = got if isinstance(got, BaseException) else TypeError(f"executor returned {type(got).__name__}")
            got = CellRun(c.condition, c.controller, "error", f"worker error: {type(err).__name__}: {err}",
                          variant=c.variant, dut=dut_text(c))
        out[i] = got
        try:
            finished(i, got)
        except KeyboardInterrupt:
            throw = True
    return [c if c is not None else not_run(cells[i]) for i, c in enumerate(out)]


def _fmt(v: Any, nd: int = 1) -> str:
    return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))
