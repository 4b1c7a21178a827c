"""What the harness checks and writes before any process starts: requests, run directories, the spec document."""

import json
import math

import pytest

import hil
from hil_shared import settings
from hil_shared.conditions import get_condition
from hil_shared.documents import (DocumentError, DutReport, EmulatorSpec, RunResult, last_json_line, versions)
from hil_shared.errors import ConfigError
from hil.spec import DutChoice, RunRequest, request_from_kwargs, resolve
from hil_shared.run_settings import RunSettings
from hil_shared.rundir import RunDir, jsonable, read_json_bounded, write_json


def _req(**kw):
    return request_from_kwargs(kw.pop("condition", "table1-1"), kw.pop("dut", "pid"), **kw)


@pytest.mark.parametrize("kwargs, needle", [
    (dict(condition="nope"), "no condition 'nope'"),
    (dict(mode="fast"), "mode"),
    (dict(dut="xyz"), "'controller' = 'xyz'"),
    (dict(duration_s=0.5), "settle_s"),
    (dict(nominal_set={"load.nope": 1.0}), "load.nope"),
    (dict(plant_set={"foo.bar": 1.0}), "foo.bar"),
    (dict(limit=["rms_force_error_N << 3"]), "is not a limit"),
    (dict(limit=["torque_Nm <= 3"]), "no measurement 'torque_Nm'"),
    (dict(period_s=1.0), "period_s"),
    (dict(wrong_name=1), "unknown setting 'wrong_name'"),
])
def test_bad_requests_are_configuration_errors_naming_the_value(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        resolve(_req(**kwargs))


def test_a_bad_request_leaves_no_run_directory(tmp_path):
    with pytest.raises(ConfigError):
        hil.run("nope", out=str(tmp_path / "runs"))
    assert not (tmp_path / "runs").exists()


def test_the_dut_choice_is_one_of_controller_command_or_hardware():
    with pytest.raises(ConfigError, match="one of controller, dut_cmd, external"):
        DutChoice(controller="pid", external="ecu")
    assert DutChoice(controller="vl").label() == "vl"
    assert DutChoice(dut_cmd=("python3", "tests/dut_minimal.py")).label() == "dut_minimal"
    assert DutChoice(dut_cmd=("./fw.elf",)).label() == "fw"
    assert DutChoice(external="ECU rev B").label() == "external"


def test_limits_are_the_defaults_then_the_conditions_then_the_users():
    r = resolve(_req(limit=["safe_stop off", "rms_force_error_N <= 300"]))
    by_name = {lim.name: lim for lim in r.limits}
    assert by_name["safe_stop"].op is None  # the user turned it off
    assert by_name["rms_force_error_N"].text() == "rms_force_error_N <= 300"
    assert by_name["answered_fraction"].text() == "answered_fraction >= 0.999"


def test_run_dirs_are_fresh_and_named_after_condition_and_dut(tmp_path):
    a = RunDir.create(tmp_path, "table1-1-pid")
    b = RunDir.create(tmp_path, "table1-1-pid")
    assert a.path != b.path and a.path.is_dir() and b.path.is_dir()
    assert a.path.name.startswith("table1-1-pid-") and a.path.name.endswith("-1") and b.path.name.endswith("-2")
    assert RunDir.create(tmp_path, "x/y-my dut").path.name.startswith("x_y-my_dut-")
    (tmp_path / "afile").write_text("")
    with pytest.raises(ConfigError, match="not a directory"):
        RunDir.create(tmp_path / "afile", "x")


def test_the_emulator_spec_carries_the_emulator_settings_and_the_resolved_condition(tmp_path):
    r = resolve(_req(condition="table2-1", mode="realtime", duration_s=2.5, plant_set={"pump.D_p": 6e-7}, seed=3,
                     actuation_delay_steps=1, record=False,
                     faults=[{"at_s": 1.0, "kind": "actuator", "valve1_stuck_at": 0.0}]))
    spec = EmulatorSpec(run_dir=str(tmp_path), settings=r.settings.emulator_part(), condition=r.condition.as_dict(),
                        faults=r.faults)
    spec.write(tmp_path / "spec.json")
    back = EmulatorSpec.load(tmp_path / "spec.json")
    s = settings.load(RunSettings, file_values=back.settings, use_env=False)
    assert s.mode == "realtime" and s.plant_set == {"pump.D_p": 6e-7} and s.actuation_delay_steps == 1
    assert s.record is False and "limit" not in back.settings and "out" not in back.settings
    assert back.condition["duration_s"] == 2.5 and back.condition["seed"] == 3
    assert back.faults == [{"at_s": 1.0, "kind": "actuator", "valve1_stuck_at": 0.0}]


def test_documents_refuse_unknown_formats_and_wrong_types(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"format": "hil.result/999", "outcome": "pass"}))
    with pytest.raises(DocumentError, match="format 'hil.result/999' is not understood"):
        RunResult.load(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"format": "hil.result/2", "outcome": "pass", "exit_code": "0",
                                                 "run_dir": "x", "condition": "c"}))
    with pytest.raises(DocumentError, match="exit_code"):
        RunResult.load(tmp_path / "b.json")


def test_a_hostile_dut_report_is_read_field_by_field_without_raising(tmp_path):
    p = tmp_path / "dut_report.json"
    p.write_text(json.dumps({"format": "hil.dut_report/2", "exit_code": "seven", "steps": {"answered": 10},
                             "fault": None, "name": 5}))
    rep, problem = DutReport.read(p)
    assert problem is None and rep.exit_code is None and rep.step_count("answered") == 10
    assert any("exit_code" in x for x in rep.problems) and any("name" in x for x in rep.problems)
    p.write_bytes(b"\xff\xfe not utf-8")
    assert DutReport.read(p) == (None, "dut_report.json: not UTF-8 (byte 0)")
    p.write_text("[1, 2]")
    assert DutReport.read(p)[1] == "dut_report.json: not a JSON object"
    assert "missing" in DutReport.read(tmp_path / "none.json")[1]


def test_a_report_on_stdout_is_found_on_its_last_json_line(tmp_path):
    p = tmp_path / "out"
    p.write_text('starting\n{"format": "hil.dut_report/2", "pid": 5}\n{broken\n')
    assert last_json_line(p) == {"format": "hil.dut_report/2", "pid": 5}
    rep, problem = DutReport.read(tmp_path / "missing.json", stdout=p)
    assert problem is None and rep.pid == 5
    assert last_json_line(tmp_path / "missing") is None


def test_json_documents_have_no_nan_and_write_atomically(tmp_path):
    import numpy as np

    data = {"x": float("nan"), "y": np.float64(2.5), "z": (1, 2), "p": tmp_path, "a": np.arange(3), "inf": math.inf}
    write_json(tmp_path / "d.json", data)
    back, problem = read_json_bounded(tmp_path / "d.json")
    assert problem is None
    assert back == {"x": None, "y": 2.5, "z": [1, 2], "p": str(tmp_path), "a": [0, 1, 2], "inf": None}
    assert jsonable({1: {2}}) == {"1": [2]}
    assert not list(tmp_path.glob("*.tmp*"))


def test_versions_name_the_dependencies():
    v = versions()
    for dist in ("numpy", "scipy", "numba", "python-can", "cantools", "mcap", "rerun-sdk", "hypothesis", "pytest"):
        assert dist in v
    assert v["numpy"] and v["python"] and v["platform"]


def test_a_condition_object_runs_with_its_own_table():
    cond = get_condition("table3-1").with_overrides(id="my-cond", duration_s=2.0, description='quote " test')
    r = resolve(request_from_kwargs(cond, "pid"))
    assert r.condition == cond and r.settings.condition == "my-cond"
    assert RunRequest().as_json()["format"] == "hil.run_request/1"
