"""One campaign per output directory: the table, the report and the cells in ``--out`` are one campaign's.

A campaign writes its table (``campaign.json`` for a campaign file, ``paper_table.json``
for the paper campaign), its HTML report (``report/``) and its cells' run directories
into its output directory.  Two campaigns in one directory used to leave only the last
one's table and report, with the first one's cells beside them and nothing saying whose
they were.  So :func:`campaign_output` refuses (ConfigError, exit 2, before anything
runs) an output directory whose table belongs to another campaign: another name, another
campaign file, or the other kind of campaign.  The same campaign again (same name, same
file) is a re-run: its table and report are replaced by the new run's, the earlier run
directories stay under ``cells/`` (or ``runs/``), and the history keeps both sessions.
A table that cannot be read is not overwritten either.
"""

from __future__ import annotations

import os
from pathlib import Path

from hil.campaign.baseline import CAMPAIGN_DOCUMENT
from hil.campaign.table import PAPER_TABLE
from hil_shared.errors import ConfigError
from hil_shared.rundir import read_json_bounded

__all__ = ["campaign_output", "TABLES"]

#: the table each kind of campaign writes into its output directory
TABLES = (CAMPAIGN_DOCUMENT, PAPER_TABLE)


def _same_file(a: str, b: str | os.PathLike) -> bool:
    return Path(a).resolve() == Path(b).resolve()


def campaign_output(out: str | os.PathLike, name: str, source: str | os.PathLike) -> Path:
    """The resolved output directory of campaign ``name`` (from the file ``source``), not created here.

    ConfigError when it exists and is not a directory, or holds the table of another
    campaign (or a table that cannot be read): see the module docstring.
    """
    shown = str(out)[:200]
    try:
        path = Path(out).resolve()
        if path.exists() and not path.is_dir():
            raise ConfigError(f"campaign output {path}: exists and is not a directory")
        for table in TABLES:
            where = path / table
            if not os.path.lexists(where):
                continue
            doc, problem = read_json_bounded(where)
            if problem is not None:
                raise ConfigError(f"campaign output {path}: holds a campaign table that cannot be read "
                                  f"({problem}); it is not overwritten: give campaign {name!r} an --out of its own")
            owner = doc.get("campaign") if isinstance(doc, dict) else None
            owner_file = doc.get("campaign_file") if isinstance(doc, dict) else None
            if owner != name or not isinstance(owner_file, str) or not _same_file(owner_file, source):
                raise ConfigError(f"campaign output {path}: holds the table of campaign {owner!r} (from "
                                  f"{owner_file}, {table}); one directory holds one campaign's table, report and "
                                  f"cells: give campaign {name!r} (from {source}) an --out of its own, or remove "
                                  f"that directory first")
    except OSError as err:
        raise ConfigError(f"campaign output {shown}: cannot be used: {err.strerror or err}") from None
    return path
