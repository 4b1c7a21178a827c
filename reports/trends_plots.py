"""Figures of a history store's trends (``hil trends``): :func:`trend_figure`.

One figure per condition: a row per metric, a column per controller (small
multiples, shared axes per row); each panel plots a series' value over sessions
(nights), shades the recent median +- band that the newest session is judged
against, and marks a regression with a red cross and a red frame (every panel of
a series whose newest run failed or errored after passing).  Outcomes other
than pass are marked on the line (``F`` fail, ``E`` error).

The trends come in as plain objects (``series``, ``points`` with ``metrics``,
``outcome``, ``firmware_version``, ``session_id``; ``regressions`` with ``metric``)
so this module needs nothing of the harness.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any, Sequence

from hil_reports.paper import label
from hil_reports.run_plots import fitted_title, pyplot


def trend_figure(condition: str, trends: Sequence[Any], metrics: Sequence[str], out_png: Path, *,
                 window: int, band_pct: float, band_abs: float) -> Path | None:
    """Small multiples of one condition's series over sessions, as ``out_png``; None when nothing has a value."""
    fig = draw_trends(condition, trends, metrics, window=window, band_pct=band_pct, band_abs=band_abs)
    if fig is None:
        return None
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=85)
    pyplot().close(fig)
    return out_png


def draw_trends(condition: str, trends: Sequence[Any], metrics: Sequence[str], *, window: int, band_pct: float,
                band_abs: float):
    """The matplotlib figure :func:`trend_figure` saves (None when nothing has a value); the caller closes it."""
    series = [t for t in trends if t.series[1] == condition]
    metrics = [m for m in metrics if any(m in p.metrics for t in series for p in t.points)]
    if not series or not metrics:
        return None
    plt = pyplot()
    cols = sorted({t.series[2] for t in series}, key=lambda c: (c != "pid", c))
    fig, axes = plt.subplots(len(metrics), len(cols), figsize=(2.9 * len(cols) + 1.2, 2.3 * len(metrics) + 1.0),
                             sharex=True, sharey="row", squeeze=False)
    for j, ctrl in enumerate(cols):
        for i, metric in enumerate(metrics):
            ax = axes[i][j]
            ax.grid(True, alpha=0.3)
            regressed = False
            for t in (t for t in series if t.series[2] == ctrl):
                pts = [(k, p) for k, p in enumerate(t.points) if metric in p.metrics]
                if not pts:
                    continue
                xs = [k + 1 for k, _ in pts]
                ys = [p.metrics[metric] for _, p in pts]
                ax.plot(xs, ys, marker="o", ms=3.5, lw=1.1, color="#1565c0")
                for x, (_, p) in zip(xs, pts):
                    if p.outcome != "pass":
                        ax.annotate("E" if p.outcome == "error" else "F", (x, p.metrics[metric]), fontsize=8,
                                    color="#8e24aa", xytext=(2, 3), textcoords="offset points")
                before = ys[:-1][-window:]
                if before:
                    med = statistics.median(before)
                    band = max(abs(med) * band_pct / 100.0, band_abs)
                    x0 = xs[max(0, len(xs) - 1 - len(before))]
                    ax.fill_between([x0, xs[-1]], med - band, med + band, color="#2a7a2a", alpha=0.12, lw=0)
                    ax.hlines(med, x0, xs[-1], color="#2a7a2a", lw=0.9, ls="--")
                if any(r.metric in (metric, "outcome") for r in t.regressions):
                    regressed = True
                    ax.plot([xs[-1]], [ys[-1]], marker="X", ms=11, color="#c62828", ls="none")
            if regressed:
                for spine in ax.spines.values():
                    spine.set_edgecolor("#c62828")
                    spine.set_linewidth(2.0)
            if i == 0:
                ax.set_title(label(ctrl), fontsize=10, color="#c62828" if any(
                    t.regressions for t in series if t.series[2] == ctrl) else "black")
            if j == 0:
                ax.set_ylabel(metric, fontsize=8)
            if i == len(metrics) - 1:
                ax.set_xlabel("session (night)", fontsize=8)
    from matplotlib.ticker import MaxNLocator

    axes[-1][0].xaxis.set_major_locator(MaxNLocator(integer=True))  # sessions are counted: no "session 1.5"
    title = (f"{condition}: metrics over sessions; green: recent median +- band ({band_pct:g} %, "
             f"at least {band_abs:g}); red X: regression")
    fitted = fitted_title(fig, title, 10)
    fig.suptitle(fitted, fontsize=10, x=0.01, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.95 - 0.03 * fitted.count("\n")))
    return fig
