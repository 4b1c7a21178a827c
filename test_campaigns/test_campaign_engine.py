"""The campaign engine itself: cells, campaign-file errors, the one verdict and its outputs, CLI, a small real one."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hil_shared.errors import ConfigError
from hil.campaign import (CampaignSettings, CampaignVerdict, CellRun, build_rows, format_table,
                                  load_campaign_data, make_cells, run_paper_campaign, write_paper_table)
from hil.cli import main

DATA = load_campaign_data()


def test_cells_put_the_pid_baseline_first_and_always_run_it(tmp_path):
    cells = make_cells(CampaignSettings(conditions=("table2-1,table1-1",), controllers=("pl", "vl")), DATA, tmp_path)
    assert [(c.condition, c.controller) for c in cells] == [
        ("table2-1", "pid"), ("table2-1", "pl"), ("table2-1", "vl"),
        ("table1-1", "pid"), ("table1-1", "pl"), ("table1-1", "vl")]
    assert all(c.request.settings.mode == "lockstep" and c.request.dut.dut_cmd is None for c in cells)
    assert all(c.request.settings.out == str(tmp_path / "runs") for c in cells)


def test_dut_cmd_with_placeholder_runs_every_cell_including_the_baseline(tmp_path):
    cs = CampaignSettings(conditions=("table2-1",), controllers=("fl",), dut_cmd=("./fw", "--law={controller}"))
    cells = make_cells(cs, DATA, tmp_path)
    assert [(c.controller, c.request.dut.controller, c.request.dut.dut_cmd) for c in cells] == [
        ("pid", None, ("./fw", "--law=pid")), ("fl", None, ("./fw", "--law=fl"))]


def test_dut_cmd_without_placeholder_runs_as_the_baseline_and_nothing_else(tmp_path):
    """One law: it runs in every (baseline) cell; asked for compensated cells as well, it is refused."""
    cs = CampaignSettings(conditions=("table2-1", "table1-1"), controllers=("pid",), dut_cmd=("./fw",),
                          nominal_set={"load.K": 4e6})
    cells = make_cells(cs, DATA, tmp_path)
    assert [(c.condition, c.controller, c.request.dut.dut_cmd) for c in cells] == [
        ("table2-1", "pid", ("./fw",)), ("table1-1", "pid", ("./fw",))]
    assert all(c.request.dut.controller is None and c.request.reference.nominal_set == {} for c in cells)
    with pytest.raises(ConfigError, match=r"no \{controller\} placeholder.*would not run as 1 cell\(s\): table2-1/fl"):
        make_cells(CampaignSettings(conditions=("table2-1",), controllers=("fl",), dut_cmd=("./fw",)), DATA, tmp_path)


def test_unknown_mode_and_controller_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="'fast'"):
        CampaignSettings(mode="fast")
    with pytest.raises(ConfigError, match="xx"):
        make_cells(CampaignSettings(controllers=("pid,xx",)), DATA, tmp_path)


@pytest.mark.parametrize("text,match", [
    ('[cells.table2-1.pl]\nmax_reduction_pct_min = 50.0\nbasis = "claim"\n', "source"),
    ('[cells.table2-1.pl]\nbasis = "claim"\nsource = "x"\n', "needs max_reduction_pct_min"),
    ('[cells.table2-1.pid]\nmax_reduction_pct_min = 5.0\nbasis = "claim"\nsource = "x"\n', "'pid'"),
    ('[cells.table2-1.pl]\nmax_reduction_pct_min = "50"\nbasis = "claim"\nsource = "x"\n', "'50'"),
    ('[cells.table2-1.pl]\nmax_reduction_pct_min = 150.0\nbasis = "claim"\nsource = "x"\n', "150"),
    ('[cells.table2-1.pl]\nmax_reduction_pct_min = 5.0\nbasis = "guess"\nsource = "x"\n', "guess"),
    ('[cells.table2-1.pl]\nmax_pct = 5.0\nbasis = "claim"\nsource = "x"\n', "max_pct"),
    ('[fuzz]\nworse_rel = -1.0\n', "worse_rel"),
    ('[paper]\nentries = [{ condition = "x" }]\n', "needs condition and controller"),
])
def test_malformed_campaign_files_are_rejected_naming_the_key(tmp_path, text, match):
    path = tmp_path / "c.toml"
    path.write_text('version = 2\n[matrix]\nconditions = ["table2-1"]\ncontrollers = ["pid", "pl"]\n' + text)
    with pytest.raises(ConfigError, match=match):
        load_campaign_data(path)
    path.write_text("version = 3\n")
    with pytest.raises(ConfigError, match="version = 3; expected 2 .* or 1: a campaign file with \\[paper\\]"):
        load_campaign_data(path)


def _three_cells(tmp_path):
    return [CellRun("table2-1", "pid", "pass", None, 200.0, 80.0, run_dir=tmp_path / "a"),
            CellRun("table2-1", "pl", "pass", None, 80.0, 28.0, run_dir=tmp_path / "b"),
            CellRun("table2-1", "pt", "error", "dut_exited: the DUT process ended", None, None)]


def test_table_json_round_trips_and_prints_ours_beside_the_papers(tmp_path):
    rows = build_rows(_three_cells(tmp_path), DATA, base_dir=tmp_path)
    assert rows[1]["max_reduction_pct"] == pytest.approx(60.0) and rows[1]["mean_reduction_pct"] == pytest.approx(65.0)
    assert rows[1]["published_max_reduction_pct"] == pytest.approx(57.32) and rows[1]["passed"] is True
    assert rows[1]["run_dir"] == "b"
    # no paper band for pt here: the unreported-cell rule judges it, and its run errored, so it cannot pass
    assert rows[2]["max_reduction_pct"] is None and rows[2]["judged_by"] == "rule" and rows[2]["passed"] is False
    assert rows[0]["judged_by"] is None and rows[0]["passed"] is None  # the baseline: nothing to judge
    doc = json.loads(write_paper_table(tmp_path / "paper_table.json", rows, DATA, mode="lockstep").read_text())
    assert doc["campaign"] == "paper" and doc["format"] == "hil.paper_table/3"
    assert Path(doc["campaign_file"]).name == "paper_campaign.toml" and Path(doc["figures_file"]).name == "paper.toml"
    assert doc["verdict"]["outcome"] == "error" and doc["passed"] is False
    assert [r["controller"] for r in doc["rows"]] == ["pid", "pl", "pt"]
    text = format_table(rows)
    pl_line = next(ln for ln in text.splitlines() if ln.startswith("table2-1   pl"))
    assert "60.0" in pl_line and "57.3" in pl_line and "pass" in pl_line


def test_every_output_of_a_campaign_tells_the_same_verdict(tmp_path):
    """One passed, one failed and one errored cell: JSON, Markdown, HTML, printed line and exit code agree."""
    from hil_reports import build_report, markdown_summary

    cells = _three_cells(tmp_path)
    cells.append(CellRun("table2-1", "vl", "fail", "limits: rms_force_error_N = 900 N (limit <= 300)", 300.0, 90.0))
    rows = build_rows(cells, DATA, base_dir=tmp_path)
    verdict = CampaignVerdict.of(rows)
    assert verdict.outcome == "error" and verdict.exit_code == 3
    line = verdict.line()
    assert "table2-1/pt: dut_exited" in line and "table2-1/vl: limits" in line and line.startswith("campaign ERROR")
    table = write_paper_table(tmp_path / "paper_table.json", rows, DATA)
    doc = json.loads(table.read_text())
    assert doc["verdict"]["line"] == line and doc["verdict"]["outcome"] == "error" and doc["passed"] is False
    md = markdown_summary(table)
    assert line in md and "**error**" in md and "**fail**" in md
    index = build_report(table, tmp_path / "report", rrd="never")
    assert line in index.read_text().replace("&gt;", ">").replace("&lt;", "<").replace("&#x27;", "'")


def test_cli_rejects_unknown_controllers_and_bad_jobs(tmp_path, capsys):
    assert main(["campaign", "paper", "--controllers", "pid,xx", "--out", str(tmp_path)]) == 2
    assert "xx" in capsys.readouterr().err
    assert main(["campaign", "paper", "--jobs", "0", "--out", str(tmp_path)]) == 2
    assert "jobs" in capsys.readouterr().err


@pytest.mark.hil_campaign
def test_a_small_real_campaign_writes_the_table_and_the_report(tmp_path, capsys):
    res = run_paper_campaign(CampaignSettings(out=str(tmp_path), conditions=("table2-1",), controllers=("pl",),
                                              duration_s=2.0, rrd="never"), progress=True)
    out = capsys.readouterr()
    # two runs at a time: either may finish first, so the progress lines come in either order
    assert "[1/2] table2-1 " in out.err and "[2/2] table2-1 " in out.err and "ETA" in out.err
    assert "table2-1 pid: pass" in out.err and "table2-1 pl: " in out.err
    assert all(c.ok for c in res.cells), [c.reason for c in res.cells]
    doc = json.loads((tmp_path / "paper_table.json").read_text())
    assert [(r["condition"], r["controller"]) for r in doc["rows"]] == [("table2-1", "pid"), ("table2-1", "pl")]
    pl = doc["rows"][1]
    pid = doc["rows"][0]
    expect = (pid["paper_max_force_error_N"] - pl["paper_max_force_error_N"]) / pid["paper_max_force_error_N"] * 100
    assert math.isclose(pl["max_reduction_pct"], expect, rel_tol=1e-9)
    assert pl["threshold"]["max_reduction_pct_band"] == pytest.approx([47.32, 67.32])
    assert pl["verdict"] in ("inside", "outside") and pl["form"] == "paper" and pl["judged_by"] == "band"
    assert pl["dut"] == "reference pl" and doc["rows"][0]["dut"] == "reference pid" and pl["firmware_version"]
    assert (tmp_path / pl["run_dir"] / "result.json").is_file()
    assert res.report_path is not None and res.report_path.is_file(), res.report_error
    assert doc["simulated_s"] == pytest.approx(4.0)
    assert out.out.strip().splitlines()[-1] == res.verdict.line()


@pytest.mark.hil_campaign
def test_a_cell_run_in_the_campaign_equals_the_same_cell_run_alone(tmp_path):
    """Lockstep is deterministic: the campaign's worker pool must not change a run's figures by one bit."""
    import dataclasses

    import hil
    from hil.campaign.data import load_campaign_data
    from hil.campaign.engine import run_cells
    from hil.campaign.paper_matrix import make_cells

    patient = {"heartbeat_timeout_s": 5.0, "lockstep_timeout_s": 10.0}  # liveness only: a loaded machine is slow
    cs = CampaignSettings(out=str(tmp_path / "campaign"), conditions=("table1-2",), controllers=("vl",),
                          duration_s=2.0)
    cells = [dataclasses.replace(c, request=dataclasses.replace(
        c.request, settings=dataclasses.replace(c.request.settings, **patient)))
        for c in make_cells(cs, load_campaign_data(), tmp_path / "campaign")]
    runs = run_cells(cells, jobs=2)  # two at a time: the campaign's worker processes
    in_campaign = {c.controller: c.result for c in runs}
    assert set(in_campaign) == {"pid", "vl"} and all(c.ok for c in runs), [c.reason for c in runs]
    alone = hil.run("table1-2", dut="vl", duration_s=2.0, out=str(tmp_path / "alone"), **patient)
    cell = in_campaign["vl"]
    assert alone.run_dir != cell.run_dir
    assert (alone.outcome, alone.steps) == (cell.outcome, cell.steps)
    assert dataclasses.asdict(alone.force_error) == dataclasses.asdict(cell.force_error)
    assert dataclasses.asdict(alone.sensor_force_error) == dataclasses.asdict(cell.sensor_force_error)
    assert [(m.name, m.value) for m in alone.measurements] == [(m.name, m.value) for m in cell.measurements]
    assert alone.force_window == cell.force_window and alone.force_window.samples > 0
    assert alone.force_error.max_N > 0.0  # a real run with a real error, not two empty documents
