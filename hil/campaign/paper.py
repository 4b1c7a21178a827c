"""The paper's judgement of a campaign: the hook a campaign file's ``[paper]`` table switches on.

A campaign file with ``[paper]`` (the shipped ``paper_campaign.toml`` is ``hil campaign
paper``) is expanded and run as every campaign file is (:mod:`.paper_matrix`,
:mod:`.matrix`, :func:`hil.campaign.runner.run_paper_campaign`); instead of limits and a
baseline directory, its cells are judged here against the figures file it names:
each compensated controller's reduction of the max and mean force error against the
baseline firmware of the *same* campaign (same plant, mode, duration, seed), the band
each asserted cell must lie in and the rule for the cells the paper reports nothing
for (:mod:`.table`).  :func:`judge` prints ours beside the paper's figures, writes
``DIR/paper_table.json``, builds the HTML report in ``DIR/report`` and appends the
history entry ``campaign paper``.  One :class:`~.table.CampaignVerdict` decides the
outcome; every output is derived from it.
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence, TextIO

from hil_shared import settings
from hil.campaign.data import CampaignData
from hil.campaign.engine import CellRun
from hil.campaign.paper_matrix import dut_cmd_for
from hil.campaign.paper_options import CampaignSettings
from hil.campaign.table import PAPER_TABLE, CampaignVerdict, build_rows, format_table, write_paper_table


@dataclass
class CampaignResult:
    """What a campaign judged against the paper made (:func:`judge`, :func:`hil.campaign.runner.run_paper_campaign`)."""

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


def judge_cell(data: CampaignData, cell: CellRun, base: CellRun | None) -> dict[str, Any]:
    """One cell's row of the paper table, judged against the baseline's run of its condition: the row a
    campaign of those two cells writes (``passed`` True or False; None where nothing judges the cell)."""
    return build_rows([c for c in (base, cell) if c is not None], data)[-1]


def judge(cs: CampaignSettings, data: CampaignData, out: Path, runs: Sequence[CellRun], jobs: int, wall: float,
          stream: TextIO) -> CampaignResult:
    """The cells that ran (also of a stopped campaign) judged against the paper: the table, the report, the history."""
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
