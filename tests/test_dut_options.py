"""Reference DUT command line: options reach the firmware, bad ones are configuration errors, defaults."""

from __future__ import annotations

import argparse
import json

import pytest

from dut_adapters.reference import __main__ as ref
from dut_adapters.reference.calibration import Calibration
from dut_adapters.reference.firmware import ReferenceFirmware
from dut_adapters.reference.nominal import load_nominal_params
from dut_adapters.reference.options import ReferenceOptions
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared import settings
from hil_shared.bus import BusConfig
from hil_shared.errors import ConfigError

ENV = BusConfig().resolved().to_env()


def _parse(*argv):
    p = argparse.ArgumentParser()
    settings.add_arguments(p, ReferenceOptions)
    settings.add_arguments(p, RuntimeOptions)
    args = p.parse_args(list(argv))
    return (settings.load(ReferenceOptions, args=args, use_env=False),
            settings.load(RuntimeOptions, args=args, environ={}))


def test_sign_error_and_comp_gain_reach_the_controller():
    opts, rt = _parse("--controller", "vl", "--sign-error", "G_pc1", "--comp-gain", "G_pc2=0.5")
    fw = ReferenceFirmware(opts, rt.period_s)
    assert fw.controller.scale["G_pc1"] == -1.0 and fw.controller.scale["G_pc2"] == 0.5
    assert ReferenceFirmware(ReferenceOptions(controller="vl"), 1e-3).controller.scale["G_pc1"] == 1.0


@pytest.mark.parametrize("argv, needle", [
    (["--controller", "pid", "--sign-error", "G_pc1"], "sign_error 'G_pc1' names no compensator"),
    (["--controller", "vl", "--comp-gain", "G_pc1=__import__('os')"], "--comp-gain"),
    (["--controller", "pid", "--sensor-fault-samples", "0"], "sensor_fault_samples"),
    (["--controller", "pid", "--sensor-low-mV", "500", "--sensor-high-mV", "100"], "must be below"),
    (["--controller", "pid", "--nominal-set", "load.nope=1"], "load.nope"),
])
def test_bad_options_are_configuration_errors_exit_2(tmp_path, capsys, argv, needle):
    report = tmp_path / "r.json"
    assert ref.main([*argv, "--report", str(report)], environ=ENV) == 2
    assert needle in capsys.readouterr().err
    assert json.loads(report.read_text())["exit_reason"] == "config_error"


def test_wrong_dut_is_a_plain_pass_through(capsys, monkeypatch):
    for k, v in ENV.items():
        monkeypatch.setenv(k, v)
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "test_campaigns" / "wrong_dut.py"
    spec = importlib.util.spec_from_file_location("wrong_dut", path)
    wrong_dut = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(wrong_dut)
    assert wrong_dut.main(["--controller", "pid", "--sign-error", "G_pc1", "--report", "/dev/null"]) == 2
    assert "names no compensator" in capsys.readouterr().err


def test_option_defaults_and_overrides():
    _, rt = _parse("--controller", "pid")
    assert rt.poll is False and (rt.sensor_low_mV, rt.sensor_high_mV) == (20.0, 9980.0) and rt.sensor_check
    assert rt.max_missing_steps == 20 and rt.sensor_fault_samples == 3
    _, rt = _parse("--controller", "pid", "--poll", "--no-sensor-check", "--max-missing-steps", "0")
    assert rt.poll is True and rt.sensor_check is False and rt.max_missing_steps == 0


def test_period_and_report_come_from_the_run_environment():
    rt = settings.load(RuntimeOptions, environ={"HIL_PERIOD_S": "0.0005", "HIL_DUT_REPORT": "/tmp/x.json"})
    assert rt.period_s == 0.0005 and rt.report_file == "/tmp/x.json"
    with pytest.raises(ConfigError, match="HIL_PERIOD_S"):
        settings.load(RuntimeOptions, environ={"HIL_PERIOD_S": "fast"})


def test_tank_pressure_uses_the_tank_sensor_calibration():
    nominal = load_nominal_params()
    cal = Calibration.from_nominal(nominal)
    assert cal.tank.gain_mV_per_unit == nominal.values["sensors.ptank_gain_mV_per_Pa"]
    assert cal.tank.gain_mV_per_unit != cal.pressure.gain_mV_per_unit
    assert cal.tank.to_si(5000.0) == pytest.approx(5000.0 / nominal.values["sensors.ptank_gain_mV_per_Pa"])
