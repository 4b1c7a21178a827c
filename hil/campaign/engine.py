"""Running many cells: each cell is one run (:func:`hil.runner.run`), on an executor.

A :class:`CellSpec` is a labelled :class:`~hil.spec.RunRequest`;
:func:`run_cells` hands the cells to an executor (:mod:`.executors`: this
machine's process pool by default, or Dask distributed workers) and returns one
:class:`CellRun` per cell, in order, whatever happened to each (a worker that
crashed becomes an ``error`` cell, it never loses the campaign).  Progress: one
line per finished cell with its outcome and the ETA.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

from hil_shared.documents import RunResult
from hil_shared.errors import HilError
from hil.progress import Progress, eta_text
from hil.spec import RunRequest

if TYPE_CHECKING:
    from hil.campaign.executors import Executor


@dataclass(frozen=True)
class CellSpec:
    """One cell to run: the request plus the labels the table uses."""

    condition: str
    controller: str
    request: RunRequest
    #: index of the plant variant this cell runs on (None: the nominal plant)
    variant: int | None = None

    @property
    def planned_s(self) -> float:
        """Simulated seconds this cell plans (for the ETA)."""
        s = self.request.settings
        if s.duration_s:
            return float(s.duration_s)
        try:
            from hil_shared.conditions import resolve_condition

            return resolve_condition(self.request.condition or s.condition, s.conditions_file).duration_s
        except HilError:
            return 1.0


@dataclass
class CellRun:
    """What the campaign keeps of one run."""

    condition: str
    controller: str
    outcome: str  # pass | fail | error (the run's own verdict against its limits)
    reason: str | None
    max_force_error_N: float | None = None
    mean_force_error_N: float | None = None
    rms_force_error_N: float | None = None
    run_dir: Path | None = None
    simulated_s: float = 0.0
    wall_s: float = 0.0
    result: RunResult | None = field(default=None, repr=False)
    variant: int | None = None  # the plant variant (None: nominal)
    #: the DUT that ran: its command line, or ``reference <controller>`` for the bundled firmware
    dut: str | None = None
    firmware_version: str | None = None  # as the DUT reported it (or the campaign's --firmware-version)

    @property
    def ok(self) -> bool:
        """The run itself worked (pass or fail): it has figures to compare."""
        return self.outcome != "error"


def _finite(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def dut_text(spec: CellSpec) -> str:
    """The DUT a cell asks for, as the table names it: its command line, or ``reference <controller>``."""
    d = spec.request.dut
    if d.dut_cmd:
        return shlex.join(d.dut_cmd)
    if d.dut_lib:
        return f"library {d.dut_lib}"
    if d.external:
        return f"external {d.external}"
    return f"reference {d.controller or spec.request.reference.controller}"


def cell_from_result(condition: str, controller: str, res: RunResult, wall_s: float = 0.0) -> CellRun:
    """The campaign's figures of one run: max and mean error are the paper's measurement (F from the pressure
    sensors after the paper's Butterworth, ``paper_*_force_error_N``), the ones compared with the paper."""
    from hil.history import firmware_identity

    fw, version = firmware_identity(res)
    fp = res.paper_force_error
    return CellRun(condition=condition, controller=controller, outcome=res.outcome, reason=res.reason,
                   dut=f"reference {res.dut.controller or controller}" if fw == "reference" else fw,
                   firmware_version=version,
                   max_force_error_N=_finite(fp.max_N), mean_force_error_N=_finite(fp.mean_N),
                   rms_force_error_N=_finite(res.force_error.rms_N), run_dir=Path(res.run_dir),
                   simulated_s=_finite(res.duration_s) or 0.0,
                   wall_s=_finite((res.timing or {}).get("run_wall_s")) or wall_s, result=res)


def run_cell(cell: CellSpec) -> CellRun:
    """Run one cell (top level so a process pool can pickle it)."""
    from hil.runner import run

    t0 = time.monotonic()
    try:
        res = run(cell.request, progress=False)
    except HilError as err:
        return CellRun(cell.condition, cell.controller, "error", f"{type(err).__name__}: {err}",
                       wall_s=time.monotonic() - t0, variant=cell.variant, dut=dut_text(cell))
    return dataclasses.replace(cell_from_result(cell.condition, cell.controller, res, time.monotonic() - t0),
                               variant=cell.variant)


def default_jobs(mode: str) -> int:
    """Runs at a time: 1 in realtime (runs would disturb each other's timing), else min(2, cores).

    A lockstep run keeps about one core busy (emulator and DUT hand each step to
    each other); measurements in docs/campaigns.md.
    """
    if mode == "realtime":
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def run_cells(cells: Sequence[CellSpec], jobs: int = 1, progress: Progress | None = None,
              runner: Callable[[CellSpec], CellRun] = run_cell, executor: "Executor | None" = None) -> list[CellRun]:
    """Run the cells on ``executor`` (default: :class:`~.executors.LocalExecutor` with ``jobs``); order kept.

    Whatever the executor, a cell whose worker raised becomes an ``error`` cell and
    progress is one line per finished cell.
    """
    from hil.campaign.executors import LocalExecutor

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
        progress.line(f"[{k}/{len(cells)}] {c.condition} {c.controller}{label}: {state}, max {_fmt(c.max_force_error_N)} N, "
                      f"mean {_fmt(c.mean_force_error_N)} N, {c.wall_s:.1f} s wall; elapsed "
                      f"{time.monotonic() - t0:.0f} s, {eta_text(time.monotonic() - t0, done_s, total_s)}")

    if executor.parallel and len(cells) > 1:
        # runs side by side share the cores: the reference DUT waits in select instead of spinning
        cells = [dataclasses.replace(c, request=dataclasses.replace(
            c.request, dut=dataclasses.replace(c.request.dut, dut_poll=False))) if c.request.dut.dut_poll is None
            else c for c in cells]
    for i, got in executor.run(cells, runner):
        if not isinstance(got, CellRun):
            c = cells[i]
            err = got if isinstance(got, BaseException) else TypeError(f"executor returned {type(got).__name__}")
            got = CellRun(c.condition, c.controller, "error", f"worker error: {type(err).__name__}: {err}",
                          variant=c.variant, dut=dut_text(c))
        out[i] = got
        finished(i, got)
    return out  # type: ignore[return-value]


def _fmt(v: Any, nd: int = 1) -> str:
    return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))
