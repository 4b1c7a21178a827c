"""The report of one run directory: :func:`build_run_report` (``hil report RUN_DIR``).

``RUN_DIR/report/`` (or the directory given) gets ``index.html``, ``run.png`` (the
five-panel figure of :mod:`hil_reports.run_plots`) and ``summary.md``.  The page opens
with the outcome and why, then every measurement with its limit and verdict
(failing ones first), the figure, the run's events, and links to its files
(``result.json``, the recording, the rerun file when there is one).

Input is the run directory's own documents: ``result.json`` read as the typed
:class:`~hil_shared.documents.RunResult` (a file that is not one is refused with the
field that was wrong) and ``recording.mcap``.  A run without a readable recording
still gets its page, with the problem stated where the figure would be.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Callable

from hil_shared.documents import RunResult
from hil_shared.errors import ConfigError, HilError
from hil_shared.rundir import RunDir
from hil_reports.page import CSS, rel_path, render_table
from hil_reports.tables import Link, TableModel

__all__ = ["build_run_report", "load_result", "measurements_table"]

ProgressFn = Callable[[str], None]


def load_result(run_dir: str | os.PathLike) -> RunResult:
    """The run's :class:`RunResult`; ConfigError naming the file and the field when it is not one."""
    rd = RunDir(run_dir)
    if not rd.path.is_dir():
        raise ConfigError(f"{rd.path}: not a run directory")
    if not rd.result.is_file():
        raise ConfigError(f"{rd.path}: no {rd.result.name} (not a run directory, or the run never finished)")
    return RunResult.load(rd.result)


def _fmt_value(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-2) else f"{v:.2f}"
    return "-" if v is None else str(v)


def measurements_table(res: RunResult) -> TableModel:
    """Every measurement: value, unit, limit, verdict; failing first, then judged, then recorded only."""
    order = {"fail": 0, "pass": 1, "skip": 2}
    ms = sorted(res.measurements, key=lambda m: (order.get(m.outcome, 3), m.limit is None))
    t = TableModel(key="measurements", title="Measurements", columns=[
        "measurement", "value", "unit", "limit", "verdict", "meaning"])
    for m in ms:
        verdict = "FAIL" if m.outcome == "fail" else ("pass" if m.limit else "recorded") if m.outcome == "pass" \
            else m.outcome
        t.rows.append([m.name, _fmt_value(m.value), m.unit, m.limit or "-", verdict, m.description])
    return t


def _facts(res: RunResult) -> TableModel:
    d = res.dut
    report = d.report
    cond = res.condition_detail or {}
    t = TableModel(key="facts", title="Run", columns=["", ""])
    rows = [
        ("condition", f"{res.condition}: {cond.get('description', '')}".rstrip(": ")),
        ("DUT", " ".join(x for x in (d.name or d.label, f"(controller {d.controller})" if d.controller else "")
                         if x)),
        ("DUT command", " ".join(d.argv or []) or "-"),
        ("firmware version", d.firmware_version or (report.version if report is not None else None) or "-"),
        ("mode / duration / seed", f"{res.mode} / {_fmt_value(res.duration_s)} s / {res.seed}"),
        ("steps planned / done / answered", f"{res.steps.planned} / {res.steps.done} / {res.steps.answered}"),
        ("safe stop", f"{res.safe_stop.reason}: {res.safe_stop.text} at {_fmt_value(res.safe_stop.t_s)} s"
         if res.safe_stop else "none"),
        ("started", res.started_at or "-"),
        ("run directory", res.run_dir),
    ]
    t.rows = [[a, b] for a, b in rows]
    return t


def _events_table(series) -> TableModel:
    t = TableModel(key="events", title="Events (vertical lines in the figure)", columns=["t (s)", "event"])
    for ts, text, is_fault in series.events:
        t.rows.append([f"{ts:.3f}", ("FAULT/STOP: " if is_fault else "") + text])
    return t


def summary_markdown(res: RunResult, figure: str | None) -> str:
    """A Markdown page of one run for CI job pages."""
    failed = res.failed_measurements()
    lines = [f"## HIL run `{res.condition}` / `{res.dut.label}`: **{res.outcome.upper()}**", ""]
    if res.reason:
        lines += [f"{res.reason}", ""]
    lines += ["| measurement | value | limit | verdict |", "|---|---|---|---|"]
    for row in measurements_table(res).rows:
        name, value, unit, limit, verdict, _ = row
        v = f"**{verdict}**" if verdict == "FAIL" else verdict
        lines.append(f"| {name} | {value} {unit} | {limit} | {v} |")
    if failed:
        lines += ["", "Failing: " + ", ".join(m.name for m in failed)]
    if figure:
        lines += ["", f"![run]({figure})"]
    return "\n".join(lines) + "\n"


def build_run_report(run_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
                     rrd: bool = False, progress: ProgressFn | None = None) -> Path:
    """Build the report of one run in ``out_dir`` (default ``RUN_DIR/report``); return ``index.html``."""
    say = progress or (lambda text: None)
    rd = RunDir(run_dir)
    res = load_result(rd.path)
    out = Path(out_dir) if out_dir is not None else rd.report_dir
    out.mkdir(parents=True, exist_ok=True)
    problems: list[str] = []
    figure = series = None
    if rd.recording.is_file():
        say(f"reading {rd.recording}")
        try:
            from hil_shared.recording import read_recording
            from hil_reports.run_plots import run_figure
            from hil_reports.run_series import run_series

            rec = read_recording(rd.recording)
            if rec.truncated:
                problems.append(f"recording truncated: {rec.truncation}")
            series = run_series(rec, window_from_s=res.force_error.window_from_s or None)
            if series is None:
                problems.append("the recording has no force reference and force to plot")
            else:
                say("drawing the run figure")
                figure = run_figure(series, res, out / "run.png", f"{res.condition} / {res.dut.label}")
        except HilError as err:
            problems.append(f"recording unreadable: {err}")
    else:
        problems.append("no recording in the run directory (recording off, or the emulator never started)")
    bode = None
    if res.response:
        try:
            from hil_reports.bode import bode_figure

            bode = bode_figure(res.response, out / "bode.png", f"{res.condition} / {res.dut.label}")
        except Exception as err:  # noqa: BLE001 - a report shows what it could not make
            problems.append(f"no Bode plot: {type(err).__name__}: {err}")
    links = [Link(rd.result.name, rel_path(rd.result, out))]
    if rd.recording.is_file():
        links.append(Link(rd.recording.name, rel_path(rd.recording, out)))
    if rrd and rd.recording.is_file():
        say("making the rerun file")
        try:
            from hil_reports.rerun_view import make_rrd

            make_rrd(rd.path)
        except Exception as err:  # noqa: BLE001 - a report shows what it could not make
            problems.append(f"no .rrd: {type(err).__name__}: {err}")
    if rd.rerun.is_file():
        links.append(Link(rd.rerun.name, rel_path(rd.rerun, out)))
    for name in (rd.emulator_stderr, rd.dut_stderr):
        if name.is_file() and name.stat().st_size:
            links.append(Link(name.name, rel_path(name, out)))

    colour = {"pass": "#2a7a2a", "fail": "#c62828", "error": "#8e24aa"}.get(res.outcome, "#222")
    failed = res.failed_measurements()
    headline = res.outcome.upper() + (f": {res.reason}" if res.reason else "")
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>HIL run {html.escape(res.condition)} / {html.escape(str(res.dut.label))}: {res.outcome}</title>"
        f"<style>{CSS}</style></head><body>",
        f"<h1>HIL run: {html.escape(res.condition)} / {html.escape(str(res.dut.name or res.dut.label))}"
        + (f" {html.escape(res.dut.firmware_version)}" if res.dut.firmware_version else "") + "</h1>",
        f"<p id='outcome' style='font-size:1.4em;color:{colour}'><b>{html.escape(headline)}</b></p>",
    ]
    if failed:
        parts.append("<p>Failing measurements: " + ", ".join(
            f"<b>{html.escape(m.name)}</b> = {html.escape(_fmt_value(m.value))} {html.escape(m.unit)} "
            f"(limit {html.escape(m.limit or '')})" for m in failed) + "</p>")
    if res.failure is not None:
        parts.append(f"<p class='note'>detected by {html.escape(res.failure.detected_by)}: "
                     f"{html.escape(res.failure.code)}: {html.escape(res.failure.text)}</p>")
    if problems:
        parts.append("<h2>Problems</h2><ul id='problems'>"
                     + "".join(f"<li>{html.escape(p)}</li>" for p in problems) + "</ul>")
    parts.append(render_table(measurements_table(res)))
    if figure is not None:
        parts.append(f"<h2>Signals</h2><img id='run-figure' src='{html.escape(rel_path(figure, out))}' "
                     "alt='force, error, pressures, commands and disturbance of the run'>")
        parts.append("<p class='note'>Grey: before the metrics window (the figures are taken after it). "
                     "Red dashed lines: limits; vertical lines: events (red: faults and stops).</p>")
    if bode is not None:
        parts.append(f"<h2>Frequency response</h2><img id='bode-figure' src='{html.escape(rel_path(bode, out))}' "
                     "alt='Bode plot of the closed loop'>")
    if series is not None and series.events:
        parts.append(render_table(_events_table(series)))
    parts.append(render_table(_facts(res)))
    parts.append("<h2>Files</h2><p>" + " ".join(
        f"<a href='{html.escape(lk.href)}'>{html.escape(lk.text)}</a>" for lk in links) + "</p>")
    parts.append(f"<p class='note'>Open the recording in rerun: <code>hil view {html.escape(str(rd.path))}</code>; "
                 "compare with another run: <code>hil diff RUN_A RUN_B</code>.</p></body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts), encoding="utf-8")
    (out / "summary.md").write_text(summary_markdown(res, rel_path(figure, out) if figure else None),
                                    encoding="utf-8")
    return index
