"""Loading a campaign results JSON and the run directories it names.

Input format (written by the campaign runner)::

    {"campaign": "paper",
     "rows": [{"condition": "table2-1", "controller": "vl",
               "paper_max_force_error_N": ..., "paper_mean_force_error_N": ...,
               "rms_force_error_N": ..., "max_reduction_pct": ..., "mean_reduction_pct": ...,
               "published_max_force_error_N": ... | null, ... ,
               "threshold": {...} | null, "passed": true | false | null,
               "run_dir": "relative/or/absolute"}, ...]}

Ours carry the run's own names (``paper_max_force_error_N`` is the run's measurement of that
name, the paper's force from the pressure sensors); the paper's figures are ``published_*``.
A table of an older format (``hil.paper_table/1`` or ``/2``) named the paper's figures
``paper_*``: :func:`load_campaign` renames them ``published_*`` and keeps its other
fields as they were.

A relative ``run_dir`` is relative to the directory of the results file.  Each
run directory holds ``result.json`` and ``recording.mcap``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil_shared.errors import ConfigError
from hil_shared.rundir import RunDir, read_json_bounded

#: the campaign's table in its output directory (written by ``hil campaign paper``)
CAMPAIGN_TABLE = "paper_table.json"
#: formats of paper tables whose ``paper_*`` fields are the paper's published figures
_PUBLISHED_AS_PAPER = ("hil.paper_table/1", "hil.paper_table/2")
#: the paper's figures a row carries (``published_<name>``)
PUBLISHED = ("max_force_error_N", "mean_force_error_N", "max_reduction_pct", "mean_reduction_pct")


def current_names(row: dict, fmt: Any) -> dict:
    """A row of an older paper table with the paper's figures under ``published_*`` (a new table as it is)."""
    if fmt not in _PUBLISHED_AS_PAPER:
        return row
    out = {k: v for k, v in row.items() if not (k.startswith("paper_") and k[6:] in PUBLISHED)}
    out.update({f"published_{k}": row.get(f"paper_{k}") for k in PUBLISHED})
    return out


@dataclass
class Row:
    """One campaign row, with its run directory resolved and its result.json loaded."""

    data: dict
    run_dir: Path | None
    result: dict | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def condition(self) -> str:
        return str(self.data.get("condition", "?"))

    @property
    def controller(self) -> str:
        return str(self.data.get("controller", "?"))

    def get(self, key: str, default: Any = None) -> Any:
        """A row field, falling back to the run's result.json."""
        v = self.data.get(key)
        if v is None and self.result is not None:
            v = self.result.get(key)
        return default if v is None else v

    @property
    def mcap(self) -> Path | None:
        if self.run_dir is None:
            return None
        p = RunDir(self.run_dir).recording
        return p if p.is_file() else None


@dataclass
class Campaign:
    name: str
    rows: list[Row]
    source: Path | None = None
    #: the document's other fields (verdict, paper source and claims, run settings)
    meta: dict = field(default_factory=dict)

    def conditions(self) -> list[str]:
        """Conditions in first-seen order."""
        return list(dict.fromkeys(r.condition for r in self.rows))

    def row(self, condition: str, controller: str) -> Row | None:
        return next((r for r in self.rows if r.condition == condition and r.controller == controller), None)


def load_campaign(results: str | os.PathLike | dict, base_dir: str | os.PathLike | None = None) -> Campaign:
    """Read a campaign results JSON (path or already-parsed dict) and its run directories."""
    source = None
    if isinstance(results, dict):
        doc = results
        base = Path(base_dir) if base_dir is not None else Path.cwd()
    else:
        source = Path(results)
        if source.is_dir():
            source = source / CAMPAIGN_TABLE
            if not source.is_file():
                raise ConfigError(f"{source.parent}: no {CAMPAIGN_TABLE} (not a campaign directory)")
        doc, problem = read_json_bounded(source)
        if problem is not None:
            raise ConfigError(f"campaign results {str(source)!r} cannot be read: {problem}")
        base = Path(base_dir) if base_dir is not None else source.parent
    if not isinstance(doc, dict) or not isinstance(doc.get("rows"), list):
        raise ConfigError(f"campaign results {str(source or '<dict>')!r}: expected an object with a 'rows' list")
    rows = []
    for i, raw in enumerate(doc["rows"]):
        if not isinstance(raw, dict):
            raise ConfigError(f"campaign results {str(source or '<dict>')!r}: rows[{i}] is not an object")
        rd = raw.get("run_dir")
        run_dir = None
        if rd:
            run_dir = Path(rd)
            if not run_dir.is_absolute():
                run_dir = (base / run_dir).resolve()
        row = Row(data=current_names(raw, doc.get("format")), run_dir=run_dir)
        if run_dir is not None and run_dir.is_dir():
            rj = RunDir(run_dir).result
            row.result, problem = read_json_bounded(rj)
            if problem is not None:
                row.problems.append(f"no {rj.name} in {run_dir}" if problem.endswith(": missing")
                                    else f"{rj.name} unreadable: {problem}")
            elif not isinstance(row.result, dict):
                row.problems.append(f"{rj.name} is not a JSON object ({type(row.result).__name__})")
                row.result = None
            if not RunDir(run_dir).recording.is_file():
                row.problems.append(f"no {RunDir(run_dir).recording.name} in {run_dir}")
        rows.append(row)
    meta = {k: v for k, v in doc.items() if k != "rows"}
    return Campaign(name=str(doc.get("campaign", "campaign")), rows=rows, source=source, meta=meta)
