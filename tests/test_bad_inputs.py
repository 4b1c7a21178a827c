"""Bad input never escapes as a traceback: every case through the public CLI (``hil run``), each with the message
a user needs (the file, the key, the allowed range) and nothing left half-done.

* a hostile DUT report (not UTF-8, fields of the wrong types, a FIFO) is read as untrusted input: the run is
  judged, the problem named in ``result.json``, nothing hangs;
* configuration errors -- a TOML file that is not UTF-8 (conditions, plant, nominal parameters), an output
  directory that is a file or cannot be written, absurd condition values, emulator options out of range --
  end ``hil run`` with exit status 2 before any run directory exists or any process starts.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import hil
from hil.cli import main

HERE = Path(__file__).resolve().parent
PY = sys.executable
#: liveness bounds a loaded machine cannot trip (these runs test the report, not a hung DUT)
PATIENT = ("--heartbeat-timeout-s", "30", "--lockstep-timeout-s", "30")


# -- a hostile DUT report ------------------------------------------------------------------------------------

@pytest.mark.timeout(900)
@pytest.mark.parametrize("kind, problem", [
    ("utf8", "dut_report.json: not UTF-8"),
    ("fifo", "dut_report.json: not a regular file"),
    ("types", None),
])
def test_a_hostile_dut_report_is_named_in_the_result_and_never_crashes_or_hangs_hil_run(
        tmp_path, monkeypatch, capsys, kind, problem):
    monkeypatch.setenv("HOSTILE_REPORT", kind)
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table2-1", "--duration", "1.5", "--out", str(out), "-q", *PATIENT,
                 "--dut-cmd", PY, str(HERE / "hostile_report_dut.py")])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    (run_dir,) = out.iterdir()
    r = hil.load_run(run_dir)
    # the firmware (the reference PID) did its job: the run is judged on the plant's figures
    assert code == 0 and r.outcome == "pass", r.reason
    if problem is not None:
        assert r.dut.report is None and problem in r.dut.report_problem
    else:  # every field of the wrong type is dropped and named; nothing raised
        assert r.dut.report is not None
        named = " ".join(r.dut.report.problems)
        for field in ("name", "pid", "exit_code", "exit_reason", "fault", "steps", "frames", "timing", "period_s"):
            assert f": {field}:" in named, (field, named)
        assert r.dut.report.fault is None and r.measurement("dut_fault").value == 0


# -- configuration errors: exit 2, nothing made, nothing started ---------------------------------------------

def _config_error(tmp_path, capsys, *args: str) -> str:
    out = tmp_path / "runs"
    code = main(["run", "--out", str(out), "-q", *args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "configuration error" in err
    assert not out.exists() or not any(out.iterdir()), "a run directory was made"
    return err


NOT_UTF8 = b'# parameters\n[x]\ndescription = "caf\xe9"\n'


def test_a_conditions_file_that_is_not_utf8_is_named(tmp_path, capsys):
    f = tmp_path / "conditions.toml"
    f.write_bytes(NOT_UTF8)
    err = _config_error(tmp_path, capsys, "--conditions-file", str(f), "--condition", "x")
    assert f"{f}: not UTF-8 (byte 0xe9 at offset 35, line 3)" in err


def test_a_plant_parameter_file_that_is_not_utf8_is_named(tmp_path, capsys):
    f = tmp_path / "plant.toml"
    f.write_bytes(NOT_UTF8)
    err = _config_error(tmp_path, capsys, "--condition", "table1-1", "--plant-params", str(f))
    assert f"{f}: not UTF-8" in err


def test_a_nominal_parameter_file_that_is_not_utf8_is_named(tmp_path, capsys):
    f = tmp_path / "nominal.toml"
    f.write_bytes(NOT_UTF8)
    err = _config_error(tmp_path, capsys, "--condition", "table1-1", "--nominal", str(f))
    assert f"{f}: not UTF-8" in err


def test_a_conditions_file_that_is_a_fifo_is_refused_without_blocking(tmp_path, capsys):
    import os

    f = tmp_path / "conditions.toml"
    os.mkfifo(f)
    err = _config_error(tmp_path, capsys, "--conditions-file", str(f), "--condition", "x")
    assert f"{f}: not a regular file" in err


def test_an_output_directory_that_is_a_file_is_a_configuration_error(tmp_path, capsys):
    f = tmp_path / "a-file"
    f.write_text("not a directory")
    assert main(["run", "--condition", "table1-1", "--out", str(f), "-q"]) == 2
    assert f"output directory {f}: exists and is not a directory" in capsys.readouterr().err
    assert main(["run", "--condition", "table1-1", "--out", str(f / "sub"), "-q"]) == 2
    assert "cannot be created: Not a directory" in capsys.readouterr().err


def test_an_output_directory_that_cannot_be_written_is_a_configuration_error(capsys):
    # (sysfs refuses new directories even to root, where a chmod would not)
    assert main(["run", "--condition", "table1-1", "--out", "/sys/hil-runs", "-q"]) == 2
    err = capsys.readouterr().err
    assert "output directory /sys/hil-runs: cannot be created" in err and "Traceback" not in err


@pytest.mark.parametrize("profile, needle", [
    ('force = { kind = "sine", amplitude = 1e300, frequency_Hz = 0.5 }',
     "absurd.force.amplitude = 1e+300: outside the allowed range; expected a finite number in [-1e+06, 1e+06] N"),
    ('disturbance = { kind = "sine", amplitude = 5.0, frequency_Hz = 1.0 }',
     "absurd.disturbance.amplitude = 5.0: outside the allowed range; expected a finite number in [-1, 1] m"),
    ('force = { kind = "sine", amplitude = 100.0, frequency_Hz = 1e9 }',
     "absurd.force.frequency_Hz = 1000000000.0: outside the allowed range; expected a finite number in "
     "[0 (exclusive), 1000] Hz"),
    ('force = { kind = "step", value = 100.0, at_s = -1.0 }',
     "absurd.force.at_s = -1.0: outside the allowed range; expected a finite number in [0, 86400] s"),
])
def test_absurd_condition_values_are_configuration_errors_with_the_allowed_range(tmp_path, capsys, profile, needle):
    f = tmp_path / "conditions.toml"
    f.write_text(f"[absurd]\nduration_s = 2.0\n{profile}\n")
    err = _config_error(tmp_path, capsys, "--conditions-file", str(f), "--condition", "absurd")
    assert needle in err


@pytest.mark.parametrize("args, needle", [
    (["--duration", "1e9"], "duration_s' = 1000000000.0 is not allowed; expected a number in [0.001, 86400] s"),
    (["--duration", "nan"], "expected a number in [0.001, 86400] s"),
    (["--period-s", "1e-5", "--duration", "200"], "a run may have 1 to 1e+07 steps"),
])
def test_absurd_durations_are_configuration_errors_with_the_allowed_range(tmp_path, capsys, args, needle):
    assert needle in _config_error(tmp_path, capsys, "--condition", "table1-1", *args)


@pytest.mark.parametrize("args, needle", [
    (["--lockstep-timeout-s", "0"], "lockstep_timeout_s' = 0.0 is not allowed; expected a number in [0.001, 3600] s"),
    (["--heartbeat-timeout-s", "1e9"], "heartbeat_timeout_s' = 1000000000.0 is not allowed"),
    (["--actuation-delay-steps", "5000"], "actuation_delay_steps' = 5000 is not allowed; expected an integer in "
                                          "[0, 1000]"),
    (["--period-s", "1"], "period_s' = 1.0 is not allowed; expected a number in [1e-05, 0.1] s"),
    (["--seed", "-1"], "seed' = -1 is not allowed"),
    (["--plant-set", "fluid.beta_e=-1"], "fluid.beta_e"),
    (["--bus-port", "70000"], "port' = 70000 is not allowed"),
    (["--bus-channel", "ff02::1"], "udp_multicast needs an IPv6 interface-local group"),
])
def test_emulator_options_out_of_range_are_refused_before_anything_starts(tmp_path, capsys, args, needle):
    assert needle in _config_error(tmp_path, capsys, "--condition", "table1-1", *args)


@pytest.mark.parametrize("cpu", ["banana", "4096", "-1"])
def test_an_emulator_only_setting_out_of_range_is_refused_by_hil_run_before_anything_starts(tmp_path, cpu):
    from hil_shared.errors import ConfigError

    with pytest.raises(ConfigError, match=f"cpu = '{cpu}': expected auto, none, or a CPU index this process may use"):
        hil.run("table1-1", cpu=cpu, out=str(tmp_path / "runs"))
    assert not (tmp_path / "runs").exists()


def test_an_actuator_fault_value_the_plant_would_refuse_is_refused_before_anything_starts(tmp_path, capsys):
    f = tmp_path / "conditions.toml"
    f.write_text('[faulty]\nduration_s = 2.0\nforce = { kind = "none" }\n'
                 'faults = [{ kind = "actuator", at_s = 0.5, valve1_stuck_at = 3.0 }]\n')
    err = _config_error(tmp_path, capsys, "--conditions-file", str(f), "--condition", "faulty")
    assert "faults[0].valve1_stuck_at = 3.0: expected a fraction of stroke in [-1, 1]" in err
