"""Campaign figures (matplotlib, Agg backend, PNG).

* :func:`condition_figure`: one per condition, as small multiples -- one row per
  controller beside the PID baseline (left: force reference, PID's force and the
  controller's; right: both force errors), all rows on shared axes, the settle
  time before the metrics window greyed.  A cell that failed or errored has a red
  frame and says why in its title; a cell without a recording says so in its
  panel.  Cf. the paper's Figs. 17-23, which overlay every controller in one plot.
* :func:`lateness_figure`: tick-lateness percentiles of the realtime runs (one row
  per run); lockstep runs have no wall-clock ticks to show and are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from hil_shared.recording import Recording
from hil_reports.paper import label
from hil_reports.run_plots import OUTCOME_COLOURS, pyplot, thin
from hil_reports.run_series import RunSeries, run_series

#: the paper's figure for each condition (experiments.md)
PAPER_FIGURES = {"table1-1": "Fig. 17", "table1-2": "Fig. 18", "table2-2": "Fig. 21",
                 "table3-1": "Fig. 22", "table3-2": "Fig. 23"}
BASELINE_COLOUR = "#9e9e9e"
CONTROLLER_COLOUR = "#1565c0"


@dataclass
class Cell:
    """One controller's run of a condition, as a figure needs it."""

    controller: str
    series: RunSeries | None
    outcome: str | None = None  # the run's outcome (pass / fail / error)
    passed: bool | None = None  # the campaign cell's threshold verdict (None: not asserted)
    reason: str | None = None
    max_N: float | None = None
    reduction_pct: float | None = None

    @property
    def flagged(self) -> bool:
        return self.outcome in ("fail", "error") or self.passed is False

    def flag_text(self) -> str:
        if self.outcome == "error":
            return f"ERROR: {self.reason or 'run errored'}"
        if self.outcome == "fail":
            return f"FAIL: {self.reason or 'missed its limits'}"
        if self.passed is False:
            return "FAIL (threshold)"
        return ""


def series_of(rec: Recording | None) -> RunSeries | None:
    return run_series(rec) if rec is not None else None


def _short(text: str, n: int = 70) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def condition_figure(condition: str, cells: Sequence[Cell], out_png: Path, baseline: str = "pid") -> Path | None:
    """Small multiples of one condition: each controller beside ``baseline``; None if nothing to draw."""
    base = next((c for c in cells if c.controller == baseline), None)
    others = [c for c in cells if c.controller != baseline]
    if base is None and not others:
        return None
    if not others:  # the baseline alone
        others, base = [base], None
    if all(c.series is None for c in others) and (base is None or base.series is None):
        return None
    plt = pyplot()
    n = len(others)
    fig, axes = plt.subplots(n, 2, figsize=(12, 1.9 * n + 1.3), sharex=True, sharey="col", squeeze=False)
    b = base.series if base is not None else None
    for row, cell in enumerate(others):
        ax_f, ax_e = axes[row]
        s = cell.series
        for ax in (ax_f, ax_e):
            ref = s or b
            if ref is not None and ref.window_from_s > 0:
                ax.axvspan(0.0, ref.window_from_s, color="black", alpha=0.07, lw=0)
            ax.grid(True, alpha=0.3)
        if b is not None:
            k = thin(len(b.t_s))
            ax_f.plot(b.t_s[k], b.force_ref_N[k], color="black", ls="--", lw=1.0)
            ax_f.plot(b.t_s[k], b.force_N[k], color=BASELINE_COLOUR, lw=1.0)
            ax_e.plot(b.t_s[k], b.error_N[k], color=BASELINE_COLOUR, lw=1.0)
        if s is not None:
            k = thin(len(s.t_s))
            if b is None:
                ax_f.plot(s.t_s[k], s.force_ref_N[k], color="black", ls="--", lw=1.0)
            ax_f.plot(s.t_s[k], s.force_N[k], color=CONTROLLER_COLOUR, lw=1.0)
            ax_e.plot(s.t_s[k], s.error_N[k], color=CONTROLLER_COLOUR, lw=1.0)
        else:
            for ax in (ax_f, ax_e):
                ax.text(0.5, 0.5, "no recording", transform=ax.transAxes, ha="center", va="center",
                        color="#c62828", fontsize=10)
        ax_e.axhline(0.0, color="black", lw=0.5)
        name = label(cell.controller)
        stats = ""
        if cell.max_N is not None:
            stats = f"max error {cell.max_N:.0f} N"
            if base is not None and base.max_N is not None:
                stats += f" (PID {base.max_N:.0f} N"
                stats += f", {cell.reduction_pct:+.1f} % reduction)" if cell.reduction_pct is not None else ")"
        flag = cell.flag_text()
        colour = OUTCOME_COLOURS["error" if cell.outcome == "error" else "fail"] if cell.flagged else "black"
        ax_f.set_title(f"{name}" + (f" vs {label(baseline)}" if base is not None else "") + (f" -- {_short(flag, 60)}" if flag else ""),
                       fontsize=9, loc="left", color=colour, fontweight="bold" if flag else "normal")
        ax_e.set_title(stats, fontsize=9, loc="left")
        ax_f.set_ylabel(f"{name}\nforce (N)", fontsize=9)
        ax_e.set_ylabel("F_ref - F (N)", fontsize=9)
        if cell.flagged:
            for ax in (ax_f, ax_e):
                for spine in ax.spines.values():
                    spine.set_edgecolor(colour)
                    spine.set_linewidth(2.0)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="black", ls="--", label="F_ref"),
               Line2D([], [], color=BASELINE_COLOUR, label=f"{label(baseline)} (baseline)"),
               Line2D([], [], color=CONTROLLER_COLOUR, label="controller of the row"),
               plt.Rectangle((0, 0), 1, 1, color="black", alpha=0.07, label="before the metrics window")]
    fig_ref = PAPER_FIGURES.get(condition)
    height_in = fig.get_figheight()
    fig.suptitle(f"{condition}: each controller beside {label(baseline)}" + (f" (cf. paper {fig_ref})" if fig_ref else ""),
                 fontsize=11, x=0.01, y=1 - 0.08 / height_in, ha="left", va="top")
    top_in = 0.45  # title, then one line of legend (or the baseline's flag), then the panels
    if base is not None and base.flagged:
        fig.text(0.01, 1 - 0.36 / height_in, f"baseline {label(baseline)}: {_short(base.flag_text(), 110)}",
                 color=OUTCOME_COLOURS["error" if base.outcome == "error" else "fail"], fontsize=9, va="top")
        top_in = 0.65
    fig.legend(handles=handles, loc="upper right", bbox_to_anchor=(0.995, 1 - 0.05 / height_in), ncol=4,
               fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - top_in / height_in))
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=85)
    plt.close(fig)
    return out_png


def lateness_figure(runs: Sequence[tuple[str, Recording]], out_png: Path) -> Path | None:
    """Tick lateness p50 / p99 / p99.9 / max of every realtime run (one row each); None without realtime runs."""
    rows = []
    for name, rec in runs:
        if rec.metadata.get("mode") != "realtime" or not rec.ticks.n_rows:
            continue
        v = rec.ticks["lateness_ns"].astype(np.float64) * 1e-3
        v = v[np.isfinite(v)]
        if len(v):
            rows.append((name, np.percentile(v, [50, 99, 99.9]), float(v.max()), int(rec.ticks["overrun"].sum())))
    if not rows:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 0.32 * len(rows) + 1.4))
    y = np.arange(len(rows))
    floor = 0.1  # us: the log axis needs a floor; a lateness below it is drawn there
    for marker, idx, text in (("o", 0, "p50"), ("s", 1, "p99"), ("^", 2, "p99.9")):
        ax.plot([max(r[1][idx], floor) for r in rows], y, ls="none", marker=marker, ms=5, label=text)
    ax.plot([max(r[2], floor) for r in rows], y, ls="none", marker="x", ms=6, color="#c62828", label="max")
    ax.set_yticks(y, [f"{r[0]} ({r[3]} overruns)" if r[3] else r[0] for r in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("tick lateness (us)")
    ax.set_title("Realtime runs: tick lateness percentiles", fontsize=10, loc="left")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png
