"""The paper campaign: conditions x controllers, reductions against PID, thresholds, table, report.

``hil campaign paper`` (and :func:`run_paper_campaign`) runs every cell of the
paper campaign's file (``paper_campaign.toml``: the paper's six conditions and the
reference controllers, judged against the figures in ``paper.toml``), computes each compensated controller's reduction of the
max and mean force error against the PID baseline of the *same* campaign (same
plant, mode, duration, seed), judges the asserted cells against their thresholds,
prints ours beside the paper's figures, writes ``DIR/paper_table.json`` and builds
the HTML report in ``DIR/report``.  One :class:`~.table.CampaignVerdict` decides the
outcome; every output is derived from it.
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence, TextIO

from dut_adapters.reference.options import ReferenceOptions
from hil_shared import settings
from hil_shared.conditions import Condition
from hil_shared.errors import ConfigError
from hil.campaign.data import CampaignData, load_campaign_data
from hil.campaign.engine import CellRun, CellSpec, default_jobs, run_cells
from hil.campaign.executors import ExecutorSettings, make_executor
from hil.campaign.stop import CampaignStop
from hil.history import TrendsSettings
from hil.campaign.output import campaign_output
from hil.campaign.table import PAPER_TABLE, CampaignVerdict, build_rows, format_table, write_paper_table
from hil.progress import Progress
from hil.spec import DutChoice, RunRequest
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting

H = ("harness",)


@dataclass(frozen=True)
class CampaignSettings:
    """Every option of ``hil campaign paper`` (run options borrowed from the run's own declarations)."""

    out: str = borrow(RunSettings, "out", scopes=H, default="hil-campaign")
    conditions: tuple = setting((), "condition ids (comma-separated or repeated; default: the campaign file's)",
                                kind="list", metavar="ID,ID", scopes=H)
    controllers: tuple = setting((), "controllers (comma-separated or repeated; default: the campaign file's); "
                                 "the baseline always runs", kind="list", metavar="NAME,NAME", scopes=H)
    conditions_file: tuple = borrow(RunSettings, "conditions_file", scopes=H)
    mode: str = borrow(RunSettings, "mode", scopes=H)
    duration_s: float | None = borrow(RunSettings, "duration_s", scopes=H)
    seed: int | None = borrow(RunSettings, "seed", scopes=H)
    plant_set: Mapping[str, Any] = borrow(RunSettings, "plant_set", scopes=H)
    limit: tuple = borrow(RunSettings, "limit", scopes=H)
    record: bool = borrow(RunSettings, "record", scopes=H)
    #: None: lean in lockstep (every cell is regenerated bit for bit by ``hil rerun``), full in realtime
    recording_profile: str | None = borrow(RunSettings, "recording_profile", scopes=H, default=None)
    bus: Any = borrow(RunSettings, "bus", scopes=H)
    nominal_set: Mapping[str, Any] = borrow(ReferenceOptions, "nominal_set", scopes=H)
    jobs: int | None = setting(None, "runs at a time (default: 2 in lockstep on 2+ cores, 1 in realtime)",
                               type=int, min=1, max=256, scopes=H)
    campaign_file: str | None = setting(None, "the paper campaign's file: a campaign file with [paper] (default: "
                                        "$HIL_CAMPAIGN_FILE or the packaged paper_campaign.toml), or an older "
                                        "figures file with its own [matrix]", kind="path", scopes=H)
    report: bool = setting(True, "build the HTML report", type=bool, scopes=H)
    rrd: str = setting("failed", "rerun .rrd files in the report: for runs that did not pass, for all, or none",
                       type=str, choices=("failed", "always", "never"), scopes=H)
    ignore_thresholds: bool = setting(False, "exit 0 even when cells miss their bands or the unreported-cell rule "
                                      "(the verdict printed and written stays FAIL; runs that error or miss "
                                      "their limits still count)", type=bool, scopes=H)
    executor: str = borrow(ExecutorSettings, "executor", scopes=H)
    scheduler: str | None = borrow(ExecutorSettings, "scheduler", scopes=H)
    dask_workers: int | None = borrow(ExecutorSettings, "dask_workers", scopes=H)
    dask_transfer: str = borrow(ExecutorSettings, "dask_transfer", scopes=H)
    warm_emulators: bool = borrow(ExecutorSettings, "warm_emulators", scopes=H)
    history: str | None = borrow(TrendsSettings, "history", scopes=H)
    firmware_version: str | None = borrow(DutChoice, "firmware_version", scopes=H)
    dut_cmd: tuple | None = borrow(DutChoice, "dut_cmd", scopes=H)
    variants: int = setting(0, "also run every asserted cell and its baseline on N plant variants drawn from the "
                            "plant file's uncertainty bands (fixed seeds) and table the worst case beside the "
                            "nominal; 0: the nominal plant only", type=int, min=0, max=32, scopes=H)
    variant_seed: int = setting(1, "seed of the plant variants (variant i uses [seed, i])", type=int, min=0,
                                scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "campaign settings")
        ExecutorSettings(executor=self.executor, scheduler=self.scheduler, dask_workers=self.dask_workers,
                         dask_transfer=self.dask_transfer)  # checks the combination
        for name in ("conditions", "controllers"):
            items = tuple(x.strip() for v in getattr(self, name) for x in v.split(",") if x.strip())
            object.__setattr__(self, name, items)


def dut_cmd_for(dut_cmd: Sequence[str] | None, controller: str) -> list[str] | None:
    """The DUT command of one cell: ``{controller}`` in any argument is replaced by the controller id."""
    if dut_cmd is None:
        return None
    return [a.replace("{controller}", controller) for a in dut_cmd]


def _uses_placeholder(dut_cmd: Sequence[str] | None) -> bool:
    return dut_cmd is not None and any("{controller}" in a for a in dut_cmd)


def make_cells(cs: CampaignSettings, data: CampaignData, out: Path,
               condition_objects: Sequence[Condition] = ()) -> list[CellSpec]:
    """The cells of a campaign, baseline first within each condition.

    With ``dut_cmd`` the named firmware runs in every cell, the baseline's included:
    with ``{controller}`` in the command, each cell runs it with its controller id
    substituted (firmware that implements several laws); without it the firmware is one
    law, so a campaign of more than the baseline is refused before anything starts,
    naming the cells that would not run it (:func:`check_firmware_runs_everywhere`).
    """
    from dut_adapters.reference.control import CONTROLLERS

    bad = [c for c in cs.controllers if c not in CONTROLLERS]
    if bad:
        raise ConfigError(f"campaign controllers: unknown {', '.join(bad)}; expected from {', '.join(CONTROLLERS)}")
    ctrls = list(dict.fromkeys(cs.controllers or data.controllers))
    if data.baseline in ctrls:
        ctrls.remove(data.baseline)
    ctrls.insert(0, data.baseline)  # the baseline always runs: reductions need it
    conds: list[str | Condition] = list(condition_objects) or list(cs.conditions or data.conditions)
    run = RunSettings(conditions_file=cs.conditions_file, mode=cs.mode, duration_s=cs.duration_s, seed=cs.seed,
                      plant_set=cs.plant_set, limit=cs.limit, record=cs.record, bus=cs.bus, out=str(out / "runs"),
                      recording_profile=cs.recording_profile or ("lean" if cs.mode == "lockstep" else "full"))
    cells = []
    for cond in conds:
        cid = cond if isinstance(cond, str) else cond.id
        for ctrl in ctrls:
            only = data.conditions_of.get(ctrl)
            if ctrl != data.baseline and only is not None and cid not in only:
                continue  # the campaign file runs this controller on other conditions only
            use_dut = cs.dut_cmd is not None
            dut = DutChoice(dut_cmd=tuple(dut_cmd_for(cs.dut_cmd, ctrl))) if use_dut else DutChoice(controller=ctrl)
            ref = ReferenceOptions(controller=ctrl, nominal_set=cs.nominal_set) if not use_dut else ReferenceOptions()
            req = RunRequest(settings=dataclasses.replace(run, condition=cid), dut=dut, reference=ref,
                             condition=cond if isinstance(cond, Condition) else None)
            cells.append(CellSpec(condition=cid, controller=ctrl, request=req))
    check_firmware_runs_everywhere(cs.dut_cmd, cells, data.baseline)
    return cells + variant_cells(cs, data, cells)


def check_firmware_runs_everywhere(dut_cmd: Sequence[str] | None, cells: Sequence[CellSpec], baseline: str) -> None:
    """ConfigError unless every cell runs the firmware named (a one-law command runs one controller only)."""
    if dut_cmd is None or _uses_placeholder(dut_cmd):
        return
    others = [f"{c.condition}/{c.controller}" for c in cells if c.controller != baseline]
    if others:
        raise ConfigError(
            f"--dut-cmd {shlex.join(dut_cmd)} has no {{controller}} placeholder, so it is one control law and "
            f"would not run as {len(others)} cell(s): {', '.join(others[:8])}{' ...' if len(others) > 8 else ''}; "
            f"give --controllers {baseline} to run it as the baseline on every condition, or put {{controller}} "
            f"in the command (e.g. --dut-cmd ./my_fw --law {{controller}}) for firmware that implements every law")


def variant_cells(cs: CampaignSettings, data: CampaignData, cells: Sequence[CellSpec]) -> list[CellSpec]:
    """The asserted cells and their baselines again on ``cs.variants`` plant variants from the uncertainty bands.

    Variant ``i`` is :func:`plant_emulator.model.uncertainty.draw_variants` with ``cs.variant_seed``: the
    same plants for every cell and every campaign with that seed; the campaign's own ``plant_set`` is
    applied on top.
    """
    if not cs.variants:
        return []
    from plant_emulator.model.uncertainty import draw_variants

    plants = draw_variants(cs.variants, seed=cs.variant_seed)
    asserted = {c.condition for c in cells if data.threshold(c.condition, c.controller) is not None}
    out = []
    for c in cells:
        if c.condition not in asserted or (c.controller != data.baseline
                                           and data.threshold(c.condition, c.controller) is None):
            continue
        for i, plant in enumerate(plants):
            s = c.request.settings
            req = dataclasses.replace(c.request, settings=dataclasses.replace(s, plant_set={**plant, **s.plant_set}))
            out.append(dataclasses.replace(c, request=req, variant=i))
    return out


@dataclass
class CampaignResult:
    """What :func:`run_paper_campaign` made."""

    out_dir: Path
    rows: list[dict]
    cells: list[CellRun]
    verdict: CampaignVerdict
    table_path: Path
    report_path: Path | None
    wall_s: float
    simulated_s: float
    report_error: str | None = None
    #: the history store could not be written (the campaign then ends ``error``, exit 3: its record is lost)
    history_error: str | None = None

    @property
    def passed(self) -> bool:
        return self.verdict.passed and self.history_error is None

    def exit_code(self, ignore_thresholds: bool = False) -> int:
        from hil.verdict import EXIT_ERROR, EXIT_INTERRUPTED

        v = self.verdict
        # --ignore-thresholds: cells judged, not runs
        code = 0 if ignore_thresholds and v.outcome == "fail" and not v.runs_failed else v.exit_code
        if self.history_error is not None and code != EXIT_INTERRUPTED:
            return EXIT_ERROR
        return code


def run_paper_campaign(cs: CampaignSettings | None = None, *, stream: TextIO | None = None,
                       progress: bool = True, condition_objects: Sequence[Condition] = ()) -> CampaignResult:
    """Run the paper campaign into ``cs.out``; print the table; write paper_table.json and the report."""
    cs = cs or CampaignSettings()
    data = load_campaign_data(cs.campaign_file)
    jobs = default_jobs(cs.mode) if cs.jobs is None else cs.jobs
    out = campaign_output(cs.out, "paper", data.campaign_path or data.path)  # the file whose cells run
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"campaign output {str(cs.out)[:200]}: cannot be used: {err.strerror or err}") from None
    stream = stream if stream is not None else sys.stdout
    cells = make_cells(cs, data, out, condition_objects)
    from hil.spec import resolve

    for c in cells:  # every cell's configuration is checked before the first run starts
        resolve(c.request)
    t0 = time.monotonic()
    with CampaignStop():
        with make_executor(cs, jobs) as executor:
            if progress:
                print(f"{len(cells)} cells on {executor.describe()}", file=sys.stderr)
            runs = run_cells(cells, progress=Progress(sys.stderr if progress else None), executor=executor)
        return _finish(cs, data, out, runs, jobs, t0, stream)


def _finish(cs: CampaignSettings, data, out: Path, runs, jobs: int, t0: float, stream) -> CampaignResult:
    """The table, the report and the history of the cells that ran (also of a stopped campaign)."""
    wall = time.monotonic() - t0
    if cs.firmware_version:  # the version the user states wins over the one the DUT reports
        runs = [dataclasses.replace(c, firmware_version=cs.firmware_version) for c in runs]
    rows = build_rows(runs, data, base_dir=out)
    sim = sum(c.simulated_s for c in runs)
    table = write_paper_table(out / PAPER_TABLE, rows, data, mode=cs.mode, duration_s=cs.duration_s,
                              seed=cs.seed, jobs=jobs, settings=settings.to_mapping(cs),
                              wall_s=round(wall, 3), simulated_s=round(sim, 3))
    verdict = CampaignVerdict.of(rows)
    print(format_table(rows), file=stream)
    print(verdict.conformance_line(), file=stream)
    report_path = report_error = None
    if cs.report:
        try:
            import hil_reports

            report_path = Path(hil_reports.build_report(table, out / "report", rrd=cs.rrd))
        except Exception as err:  # noqa: BLE001 - the table is written; a report failure is reported
            report_error = f"{type(err).__name__}: {err}"
            print(f"report not built: {report_error}", file=sys.stderr)
    history_file, history_error = append_history(cs, runs, rows, verdict, out)
    print(f"table: {table}", file=stream)
    if history_file is not None:
        print(f"history: {history_file}", file=stream)
    if report_path is not None:
        print(f"report: {report_path}", file=stream)
    print(f"wall {wall:.1f} s for {sim:.1f} s simulated ({len(runs)} runs, {jobs} at a time, "
          f"executor {cs.executor})", file=stream)
    print(verdict.line(), file=stream)
    if history_error is not None:
        print(f"campaign ERROR: the history could not be written ({history_error}): this campaign is in its "
              f"table but not in the history", file=stream)
    return CampaignResult(out_dir=out, rows=rows, cells=runs, verdict=verdict, table_path=table,
                          report_path=report_path, wall_s=wall, simulated_s=sim, report_error=report_error,
                          history_error=history_error)


def append_history(cs: CampaignSettings, runs: Sequence[CellRun], rows: Sequence[Mapping[str, Any]],
                   verdict: CampaignVerdict, out: Path) -> tuple[Path | None, str | None]:
    """Append the campaign's cells to its history store (``cs.history``, default ``OUT/history.sqlite``).

    Cells without a result (a worker that broke) are kept as ``error`` rows; cells the
    operator stopped or that never ran are left out (they say nothing about the firmware).
    Returns ``(path, None)``, ``(None, None)`` with no history, or ``(None, why)`` when it
    could not be written: the table is written all the same, and the campaign is an error.
    """
    from hil.history import CellRecord, History, history_path, record_from_result

    path = history_path(cs.history, out / "history.sqlite")
    if path is None:
        return None, None
    from hil.campaign.engine import stopped

    records = []
    for cell, row in zip(runs, rows):
        if stopped(cell.reason):  # an operator stop says nothing about the firmware: not history
            continue
        extra = {k: row.get(k) for k in ("max_reduction_pct", "mean_reduction_pct")}
        if cell.result is not None:
            rec = record_from_result(cell.result, controller=cell.controller, firmware_version=cs.firmware_version,
                                     extra_metrics=extra)
        else:
            fw = shlex.join(dut_cmd_for(cs.dut_cmd, cell.controller) or []) or "reference"
            rec = CellRecord(firmware=fw, firmware_version=cs.firmware_version, condition=cell.condition,
                             controller=cell.controller, seed=cs.seed, mode=cs.mode, outcome=cell.outcome,
                             reason=cell.reason)
        records.append(rec)
    try:
        with History(path) as h:
            h.append(records, kind="campaign paper", label=cs.firmware_version, out_dir=str(out),
                     outcome=verdict.outcome)
    except Exception as err:  # noqa: BLE001 - the campaign's table is written; say what was not
        print(f"history not written: {type(err).__name__}: {err}", file=sys.stderr)
        return None, f"{type(err).__name__}: {err}"
    return path, None
