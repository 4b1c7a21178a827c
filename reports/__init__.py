"""Report generation: HTML campaign reports, plots, paper-vs-ours tables, rerun files.

Public entry points (imported lazily, so ``import hil_reports`` stays cheap):

* :func:`build_report` (``hil_reports.html``): campaign results JSON -> ``index.html``.
* :func:`build_run_report` (``hil_reports.run_report``): one run directory -> ``report/index.html``.
* :func:`diff_runs`, :func:`diff_campaigns` (``hil_reports.diff``): what changed between two runs or campaigns.
* :func:`markdown_summary` (``hil_reports.markdown``): results -> Markdown for CI job pages.
* :func:`make_rrd`, :func:`make_overlay_rrd`, :func:`view` (``hil_reports.rerun_view``): run directory (or
  several, overlaid) -> rerun ``.rrd``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["build_report", "build_run_report", "diff_runs", "diff_campaigns", "markdown_summary", "make_rrd",
           "make_overlay_rrd", "view"]

_LAZY = {
    "build_report": "hil_reports.html",
    "build_run_report": "hil_reports.run_report",
    "diff_runs": "hil_reports.diff",
    "diff_campaigns": "hil_reports.diff",
    "make_overlay_rrd": "hil_reports.rerun_view",
    "markdown_summary": "hil_reports.markdown",
    "make_rrd": "hil_reports.rerun_view",
    "view": "hil_reports.rerun_view",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
