"""``hil report`` and ``hil diff`` through the public CLI, on real runs (emulator + reference DUT processes).

Three lockstep runs of table3-1 (2 s, force and disturbance together), made once
for the module: the reference PID twice (identical: lockstep is deterministic) and
a gain-mutated PID (force-loop ki x 0.1, a deliberate firmware error) with a
max-force-error limit the PID meets and the mutant misses.  Heartbeat and lockstep
timeouts are widened so a loaded machine cannot turn a run into an error.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import hil
from hil.cli import main
from hil_shared.rundir import RunDir, write_json

DURATION_S = 2.0
LIMIT = "max_force_error_N<=700"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RERUN = str(Path(sys.executable).with_name("rerun"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    common = dict(duration_s=DURATION_S, out=str(out), limit=(LIMIT,), heartbeat_timeout_s=10.0,
                  lockstep_timeout_s=20.0)
    a = hil.run("table3-1", "pid", **common)
    a2 = hil.run("table3-1", "pid", **common)
    b = hil.run("table3-1", "pid", nominal_set={"control.pump.ki": 0.0014}, **common)
    assert (a.outcome, a2.outcome, b.outcome) == ("pass", "pass", "fail"), (a.reason, a2.reason, b.reason)
    return {"a": Path(a.run_dir), "a2": Path(a2.run_dir), "b": Path(b.run_dir)}


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_hil_report_run_dir_shows_outcome_measurements_with_limits_and_the_figure(runs, capsys):
    assert main(["report", str(runs["b"]), "-q"]) == 0
    page = RunDir(runs["b"]).report_dir / "index.html"
    assert capsys.readouterr().out.strip() == f"report: {page}"
    text = page.read_text()
    assert "FAIL: limits: max_force_error_N" in text
    rows = text.split("<table id=\"measurements\">", 1)[1].split("</table>", 1)[0].split("<tr")[2:]
    assert "max_force_error_N" in rows[0] and "&lt;= 700" in rows[0] and "FAIL" in rows[0]  # failing first
    assert any("safe_stop" in r and "== 0" in r and "pass" in r for r in rows)
    w, h = _png_size(RunDir(runs["b"]).report_dir / "run.png")
    assert w > 800 and h > 1000  # five stacked panels
    assert (RunDir(runs["b"]).report_dir / "summary.md").read_text().startswith("## HIL run `table3-1`")
    assert RunDir(runs["b"]).rerun.is_file()  # a run that did not pass gets its .rrd


def test_hil_report_takes_a_result_json_and_an_output_directory(runs, tmp_path):
    assert main(["report", str(RunDir(runs["a"]).result), "--out", str(tmp_path / "rep"), "-q"]) == 0
    text = (tmp_path / "rep" / "index.html").read_text()
    assert "<b>PASS</b>" in text and "run.png" in text
    assert "../" in text  # links to the run's files are relative to the page


def _campaign_dir(tmp_path: Path, runs: dict) -> Path:
    """A campaign directory as ``hil campaign paper`` leaves it: paper_table.json with relative run dirs."""
    camp = tmp_path / "campaign"
    camp.mkdir()

    def row(ctrl, run_dir, outcome, passed=None, reason=None):
        res = hil.load_run(run_dir) if run_dir else None
        return {"condition": "table3-1", "controller": ctrl, "outcome": outcome, "reason": reason,
                "paper_max_force_error_N": res.measurement("paper_max_force_error_N").value if res else None,
                "paper_mean_force_error_N": res.measurement("paper_mean_force_error_N").value if res else None,
                "rms_force_error_N": res.rms_force_error_N if res else None,
                "max_reduction_pct": None, "mean_reduction_pct": None, "threshold": None, "passed": passed,
                "run_dir": str(Path("..") / run_dir.parent.name / run_dir.name) if run_dir else None}

    rows = [row("pid", runs["a"], "pass"), row("fl", runs["b"], "fail", reason="limits: max_force_error_N"),
            row("pt", None, "error", reason="worker error: RuntimeError: lost")]
    # run dirs relative to the table's directory, as the campaign writes them
    (tmp_path / runs["a"].parent.name).symlink_to(runs["a"].parent, target_is_directory=True)
    write_json(camp / "paper_table.json", {"campaign": "paper", "format": "hil.paper_table/2",
                                           "verdict": {"line": "campaign ERROR: 1/3 runs passed"}, "rows": rows})
    return camp


def test_hil_report_campaign_dir_small_multiples_flag_failed_and_errored_cells(runs, tmp_path, capsys):
    camp = _campaign_dir(tmp_path, runs)
    assert main(["report", str(camp)]) == 0
    err = capsys.readouterr().err
    assert "hil report: [1/3] reading table3-1/pid" in err and "drawing the figures" in err  # progress
    index = camp / "report" / "index.html"
    text = index.read_text()
    assert "campaign ERROR: 1/3 runs passed" in text
    assert "figures/force_table3-1.png" in text
    w, h = _png_size(camp / "report" / "figures" / "force_table3-1.png")
    assert w > 900 and h > 400  # two rows (fl, pt), force | error
    assert "runs/table3-1-fl/index.html" in text  # the failed run's own page
    assert (camp / "report" / "runs" / "table3-1-fl" / "run.png").is_file()
    assert "No realtime runs" in text and not (camp / "report" / "figures" / "lateness.png").exists()
    # the same through the table file
    assert main(["report", str(camp / "paper_table.json"), "-o", str(tmp_path / "r2"), "-q"]) == 0
    assert (tmp_path / "r2" / "index.html").is_file()


@pytest.mark.parametrize("content, expected", [
    ([1, 2, 3], "expected a JSON object, got list"),
    ({"format": "hil.result/2", "outcome": "pass", "exit_code": "zero", "run_dir": ".", "condition": "x"},
     "exit_code: 'zero' is not an integer"),
    ({"format": "hil.result/2", "outcome": "pass", "exit_code": 0, "run_dir": ".", "condition": "x",
      "measurements": "none"}, "measurements: 'none' is not a list"),
    ({"format": "hil.result/2", "outcome": "maybe", "exit_code": 0, "run_dir": ".", "condition": "x"},
     "outcome 'maybe' is not one of pass, fail, error"),
])
def test_hil_report_on_a_broken_result_json_names_the_problem(tmp_path, capsys, content, expected):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    RunDir(run_dir).result.write_text(json.dumps(content))
    assert main(["report", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "configuration error" in err and expected in err and "Traceback" not in err
    assert not RunDir(run_dir).report_dir.exists()  # nothing written for a document that is not one


def test_hil_report_on_what_is_not_a_run_or_campaign_says_what_it_expected(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "neither a run directory" in capsys.readouterr().err
    (tmp_path / "paper_table.json").write_text("[]")
    assert main(["report", str(tmp_path / "paper_table.json")]) == 2
    assert "expected a run's result.json or a campaign's table" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such file or directory" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\xff\xfe not utf-8")
    assert main(["report", str(bad)]) == 2
    assert "not UTF-8" in capsys.readouterr().err


def test_hil_report_via_the_console_script_prints_no_traceback(tmp_path):
    RunDir(tmp_path).result.write_text("[]")
    hil_exe = Path(sys.executable).with_name("hil")
    proc = subprocess.run([str(hil_exe), "report", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "expected a JSON object, got list" in proc.stderr and "Traceback" not in proc.stderr


def test_hil_diff_of_pid_and_a_gain_mutated_pid(runs, tmp_path, capsys):
    out = tmp_path / "diff"
    assert main(["diff", str(runs["a"]), str(runs["b"]), "--out", str(out)]) == 1  # B is worse
    text = capsys.readouterr().out
    assert "outcome: pass -> fail" in text and "WORSE" in text
    assert "reference.nominal_set.control.pump.ki: None -> 0.0014" in text  # what was changed on purpose
    d = json.loads((out / "diff.json").read_text())
    assert d["worse"] is True and d["empty"] is False
    assert d["diverged_at_s"] is not None and 0.0 < d["diverged_at_s"] < DURATION_S
    assert d["max_force_difference_N"] > 50.0
    # every signal overlaid and compared; the gain change shows in a command before the force parts
    parts = {p["name"]: p for p in d["signals"]}
    assert set(parts) == {"force_N", "error_N", "p1_Pa", "p2_Pa", "drive_V", "valve1_V", "valve2_V"}
    first = d["first_parted"]
    assert first["name"] in ("drive_V", "valve1_V", "valve2_V"), first
    assert first["parted_at_s"] == min(p["parted_at_s"] for p in parts.values() if p["parted_at_s"] is not None)
    assert first["parted_at_s"] < parts["force_N"]["parted_at_s"] == d["diverged_at_s"]
    assert f"first to part: {first['name']} at t = {first['parted_at_s']:.3f} s" in text
    m = {x["name"]: x for x in d["metrics"]}
    assert m["max_force_error_N"]["verdict_a"] == "pass" and m["max_force_error_N"]["verdict_b"] == "fail"
    assert m["max_force_error_N"]["delta"] == pytest.approx(m["max_force_error_N"]["b"] - m["max_force_error_N"]["a"])
    assert m["pressure_min_Pa"]["worse"] is False  # a figure with no better side is never "worse" by value
    _png_size(out / "diff.png")
    # one .rrd, both runs under their own entity paths, a blueprint that plots them together
    rrd = out / "overlay.rrd"
    assert subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True).returncode == 0
    printed = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    assert "/a/force/actual" in printed and "/b/force/actual" in printed and "ViewBlueprint" in printed


def test_hil_diff_of_two_identical_runs_is_empty(runs, tmp_path, capsys):
    out = tmp_path / "same"
    assert main(["diff", str(runs["a"]), str(runs["a2"]), "--out", str(out), "--no-overlay"]) == 0
    text = capsys.readouterr().out
    assert "no difference" in text
    d = json.loads((out / "diff.json").read_text())
    assert d["empty"] is True and d["worse"] is False and d["diverged_at_s"] is None
    assert d["max_force_difference_N"] == 0.0
    assert d["first_parted"] is None and len(d["signals"]) == 7
    assert all(p["parted_at_s"] is None and p["max_difference"] == 0.0 for p in d["signals"])
    assert not (out / "overlay.rrd").exists()


def test_hil_diff_of_two_campaigns_lists_the_cells_that_got_worse(runs, tmp_path, capsys):
    def table(path: Path, pt_max: float, fl_outcome: str):
        rows = [{"condition": "table3-1", "controller": "pid", "outcome": "pass", "paper_max_force_error_N": 500.0,
                 "paper_mean_force_error_N": 200.0, "passed": None, "run_dir": str(runs["a"])},
                {"condition": "table3-1", "controller": "pt", "outcome": "pass", "paper_max_force_error_N": pt_max,
                 "paper_mean_force_error_N": 150.0, "max_reduction_pct": (500 - pt_max) / 5, "passed": True,
                 "run_dir": str(runs["a2"])},
                {"condition": "table3-1", "controller": "fl", "outcome": fl_outcome, "paper_max_force_error_N": 300.0,
                 "paper_mean_force_error_N": 100.0, "passed": None, "run_dir": str(runs["b"])}]
        path.mkdir()
        write_json(path / "paper_table.json", {"campaign": "paper", "rows": rows})
        return path

    last_night = table(tmp_path / "n1", 300.0, "pass")
    tonight = table(tmp_path / "n2", 420.0, "fail")
    assert main(["diff", str(last_night), str(tonight), "--out", str(tmp_path / "d")]) == 1
    text = capsys.readouterr().out
    assert "2 of 3 cells got worse" in text
    assert "table3-1/pt: paper_max_force_error_N 300.00 -> 420.00" in text
    assert "table3-1/fl: outcome pass -> fail" in text
    assert "table3-1/pid" not in text.split("cells got worse", 1)[1]
    assert main(["diff", str(last_night), str(last_night), "--out", str(tmp_path / "d2")]) == 0
    assert "no difference in 3 cells" in capsys.readouterr().out
    assert main(["diff", str(last_night), str(runs["a"])]) == 2  # a campaign and a run


def _as_written_before_force_window(src: Path, dst: Path) -> Path:
    """A copy of run ``src`` whose result.json has the layout written before ``force_window``: the force figures
    also under ``force_error`` / ``sensor_force_error`` / ``paper_force_error``, the pressures at the top level."""
    import shutil

    shutil.copytree(src, dst)
    data = json.loads((dst / "result.json").read_text())
    v = {m["name"]: m["value"] for m in data["measurements"]}
    window = data.pop("force_window")
    data["force_error"] = {"max_N": v["max_force_error_N"], "mean_N": v["mean_force_error_N"],
                           "rms_N": v["rms_force_error_N"], **window}
    data["sensor_force_error"] = {"max_N": v["sensor_max_force_error_N"], "rms_N": v["sensor_rms_force_error_N"],
                                  **window}
    data["paper_force_error"] = {"max_N": v["paper_max_force_error_N"], "mean_N": v["paper_mean_force_error_N"],
                                 **window}
    data["pressure_min_Pa"], data["pressure_max_Pa"] = v["pressure_min_Pa"], v["pressure_max_Pa"]
    (dst / "result.json").write_text(json.dumps(data))
    return dst


def test_an_old_layout_result_json_is_reported_and_diffs_empty_against_the_new(runs, tmp_path, capsys):
    old = _as_written_before_force_window(runs["a"], tmp_path / "old-run")
    assert hil.load_run(old).force_error == hil.load_run(runs["a"]).force_error
    assert main(["report", str(old), "--out", str(tmp_path / "rep"), "-q"]) == 0
    assert "<b>PASS</b>" in (tmp_path / "rep" / "index.html").read_text()
    capsys.readouterr()
    assert main(["diff", str(old), str(runs["a2"]), "--out", str(tmp_path / "d"), "--no-overlay"]) == 0
    assert json.loads((tmp_path / "d" / "diff.json").read_text())["empty"] is True
