"""HTML campaign report: :func:`build_report` (results JSON -> ``index.html``).

The report holds the paper's table1-1 figures and Tables 4-6 beside ours, every
run's numbers and verdict, one small-multiples figure per condition (each
controller beside PID, :mod:`hil_reports.plots`), tick-lateness percentiles of the
realtime runs, timing and frame-statistics tables, and links to each run's
``result.json``, ``recording.mcap``, rerun ``recording.rrd`` (made here, next to
the MCAP) and, for the runs that did not pass, the run's own page
(:mod:`hil_reports.run_report`, under ``runs/``).  ``summary.md`` (see
:mod:`hil_reports.markdown`) is written beside ``index.html``.
"""

from __future__ import annotations

import html
import os
import re
from pathlib import Path
from typing import Callable

from hil_shared import rundir
from hil_shared.errors import HilError
from hil_shared.rundir import RunDir
from hil_shared.recording import read_recording
from hil_reports.campaign_table import load_campaign
from hil_reports.markdown import markdown_summary
from hil_reports.page import CSS, rel_path, render_table
from hil_reports.paper import label
from hil_reports.plots import Cell, condition_figure, lateness_figure, series_of
from hil_reports.tables import Link, frames_table, paper_tables, results_table, timing_table

__all__ = ["build_report", "render_table"]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


RRD_CHOICES = ("failed", "always", "never")


def _num(v) -> float | None:
    """A finite number from a document field, else None (a report never trusts a field's type)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
        return None
    return float(v)


def build_report(results_path: str | os.PathLike, out_dir: str | os.PathLike, *, rrd: str = "failed",
                 progress: Callable[[str], None] | None = None) -> Path:
    """Build the campaign report in ``out_dir``; return the path of ``index.html``.

    ``results_path``: a campaign's ``paper_table.json`` or the directory holding it.
    ``rrd``: make rerun files for the runs that did not pass (``failed``), for every
    run (``always``) or for none (``never``).  ``progress`` gets one line per run read.
    """
    if rrd not in RRD_CHOICES:
        raise ValueError(f"rrd = {rrd!r}: expected one of {', '.join(RRD_CHOICES)}")
    say = progress or (lambda text: None)
    campaign = load_campaign(results_path)
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    problems: list[str] = [f"{r.condition}/{r.controller}: {p}" for r in campaign.rows for p in r.problems]

    # recordings, rerun files, links
    recordings: dict[int, object] = {}
    links: dict[int, list[Link]] = {}
    n = len(campaign.rows)
    for i, r in enumerate(campaign.rows):
        if r.run_dir is None:
            continue
        say(f"[{i + 1}/{n}] reading {r.condition}/{r.controller}")
        lk = []
        if RunDir(r.run_dir).result.is_file():
            lk.append(Link(rundir.RESULT, rel_path(RunDir(r.run_dir).result, out)))
        if r.mcap is not None:
            lk.append(Link("mcap", rel_path(r.mcap, out)))
            try:
                recordings[i] = read_recording(r.mcap)
                if recordings[i].truncated:
                    problems.append(f"{r.condition}/{r.controller}: recording truncated: "
                                    f"{recordings[i].truncation}")
            except HilError as err:
                problems.append(f"{r.condition}/{r.controller}: {err}")
            if rrd == "always" or (rrd == "failed" and r.data.get("outcome", "pass") != "pass"):
                try:
                    from hil_reports.rerun_view import make_rrd

                    lk.append(Link("rrd", rel_path(make_rrd(r.run_dir), out)))
                except Exception as err:  # noqa: BLE001 - a report shows what it could not make
                    problems.append(f"{r.condition}/{r.controller}: no .rrd: {type(err).__name__}: {err}")
            if RunDir(r.run_dir).result.is_file() and (rrd == "always" or r.data.get("outcome", "pass") != "pass"
                                                        or r.data.get("passed") is False):
                try:
                    from hil_reports.run_report import build_run_report

                    page = build_run_report(r.run_dir, out / "runs" / _slug(f"{r.condition}-{r.controller}"))
                    lk.append(Link("report", rel_path(page, out)))
                except Exception as err:  # noqa: BLE001
                    problems.append(f"{r.condition}/{r.controller}: no run report: {type(err).__name__}: {err}")
        links[i] = lk

    # figures
    say("drawing the figures")
    baseline = str(campaign.meta.get("baseline") or "pid")
    figures: list[tuple[str, str]] = []
    for cond in campaign.conditions():
        cells = [Cell(controller=r.controller, series=series_of(recordings.get(i)), outcome=r.data.get("outcome"),
                      passed=r.data.get("passed"), reason=r.data.get("reason"), max_N=_num(r.get("paper_max_force_error_N")),
                      reduction_pct=_num(r.data.get("max_reduction_pct")))
                 for i, r in enumerate(campaign.rows) if r.condition == cond]
        png = condition_figure(cond, cells, out / "figures" / f"force_{_slug(cond)}.png", baseline=baseline)
        if png is not None:
            figures.append((cond, rel_path(png, out)))
    hist = lateness_figure(
        [(f"{r.condition}/{label(r.controller)}", recordings[i]) for i, r in enumerate(campaign.rows)
         if i in recordings], out / "figures" / "lateness.png")

    # page
    verdict = campaign.meta.get("verdict") or {}
    paper = campaign.meta.get("paper") or {"source": "", "claims": []}
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>HIL report: {html.escape(campaign.name)}</title><style>{CSS}</style></head><body>",
        f"<h1>HIL campaign report: {html.escape(campaign.name)}</h1>",
        f"<p id='verdicts'>{html.escape(str(verdict.get('line', 'no verdict in the results file')))}</p>",
    ]
    if problems:
        parts.append("<h2>Problems</h2><ul id='problems'>"
                     + "".join(f"<li>{html.escape(p)}</li>" for p in problems) + "</ul>")
    parts.append("<h2>Paper vs. ours</h2>")
    figures_file = campaign.meta.get("figures_file") or campaign.meta.get("campaign_file") or "paper.toml"
    parts.append(f"<p class='note'>Paper numbers (carried in the campaign file, "
                 f"{html.escape(Path(str(figures_file)).name)}): "
                 f"{html.escape(paper['source'])}. "
                 "The paper's rig is not this emulator: compare trends (reductions against PID), "
                 "not absolute errors.</p>")
    parts += [render_table(t) for t in paper_tables(campaign)]
    if paper.get("claims"):
        parts.append("<p class='note'>Paper claims: "
                     + "; ".join(html.escape(str(c.get("text", ""))) for c in paper["claims"]) + ".</p>")
    parts.append("<h2>Runs</h2>")
    parts.append(render_table(results_table(campaign, links)))
    parts.append("<h2>Force response per condition</h2>")
    parts.append(f"<p class='note'>Each row: one controller (blue) beside {html.escape(label(baseline))} (grey) on "
                 "shared axes; left the force with its reference (dashed), right the force error. Red frames: "
                 "cells that failed or errored, with the reason in the title. Grey band: before the metrics "
                 "window.</p>")
    for cond, rel in figures:
        parts.append(f"<h3>{html.escape(cond)}</h3><img src='{html.escape(rel)}' alt='force {html.escape(cond)}'>")
    parts.append("<h2>Timing</h2>")
    if hist is not None:
        parts.append(f"<img src='{html.escape(rel_path(hist, out))}' alt='tick lateness of the realtime runs'>")
    else:
        parts.append("<p class='note'>No realtime runs: lockstep runs wait for each answer, so they have no "
                     "tick lateness to show.</p>")
    parts.append(render_table(timing_table(campaign)))
    parts.append("<h2>Frames</h2>")
    parts.append(render_table(frames_table(campaign)))
    parts.append("<p class='note'>Open a run in rerun: <code>rerun path/to/recording.rrd</code> "
                 "(or <code>hil view RUN_DIR</code>); the MCAP files open in Foxglove Studio.</p>")
    parts.append("</body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts), encoding="utf-8")
    (out / "summary.md").write_text(markdown_summary(campaign), encoding="utf-8")
    return index
