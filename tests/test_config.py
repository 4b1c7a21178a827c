"""Declared-key configuration: defaults, units, ranges, unknown keys, precedence."""

from __future__ import annotations

import pytest

from hil_shared.config import Key, Schema
from hil_shared.errors import ConfigError

SCHEMA = Schema(
    "demo",
    [
        Key("beta_e", 1.2e9, "Pa", "effective bulk modulus", min=1e8, max=3e9),
        Key("stages", 4, "", "integrator sub-steps", min=1, max=100, type=int),
        Key("mode", "lockstep", "", "clock", type=str, choices=("lockstep", "realtime")),
    ],
)


def test_defaults_fill_missing_keys():
    assert SCHEMA.load() == {"beta_e": 1.2e9, "stages": 4, "mode": "lockstep"}


def test_value_table_with_matching_unit_is_accepted(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('beta_e = { value = 9e8, unit = "Pa", source = "test" }\nstages = 8\n')
    assert SCHEMA.load(f)["beta_e"] == 9e8
    assert SCHEMA.load(f)["stages"] == 8


def test_wrong_unit_names_file_key_and_expected_unit(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('beta_e = { value = 12000, unit = "bar" }\n')
    with pytest.raises(ConfigError, match=r"p\.toml: key 'beta_e' is given in 'bar' but must be in 'Pa'"):
        SCHEMA.load(f)


def test_out_of_range_names_allowed_range(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("beta_e = 5e10\n")
    with pytest.raises(ConfigError, match=r"'beta_e' = 50000000000.0 is not allowed; expected a number in \[1e\+08, 3e\+09\] Pa"):
        SCHEMA.load(f)


def test_unknown_key_is_rejected_with_its_name(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("beta = 1e9\n")
    with pytest.raises(ConfigError, match="unknown key 'beta'"):
        SCHEMA.load(f)


def test_missing_and_malformed_files_are_named(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        SCHEMA.load(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("beta_e = = 3\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        SCHEMA.load(bad)


def test_types_are_checked_without_evaluating_anything():
    with pytest.raises(ConfigError):
        SCHEMA.validate({"stages": 2.5})
    with pytest.raises(ConfigError):
        SCHEMA.validate({"beta_e": "__import__('os').system('true')"})
    with pytest.raises(ConfigError):
        SCHEMA.validate({"mode": "fast"})


def test_precedence_overrides_then_file_and_no_environment(tmp_path, monkeypatch):
    f = tmp_path / "p.toml"
    f.write_text("stages = 8\nbeta_e = 1e9\n")
    monkeypatch.setenv("DEMO_STAGES", "16")  # the environment is no layer (issue 19: every knob is a setting)
    values = SCHEMA.load(f, overrides={"beta_e": 2e9})
    assert values == {"beta_e": 2e9, "stages": 8, "mode": "lockstep"}
