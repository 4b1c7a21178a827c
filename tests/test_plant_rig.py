"""The paper's rig as a rig option (plant_emulator/model/rigs.toml): drain-only valves, tank held at 5 bar."""

from __future__ import annotations

import numpy as np
import pytest

from hil_shared.conditions import PAPER_CONDITION_IDS, get_condition
from hil_shared.errors import ConfigError
from plant_emulator.model.params import load_plant_params, rig_names
from plant_emulator.model.plant import TRUTH_NAMES, Plant


def _run(rig, valve1_V, valve2_V, seconds=1.5, x_L_ref=lambda t: 0.0):
    plant = Plant(load_plant_params(rig=rig), 1e-3, 0)
    plant.reset()
    rows = []
    for k in range(int(seconds * 1000)):
        plant.step(0.0, valve1_V, valve2_V, x_L_ref(k * 1e-3))
        rows.append(plant.truth_vector())
    return np.array(rows)


def _col(rows, name):
    return rows[:, TRUTH_NAMES.index(name)]


def test_the_paper_rig_is_known_and_sets_drain_only_valves_and_a_regulated_tank():
    assert "paper" in rig_names() and "default" in rig_names()
    p = load_plant_params(rig="paper")
    assert p["valve.supply_land"] == 0.0 and p["tank.regulated"] == 1.0
    d = load_plant_params()
    assert d["valve.supply_land"] == 1.0 and d["tank.regulated"] == 0.0
    assert "rig 'paper'" in p.sources["valve.supply_land"]


def test_an_unknown_rig_is_a_config_error_naming_the_known_ones():
    with pytest.raises(ConfigError, match=r"no rig 'lab-b'; known: default, paper"):
        load_plant_params(rig="lab-b")


def test_user_overrides_still_win_over_the_rig():
    assert load_plant_params(overrides={"valve.supply_land": 1.0}, rig="paper")["valve.supply_land"] == 1.0


def test_drain_only_valves_cannot_raise_a_chamber_above_the_tank_pressure():
    """A full supplying command: on the default rig chamber 1 rises towards p_s, on the paper's it stays at the tank's 5 bar."""
    full = _col(_run("default", 10.0, 0.0), "p1_Pa")
    paper = _run("paper", 10.0, 0.0)
    assert full[-1] > 5e6
    assert np.max(_col(paper, "p1_Pa")) < 5.5e5
    assert np.max(np.abs(_col(paper, "q_valve1_supply_m3_s"))) == 0.0


def test_drain_only_valves_still_drain():
    rows = _run("paper", -10.0, -10.0)
    assert np.min(_col(rows, "q_valve1_return_m3_s")) >= 0.0
    assert np.mean(_col(rows, "q_valve1_return_m3_s")[-500:]) > 1e-6  # fed by the check valve from the tank


def test_the_paper_rig_holds_the_tank_at_5_bar_while_the_valves_drain():
    """Both valves draining for 1.5 s draw ~0.8 L/min through the check valves: the accumulator tank sags, the paper's holds."""
    acc = _col(_run("default", -10.0, -10.0), "ptank_Pa")
    reg = _run("paper", -10.0, -10.0)
    assert acc[-1] < 4.9e5
    np.testing.assert_allclose(_col(reg, "ptank_Pa"), 5e5, rtol=0, atol=1e-6)
    # the regulated tank is refilled exactly as fast as the check valves draw
    draw = _col(reg, "q_check_valve1_m3_s") + _col(reg, "q_check_valve2_m3_s")
    np.testing.assert_allclose(_col(reg, "q_tank_fill_m3_s"), draw, rtol=1e-12, atol=1e-15)


def test_the_identification_runs_the_paper_conditions_on_the_paper_rig():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import identify_rig

    cfg = identify_rig.load_config()
    assert cfg.fit["rig"] == "paper" and cfg.fit["force"] == "paper"
    assert {c for c, _ in identify_rig.cells_of(cfg, cfg.targets)} <= set(PAPER_CONDITION_IDS) | {"table2-2-1hz"}
    for cid in (*PAPER_CONDITION_IDS, "table2-2-1hz", "table3-1-2hz"):
        assert get_condition(cid).rig == "default"  # the harness's campaign: the plant file's rig


def test_a_condition_rig_must_be_a_name():
    from hil_shared.conditions import condition_from_dict

    with pytest.raises(ConfigError, match=r"rig = 'a b': expected a rig name"):
        condition_from_dict("x", {"rig": "a b"}, "file.toml")
    assert condition_from_dict("x", {}, "file.toml").rig == "default"
