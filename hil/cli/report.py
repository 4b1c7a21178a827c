"""``hil report PATH [-o DIR]``: the report of a run directory, a campaign directory or a ``paper_table.json``.

* a campaign-file directory (or its ``campaign.json``): every cell, and the baseline
  comparisons side by side (:func:`hil_reports.campaign_file.build_campaign_file_report`);

* a run directory (or its ``result.json``): the single-run page, ``RUN_DIR/report/``
  by default (:func:`hil_reports.run_report.build_run_report`);
* a campaign directory (or its ``paper_table.json``): the campaign page,
  ``CAMPAIGN_DIR/report/`` by default (:func:`hil_reports.html.build_report`).

Anything else is a configuration error (exit 2) that says what the path is and
what was expected; a document that is not what it claims (a list, a field of the
wrong type) is named with the field.  Progress lines go to stderr.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil.campaign.paper_options import CampaignSettings
from hil_shared.run_settings import RunSettings
from hil_shared.rundir import RunDir, read_json_bounded


@dataclass(frozen=True)
class ReportSettings:
    """``hil report``'s options (the rerun policy is the campaign's own declaration)."""

    out: str | None = settings.borrow(RunSettings, "out", scopes=("harness",), default=None)
    rrd: str = settings.borrow(CampaignSettings, "rrd", scopes=("harness",))

    def __post_init__(self) -> None:
        settings.check(self, "report settings")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("results", metavar="PATH",
                   help="a run directory (or its result.json), a campaign directory or its paper_table.json")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    settings.add_arguments(p, ReportSettings)
    p.add_argument("-o", dest="out", metavar="DIR", default=None,
                   help="short for --out (default for a report: PATH's directory /report)")


def classify(path: Path) -> tuple[str, Path]:
    """``("run", run_dir)``, ``("campaign", paper table)`` or ``("matrix", campaign.json)`` for a path."""
    from hil.campaign.baseline import CAMPAIGN_DOCUMENT, CAMPAIGN_FORMAT
    from hil_reports.campaign_table import CAMPAIGN_TABLE

    if not path.exists():
        raise ConfigError(f"{path}: no such file or directory")
    if path.is_dir():
        if RunDir(path).result.is_file():
            return "run", path
        if (path / CAMPAIGN_TABLE).is_file():
            return "campaign", path / CAMPAIGN_TABLE
        if (path / CAMPAIGN_DOCUMENT).is_file():
            return "matrix", path / CAMPAIGN_DOCUMENT
        raise ConfigError(f"{path}: neither a run directory (no {RunDir(path).result.name}) nor a campaign "
                          f"directory (no {CAMPAIGN_TABLE})")
    if path.name == RunDir(path.parent).result.name:
        return "run", path.parent
    doc, problem = read_json_bounded(path)
    if problem is not None:
        raise ConfigError(f"{path}: {problem.split(': ', 1)[-1]}")
    if isinstance(doc, dict) and doc.get("format") == CAMPAIGN_FORMAT:
        return "matrix", path
    if isinstance(doc, dict) and isinstance(doc.get("rows"), list):
        return "campaign", path
    if isinstance(doc, dict) and str(doc.get("format", "")).startswith("hil.result/"):
        return "run", path.parent
    raise ConfigError(f"{path}: expected a run's result.json or a campaign's table (an object with 'rows'), "
                      f"got {type(doc).__name__ if not isinstance(doc, dict) else 'an object without rows'}")


def run(args: argparse.Namespace) -> int:
    from hil.progress import Progress

    rs = settings.load(ReportSettings, args=args, where="hil report")
    kind, target = classify(Path(args.results))
    progress = Progress(None if args.quiet else sys.stderr)
    base = target if kind == "run" else target.parent
    out = Path(rs.out) if rs.out else RunDir(base).report_dir
    if out.exists() and not out.is_dir():
        raise ConfigError(f"report output {out}: exists and is not a directory")
    if kind == "run":
        from hil_reports.run_report import build_run_report, load_result

        res = load_result(target)  # a broken result.json is a config error before anything is written
        index = build_run_report(target, out, rrd=rs.rrd == "always" or (rs.rrd == "failed" and not res.passed),
                                 progress=lambda text: progress.line(f"hil report: {text}"))
    elif kind == "matrix":
        from hil_reports.campaign_file import build_campaign_file_report

        doc, problem = read_json_bounded(target)
        if problem is not None or not isinstance(doc, dict):
            raise ConfigError(f"{target}: {problem or 'not a campaign document'}")
        index = build_campaign_file_report(doc, target.parent, out)
    else:
        from hil_reports import build_report

        index = build_report(target, out, rrd=rs.rrd, progress=lambda text: progress.line(f"hil report: {text}"))
    print(f"report: {index}")
    return 0
