"""Configuration errors through ``hil run``: exit 2, a message naming the file, the key and what is allowed,
and no run directory left behind.  Also: no configuration value is ever evaluated as code."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hil.cli import main

CONDITION_WITH_BAD_FAULT = """
[short]
duration_s = 1.5
force = {{ kind = "sine", amplitude = 1000.0, frequency_Hz = 0.5 }}
disturbance = {{ kind = "none" }}
faults = [{fault}]
"""


def _hil_run(tmp_path, capsys, *args) -> str:
    out = tmp_path / "runs"
    assert main(["run", *args, "--out", str(out), "--quiet"]) == 2
    assert not out.exists() or not any(out.iterdir())  # nothing half-written
    return capsys.readouterr().err


def test_unknown_plant_key_names_the_key_and_lists_the_known_ones(tmp_path, capsys):
    err = _hil_run(tmp_path, capsys, "--condition", "table1-1", "--controller", "pid", "--plant-set", "foo.bar=1")
    assert "unknown key 'foo.bar'" in err and "fluid.beta_e" in err


def test_wrong_unit_in_a_parameter_file_names_file_key_and_unit(tmp_path, capsys):
    f = tmp_path / "plant.toml"
    f.write_text('[fluid]\nbeta_e = { value = 1.0e9, unit = "bar" }\n')
    err = _hil_run(tmp_path, capsys, "--condition", "table1-1", "--controller", "pid", "--plant-params", str(f))
    assert "plant.toml" in err and "fluid.beta_e" in err and "'bar'" in err and "'Pa'" in err


def test_value_out_of_range_names_the_range(tmp_path, capsys):
    err = _hil_run(tmp_path, capsys, "--condition", "table1-1", "--controller", "pid",
                   "--plant-set", "fluid.beta_e=-5")
    assert "fluid.beta_e" in err and "expected a number in" in err


def test_missing_file_is_named(tmp_path, capsys):
    err = _hil_run(tmp_path, capsys, "--condition", "table1-1", "--controller", "pid",
                   "--plant-params", str(tmp_path / "nope.toml"))
    assert "nope.toml" in err and "not found" in err


def test_condition_that_does_not_exist_lists_the_known_ones(tmp_path, capsys):
    err = _hil_run(tmp_path, capsys, "--condition", "nope", "--controller", "pid")
    assert "no condition 'nope'" in err and "table1-1" in err


@pytest.mark.parametrize("fault, needle", [
    ('{ kind = "sensor", channel = "p9", mode = "open", at_s = 0.1 }',
     "faults[0].channel = 'p9': expected one of p1, p2, ptank, xL, motor_speed"),
    ('{ kind = "laser", at_s = 0.1 }', "faults[0].kind = 'laser': expected one of actuator, sensor, bus"),
    ('{ kind = "bus", message = "ForceSetpoint", mode = "drop", fraction = 1.5, at_s = 0.1 }',
     "faults[0].fraction = 1.5: expected a fraction in (0, 1]"),
    ('{ kind = "bus", message = "PlantAnalog", mode = "delay", at_s = 0.1 }', "needs key(s) steps"),
    ('{ kind = "sensor", channel = "p1", mode = "open", at_s = 0.5, until_s = 0.2 }', "until_s = 0.2"),
    ('{ kind = "actuator", at_s = 0.1, valve3_stuck_at = 0.0 }', "unknown key(s) valve3_stuck_at"),
    ('{ kind = "sensor", channel = "p1", mode = "gain", at_s = "soon", gain = 2 }', "at_s = 'soon'"),
])
def test_bad_fault_spec_names_file_index_key_and_what_is_allowed(tmp_path, capsys, fault, needle):
    f = tmp_path / "cond.toml"
    f.write_text(CONDITION_WITH_BAD_FAULT.format(fault=fault))
    err = _hil_run(tmp_path, capsys, "--condition", "short", "--conditions-file", str(f), "--controller", "pid")
    assert needle in err and "cond.toml" in err and "condition short" in err


def test_values_are_never_evaluated_and_the_real_command_exits_2(tmp_path):
    marker = tmp_path / "pwned"
    p = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--condition", "table1-1",
                        "--controller", "pid", "--out", str(tmp_path / "runs"), "--plant-set",
                        f"fluid.beta_e=__import__('pathlib').Path({str(marker)!r}).touch()"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "is not a number" in p.stderr
    assert not marker.exists() and not (tmp_path / "runs").exists()
