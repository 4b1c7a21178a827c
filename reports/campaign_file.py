"""HTML report of a campaign-file campaign: :func:`build_campaign_file_report` (``campaign.json`` -> ``report/index.html``).

One table of every cell (firmware name and version, condition, seed, plant
variant, fault schedule, the run's outcome, force errors, the cell's verdict and
why), and with a baseline one more: each compared measurement, ours beside the
baseline's and the bound it set.  Every row links to its run directory.  The
document is read as data (a mapping), so this module stands on the shared floor only.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any, Mapping

from hil_reports.html import CSS, render_table
from hil_reports.tables import Link, TableModel


def _verdict(v: Any) -> str:
    return {"pass": "pass", "fail": "FAIL", "error": "ERROR"}.get(str(v), "-")


def cells_table(doc: Mapping[str, Any], campaign_dir: Path, out_dir: Path) -> TableModel:
    t = TableModel("cells", "Cells", ["firmware", "version", "condition", "seed", "plant", "faults", "run",
                                      "max N", "mean N", "rms N", "verdict", "why", "run directory"])
    for r in doc.get("rows") or []:
        m = r.get("measurements") or {}
        link = Link(str(r.get("run_dir")), os.path.relpath(campaign_dir / str(r["run_dir"]), out_dir)) \
            if r.get("run_dir") else "-"
        t.rows.append([r.get("firmware"), r.get("firmware_version") or "-", r.get("condition"),
                       "-" if r.get("seed") is None else str(r.get("seed")), r.get("plant"), r.get("faults"),
                       r.get("outcome"), m.get("max_force_error_N"), m.get("mean_force_error_N"),
                       m.get("rms_force_error_N"), _verdict(r.get("verdict")), r.get("reason") or "", link])
    return t


def baseline_table(doc: Mapping[str, Any]) -> TableModel | None:
    base = doc.get("baseline")
    if not base:
        return None
    t = TableModel("baseline", f"Against the baseline {base.get('source')}",
                   ["cell", "measurement", "ours", "baseline", "limit", "bound", "verdict"],
                   note=f"baseline firmware {base.get('version') or '(version not recorded)'}; limits: "
                        + "; ".join(base.get("limits") or []))
    for r in doc.get("rows") or []:
        for c in r.get("baseline") or []:
            t.rows.append([r.get("key"), c.get("name"), c.get("value"), c.get("baseline_value"),
                           c.get("limit"), c.get("bound"),
                           _verdict(c.get("outcome")) + (f" ({c['why']})" if c.get("why") else "")])
    return t


def build_campaign_file_report(doc: Mapping[str, Any], campaign_dir: str | os.PathLike,
                               out_dir: str | os.PathLike | None = None) -> Path:
    """Write ``index.html`` (in ``out_dir``, default ``campaign_dir/report``) from the campaign document."""
    campaign_dir = Path(campaign_dir).resolve()
    out_dir = Path(out_dir).resolve() if out_dir is not None else campaign_dir / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    v = doc.get("verdict") or {}
    fw = "; ".join(f"{f.get('name')}: {' '.join(f.get('command') or []) or 'reference ' + str(f.get('controller'))}"
                   for f in doc.get("firmware") or [])
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>campaign {html.escape(str(doc.get('campaign')))}"
             f"</title><style>{CSS}</style></head><body>",
             f"<h1>Campaign {html.escape(str(doc.get('campaign')))}</h1>",
             f"<p><b>{html.escape(str(v.get('line', '')))}</b></p>",
             f"<p class='note'>file {html.escape(str(doc.get('campaign_file')))}; firmware {html.escape(fw)}; "
             f"mode {html.escape(str(doc.get('mode')))}; {doc.get('simulated_s')} s simulated in "
             f"{doc.get('wall_s')} s wall</p>",
             render_table(cells_table(doc, campaign_dir, out_dir))]
    bt = baseline_table(doc)
    if bt is not None:
        parts.append(render_table(bt))
    parts.append("</body></html>")
    path = out_dir / "index.html"
    path.write_text("\n".join(parts))
    return path
