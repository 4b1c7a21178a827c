"""Table models for the report: paper-vs-ours comparisons, results, timing, frames.

A :class:`TableModel` is plain data (title, column names, rows of cells); the
HTML and Markdown renderers format it.  Cells are numbers, strings, ``None``
(shown as a dash) or :class:`Link`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

from hil_reports.campaign_table import Campaign, Row
from hil_reports.paper import label

INDEX_LABELS = {
    "max_force_error_N": "max error (N)",
    "mean_force_error_N": "mean error (N)",
    "max_reduction_pct": "max-error reduction (%)",
    "mean_reduction_pct": "mean-error reduction (%)",
}


@dataclass(frozen=True)
class Link:
    text: str
    href: str


@dataclass
class TableModel:
    key: str            # stable id (HTML id, tests)
    title: str
    columns: list[str]
    rows: list[list[Any]] = field(default_factory=list)
    note: str = ""


def paper_value(row: Row | None, condition: str, controller: str, index: str) -> float | None:
    """The paper's figure for a cell, as the campaign table's row carries it (``published_<index>``)."""
    return None if row is None else row.data.get(f"published_{index}")


def ours_name(index: str) -> str:
    """The row field of our figure for a paper index: the run's paper measurement for the force errors."""
    return f"paper_{index}" if index.endswith("_force_error_N") else index


def comparison_table(campaign: Campaign, key: str, title: str, conditions: Sequence[str],
                     controllers: Sequence[str], indexes: Sequence[str], note: str = "") -> TableModel:
    """Ours beside the paper's, one row per condition x controller that either side has."""
    cols = ["condition", "controller"]
    for ix in indexes:
        cols += [f"{INDEX_LABELS[ix]} ours", f"{INDEX_LABELS[ix]} paper"]
    t = TableModel(key=key, title=title, columns=cols, note=note)
    for cond in conditions:
        for ctrl in controllers:
            row = campaign.row(cond, ctrl)
            if row is None:
                continue
            cells: list[Any] = [cond, label(ctrl)]
            for ix in indexes:
                cells += [row.get(ours_name(ix)) if row is not None else None, paper_value(row, cond, ctrl, ix)]
            t.rows.append(cells)
    return t


def paper_tables(campaign: Campaign) -> list[TableModel]:
    """The paper's table1-1 figures and Tables 4-6, each with our numbers beside them."""
    return [
        comparison_table(campaign, "paper-table1-1", "Tracking-error compensation, table1-1 (paper: text, Fig. 17)",
                         ["table1-1"], ["pid", "pt"],
                         ["max_force_error_N", "mean_force_error_N", "max_reduction_pct", "mean_reduction_pct"]),
        comparison_table(campaign, "paper-table4", "Table 4: maximum force error, load compensation",
                         ["table2-1", "table2-2"], ["pid", "vl", "pl", "vlpl"],
                         ["max_force_error_N", "max_reduction_pct"]),
        comparison_table(campaign, "paper-table5", "Table 5: mean force error, load compensation",
                         ["table2-1", "table2-2"], ["pid", "vl", "pl", "vlpl"],
                         ["mean_force_error_N", "mean_reduction_pct"]),
        comparison_table(campaign, "paper-table6", "Table 6: compound control (paper: text only)",
                         ["table3-1", "table3-2"], ["pid", "fl"],
                         ["max_force_error_N", "max_reduction_pct", "mean_force_error_N", "mean_reduction_pct"]),
    ]


def _threshold_text(th: Any) -> str | None:
    if not th:
        return None
    if isinstance(th, dict):
        return ", ".join(f"{k} {v}" for k, v in th.items())
    return str(th)


def cell_verdict(data: dict) -> str:
    """A cell's verdict as the campaign judged it: pass / FAIL (by its paper band or, ``(rule)``, by the
    unreported-cell rule) / - (the baseline: nothing to judge)."""
    passed = data.get("passed")
    text = "FAIL" if passed is False else ("pass" if passed is True else "-")
    return text + " (rule)" if passed is not None and data.get("judged_by") == "rule" else text


def results_table(campaign: Campaign, links: dict[int, list[Link]] | None = None) -> TableModel:
    """Every campaign row: our errors and reductions, thresholds, verdicts, files."""
    t = TableModel(key="results", title="All runs", columns=[
        "condition", "controller", "DUT", "fw version", "paper max error (N)", "paper mean error (N)",
        "rms error (N)",
        "max-error reduction (%)", "mean-error reduction (%)", "threshold", "verdict", "files"])
    for i, r in enumerate(campaign.rows):
        verdict = cell_verdict(r.data)
        if r.data.get("outcome") not in (None, "pass"):
            verdict = f"{verdict} (run {r.data.get('outcome')}: {r.data.get('reason')})"
        t.rows.append([r.condition, label(r.controller), r.data.get("dut") or "-", r.data.get("firmware_version") or "-",
                       r.get("paper_max_force_error_N"),
                       r.get("paper_mean_force_error_N"), r.get("rms_force_error_N"),
                       r.get("max_reduction_pct"), r.get("mean_reduction_pct"),
                       _threshold_text(r.data.get("threshold")), verdict, (links or {}).get(i, [])])
    return t


def _dig(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def timing_table(campaign: Campaign) -> TableModel:
    """Tick timing and command latency per run (from result.json)."""
    t = TableModel(key="timing", title="Timing", columns=[
        "condition", "controller", "mode", "period (ms)", "lateness p50 (us)", "p99 (us)",
        "p99.9 (us)", "max (us)", "overruns", "cmd latency p50 (us)", "cmd latency p99 (us)"])
    for r in campaign.rows:
        tm = (r.result or {}).get("timing") or {}
        period = tm.get("period_s")
        t.rows.append([r.condition, label(r.controller), (r.result or {}).get("mode"),
                       period * 1e3 if isinstance(period, (int, float)) else None,
                       _dig(tm, "lateness_us", "p50"), _dig(tm, "lateness_us", "p99"),
                       _dig(tm, "lateness_us", "p99_9"), _dig(tm, "lateness_us", "max"),
                       tm.get("overruns"), _dig(tm, "command_latency_us", "p50"),
                       _dig(tm, "command_latency_us", "p99")])
    return t


def frames_table(campaign: Campaign) -> TableModel:
    """Frame counters of both sides per run (from result.json ``frames``)."""
    preferred = ["sent", "received", "lost", "stale", "corrupt", "repeated", "unknown_id", "bad_length"]
    sides = ("plant", "dut")
    keys: dict[str, list[str]] = {s: [] for s in sides}
    for r in campaign.rows:
        fr = (r.result or {}).get("frames") or {}
        for s in sides:
            for k in (fr.get(s) or {}):
                if k not in keys[s]:
                    keys[s].append(k)
    for s in sides:
        keys[s].sort(key=lambda k: (preferred.index(k) if k in preferred else len(preferred), k))
    t = TableModel(key="frames", title="CAN frame statistics", columns=[
        "condition", "controller", *[f"{s} {k}" for s in sides for k in keys[s]]])
    for r in campaign.rows:
        fr = (r.result or {}).get("frames") or {}
        t.rows.append([r.condition, label(r.controller),
                       *[_dig(fr, s, k) for s in sides for k in keys[s]]])
    return t


def format_cell(v: Any) -> str:
    """Plain-text form of a cell (numbers to 2 decimals, None as a dash)."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.2f}" if v == v else "nan"
    if isinstance(v, Link):
        return v.text
    if isinstance(v, (list, tuple)):
        return " ".join(format_cell(x) for x in v)
    return str(v)
