"""One campaign cell: what to run (:class:`CellSpec`), what is kept of it (:class:`CellRun`), and running it.

Both the engine (:mod:`.engine`) and the executors (:mod:`.executors`) stand on this
module; neither imports the other back.
"""

from __future__ import annotations

import dataclasses
import math
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil_shared.documents import RunResult
from hil_shared.errors import HilError
from hil.spec import RunRequest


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
    #: the paper's measurement of the run (``paper_max_force_error_N`` / ``paper_mean_force_error_N`` in its
    #: result.json: F from the pressure sensors after the paper's filter), the figures compared with the paper
    paper_max_force_error_N: float | None = None
    paper_mean_force_error_N: float | None = None
    #: the run's ``rms_force_error_N`` (the plant's true force, as in its result.json)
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
        return f"library {d.lib_text()}"
    if d.external:
        return f"external {d.external}"
    return f"reference {d.controller or spec.request.reference.controller}"


def cell_from_result(condition: str, controller: str, res: RunResult, wall_s: float = 0.0) -> CellRun:
    """The campaign's figures of one run, each under the name the run's result.json gives it: the paper's
    measurement ``paper_max_force_error_N`` / ``paper_mean_force_error_N`` (F from the pressure sensors after
    the paper's Butterworth: the figures compared with the paper) and the plant's ``rms_force_error_N``."""
    from hil.history import firmware_identity

    fw, version = firmware_identity(res)
    fp = res.paper_force_error
    return CellRun(condition=condition, controller=controller, outcome=res.outcome, reason=res.reason,
                   dut=f"reference {res.dut.controller or controller}" if fw == "reference" else fw,
                   firmware_version=version,
                   paper_max_force_error_N=_finite(fp.max_N), paper_mean_force_error_N=_finite(fp.mean_N),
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
