"""Plant parameter file: schema, units, ranges, cross-checks, layering."""

from __future__ import annotations

import math

import pytest

from hil_shared.config import read_toml_flat
from hil_shared.errors import ConfigError
from plant_emulator.model.params import DEFAULT_PARAMS_PATH, PLANT_SCHEMA, load_plant_params, parameter_table_markdown


def test_default_file_defines_every_key_with_unit_and_source():
    raw = read_toml_flat(DEFAULT_PARAMS_PATH)
    assert set(raw) == {k.name for k in PLANT_SCHEMA.keys}
    for name, entry in raw.items():
        assert isinstance(entry, dict), name
        assert entry["unit"] == PLANT_SCHEMA[name].unit, name
        assert len(entry["source"]) > 10, name


def test_defaults_load_with_attribute_and_dict_access():
    p = load_plant_params()
    assert p.pump.D_p == p["pump.D_p"] == p.as_dict()["pump.D_p"]
    assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in p.as_dict().values())
    with pytest.raises(AttributeError):
        p.pump.D_p = 1.0  # read-only


def test_defaults_make_the_paper_conditions_reachable():
    """Pump + valves move A1 x 0.15 m/s; drive and cylinder reach 2000 N with margin."""
    p = load_plant_params()
    q_need = p.cylinder.A1 * 0.15
    q_pump = p.pump.D_p * p.motor.w_max
    kd = p.valve.Cd * p.valve.W * math.sqrt(2.0 / p.fluid.rho)
    q_valve = kd * p.valve.x_max * math.sqrt(p.valve.p_s / 2.0)
    assert q_pump > 1.2 * q_need
    assert q_pump + q_valve > 2.0 * q_need
    stall_dp = p.motor.Kt * p.motor.i_max / p.pump.D_p
    assert stall_dp * p.cylinder.A1 > 2.0 * 2000.0
    assert p.valve.p_s * p.cylinder.A1 > 2.0 * 2000.0
    assert 0.7e9 <= p.fluid.beta_e <= 1.5e9
    assert 20.0 <= p.mass.m_t <= 30.0


def _write(tmp_path, text):
    path = tmp_path / "plant.toml"
    path.write_text(text)
    return path


def test_user_file_overrides_some_keys(tmp_path):
    path = _write(tmp_path, '[mass]\nm_t = { value = 22.0, unit = "kg", source = "lighter block" }\n')
    p = load_plant_params(path)
    assert p.mass.m_t == 22.0
    assert p.sources["mass.m_t"] == "lighter block"
    assert p.pump.D_p == load_plant_params().pump.D_p


def test_wrong_unit_names_file_and_key(tmp_path):
    path = _write(tmp_path, '[valve]\np_s = { value = 100.0, unit = "bar" }\n')
    with pytest.raises(ConfigError) as err:
        load_plant_params(path)
    assert str(path) in str(err.value) and "valve.p_s" in str(err.value) and "'Pa'" in str(err.value)


def test_out_of_range_names_key_and_range(tmp_path):
    path = _write(tmp_path, "[fluid]\nbeta_e = 5e10\n")
    with pytest.raises(ConfigError) as err:
        load_plant_params(path)
    msg = str(err.value)
    assert str(path) in msg and "fluid.beta_e" in msg and "[1e+08, 3e+09]" in msg


def test_unknown_key_is_an_error(tmp_path):
    path = _write(tmp_path, "[pump]\nD_pp = 1e-7\n")
    with pytest.raises(ConfigError, match="pump.D_pp"):
        load_plant_params(path)


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"cylinder.A2": 6e-4}, "cylinder.A2"),
        ({"cylinder.p_relief": 4e5}, "cylinder.p_relief"),
        ({"valve.p_s": 3e5}, "valve.p_s"),
        ({"sensors.adc_max": -1.0}, "sensors.adc_max"),
    ],
)
def test_cross_checks(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_plant_params(overrides=overrides)


def test_replace_revalidates():
    p = load_plant_params()
    q = p.replace({"mass.K": 1e7})
    assert q.mass.K == 1e7 and p.mass.K != 1e7
    with pytest.raises(ConfigError, match="mass.K"):
        p.replace({"mass.K": -1.0})


def test_the_environment_is_no_layer_of_the_plant_parameters(monkeypatch):
    """A PCDS_PLANT_* variable changes nothing: parameters change through the declared plant_set setting."""
    monkeypatch.setenv("PCDS_PLANT_MASS_M_T", "21.5")
    assert load_plant_params().mass.m_t == 25.0
    assert load_plant_params(overrides={"mass.m_t": 21.5}).mass.m_t == 21.5


def test_parameter_table_lists_every_key():
    table = parameter_table_markdown()
    for key in PLANT_SCHEMA.keys:
        assert f"`{key.name}`" in table


# --------------------------------------------------------------------------- uncertainty bands
def test_bands_are_read_and_contain_their_values():
    p = load_plant_params()
    assert len(p.bands) >= 20
    for key, band in p.bands.items():
        assert band.lo < band.hi, key
        assert band.contains(p[key]), key
        schema_key = PLANT_SCHEMA[key]
        assert schema_key.min is None or band.lo >= schema_key.min
        assert schema_key.max is None or band.hi <= schema_key.max


@pytest.mark.parametrize(
    "entry, fragment",
    [
        ('J = { value = 5e-5, unit = "kg*m^2", band = [6e-5, 9e-5] }', "must contain the value"),
        ('J = { value = 5e-5, unit = "kg*m^2", band = [1e-6, 9e-5] }', "allowed range"),
        ('J = { value = 5e-5, unit = "kg*m^2", band = [9e-5, 3e-5] }', "lo must be below hi"),
        ('J = { value = 5e-5, unit = "kg*m^2", band = [3e-5] }', "expected [lo, hi]"),
        ('J = { value = 5e-5, unit = "kg*m^2", band = ["a", 9e-5] }', "expected [lo, hi]"),
        ('B = { value = 1e-4, unit = "N*m*s/rad", band = [0.0, 1e-3], band_log = true }', "log band needs lo > 0"),
        ('J = { value = 5e-5, unit = "kg*m^2", band = [3e-5, 9e-5], band_log = "yes" }', "band_log"),
    ],
)
def test_bad_band_names_file_key_and_problem(tmp_path, entry, fragment):
    path = _write(tmp_path, f"[motor]\n{entry}\n")
    with pytest.raises(ConfigError) as err:
        load_plant_params(path)
    msg = str(err.value)
    assert str(path) in msg and "motor." in msg and fragment in msg


def test_user_file_band_replaces_the_default_band(tmp_path):
    path = _write(tmp_path, '[motor]\nJ = { value = 8e-5, unit = "kg*m^2", band = [6e-5, 1e-4], source = "ours" }\n')
    p = load_plant_params(path)
    assert (p.bands["motor.J"].lo, p.bands["motor.J"].hi) == (6e-5, 1e-4)
    assert p.replace({"mass.K": 4e6}).bands == p.bands  # overrides keep the bands


def test_variants_are_seeded_inside_the_bands_and_consistent():
    from plant_emulator.model.uncertainty import draw_variants

    p = load_plant_params()
    a, b = draw_variants(4, seed=3), draw_variants(4, seed=3)
    assert a == b and draw_variants(4, seed=4) != a
    assert len({tuple(sorted(v.items())) for v in a}) == 4
    for v in a:
        q = p.replace(v)  # validates, cross-checks included
        for key, value in v.items():
            if key in ("motor.T_s", "mass.F_s", "loading.F_s", "motor.Ke"):
                continue  # raised to / tied to their partner, may leave their own band
            assert p.bands[key].contains(value), key
        assert q["motor.T_s"] >= q["motor.T_c"] and q["mass.F_s"] >= q["mass.F_f"]
        assert q["motor.Ke"] == q["motor.Kt"]
    # the draw of one key does not depend on which other keys are drawn
    only = draw_variants(1, seed=3, keys=["mass.K"])[0]
    assert only == {"mass.K": a[0]["mass.K"]}
