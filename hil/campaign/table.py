"""The campaign's table and its one verdict: rows, threshold checks, the printed table, ``paper_table.json``.

:class:`CampaignVerdict` is the single source of the campaign's outcome: the JSON
document, the printed table's last line, ``summary.md``, the HTML report and the
exit status all read it (``docs/campaigns.md``, "Verdict").  Outcome, first match:

* ``error`` -- a run errored (nothing could be judged for that cell);
* ``fail``  -- an asserted cell missed its threshold, or a run missed its own limits;
* ``pass``  -- every run passed and every asserted cell met its threshold.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import math

from hil.campaign.data import PAPER_FIGURES, CampaignData, Threshold, UnreportedRule, band_text
from hil.campaign.engine import CellRun
from hil_shared.metrics import reduction_rate_pct
from hil_reports.tables import cell_verdict

try:  # the paper-form / ours flag of a row (the registry of the reference controllers)
    from dut_adapters.reference.control import OUR_CONTROLLERS
except ImportError:  # pragma: no cover - the reference package is part of the distribution
    OUR_CONTROLLERS = ()
from hil_shared.rundir import write_json

#: /3: ours under the run's own names (``paper_max_force_error_N`` ...), the paper's figures as ``published_*``
TABLE_FORMAT = "hil.paper_table/3"
#: the paper campaign's table in its output directory
PAPER_TABLE = "paper_table.json"


def _band_verdict(th: Threshold, max_red: float | None, mean_red: float | None,
                  cell: CellRun, base: CellRun | None, baseline: str) -> tuple[str, list[str], list[dict]]:
    """An asserted cell: ``inside`` | ``outside``, why, and each paper figure (band) with ``inside`` true/false."""
    why = _runs_missing(cell, base, baseline)
    runs_broke = bool(why)
    figures = []
    for (ix, band), red in zip(th.bands(), (max_red, mean_red)):
        if band is None:
            continue
        lo, hi = band
        inside = False
        if runs_broke:
            pass
        elif red is None:
            why.append(f"{ix}-error reduction undefined (needs both runs' {ix} error)")
        elif red < lo:
            why.append(f"{ix}-error reduction {red:.2f} % < {lo:g} % ({th.basis})")
        elif hi is not None and red > hi:
            why.append(f"{ix}-error reduction {red:.2f} % > {hi:g} % ({th.basis}: better than the paper's rig "
                       f"by more than the tolerance)")
        else:
            inside = True
        figures.append({"index": ix, "band": list(band), "ours_pct": red, "inside": inside})
    return ("inside" if not why else "outside"), why, figures


def _rule_verdict(rule: UnreportedRule, cell: CellRun, base: CellRun | None,
                  baseline: str) -> tuple[str, list[str]]:
    """A cell the paper reports nothing for: ``inside`` the rule (no more than worse_pct worse than the baseline)."""
    why = _runs_missing(cell, base, baseline)
    if not why:
        for ix in ("max", "mean"):
            ours, theirs = getattr(cell, f"paper_{ix}_force_error_N"), getattr(base, f"paper_{ix}_force_error_N")
            if ours is None or theirs is None:
                why.append(f"{ix} force error undefined (needs both runs' {ix} error)")
            elif ours > rule.allowed_N(theirs):
                worse = (ours / theirs - 1.0) * 100.0 if theirs > 0 else math.inf
                why.append(f"{ix} force error {ours:.1f} N is {worse:.1f} % above {baseline}'s {theirs:.1f} N "
                           f"(rule: {rule.describe(baseline)})")
    return ("inside" if not why else "outside"), why


def _runs_missing(cell: CellRun, base: CellRun | None, baseline: str) -> list[str]:
    why = []
    if not cell.ok:
        why.append(f"run errored: {cell.reason}")
    if base is None:
        why.append(f"no {baseline} baseline run for {cell.condition}")
    elif not base.ok:
        why.append(f"{baseline} baseline run errored: {base.reason}")
    return why


def build_rows(cells: Iterable[CellRun], data: CampaignData, base_dir: Path | None = None) -> list[dict]:
    """Table rows from the cells of one campaign; reductions against the same campaign's baseline cell."""
    cells = list(cells)
    variants = [c for c in cells if c.variant is not None]
    cells = [c for c in cells if c.variant is None]
    base_of = {c.condition: c for c in cells if c.controller == data.baseline}
    rows = []
    for c in cells:
        base = base_of.get(c.condition)
        max_red = mean_red = None
        if c.controller != data.baseline and base is not None and c.ok and base.ok:
            max_red = reduction_rate_pct(base.paper_max_force_error_N, c.paper_max_force_error_N)
            mean_red = reduction_rate_pct(base.paper_mean_force_error_N, c.paper_mean_force_error_N)
        th = data.threshold(c.condition, c.controller)
        verdict, why, figures, judged_by = None, [], [], None
        if th is not None:
            judged_by = "band"
            verdict, why, figures = _band_verdict(th, max_red, mean_red, c, base, data.baseline)
        elif c.controller != data.baseline:
            judged_by = "rule"
            verdict, why = _rule_verdict(data.unreported, c, base, data.baseline)
        passed = {"inside": True, "outside": False}.get(verdict) if verdict else None
        paper = data.paper_figures(c.condition, c.controller)
        if not paper and c.controller in OUR_CONTROLLERS:  # ours beside the paper form it extends (pl+ -> pl)
            paper = data.paper_figures(c.condition, c.controller.rstrip("+"))
        run_dir = None
        if c.run_dir is not None:
            run_dir = str(c.run_dir)
            if base_dir is not None:
                try:
                    run_dir = os.path.relpath(c.run_dir, base_dir)
                except ValueError:
                    pass
        rows.append({
            "condition": c.condition, "controller": c.controller,
            "dut": c.dut, "firmware_version": c.firmware_version,
            "outcome": c.outcome, "ok": c.ok, "reason": c.reason,
            "paper_max_force_error_N": c.paper_max_force_error_N,
            "paper_mean_force_error_N": c.paper_mean_force_error_N,
            "rms_force_error_N": c.rms_force_error_N,
            "max_reduction_pct": max_red, "mean_reduction_pct": mean_red,
            **{f"published_{k}": paper.get(k) for k in PAPER_FIGURES},
            "threshold": th.as_dict() if th is not None else None,
            "band": ({ix: list(b) for ix, b in th.bands() if b is not None} if th is not None else None),
            "form": "ours" if c.controller in OUR_CONTROLLERS else "paper",
            "judged_by": judged_by,
            "rule": data.unreported.describe(data.baseline) if judged_by == "rule" else None,
            "figures": figures,
            "verdict": verdict, "passed": passed, "failures": why,
            "simulated_s": c.simulated_s, "wall_s": c.wall_s, "run_dir": run_dir,
        })
        if variants and th is not None:
            rows[-1].update(_variant_summary(c, variants, data.baseline))
    return rows


def _variant_summary(c: CellRun, variants: Sequence[CellRun], baseline: str) -> dict[str, Any]:
    """The cell's reductions on each plant variant and their worst (lowest) value; the verdict stays nominal."""
    mine = {v.variant: v for v in variants if v.condition == c.condition and v.controller == c.controller}
    bases = {v.variant: v for v in variants if v.condition == c.condition and v.controller == baseline}
    per = []
    for i in sorted(mine):
        v, b = mine[i], bases.get(i)
        ok = v.ok and b is not None and b.ok
        per.append({"variant": i, "outcome": v.outcome,
                    "max_reduction_pct": reduction_rate_pct(b.paper_max_force_error_N, v.paper_max_force_error_N)
                    if ok else None,
                    "mean_reduction_pct": reduction_rate_pct(b.paper_mean_force_error_N, v.paper_mean_force_error_N)
                    if ok else None})
    out: dict[str, Any] = {"variants": per}
    for ix in ("max", "mean"):
        vals = [p[f"{ix}_reduction_pct"] for p in per if p[f"{ix}_reduction_pct"] is not None]
        out[f"worst_{ix}_reduction_pct"] = min(vals) if vals else None
    return out


@dataclass
class CampaignVerdict:
    """The campaign's outcome and why, derived from its rows (the one source every output reads).

    Three judgements, each counted and printed: the runs against their own limits,
    the **paper conformance** (every paper figure -- the max or mean reduction of an
    asserted cell -- inside its band: ``N of M paper figures inside their bands``) and
    the cells the paper does not report, against the campaign file's rule.  Any miss
    fails the campaign; nothing excuses a cell.
    """

    outcome: str
    runs: int
    runs_passed: int
    errored: list[str] = field(default_factory=list)  # "cond/ctrl: reason"
    runs_failed: list[str] = field(default_factory=list)
    asserted: int = 0
    thresholds_failed: list[str] = field(default_factory=list)
    #: paper conformance: the paper figures (bands) of the asserted cells, and those inside
    figures: int = 0
    figures_inside: int = 0
    figures_outside: list[str] = field(default_factory=list)  # "cond/ctrl max 35.80 % outside [47.32, 67.32] %"
    #: cells the paper does not report, judged by the campaign file's rule
    ruled: int = 0
    rule_failed: list[str] = field(default_factory=list)
    #: cells the operator stopped (SIGINT/SIGTERM) or that the stopped campaign never started
    stopped: list[str] = field(default_factory=list)

    @classmethod
    def of(cls, rows: Sequence[Mapping[str, Any]]) -> "CampaignVerdict":
        def name(r):
            return f"{r['condition']}/{r['controller']}"

        errored = [f"{name(r)}: {r.get('reason')}" for r in rows if r.get("outcome") == "error"]
        failed = [f"{name(r)}: {r.get('reason')}" for r in rows if r.get("outcome") == "fail"]
        asserted = [r for r in rows if r.get("threshold")]
        th_failed = [f"{name(r)}: " + "; ".join(r.get("failures") or ["no verdict"])
                     for r in asserted if r.get("passed") is not True]
        figures = [(r, f) for r in asserted for f in _figures_of(r)]
        outside = [f"{name(r)} {f['index']} " + ("-" if f.get("ours_pct") is None else f"{f['ours_pct']:.2f} %")
                   + f" outside {band_text(f['band'])} %" for r, f in figures if not f.get("inside")]
        ruled = [r for r in rows if r.get("judged_by") == "rule"]
        rule_failed = [f"{name(r)}: " + "; ".join(r.get("failures") or ["no verdict"])
                       for r in ruled if r.get("passed") is not True]
        from hil.campaign.engine import stopped as was_stopped

        halted = [name(r) for r in rows if was_stopped(r.get("reason"))]
        outcome = "error" if errored else ("fail" if failed or th_failed or rule_failed else "pass")
        return cls(outcome=outcome, runs=len(rows), runs_passed=sum(1 for r in rows if r.get("outcome") == "pass"),
                   errored=errored, runs_failed=failed, asserted=len(asserted), thresholds_failed=th_failed,
                   figures=len(figures), figures_inside=len(figures) - len(outside), figures_outside=outside,
                   ruled=len(ruled), rule_failed=rule_failed, stopped=halted)

    @property
    def passed(self) -> bool:
        return self.outcome == "pass"

    @property
    def conforms(self) -> bool:
        """Every paper figure inside its band."""
        return self.figures_inside == self.figures and not self.thresholds_failed

    @property
    def exit_code(self) -> int:
        from hil.verdict import EXIT_ERROR, EXIT_FAIL, EXIT_INTERRUPTED, EXIT_PASS

        if self.stopped:
            return EXIT_INTERRUPTED
        return {"pass": EXIT_PASS, "fail": EXIT_FAIL, "error": EXIT_ERROR}[self.outcome]

    def conformance_line(self) -> str:
        """``paper conformance PASS|FAIL: N of M paper figures inside their bands`` (and which are not)."""
        head = (f"paper conformance {'PASS' if self.conforms else 'FAIL'}: {self.figures_inside} of {self.figures} "
                f"paper figures inside their bands")
        if self.figures_outside:
            head += " -- outside: " + "; ".join(self.figures_outside)
        return head

    def line(self) -> str:
        """One line: the outcome and, when not pass, why (the last line the campaign prints)."""
        if self.stopped:
            return (f"campaign INTERRUPTED: {self.runs - len(self.stopped)}/{self.runs} cells ran to their end "
                    f"({self.runs_passed} passed); {len(self.stopped)} stopped or not run: "
                    + ", ".join(self.stopped[:6]) + (" ..." if len(self.stopped) > 6 else ""))
        head = (f"campaign {self.outcome.upper()}: {self.runs_passed}/{self.runs} runs passed, "
                f"{self.figures_inside} of {self.figures} paper figures inside their bands, "
                f"{self.ruled - len(self.rule_failed)}/{self.ruled} unreported cells within the rule")
        why = []
        for items, what in ((self.errored, "run(s) errored"), (self.runs_failed, "run(s) missed their limits"),
                            (self.thresholds_failed, "asserted cell(s) outside their bands"),
                            (self.rule_failed, "unreported cell(s) beyond the rule")):
            if items:
                why.append(f"{len(items)} {what}: " + "; ".join(items[:3]) + (" ..." if len(items) > 3 else ""))
        return head + (" -- " + " | ".join(why) if why else "")

    def as_dict(self) -> dict:
        return {"outcome": self.outcome, "runs": self.runs, "runs_passed": self.runs_passed, "errored": self.errored,
                "runs_failed": self.runs_failed, "asserted": self.asserted,
                "thresholds_failed": self.thresholds_failed,
                "conformance": {"figures": self.figures, "inside": self.figures_inside,
                                "outside": self.figures_outside, "passed": self.conforms,
                                "line": self.conformance_line()},
                "unreported": {"cells": self.ruled, "failed": self.rule_failed},
                "stopped": self.stopped, "line": self.line()}


def _figures_of(row: Mapping[str, Any]) -> list[dict]:
    """The paper figures of an asserted row (rows of an older table: one per band, inside when the row passed)."""
    if row.get("figures"):
        return list(row["figures"])
    return [{"index": ix, "band": b, "ours_pct": row.get(f"{ix}_reduction_pct"), "inside": row.get("passed") is True}
            for ix, b in (row.get("band") or {}).items()]


def _fmt(v: Any, nd: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Ours beside the paper's, one line per row: errors (N), reductions (%), threshold, verdicts."""
    head = ["condition", "ctrl", "form", "run", "max N", "(paper)", "mean N", "(paper)", "max red %", "(paper)",
            "mean red %", "(paper)", "band %", "cell", "DUT", "fw version"]
    with_variants = any("variants" in r for r in rows)
    if with_variants:
        head[-3:-3] = ["worst max/mean red % (variants)"]
    lines = []
    for r in rows:
        band = r.get("band") or {}
        th_text = ",".join(f"{ix} {band_text(b)}" for ix, b in band.items()) if band else (
            "rule" if r.get("judged_by") == "rule" else "-")
        cell = cell_verdict(r)  # the one label of a cell's verdict (the report's tables use it too)
        lines.append([r["condition"], r["controller"], r.get("form", "-"), r.get("outcome", "-"),
                      _fmt(r.get("paper_max_force_error_N")), _fmt(r.get("published_max_force_error_N")),
                      _fmt(r.get("paper_mean_force_error_N")), _fmt(r.get("published_mean_force_error_N")),
                      _fmt(r.get("max_reduction_pct")), _fmt(r.get("published_max_reduction_pct")),
                      _fmt(r.get("mean_reduction_pct")), _fmt(r.get("published_mean_reduction_pct")),
                      th_text, cell, r.get("dut") or "-", r.get("firmware_version") or "-"])
        if with_variants:
            worst = "-" if "variants" not in r else (f"{_fmt(r.get('worst_max_reduction_pct'))} / "
                                                     f"{_fmt(r.get('worst_mean_reduction_pct'))} "
                                                     f"({len(r['variants'])})")
            lines[-1][-3:-3] = [worst]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines)] if lines else [len(h) for h in head]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    for ln in lines:
        out.append("  ".join(str(x).ljust(w) for x, w in zip(ln, widths)).rstrip())
    return "\n".join(out)


def table_document(rows: Sequence[Mapping[str, Any]], data: CampaignData, **meta: Any) -> dict:
    """The ``paper_table.json`` document: meta, the paper's source and claims, the verdict, the rows."""
    verdict = CampaignVerdict.of(rows)
    doc: dict[str, Any] = {"campaign": "paper", "format": TABLE_FORMAT}
    doc.update(meta)
    doc["campaign_file"] = str(data.campaign_path or data.path)  # the file whose cells ran
    doc["figures_file"] = str(data.path)  # the paper's figures, bands and rule
    doc["paper"] = {"source": data.paper_source, "claims": list(data.claims)}
    doc["verdict"] = verdict.as_dict()
    doc["passed"] = verdict.passed
    doc["rows"] = list(rows)
    return doc


def write_paper_table(path: str | os.PathLike, rows: Sequence[Mapping[str, Any]], data: CampaignData,
                      **meta: Any) -> Path:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    return write_json(target, table_document(rows, data, **meta), indent=1)
