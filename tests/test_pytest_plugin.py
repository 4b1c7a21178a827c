"""The hil pytest plugin, exercised with pytester on inner test files."""

from __future__ import annotations

import xml.etree.ElementTree as ET

# Inner runs are in-process: pytester restores sys.modules after each, and
# extension modules (numpy, rerun) cannot be loaded twice, so load them here first.
import numpy  # noqa: F401
import rerun  # noqa: F401

import hil_shared.recording  # noqa: F401
import hil_reports.rerun_view  # noqa: F401

pytest_plugins = ["pytester"]

INNER = '''
import pytest
from plant_emulator.recording import RunRecorder


def _fake_run(run_dir):
    with RunRecorder(run_dir / "recording.mcap", {"condition": "table1-1", "controller": "pid",
                                                  "period_s": 1e-3}, ("force_N", "p1_Pa")) as rec:
        for k in range(200):
            rec.setpoint(k, k * 1e-3, 100.0, 0.0)
            rec.truth(k, k * 1e-3, [90.0, 5e5])
            rec.tick(k, k * 1000000, k * 1000000 + 10, 10, False)
    return run_dir


def test_fails_with_a_run(hil_record_run, tmp_path):
    hil_record_run(_fake_run(tmp_path / "run-a"))
    assert 1 == 2, "force error too large"


def test_passes_with_a_run(hil_record_run, tmp_path):
    hil_record_run(_fake_run(tmp_path / "run-b"))


@pytest.mark.hil_campaign
@pytest.mark.hil_realtime
@pytest.mark.hil_socketcan
def test_markers_are_registered():
    pass
'''


def _rrds(pytester):
    return sorted(p for p in pytester.path.rglob("recording.rrd"))


def test_failing_test_gets_rrd_section_and_junit_property(pytester):
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest("--strict-markers", "--junitxml=junit.xml", "-p", "no:cacheprovider",
                                f"--basetemp={pytester.path / 'bt'}")
    result.assert_outcomes(passed=2, failed=1)
    rrds = _rrds(pytester)
    assert [p.parent.name for p in rrds] == ["run-a"]  # only the failing test's run
    text = result.stdout.str()
    assert "hil runs" in text
    assert f"rerun {rrds[0]}" in text

    cases = {c.get("name"): c for c in ET.parse(pytester.path / "junit.xml").getroot().iter("testcase")}
    props = {p.get("name"): p.get("value")
             for p in cases["test_fails_with_a_run"].iter("property")}
    assert props["hil_run_dir"] == str(rrds[0].parent)
    assert props["hil_rrd"] == str(rrds[0])
    # failure text in the JUnit file carries the paths too
    failure = cases["test_fails_with_a_run"].find("failure")
    assert str(rrds[0]) in (failure.text or "")
    passed_props = {p.get("name") for p in cases["test_passes_with_a_run"].iter("property")}
    assert passed_props == {"hil_run_dir"}


INNER_WITH_RESULTS = '''
from hil_shared.documents import ForceWindow, Measurement, RunResult
from plant_emulator.recording import RunRecorder
from hil_shared.rundir import RunDir


def _run(run_dir, error_N):
    run_dir.mkdir(parents=True)
    with RunRecorder(RunDir(run_dir).recording, {"condition": "table1-1", "controller": "pid",
                                                 "period_s": 1e-3}, ("force_N", "p1_Pa")) as rec:
        for k in range(300):
            rec.setpoint(k, k * 1e-3, 100.0, 0.0)
            rec.truth(k, k * 1e-3, [100.0 - error_N, 5e5])
            rec.command(k, k * 1e-3, 1.0, 0.0, 0.0, k, 100.0)
    outcome = "fail" if error_N > 50 else "pass"
    RunResult(outcome=outcome, exit_code=1 if outcome == "fail" else 0, run_dir=str(run_dir), condition="table1-1",
              measurements=[Measurement("max_force_error_N", float(error_N), "N", "<= 50",
                                        "fail" if error_N > 50 else "pass"),
                            Measurement("safe_stop", 0, "", "== 0", "pass")],
              force_window=ForceWindow(samples=300)).write(RunDir(run_dir).result)
    return run_dir


def test_fails_with_a_judged_run(hil_record_run, hil_out):
    hil_record_run(_run(hil_out / "judged-fail", 80.0))
    assert False, "the run failed its limits"


def test_passes_with_a_judged_run(hil_record_run, hil_out):
    hil_record_run(_run(hil_out / "judged-pass", 10.0))
'''


def test_junit_has_metrics_and_relative_artifact_paths_and_a_failing_runs_report(pytester):
    pytester.makepyfile(test_inner=INNER_WITH_RESULTS)
    out = pytester.path / "archive" / "hil-runs"
    history = pytester.path / "history.sqlite"
    result = pytester.runpytest("--junitxml=junit.xml", "-p", "no:cacheprovider", f"--hil-out={out}",
                                f"--hil-history={history}")
    result.assert_outcomes(passed=1, failed=1)
    cases = {c.get("name"): c for c in ET.parse(pytester.path / "junit.xml").getroot().iter("testcase")}
    failing = [(p.get("name"), p.get("value")) for p in cases["test_fails_with_a_judged_run"].iter("property")]
    props = dict(failing)
    assert props["hil_run_dir"] == "judged-fail"  # relative to --hil-out: an artifact link
    assert props["hil_rrd"] == "judged-fail/recording.rrd"
    assert props["hil_report"] == "judged-fail/report/index.html"
    assert (out / props["hil_report"]).is_file() and (out / "judged-fail" / "report" / "run.png").is_file()
    assert props["hil_outcome"] == "fail" and float(props["hil_max_force_error_N"]) == 80.0
    assert props["hil_safe_stop"] == "0"
    passing = dict((p.get("name"), p.get("value")) for p in cases["test_passes_with_a_judged_run"].iter("property"))
    assert passing == {"hil_run_dir": "judged-pass", "hil_outcome": "pass", "hil_max_force_error_N": "10.0",
                       "hil_safe_stop": "0"}
    assert not (out / "judged-pass" / "report").exists()  # reports only for failing tests
    assert "report:  " + str(out / "judged-fail" / "report" / "index.html") in result.stdout.str()
    # the session's runs went to the history store
    from hil.history import History

    with History(history) as h:
        points = h.points()
        assert [s["kind"] for s in h.sessions()] == ["pytest"]
    assert sorted((p.outcome, p.metrics["max_force_error_N"]) for p in points) == [("fail", 80.0), ("pass", 10.0)]
    assert "2 runs appended to the history" in result.stdout.str()


def test_default_output_is_hil_runs_in_the_rootdir(pytester):
    pytester.makepyfile(test_inner=INNER_WITH_RESULTS)
    result = pytester.runpytest("-p", "no:cacheprovider", "-k", "passes")
    result.assert_outcomes(passed=1)
    from hil_shared.rundir import RunDir

    assert RunDir(pytester.path / "hil-runs" / "judged-pass").result.is_file()


def test_plugin_executor_choices_are_the_declared_ones():
    from hil_shared import settings
    from hil.campaign.executors import ExecutorSettings
    from hil.pytest_plugin import EXECUTOR_CHOICES

    [decl] = [s for s in settings.settings_of(ExecutorSettings) if s.name == "executor"]
    assert EXECUTOR_CHOICES == decl.key.choices


def test_hil_rrd_never_makes_none(pytester):
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest("--hil-rrd=never", "-p", "no:cacheprovider",
                                f"--basetemp={pytester.path / 'bt'}")
    result.assert_outcomes(passed=2, failed=1)
    assert _rrds(pytester) == []
    assert "run-a" in result.stdout.str()  # the run dir is still reported


def test_hil_rrd_always_makes_every_one(pytester):
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest("--hil-rrd", "always", "-p", "no:cacheprovider",
                                f"--basetemp={pytester.path / 'bt'}")
    result.assert_outcomes(passed=2, failed=1)
    assert [p.parent.name for p in _rrds(pytester)] == ["run-a", "run-b"]


def test_bad_option_value_is_a_usage_error(pytester):
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest("--hil-rrd=sometimes")
    assert result.ret == 4  # pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*--hil-rrd*'sometimes'*is not one of failed, always, never*"])
    result = pytester.runpytest("--hil-mode=fast")
    assert result.ret == 4
    result.stderr.fnmatch_lines(["*--hil-mode*'fast'*lockstep, realtime*"])


def test_hil_run_fixture_reports_a_missing_runner_clearly(pytester):
    pytester.makepyfile(test_inner='''
import sys

def test_uses_runner(hil_run, monkeypatch):
    monkeypatch.setitem(sys.modules, "hil.runner", None)  # runner not importable
    hil_run("table1-1", dut="pid")
''')
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*hil_run: cannot import the harness's runner*"])
