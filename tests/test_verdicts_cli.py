"""No false greens: the verdicts say what happened to the firmware the user named (issue 19).

Through the command line (``hil.cli.main``, the ``hil`` console script's function) with
real runs where a run is needed:

* a limited measurement without a finite value fails, named in the reason;
* ``--`` passes the rest of the line to the firmware on ``hil run``, ``hil rerun``,
  ``hil campaign`` and the pytest plugin;
* the firmware named by ``hil campaign --dut-cmd`` runs in every cell, baseline included,
  or the campaign is refused before anything starts, naming the cells;
* a campaign cell outside its paper band fails the campaign, exits 1 and is named, with
  the conformance count printed.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from hil.cli import main
from hil.verdict import decide, judge, Supervision
from hil_shared.documents import EmulatorSummary
from hil_shared.limits import MEASUREMENTS, parse_limit

ROOT = Path(__file__).resolve().parents[1]
UNMUTATED = ROOT / "test_campaigns" / "mutants" / "unmutated.py"
#: liveness bounds for a loaded machine (lockstep figures do not depend on them)
PATIENT = ["--heartbeat-timeout-s", "60", "--lockstep-timeout-s", "30"]
#: a runtime option every DUT built on the public runtime takes; its value shows up in the recorded argv
FW_ARGS = ["--heartbeat-period-s", "0.01"]


def _result(run_dir: Path) -> dict:
    return json.loads((run_dir / "result.json").read_text())


def _only_run(out: Path) -> Path:
    [run] = [p.parent for p in out.rglob("result.json")]
    return run


# -- unset, NaN or infinite is fail -----------------------------------------------------------

@pytest.mark.parametrize("bad", [None, math.nan, math.inf, -math.inf], ids=["unset", "nan", "inf", "-inf"])
@pytest.mark.parametrize("name", list(MEASUREMENTS))
def test_a_limited_measurement_without_a_finite_value_fails_and_is_named(name, bad):
    lim = parse_limit(f"{name} <= 1e30" if name != "pressure_min_Pa" else f"{name} >= -1e30")
    values = {n: 0.0 for n in MEASUREMENTS} | {name: bad}
    measurements = judge(values, [lim])
    [m] = [m for m in measurements if m.name == name]
    assert m.outcome == "fail" and m.limit == lim.bound()
    assert all(x.outcome == "pass" for x in measurements if x.name != name)
    outcome, code, reason, failure = decide(EmulatorSummary(ok=True), None, None, Supervision(), measurements)
    assert (outcome, code) == ("fail", "limits")
    assert reason.startswith(f"limits: {name}: ") and "is not met" in reason
    assert ("no value" if bad is None else "not finite") in reason


def test_without_a_limit_a_missing_value_is_recorded_not_judged():
    [m] = [m for m in judge({"overruns": None}, []) if m.name == "overruns"]
    assert (m.outcome, m.limit) == ("skip", None)


def test_hil_run_fails_a_limit_on_a_measurement_the_run_has_no_value_for(tmp_path, capsys):
    """Lockstep has no overruns: a limit on them cannot be met, so the run fails and says which and why."""
    rc = main(["run", "--condition", "table1-1", "--duration-s", "1.5", "--out", str(tmp_path), "-q", *PATIENT,
               "--limit", "overruns <= 0"])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "FAIL: table1-1 pid: limits: overruns: no value, so its limit <= 0 is not met" in err
    r = _result(_only_run(tmp_path))
    [m] = [m for m in r["measurements"] if m["name"] == "overruns"]
    assert (r["outcome"], m["value"], m["outcome"]) == ("fail", None, "fail")


# -- `--` passes the rest of the line to the firmware ------------------------------------------

def test_double_dash_passes_the_rest_of_the_line_to_the_firmware_on_hil_run_and_hil_rerun(tmp_path, capsys):
    rc = main(["run", "--condition", "table1-1", "--duration-s", "1.5", "--out", str(tmp_path / "a"), "-q",
               *PATIENT, "--dut-cmd", sys.executable, str(UNMUTATED), "--", *FW_ARGS])
    err = capsys.readouterr().err
    assert rc == 0, err
    run = _only_run(tmp_path / "a")
    assert _result(run)["dut"]["argv"] == [sys.executable, str(UNMUTATED), *FW_ARGS]
    spec = json.loads((run / "run_spec.json").read_text())
    assert spec["dut"]["dut_cmd"] == [sys.executable, str(UNMUTATED), *FW_ARGS]
    # rerun: after -- without a new --dut-cmd, the arguments go to the recorded firmware's command
    rc = main(["rerun", str(run), "--out", str(tmp_path / "b"), "-q", "--", "--max-missing-steps", "30"])
    err = capsys.readouterr().err
    assert rc == 0, err
    again = _only_run(tmp_path / "b")
    assert _result(again)["dut"]["argv"] == [sys.executable, str(UNMUTATED), *FW_ARGS, "--max-missing-steps", "30"]


def test_double_dash_without_a_firmware_command_is_refused_before_anything_starts(tmp_path, capsys):
    rc = main(["run", "--condition", "table1-1", "--out", str(tmp_path), "--", "--sign", "-1"])
    err = capsys.readouterr().err
    assert rc == 2 and "the arguments after -- (--sign -1) are for your firmware: name it with --dut-cmd" in err
    assert not any(tmp_path.iterdir())
    assert main(["conditions", "--", "x"]) == 2
    assert "runs no firmware" in capsys.readouterr().err


def test_double_dash_in_the_pytest_plugin_appends_to_hil_dut_cmd():
    from hil.pytest_plugin import firmware_args_into_dut_cmd

    assert firmware_args_into_dut_cmd(["-q", "--hil-dut-cmd", "./fw --a", "tests", "--", "--sign", "-1"]) == \
        ["-q", "--hil-dut-cmd", "./fw --a --sign -1", "tests"]
    assert firmware_args_into_dut_cmd(["--hil-dut-cmd=./fw", "--", "x y"]) == ["--hil-dut-cmd=./fw 'x y'"]
    # without --hil-dut-cmd, -- keeps pytest's meaning
    assert firmware_args_into_dut_cmd(["-q", "--", "-odd-file.py"]) == ["-q", "--", "-odd-file.py"]


pytest_plugins = ["pytester"]


def test_double_dash_reaches_the_hil_dut_cmd_fixture_of_a_pytest_session(pytester):
    pytester.makepyfile(test_inner='''
def test_cmd(hil_dut_cmd):
    print("CMD=" + repr(hil_dut_cmd))
''')
    result = pytester.runpytest("-s", "-p", "no:cacheprovider", "--hil-dut-cmd", "./fw --law pid", "--",
                                "--sign", "-1")
    result.assert_outcomes(passed=1)
    # (pytester appends its own --basetemp to the line, after the firmware's arguments)
    result.stdout.fnmatch_lines(["*CMD=['./fw', '--law', 'pid', '--sign', '-1'*"])


# -- the firmware named is the firmware run ------------------------------------------------------

def test_a_campaign_runs_the_named_firmware_in_every_cell_and_names_it_in_every_row(tmp_path, capsys):
    """--dut-cmd without {controller} is one law: it runs as the baseline (pid) cell, never the reference."""
    out = tmp_path / "c"
    rc = main(["campaign", "paper", "--conditions", "table1-1", "--controllers", "pid", "--duration-s", "1.5",
               "--out", str(out), "--no-report", "-q", "--firmware-version", "1.2.3-test",
               "--dut-cmd", sys.executable, str(UNMUTATED), "--", *FW_ARGS])
    printed = capsys.readouterr().out
    doc = json.loads((out / "paper_table.json").read_text())
    [row] = doc["rows"]
    argv = [sys.executable, str(UNMUTATED), *FW_ARGS]
    assert row["controller"] == "pid" and row["dut"] == " ".join(argv)
    assert _result(out / row["run_dir"])["dut"]["argv"] == argv  # the cell ran the user's firmware
    assert row["firmware_version"] == "1.2.3-test"
    assert str(UNMUTATED) in printed and "1.2.3-test" in printed  # the printed table names both in the row
    assert rc == 0, printed


def test_a_one_law_firmware_in_a_campaign_of_several_controllers_is_refused_naming_the_cells(tmp_path, capsys):
    rc = main(["campaign", "paper", "--conditions", "table1-1,table2-1", "--controllers", "pt,pl",
               "--out", str(tmp_path / "c"), "--dut-cmd", "./my_fw"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "--dut-cmd ./my_fw has no {controller} placeholder" in err
    for cell in ("table1-1/pt", "table1-1/pl", "table2-1/pt", "table2-1/pl"):
        assert cell in err
    assert "table1-1/pid" not in err  # the baseline cells would run it
    assert not (tmp_path / "c" / "runs").exists()  # nothing started


def test_a_controller_placeholder_runs_the_named_firmware_with_each_law_in_every_cell(tmp_path):
    from hil.campaign import CampaignSettings, load_campaign_data, make_cells

    cs = CampaignSettings(conditions=("table2-1",), controllers=("pl", "vl"),
                          dut_cmd=("./my_fw", "--law={controller}"))
    cells = make_cells(cs, load_campaign_data(), tmp_path)
    assert [(c.controller, c.request.dut.dut_cmd) for c in cells] == [
        ("pid", ("./my_fw", "--law=pid")), ("pl", ("./my_fw", "--law=pl")), ("vl", ("./my_fw", "--law=vl"))]


# -- paper conformance is its own verdict ------------------------------------------------------

OUT_OF_BAND = '''
version = 2
baseline = "pid"
[matrix]
conditions = ["table1-1"]
controllers = ["pid", "pt"]
[paper]
source = "a test band PT cannot reach: it would have to be 10x worse than PID"
[cells.table1-1.pt]
max_reduction_pct = [-100, -90]
mean_reduction_pct_min = 0
basis = "reported"
tolerance = "test"
source = "test"
'''


def test_a_campaign_with_a_cell_outside_its_band_exits_1_and_names_it(tmp_path, capsys):
    """Real runs: PT's table1-1 error is nowhere near 10x PID's (the printed PT changes it by 0-1 %), so a band of
    'at least 90 % worse' is missed -- and that is a FAIL."""
    f = tmp_path / "campaign.toml"
    f.write_text(OUT_OF_BAND)
    out = tmp_path / "c"
    rc = main(["campaign", "paper", "--campaign-file", str(f), "--duration-s", "1.5", "--out", str(out),
               "--no-report", "-q"])
    lines = capsys.readouterr().out.strip().splitlines()
    doc = json.loads((out / "paper_table.json").read_text())
    pid, pt = doc["rows"]
    assert pid["outcome"] == pt["outcome"] == "pass", (pid["reason"], pt["reason"])
    assert pt["max_reduction_pct"] > -50.0 and pt["verdict"] == "outside"
    assert rc == 1
    conformance = next(ln for ln in lines if ln.startswith("paper conformance"))
    assert conformance.startswith("paper conformance FAIL: 1 of 2 paper figures inside their bands -- outside: "
                                  "table1-1/pt max "), conformance
    assert lines[-1].startswith("campaign FAIL: 2/2 runs passed, 1 of 2 paper figures inside their bands")
    assert "table1-1/pt" in lines[-1]
    assert doc["verdict"]["conformance"]["inside"] == 1 and doc["verdict"]["outcome"] == "fail"


# -- every knob is a declared setting ----------------------------------------------------------

def test_a_stray_pcds_variable_warns_is_recorded_and_changes_nothing(tmp_path, capsys, monkeypatch):
    """PCDS_DUT_CONTROL_PUMP_KP=0 once zeroed the reference PID's gain without a trace; now it is no setting."""
    from dut_adapters.reference.nominal import load_nominal_params

    before = load_nominal_params().values["control.pump.kp"]
    monkeypatch.setenv("PCDS_DUT_CONTROL_PUMP_KP", "0")
    monkeypatch.setenv("PCDS_PLANT_MASS_M_T", "21.5")
    assert load_nominal_params().values["control.pump.kp"] == before > 0  # the firmware's loader ignores it
    rc = main(["run", "--condition", "table1-1", "--duration-s", "1.5", "--out", str(tmp_path), "-q", *PATIENT])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert ("hil: warning: undeclared environment variable(s) PCDS_DUT_CONTROL_PUMP_KP=0, PCDS_PLANT_MASS_M_T=21.5: "
            "not settings of this harness, they change nothing") in err
    run = _only_run(tmp_path)
    r = _result(run)
    assert r["undeclared_environment"] == {"PCDS_DUT_CONTROL_PUMP_KP": "0", "PCDS_PLANT_MASS_M_T": "21.5"}
    assert any("PCDS_DUT_CONTROL_PUMP_KP=0" in n for n in r["notes"])
    # the plant ran with the declared mass, and the run's spec holds every knob that was set: none
    emu = json.loads((run / "emulator.json").read_text())
    assert emu["plant_params"]["mass.m_t"] == 25.0
    spec = json.loads((run / "run_spec.json").read_text())
    assert spec["settings"].get("plant_set", {}) == {} and spec["reference"].get("nominal_set", {}) == {}


def test_plant_and_nominal_overrides_are_declared_settings_that_rerun_repeats(tmp_path, capsys):
    rc = main(["run", "--condition", "table1-1", "--duration-s", "1.5", "--out", str(tmp_path / "a"), "-q", *PATIENT,
               "--plant-set", "mass.m_t=21.5", "--nominal-set", "control.pump.kp=0.0015"])
    assert rc == 0, capsys.readouterr().err
    run = _only_run(tmp_path / "a")
    spec = json.loads((run / "run_spec.json").read_text())
    assert spec["settings"]["plant_set"] == {"mass.m_t": 21.5}
    assert spec["reference"]["nominal_set"] == {"control.pump.kp": 0.0015}
    rc = main(["rerun", str(run), "--out", str(tmp_path / "b"), "-q"])
    assert rc == 0, capsys.readouterr().err
    again = _only_run(tmp_path / "b")
    assert json.loads((again / "run_spec.json").read_text())["settings"]["plant_set"] == {"mass.m_t": 21.5}
    assert json.loads((again / "run_spec.json").read_text())["reference"]["nominal_set"] == {"control.pump.kp": 0.0015}
    assert _result(again)["measurements"] == _result(run)["measurements"]  # lockstep: the same run again
    assert json.loads((again / "emulator.json").read_text())["plant_params"]["mass.m_t"] == 21.5


# -- the rig trips like a rig ------------------------------------------------------------------

DRIVE_SIGN = ROOT / "test_campaigns" / "mutants" / "drive_sign.py"


def test_the_drive_sign_mutant_trips_the_rig_interlock_within_a_second(tmp_path, capsys):
    rc = main(["run", "--condition", "table1-1", "--duration-s", "4", "--out", str(tmp_path), "-q", *PATIENT,
               "--dut-cmd", sys.executable, str(DRIVE_SIGN)])
    err = capsys.readouterr().err
    assert rc == 1, err
    r = _result(_only_run(tmp_path))
    assert (r["outcome"], r["reason_code"]) == ("fail", "rig_trip")
    assert r["safe_stop"]["reason"] == "rig_trip" and r["safe_stop"]["t_s"] < 1.0
    assert r["steps"]["done"] < 1000  # stopped by the safety PLC, not after the 4 s
    assert "rig_trip: the rig's safety interlock tripped: drive saturated: +10.00 V" in r["reason"]
    assert " at t = 0." in r["reason"] and "FAIL: table1-1 drive_sign: rig_trip:" in err


def test_without_the_interlock_the_same_firmware_runs_on_and_fails_its_limits(tmp_path, capsys):
    rc = main(["run", "--condition", "table1-1", "--duration-s", "1.5", "--out", str(tmp_path), "-q", *PATIENT,
               "--no-interlock", "--dut-cmd", sys.executable, str(DRIVE_SIGN)])
    capsys.readouterr()
    r = _result(_only_run(tmp_path))
    assert rc == 1 and r["reason_code"] != "rig_trip" and r["steps"]["done"] > 1000, r["reason"]
    assert r["settings"]["run"]["interlock"] is False


def _interlock():
    from plant_emulator.interlock import Interlock
    from plant_emulator.model.params import load_plant_params

    return Interlock(load_plant_params(), 1e-3)


@pytest.mark.parametrize("p1,p2,x,what", [
    (17.6e6, 5e5, 0.0, "over-pressure: p1 = 17.60 MPa > 17.50 MPa (relief setting + margin)"),
    (5e5, -95e3, 0.0, "pressure floor: p2 = 6.3 kPa abs < 10.0 kPa abs"),
    (5e5, 5e5, -0.0452, "end stop: piston at -45.2 mm, beyond +-45.0 mm"),
])
def test_each_interlock_limit_comes_from_the_rigs_data_and_trips_naming_what_and_when(p1, p2, x, what):
    from plant_emulator.loop.records import Stop

    il = _interlock()
    il.check_state(10, 17.4e6, 1e5, 0.044)  # just inside every limit
    with pytest.raises(Stop) as trip:
        il.check_state(250, p1, p2, x)
    assert trip.value.code == "rig_trip" and trip.value.text == f"{what} at t = 0.250 s"


def test_the_drive_trips_only_when_held_at_its_limit_longer_than_declared():
    from plant_emulator.loop.records import Stop

    il = _interlock()
    for k in range(500):  # 0.5 s at the limit: allowed
        il.check_drive(k, 10.0)
    il.check_drive(500, 9.99)  # a break resets the timer
    for k in range(501, 1001):
        il.check_drive(k, -10.0)
    with pytest.raises(Stop, match=r"drive saturated: -10.00 V .* for 0.501 s > 0.5 s \(since t = 0.501 s\)"):
        il.check_drive(1001, -10.0)
