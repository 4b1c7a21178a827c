"""The DUT's nominal parameters: loading, validation, calibration, independence from the plant."""

from __future__ import annotations

import ast
import inspect

import pytest

from dut_adapters.reference import nominal as nom
from dut_adapters.reference.nominal import load_nominal_params
from hil_shared.errors import ConfigError


def test_bundled_file_loads_and_gives_linear_params():
    n = load_nominal_params()
    lp = n.linear()
    assert lp.A1 == n["cylinder.A1"] and lp.A1 > lp.A2
    assert lp.C_ip == pytest.approx(n["pump.C_ip"] + n["cylinder.C_ce"])
    assert n.linear(p1_Pa=4e6).p1 == 4e6


def test_every_declared_key_is_in_the_bundled_file():
    from hil_shared.config import read_toml_flat

    flat = read_toml_flat(nom.DEFAULT_PATH)
    assert set(flat) == {k.name for k in nom.KEYS}


def test_overrides_and_validation(tmp_path):
    n = load_nominal_params(overrides={"load.K": 1e6})
    assert n["load.K"] == 1e6
    with pytest.raises(ConfigError, match="unknown key"):
        load_nominal_params(overrides={"load.KK": 1.0})
    with pytest.raises(ConfigError):
        load_nominal_params(overrides={"load.K": -1.0})
    with pytest.raises(ConfigError, match="A2"):
        load_nominal_params(overrides={"cylinder.A2": 1e-3})
    bad = tmp_path / "bad.toml"
    bad.write_text('[fluid]\nbeta_e = { value = 12000, unit = "bar" }\n')
    with pytest.raises(ConfigError, match="bar"):
        load_nominal_params(bad)
    n2 = n.with_overrides({"fluid.beta_e": 0.9e9})
    assert n2["fluid.beta_e"] == 0.9e9 and n["fluid.beta_e"] != 0.9e9


def test_sensor_calibration_round_trip():
    n = load_nominal_params()
    g, o = n["sensors.pressure_gain_mV_per_Pa"], n["sensors.pressure_offset_mV"]
    assert n.pressure_Pa(o + g * 3e6) == pytest.approx(3e6)
    g, o = n["sensors.position_gain_mV_per_m"], n["sensors.position_offset_mV"]
    assert n.position_m(o + g * -0.012) == pytest.approx(-0.012)
    g, o = n["sensors.ptank_gain_mV_per_Pa"], n["sensors.ptank_offset_mV"]
    assert n.tank_pressure_Pa(o + g * 5e5) == pytest.approx(5e5)


def test_dut_side_never_imports_the_plant():
    import dut_adapters.reference.control as ctl
    from dut_adapters.reference.control import base, compensators, controllers, filters, pid

    for mod in (nom, ctl, base, compensators, controllers, filters, pid):
        tree = ast.parse(inspect.getsource(mod))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("plant_emulator")
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("plant_emulator") for a in node.names)
