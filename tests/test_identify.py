"""Identification of the shaft's nominal values from a real run's recording (dut_adapters/reference/identify.py).

One real lockstep run (plant emulator and reference DUT as processes, udp_multicast,
recording on) of the 8 mm / 1 Hz disturbance with the PID baseline: the loading rig
back-drives the pump, so the shaft slides both ways at up to ~40 rad/s.  The
identification reads only the recording's sensor voltages and commands; the test then
compares it with the plant's true values, which the identification never sees.
"""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys

import numpy as np
import pytest

from dut_adapters.reference import identify as idf
from dut_adapters.reference.nominal import load_nominal_params
from hil_shared.errors import ConfigError
from plant_emulator.model.params import load_plant_params


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    import hil

    out = tmp_path_factory.mktemp("ident")
    result = hil.run("table2-1", dut="pid", mode="lockstep", duration_s=4.0, record=True, out=str(out),
                     heartbeat_timeout_s=5.0, lockstep_timeout_s=10.0)
    assert result.ok, result.reason
    return result.run_dir


def test_identification_recovers_the_shaft_from_a_recording(pid_run):
    nominal = load_nominal_params()
    fit = idf.identify_from_runs([pid_run], nominal)
    plant = load_plant_params()
    mo = plant.motor
    # what the drive's command sees: rotor + the current loop's apparent inertia (docs/model.md)
    j_eff_true = mo.J + mo.Kt * mo.Ke / plant.drive.Ki_i
    # the DUT's datasheet K_t differs from the plant's: J, B, T_c come out scaled by K_t,nominal / K_t,true
    scale = nominal["motor.K_t"] / mo.Kt
    assert fit.n > 1000 and fit.r2 > 0.95
    assert fit.J_eff == pytest.approx(j_eff_true * scale, rel=0.1)
    # the slowly-sliding samples carry some of the breakaway level: T_c is found between T_c and T_s
    assert mo.T_c * scale * 0.9 < fit.T_c < mo.T_s * scale * 1.1
    assert fit.J_eff_se < 0.05 * fit.J_eff and fit.T_c_se < 0.05 * fit.T_c
    updates = idf.nominal_updates(fit, nominal, "test")
    assert updates["motor.J"]["value"] == pytest.approx(fit.J_eff - idf.current_loop_apparent_inertia(nominal))
    assert "least squares" in updates["motor.J"]["source"]


def test_identify_command_writes_a_loadable_nominal_file(pid_run, tmp_path):
    out = tmp_path / "identified.toml"
    proc = subprocess.run([sys.executable, "-m", "dut_adapters.reference.identify", str(pid_run), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "J_eff" in proc.stdout and "+-" in proc.stdout
    written = load_nominal_params(out)
    bundled = load_nominal_params()
    fit = idf.identify_from_runs([pid_run], bundled)
    assert written["motor.B_m"] == pytest.approx(fit.B, rel=1e-9)
    assert written["motor.T_c"] == pytest.approx(fit.T_c, rel=1e-9)
    for key in bundled.values:  # everything else is the file it started from
        if key not in idf.IDENTIFIED_KEYS:
            assert written[key] == bundled[key], key


def test_identify_names_a_run_dir_without_recording(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dut_adapters.reference.identify", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "recording.mcap" in proc.stderr and str(tmp_path) in proc.stderr


def test_a_shaft_that_never_slides_is_refused():
    t = np.arange(2000) * 1e-3
    zeros = np.zeros_like(t)
    run = idf.rotor_signals(t, zeros + 0.1, zeros + 5e5, zeros + 5e5, zeros)
    with pytest.raises(ConfigError, match="sliding"):
        idf.identify_rotor([run], K_V=1.0, K_t=0.6, D_p=4.7e-7)


def test_identification_never_imports_the_plant():
    tree = ast.parse(inspect.getsource(idf))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            assert not node.module.startswith("plant_emulator")
        elif isinstance(node, ast.Import):
            assert not any(a.name.startswith("plant_emulator") for a in node.names)
