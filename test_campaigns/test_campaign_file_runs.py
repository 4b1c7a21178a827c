"""Campaign files run for real (issue 21's acceptance): every cell is a full two-process run.

* one external firmware x 3 conditions x 2 seeds x 2 plant draws x 2 fault schedules (none and one
  schedule) = 24 cells, each run directory holding that firmware's own DUT report, started with the
  command the file gives (checked on every cell's run_spec.json, result.json and dut_report.json, not
  on the table);
* golden comparison: the build with every gain x0.7 passes the default limits but fails
  ``--baseline`` against the unmutated build's campaign on the same cells; the unmutated build
  against itself passes.

Cells are short (1.5 s, lockstep) so the campaign costs minutes, not hours, on a loaded machine.
"""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

from hil.campaign.runner import FileCampaignSettings, run_campaign_file
from hil.verdict import EXIT_FAIL, EXIT_PASS
from hil_shared.rundir import RunDir

FW = str(Path(__file__).resolve().parents[1] / "tests" / "fw_scaled_pid.py")
pytestmark = [pytest.mark.hil_campaign, pytest.mark.timeout(3600)]

MATRIX = f"""
version = 1
name = "acceptance"
duration_s = 1.5
seeds = [0, 1]
conditions = ["table1-1", "table2-1", "table3-1"]

[[firmware]]
name = "acme"
cmd = ["{{python}}", "{FW}", "--fw-version", "2.0.0"]
version_cmd = ["{{python}}", "{FW}", "--print-version", "--fw-version", "2.0.0"]

[[plant]]
name = "band"
draws = 2
seed = 7

[[faults]]
name = "none"
[[faults]]
name = "drop"
faults = [{{ kind = "bus", message = "ForceSetpoint", mode = "drop", fraction = 0.02, at_s = 0.5 }}]
"""

#: the golden-comparison campaign: the same build, one cell per condition
GOLDEN = f"""
version = 1
name = "golden"
duration_s = 1.5
seeds = [0]
conditions = ["table1-1", "table2-1", "table3-1"]

[[firmware]]
name = "acme"
cmd = ["{{python}}", "{FW}"]
version = "1.4.0"

[baseline]
max_force_error_N = "<= 1.05 x baseline"
rms_force_error_N = "<= 1.05 x baseline"
"""


def _write(tmp: Path, body: str) -> Path:
    p = tmp / "campaign.toml"
    p.write_text(textwrap.dedent(body))
    return p


def test_24_cells_each_run_the_external_firmware_and_hold_its_report(tmp_path):
    out = tmp_path / "out"
    res = run_campaign_file(_write(tmp_path, MATRIX), FileCampaignSettings(out=str(out), report=True,
                                                                           junit=str(tmp_path / "junit.xml")),
                            progress=False)
    assert len(res.cells) == 24
    keys = set()
    for cell in res.cells:
        cell_dir = out / "cells" / cell.cell_id
        [run_dir] = [p for p in cell_dir.iterdir() if p.is_dir()]  # one run directory per cell
        assert run_dir.name.startswith(f"{cell.labels['condition']}-acme-")  # the firmware's name
        spec = json.loads((run_dir / "run_spec.json").read_text())
        assert spec["dut"]["dut_cmd"] == [sys.executable, FW, "--fw-version", "2.0.0"]
        assert spec["settings"]["seed"] == cell.labels["seed"]
        assert spec["settings"]["plant_set"] == dict(cell.request.settings.plant_set) != {}
        assert len(spec["settings"]["faults"]) == (0 if cell.labels["faults"] == "none" else 1)
        result = json.loads((run_dir / "result.json").read_text())
        assert result["dut"]["argv"] == [sys.executable, FW, "--fw-version", "2.0.0"]
        assert result["dut"]["name"] == "acme" and result["dut"]["firmware_version"] == "2.0.0"
        report = json.loads(RunDir(run_dir).dut_report.read_text())  # written by that firmware, in its own dut/
        assert report["name"] == "scaled-pid" and report["version"] == "2.0.0"
        assert report["firmware"]["gain_scale"] == 1.0
        assert report["steps"]["answered"] > 1000
        assert result["outcome"] == "pass", (cell.key, result["reason"])
        keys.add(cell.key)
    assert len(keys) == 24
    doc = json.loads((out / "campaign.json").read_text())
    assert [r["key"] for r in doc["rows"]] == [c.key for c in res.cells]
    assert {r["firmware_version"] for r in doc["rows"]} == {"2.0.0"}
    assert res.verdict.outcome == "pass" and res.exit_code == EXIT_PASS
    junit = (tmp_path / "junit.xml").read_text()
    assert junit.count("<testcase ") == 24 and 'name="hil_max_force_error_N"' in junit
    assert (out / "report" / "index.html").is_file()


def test_gains_x07_pass_the_default_limits_but_fail_against_the_unmutated_baseline(tmp_path):
    path = _write(tmp_path, GOLDEN)
    release = run_campaign_file(path, FileCampaignSettings(out=str(tmp_path / "release"), report=False),
                                progress=False)
    assert release.verdict.outcome == "pass", release.verdict.line("golden")
    detuned = run_campaign_file(path, FileCampaignSettings(out=str(tmp_path / "detuned"), report=False,
                                                           dut_args=("--gain-scale", "0.7"),
                                                           baseline=str(tmp_path / "release")),
                                progress=False)
    for cell, run in zip(detuned.cells, detuned.runs):
        assert "--gain-scale" in cell.request.dut.dut_cmd
        assert run.result.dut.report.firmware["gain_scale"] == 0.7
        assert run.outcome == "pass", (cell.key, run.reason)  # the default limits alone pass it
    rows = detuned.rows
    assert all(r["verdict"] == "fail" for r in rows), [(r["key"], r["reason"]) for r in rows]
    for r in rows:
        [mx] = [c for c in r["baseline"] if c["name"] == "max_force_error_N"]
        assert mx["value"] > 1.05 * mx["baseline_value"], r["key"]
        assert "baseline:" in r["reason"]
    assert detuned.exit_code == EXIT_FAIL
    same = run_campaign_file(path, FileCampaignSettings(out=str(tmp_path / "same"), report=False,
                                                        baseline=str(tmp_path / "release")), progress=False)
    assert same.verdict.outcome == "pass", same.verdict.line("golden")
    for r in same.rows:  # lockstep: the same build gives the same figures
        for c in r["baseline"]:
            assert c["value"] == pytest.approx(c["baseline_value"], rel=1e-9)
