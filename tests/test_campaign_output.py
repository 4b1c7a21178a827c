"""One campaign per output directory: a second campaign into the first one's --out is refused, a re-run replaces.

Real campaigns through ``hil campaign``: two campaign files of one short lockstep
cell each (the reference PID), run into one ``--out``.  The second campaign is
refused with exit 2 before anything runs and the first one's table, report and
cells are left as they were; the first campaign again is a re-run whose table
replaces its own, with both sessions in the history.  The paper campaign into that
directory is refused the same way, and so is a table that cannot be read.
"""

from __future__ import annotations

import json
import sqlite3
import textwrap
from pathlib import Path

import pytest

from hil.cli import main
from hil.verdict import EXIT_CONFIG, EXIT_PASS

pytestmark = pytest.mark.timeout(1800)


def _campaign(tmp_path: Path, name: str) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(f"""
        version = 1
        name = "{name}"
        mode = "lockstep"
        duration_s = 1.2
        seeds = [0]
        conditions = ["table1-1"]

        [[firmware]]
        name = "pid"
        controller = "pid"
    """))
    return p


def _table(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())


def _tree(out: Path) -> dict[str, int]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in sorted(out.rglob("*"))}


def test_a_second_campaign_is_refused_and_a_rerun_replaces_the_table(tmp_path, capsys):
    out = tmp_path / "night"
    first, other = _campaign(tmp_path, "alpha"), _campaign(tmp_path, "beta")
    assert main(["campaign", str(first), "--out", str(out), "-q"]) == EXIT_PASS
    capsys.readouterr()
    table = _table(out)
    assert table["campaign"] == "alpha" and len(table["rows"]) == 1
    before = _tree(out)
    assert "report/index.html" in before

    assert main(["campaign", str(other), "--out", str(out), "-q"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert f"holds the table of campaign 'alpha' (from {first.resolve()}, campaign.json)" in err
    assert "give campaign 'beta'" in err and "an --out of its own" in err
    assert _tree(out) == before, "the refused campaign changed the first one's directory"

    assert main(["campaign", "paper", "--out", str(out), "-q"]) == EXIT_CONFIG
    assert "holds the table of campaign 'alpha'" in capsys.readouterr().err
    assert _tree(out) == before

    assert main(["campaign", str(first), "--out", str(out), "-q"]) == EXIT_PASS  # a re-run of the same campaign
    again = _table(out)
    assert again["campaign"] == "alpha" and len(again["rows"]) == 1
    assert again["rows"][0]["run_dir"] != table["rows"][0]["run_dir"]  # the new run's table replaced the old one
    (cell,) = (out / "cells").iterdir()
    assert len([p for p in cell.iterdir() if p.is_dir()]) == 2  # both runs' directories are kept
    with sqlite3.connect(out / "history.sqlite") as db:
        kinds = [k for (k,) in db.execute("SELECT kind FROM sessions ORDER BY id")]
    assert kinds == ["campaign alpha", "campaign alpha"]


def test_a_table_that_cannot_be_read_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "night"
    out.mkdir()
    (out / "campaign.json").write_text("{not json")
    assert main(["campaign", str(_campaign(tmp_path, "alpha")), "--out", str(out), "-q"]) == EXIT_CONFIG
    assert "holds a campaign table that cannot be read (campaign.json: not valid JSON" in capsys.readouterr().err
    assert (out / "campaign.json").read_text() == "{not json" and sorted(p.name for p in out.iterdir()) == [
        "campaign.json"]


def test_a_campaign_whose_history_cannot_be_written_is_an_error(tmp_path, capsys):
    """The cells ran and passed, but the history store is unwritable (its directory is a plain file): the
    campaign's record is lost, so it ends ``error`` (exit 3) and says why, instead of exit 0."""
    from hil.verdict import EXIT_ERROR

    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the history's directory should be\n")
    out = tmp_path / "night"
    code = main(["campaign", str(_campaign(tmp_path, "alpha")), "--out", str(out), "-q",
                 "--history", str(blocker / "history.sqlite")])
    printed = capsys.readouterr()
    assert code == EXIT_ERROR, printed.out
    assert "the history could not be written" in printed.out
    assert _table(out)["rows"][0]["verdict"] == "pass"  # the cells' own verdicts are kept in the document
