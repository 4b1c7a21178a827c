"""A campaign file judged against the paper, run for real by the campaign-file runner (two cells, lockstep).

``hil campaign paper`` is such a file (the shipped ``paper_campaign.toml``); here a small one of the same
form, one condition and two controllers, goes through :func:`hil.campaign.runner.run_campaign_file` and
must come out as the paper campaign writes it.
"""

from __future__ import annotations

import json

import pytest

from hil.campaign.runner import FileCampaignSettings, run_campaign_file
from hil.verdict import EXIT_FAIL, EXIT_PASS
from paper_files import write_paper_file

pytestmark = [pytest.mark.hil_campaign, pytest.mark.timeout(1800)]


def test_the_file_runner_runs_a_paper_file_and_judges_it_by_the_paper_hook(tmp_path, capsys):
    """``run_campaign_file`` on a [paper] file: two cells run as any file's, judged against the paper
    (paper_table.json hil.paper_table/3, reductions of the same campaign's runs, history "campaign paper")."""
    import sqlite3

    path = write_paper_file(tmp_path, ["table1-1"], {"pid": None, "vl": None}, name="paper-small")
    res = run_campaign_file(path, FileCampaignSettings(out=str(tmp_path / "out"), report=False), progress=False)
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "out" / "paper_table.json").read_text())
    assert doc["format"] == "hil.paper_table/3" and doc["campaign"] == "paper"
    assert doc["campaign_file"] == str(path.resolve())
    assert [(r["condition"], r["controller"]) for r in doc["rows"]] == [("table1-1", "pid"), ("table1-1", "vl")]
    pid, vl = doc["rows"]
    for row in doc["rows"]:
        assert row["run_dir"].startswith("runs/")
        result = json.loads((tmp_path / "out" / row["run_dir"] / "result.json").read_text())
        m = {x["name"]: x["value"] for x in result["measurements"]}
        assert row["paper_max_force_error_N"] == m["paper_max_force_error_N"]
        assert row["paper_mean_force_error_N"] == m["paper_mean_force_error_N"]
    assert vl["max_reduction_pct"] == pytest.approx(
        (pid["paper_max_force_error_N"] - vl["paper_max_force_error_N"]) / pid["paper_max_force_error_N"] * 100,
        rel=1e-12)
    assert vl["judged_by"] == "rule" and pid["judged_by"] is None  # the paper reports no vl on table1-1
    rule_ok = all(vl[f"paper_{ix}_force_error_N"] <= pid[f"paper_{ix}_force_error_N"] * 1.10 for ix in ("max", "mean"))
    assert vl["passed"] is rule_ok and doc["verdict"]["outcome"] == ("pass" if rule_ok else "fail")
    assert res.exit_code() == (EXIT_PASS if rule_ok else EXIT_FAIL) == res.verdict.exit_code
    assert out.strip().splitlines()[-1] == res.verdict.line() == doc["verdict"]["line"]
    with sqlite3.connect(tmp_path / "out" / "history.sqlite") as db:
        assert db.execute("select kind, outcome from sessions").fetchall() == [("campaign paper",
                                                                                doc["verdict"]["outcome"])]
        assert db.execute("select controller from cells order by controller").fetchall() == [("pid",), ("vl",)]
