"""Running a campaign file: ``hil campaign FILE.toml [--plan] [--baseline DIR] [--junit FILE]``.

The file (:mod:`.file`) expands to cells (:mod:`.matrix`); each cell is one full
run (emulator + DUT processes, :func:`hil.runner.run`) judged against its limits
(the condition's, then the campaign's, per condition and per cell); with
``--baseline`` each cell is also judged against the same cell of the baseline
(:mod:`.baseline`).  The campaign writes ``OUT/campaign.json`` (one row per cell:
labels, firmware name, version and command, every measurement, limits, baseline
comparisons, the run directory), prints the table, writes the HTML report
(``OUT/report/index.html``), JUnit XML on request, and appends to the history.

Verdict, first match: ``error`` when a cell errored (nothing could be judged
there), ``fail`` when a cell missed a limit or a baseline comparison, else
``pass``.  No cell is excused.

A file with a ``[paper]`` table (``hil campaign paper`` is the shipped
``paper_campaign.toml``) is expanded by the same :func:`~.matrix.expand`
(:mod:`.paper_matrix`: the options of ``hil campaign paper`` select its cells) and
run by the same :func:`execute`; its judgement is the paper's hook
(:func:`hil.campaign.paper.judge`: reductions against its baseline firmware, bands,
``paper_table.json``, the report, the history entry ``campaign paper``).
"""

from __future__ import annotations

import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TextIO

from hil.campaign.baseline import (CAMPAIGN_DOCUMENT, CAMPAIGN_FORMAT, DEFAULT_RELATIVE, Baseline, Comparison,
                                   compare, failed_text, load_baseline, relative_limits)
from hil.campaign.engine import CellRun, default_jobs, run_cells
from hil.campaign.executors import ExecutorSettings, make_executor
from hil.campaign.file import CampaignFile, RelativeLimit, load_campaign_file
from hil.campaign.paper_options import CampaignSettings
from hil.campaign.output import campaign_output
from hil.campaign.matrix import MatrixCell, cpu_probe_s, estimate_wall_s, expand, plan_text
from hil.history import TrendsSettings
from hil.progress import Progress
from hil_shared import settings
from hil_shared.errors import ConfigError
from hil_shared.run_settings import RunSettings
from hil_shared.rundir import write_json
from hil_shared.settings import borrow, setting

H = ("harness",)


@dataclass(frozen=True)
class FileCampaignSettings:
    """The options of ``hil campaign FILE`` (the matrix itself is the file's)."""

    out: str = borrow(RunSettings, "out", scopes=H, default="hil-campaign")
    plan: bool = setting(False, "print the cells and the wall-time estimate, run nothing", type=bool, scopes=H)
    baseline: str | None = setting(None, "judge every cell against the same cell of a baseline: a campaign "
                                   "directory, a run directory, or history:FILE[#SESSION-ID-or-LABEL]", type=str,
                                   scopes=H, metavar="DIR")
    baseline_limit: tuple = setting((), "a relative limit, e.g. 'max_force_error_N <= 1.05 x baseline' "
                                    "(repeatable; replaces the campaign file's [baseline]; default: the file's, "
                                    "else max/mean/rms force error <= 1.05 x baseline)", kind="list",
                                    metavar="EXPR", scopes=H)
    junit: str | None = setting(None, "also write JUnit XML here (one test case per cell, measurements as "
                                "properties)", kind="path", scopes=H, metavar="FILE")
    jobs: int | None = borrow(CampaignSettings, "jobs", scopes=H)  # default: the file's jobs, else as the paper's
    report: bool = borrow(CampaignSettings, "report", scopes=H)
    bus: Any = borrow(RunSettings, "bus", scopes=H)
    executor: str = borrow(ExecutorSettings, "executor", scopes=H)
    scheduler: str | None = borrow(ExecutorSettings, "scheduler", scopes=H)
    dask_workers: int | None = borrow(ExecutorSettings, "dask_workers", scopes=H)
    dask_transfer: str = borrow(ExecutorSettings, "dask_transfer", scopes=H)
    warm_emulators: bool = borrow(ExecutorSettings, "warm_emulators", scopes=H)
    history: str | None = borrow(TrendsSettings, "history", scopes=H)
    #: arguments after ``--``: appended to every external firmware's command
    dut_args: tuple = setting((), "arguments appended to every external firmware's command (after --)",
                              kind="list", cli=False, scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "campaign-file settings")


@dataclass
class FileCampaignVerdict:
    """The campaign's one outcome, from its rows."""

    outcome: str
    cells: int
    passed: int
    errored: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    baseline: str | None = None

    @classmethod
    def of(cls, rows: Sequence[Mapping[str, Any]], baseline: str | None = None) -> "FileCampaignVerdict":
        errored = [f"{r['key']}: {r.get('reason')}" for r in rows if r.get("verdict") == "error"]
        failed = [f"{r['key']}: {r.get('reason')}" for r in rows if r.get("verdict") == "fail"]
        outcome = "error" if errored else ("fail" if failed else "pass")
        return cls(outcome, len(rows), sum(1 for r in rows if r.get("verdict") == "pass"), errored, failed, baseline)

    @property
    def exit_code(self) -> int:
        from hil.verdict import EXIT_ERROR, EXIT_FAIL, EXIT_PASS

        return {"pass": EXIT_PASS, "fail": EXIT_FAIL, "error": EXIT_ERROR}[self.outcome]

    def line(self, name: str) -> str:
        vs = f" (against the baseline {self.baseline})" if self.baseline else ""
        head = f"campaign {name} {self.outcome.upper()}: {self.passed}/{self.cells} cells passed{vs}"
        why = []
        for label, items in (("errored", self.errored), ("failed", self.failed)):
            if items:
                why.append(f"{len(items)} cell(s) {label}: " + "; ".join(items[:3]) + (" ..." if len(items) > 3 else ""))
        return head + (" -- " + " | ".join(why) if why else "")

    def as_dict(self, name: str) -> dict[str, Any]:
        return {"outcome": self.outcome, "cells": self.cells, "passed": self.passed, "errored": self.errored,
                "failed": self.failed, "baseline": self.baseline, "line": self.line(name)}


@dataclass
class FileCampaignResult:
    """What :func:`run_campaign_file` made."""

    out_dir: Path
    campaign: CampaignFile
    cells: list[MatrixCell]
    runs: list[CellRun]
    rows: list[dict]
    verdict: FileCampaignVerdict
    document: Path
    report_path: Path | None = None
    junit_path: Path | None = None
    wall_s: float = 0.0
    #: the history store could not be written (the campaign then ends ``error``, exit 3: its record is lost)
    history_error: str | None = None

    @property
    def exit_code(self) -> int:
        from hil.verdict import EXIT_ERROR, EXIT_INTERRUPTED

        code = self.verdict.exit_code
        if self.history_error is not None and code != EXIT_INTERRUPTED:
            return EXIT_ERROR
        return code


def baseline_limits(cf: CampaignFile, cs: FileCampaignSettings) -> tuple[RelativeLimit, ...]:
    """The relative limits in force: --baseline-limit, else the file's [baseline], else :data:`DEFAULT_RELATIVE`."""
    if cs.baseline_limit:
        return relative_limits(cs.baseline_limit)
    return cf.baseline or relative_limits(DEFAULT_RELATIVE, "default baseline limits")


def build_row(cell: MatrixCell, run: CellRun, base: Baseline | None, rel: Sequence[RelativeLimit],
              out: Path) -> dict[str, Any]:
    """One cell's row: labels, firmware, the run's outcome and measurements, the baseline comparisons, the verdict."""
    res = run.result
    values = {m.name: m.value for m in res.measurements} if res is not None else {}
    limits = {m.name: m.limit for m in res.measurements if m.limit} if res is not None else {}
    failed_ms = [m.name for m in res.measurements if m.outcome == "fail"] if res is not None else []
    comps: list[Comparison] = []
    if base is not None and run.outcome != "error":
        comps = compare(values, base.cell(cell.key), rel)
    verdict, reason = run.outcome, run.reason
    if verdict != "error" and any(c.outcome == "fail" for c in comps):
        text = f"baseline: {failed_text(comps)}"
        reason = f"{reason}; {text}" if verdict == "fail" and reason else text
        verdict = "fail"
    run_dir = None
    if run.run_dir is not None:
        try:
            run_dir = str(Path(run.run_dir).resolve().relative_to(out))
        except ValueError:
            run_dir = str(run.run_dir)
    dut = res.dut if res is not None else None
    return {"key": cell.key, **{k: v for k, v in cell.labels.items()},
            "firmware_version": (dut.firmware_version if dut is not None else None) or cell.version,
            "dut_cmd": list(cell.request.dut.dut_cmd) if cell.request.dut.dut_cmd else None,
            "controller": cell.firmware.controller,
            "outcome": run.outcome, "verdict": verdict, "reason": reason,
            "measurements": values, "limits": limits, "failed_measurements": failed_ms,
            "baseline": [c.as_dict() for c in comps] if base is not None else None,
            "simulated_s": run.simulated_s, "wall_s": run.wall_s, "run_dir": run_dir}


def _fmt(v: Any, nd: int = 1) -> str:
    return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def format_rows(rows: Sequence[Mapping[str, Any]]) -> str:
    """The table: one line per cell; with a baseline, ours beside the baseline's for every compared measurement."""
    compared = list(dict.fromkeys(c["name"] for r in rows for c in (r.get("baseline") or [])))
    head = ["firmware", "version", "condition", "seed", "plant", "faults", "run", "max N", "mean N", "rms N"]
    head += [f"{_short(n)} (baseline, bound)" for n in compared] + ["cell"]
    lines = []
    for r in rows:
        m = r.get("measurements") or {}
        ln = [r["firmware"], r.get("firmware_version") or "-", r["condition"], _fmt(r.get("seed")), r["plant"],
              r["faults"], r.get("outcome", "-"), _fmt(m.get("max_force_error_N")), _fmt(m.get("mean_force_error_N")),
              _fmt(m.get("rms_force_error_N"))]
        by = {c["name"]: c for c in (r.get("baseline") or [])}
        for n in compared:
            c = by.get(n)
            ln.append("-" if c is None else f"{_fmt(c['value'])} ({_fmt(c['baseline_value'])}, "
                                            f"{_fmt(c['bound'])}){'' if c['outcome'] == 'pass' else ' FAIL'}")
        ln.append({"pass": "pass", "fail": "FAIL", "error": "ERROR"}.get(r.get("verdict"), "-"))
        lines.append(ln)
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines)] if lines else [len(h) for h in head]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(str(x).ljust(w) for x, w in zip(ln, widths)).rstrip() for ln in lines]
    return "\n".join(out)


def _short(name: str) -> str:
    return name.replace("_force_error", "").replace("_N", " N")


def campaign_document(cf: CampaignFile, rows: Sequence[Mapping[str, Any]], verdict: FileCampaignVerdict,
                      **meta: Any) -> dict[str, Any]:
    return {"format": CAMPAIGN_FORMAT, "campaign": cf.name, "campaign_file": str(cf.path),
            "description": cf.description, "mode": cf.mode, "duration_s": cf.duration_s,
            "firmware": [{"name": f.name, "command": list(f.cmd) if f.cmd else None, "controller": f.controller}
                         for f in cf.firmware],
            **meta, "verdict": verdict.as_dict(cf.name), "passed": verdict.outcome == "pass", "rows": list(rows)}


def junit_cases(cf: CampaignFile, rows: Sequence[Mapping[str, Any]]):
    from hil.junit import Case

    cases = []
    for r in rows:
        props: dict[str, Any] = {"hil_outcome": r.get("verdict"), "hil_run_dir": r.get("run_dir"),
                                 "hil_dut_name": r.get("firmware"), "hil_firmware_version": r.get("firmware_version")}
        for k, v in (r.get("measurements") or {}).items():
            if v is not None:
                props[f"hil_{k}"] = v
        for c in r.get("baseline") or []:
            props[f"hil_baseline_{c['name']}"] = c.get("baseline_value")
        cases.append(Case(name=r["key"], classname=f"hil.campaign.{cf.name}", outcome=r.get("verdict") or "error",
                          reason=r.get("reason"), time_s=float(r.get("wall_s") or 0.0), properties=props))
    return cases


def plan(path: str | Path, cs: FileCampaignSettings | None = None, probe_s: float | None = None) -> str:
    """The plan text of a campaign file (nothing runs; ``version_cmd`` does, once per firmware)."""
    cs = cs or FileCampaignSettings()
    cf = load_campaign_file(path)
    out = Path(cs.out).resolve()
    cells = expand(cf, out, bus=cs.bus, dut_args=cs.dut_args)
    jobs = cs.jobs or cf.jobs or default_jobs(cf.mode)
    text = plan_text(cf, cells, jobs, probe_s)
    if cs.baseline:
        text += "\njudged against the baseline " + cs.baseline + ": " + "; ".join(
            r.text() for r in baseline_limits(cf, cs))
    return text


def check_cells(cells: Sequence[MatrixCell]) -> None:
    """Every cell's configuration checked (ConfigError naming the problem) before the first run starts."""
    from hil.spec import resolve

    for c in cells:
        resolve(c.request)


def execute(cells: Sequence[MatrixCell], ex: Any, jobs: int, *, progress: bool,
            banner: Callable[[str], str]) -> list[CellRun]:
    """Run every cell (checked: :func:`check_cells`), ``jobs`` at a time on the executor ``ex`` names (its
    executor settings); ``banner(executor)`` is the first progress line."""
    with make_executor(ex, jobs) as executor:
        if progress:
            print(banner(executor.describe()), file=sys.stderr)
        return run_cells([c.spec() for c in cells], progress=Progress(sys.stderr if progress else None),
                         executor=executor)


def run_paper_campaign(cs: CampaignSettings | None = None, *, stream: TextIO | None = None,
                       progress: bool = True):
    """Run a campaign file judged against the paper into ``cs.out`` (``cs.campaign_file``, default
    ``$HIL_CAMPAIGN_FILE`` or the shipped ``paper_campaign.toml``): its cells as the options select them,
    run as any campaign file's, judged by :func:`hil.campaign.paper.judge` (the table, paper_table.json,
    the report, the history).  Returns a :class:`hil.campaign.paper.CampaignResult`."""
    from hil.campaign.data import load_campaign_data
    from hil.campaign.paper import judge
    from hil.campaign.paper_matrix import paper_cells
    from hil.campaign.stop import CampaignStop

    cs = cs or CampaignSettings()
    data = load_campaign_data(cs.campaign_file)
    jobs = default_jobs(cs.mode) if cs.jobs is None else cs.jobs
    out = campaign_output(cs.out, "paper", data.campaign_path or data.path)  # the file whose cells run
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"campaign output {str(cs.out)[:200]}: cannot be used: {err.strerror or err}") from None
    stream = stream if stream is not None else sys.stdout
    cells = paper_cells(cs, data, out)
    check_cells(cells)
    t0 = time.monotonic()
    with CampaignStop():
        runs = execute(cells, cs, jobs, progress=progress, banner=lambda ex: f"{len(cells)} cells on {ex}")
        return judge(cs, data, out, runs, jobs, time.monotonic() - t0, stream)


def paper_settings(cf: CampaignFile, cs: FileCampaignSettings) -> CampaignSettings:
    """The options of ``hil campaign paper`` for a ``[paper]`` file run with those of ``hil campaign FILE``."""
    given = [f"--{n.replace('_', '-')}" for n in ("baseline", "baseline_limit", "junit") if getattr(cs, n)]
    if given or cs.dut_args:
        raise ConfigError(f"{cf.path}: [paper]: judged against the paper's figures, not by limits and a baseline: "
                          f"{', '.join(given) or '--'} do(es) not apply (hil campaign paper --help)")
    return CampaignSettings(out=cs.out, campaign_file=str(cf.path), jobs=cs.jobs, report=cs.report, bus=cs.bus,
                            executor=cs.executor, scheduler=cs.scheduler, dask_workers=cs.dask_workers,
                            dask_transfer=cs.dask_transfer, history=cs.history)


def run_campaign_file(path: str | Path, cs: FileCampaignSettings | None = None, *, stream: TextIO | None = None,
                      progress: bool = True):
    """Run every cell of the campaign file into ``cs.out``; print the table; write campaign.json and the report.

    A ``[paper]`` file is judged against the paper (:func:`run_paper_campaign` with its default options:
    a :class:`hil.campaign.paper.CampaignResult`); any other gives a :class:`FileCampaignResult`.
    """
    cs = cs or FileCampaignSettings()
    stream = stream if stream is not None else sys.stdout
    cf = load_campaign_file(path)
    if cf.paper is not None:
        return run_paper_campaign(paper_settings(cf, cs), stream=stream, progress=progress)
    out = campaign_output(cs.out, cf.name, cf.path)  # another campaign's table there is refused
    base = load_baseline(cs.baseline) if cs.baseline else None  # a bad baseline is refused before anything runs
    rel = baseline_limits(cf, cs) if base is not None else ()
    cells = expand(cf, out, bus=cs.bus, dut_args=cs.dut_args)
    jobs = cs.jobs or cf.jobs or default_jobs(cf.mode)
    check_cells(cells)
    out.mkdir(parents=True, exist_ok=True)
    probe = cpu_probe_s()
    t0 = time.monotonic()
    runs = execute(cells, cs, jobs, progress=progress,
                   banner=lambda ex: f"campaign {cf.name}: {len(cells)} cells on {ex}; estimate "
                                     f"{estimate_wall_s(cells, jobs, probe):.0f} s")
    wall = time.monotonic() - t0
    rows = [build_row(c, r, base, rel, out) for c, r in zip(cells, runs)]
    verdict = FileCampaignVerdict.of(rows, base.source if base is not None else None)
    doc = campaign_document(cf, rows, verdict, baseline={"source": base.source, "version": base.version(),
                                                         "limits": [r.text() for r in rel]} if base else None,
                            jobs=jobs, wall_s=round(wall, 3), cpu_probe_s=round(probe, 4),
                            simulated_s=round(sum(r.simulated_s for r in runs), 3))
    document = write_json(out / CAMPAIGN_DOCUMENT, doc, indent=1)
    print(format_rows(rows), file=stream)
    result = FileCampaignResult(out_dir=out, campaign=cf, cells=cells, runs=runs, rows=rows, verdict=verdict,
                                document=document, wall_s=wall)
    if cs.report:
        try:
            from hil_reports.campaign_file import build_campaign_file_report

            result.report_path = build_campaign_file_report(doc, out)
        except Exception as err:  # noqa: BLE001 - the document is written; a report failure is reported
            print(f"report not built: {type(err).__name__}: {err}", file=sys.stderr)
    if cs.junit:
        from hil.junit import write_junit

        result.junit_path = write_junit(cs.junit, f"campaign {cf.name}", junit_cases(cf, rows))
    history, result.history_error = append_history(cf, cs, cells, runs, rows, verdict, out)
    print(f"campaign document: {document}", file=stream)
    for label, p in (("report", result.report_path), ("junit", result.junit_path), ("history", history)):
        if p is not None:
            print(f"{label}: {p}", file=stream)
    print(f"wall {wall:.1f} s for {doc['simulated_s']:.1f} s simulated ({len(runs)} cells, {jobs} at a time)",
          file=stream)
    print(verdict.line(cf.name), file=stream)
    if result.history_error is not None:
        print(f"campaign ERROR: the history could not be written ({result.history_error}): this campaign is in "
              f"its document but not in the history", file=stream)
    return result


def append_history(cf: CampaignFile, cs: FileCampaignSettings, cells: Sequence[MatrixCell], runs: Sequence[CellRun],
                   rows: Sequence[Mapping[str, Any]], verdict: FileCampaignVerdict,
                   out: Path) -> tuple[Path | None, str | None]:
    """Append the cells to the history store (``cs.history``, default ``OUT/history.sqlite``): ``(path, None)``,
    ``(None, None)`` with the history off, ``(None, why)`` when it could not be written (never raises)."""
    from hil.history import CellRecord, History, history_path, record_from_result

    path = history_path(cs.history, out / "history.sqlite")
    if path is None:
        return None, None
    records = []
    for cell, run, row in zip(cells, runs, rows):
        if run.result is not None:
            rec = record_from_result(run.result, controller=cell.firmware.name, firmware_version=cell.version)
        else:
            fw = shlex.join(cell.request.dut.dut_cmd) if cell.request.dut.dut_cmd else "reference"
            rec = CellRecord(firmware=fw, firmware_version=cell.version, condition=str(cell.labels["condition"]),
                             controller=cell.firmware.name, seed=cell.labels["seed"], mode=cf.mode,
                             outcome=run.outcome, reason=run.reason)
        rec.outcome = row["verdict"]
        rec.reason = row["reason"]
        rec.dut_name = cell.firmware.name
        rec.cell_key = cell.key
        records.append(rec)
    versions = sorted({c.version for c in cells if c.version})
    try:
        with History(path) as h:
            h.append(records, kind=f"campaign {cf.name}", label=", ".join(versions) or None, out_dir=str(out),
                     outcome=verdict.outcome)
    except Exception as err:  # noqa: BLE001 - the document is written; say what was not
        print(f"history not written: {type(err).__name__}: {err}", file=sys.stderr)
        return None, f"{type(err).__name__}: {err}"
    return path, None
