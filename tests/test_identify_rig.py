"""The identification of the paper's rig (benchmarks/identify_rig.py): candidates, the firmware's view, the score, resuming."""

from __future__ import annotations

import json
import math
import pickle
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import identify_rig as ir  # noqa: E402

from plant_emulator.model.params import load_plant_params  # noqa: E402

CFG = ir.load_config()


def _u_for(**fractions):
    u = ir.start_point(CFG, load_plant_params().as_dict())
    for i, p in enumerate(CFG.params):
        if p.key in fractions:
            u[i] = fractions[p.key]
    return u


def test_every_band_has_its_basis_and_the_start_lies_inside():
    assert len(CFG.params) >= 30 and all(p.why for p in CFG.params)
    keys = {p.key for p in CFG.params}
    # geometry, fluid, link, friction, inertia, leakage, valve and the shared PID gains are all fitted
    for k in ("bore_mm", "rod_ratio", "pump_cc_rev", "pump.V_P", "pipe_volume", "fluid.beta_e", "mass.K", "motor.J",
              "motor.T_c", "mass.F_f", "pump.K_ip", "cylinder.C_im", "valve.W", "valve.omega",
              "control.pump.kp", "control.pump.ki", "control.valve.kp", "control.valve.ki"):
        assert k in keys, k
    u = ir.start_point(CFG, load_plant_params().as_dict())
    assert all(0.0 <= x <= 1.0 for x in u)


def test_a_candidate_maps_the_unit_cube_onto_plant_values_and_the_firmwares_gains():
    plant, gains = ir.candidate(CFG, _u_for(bore_mm=1.0, rod_ratio=0.0, pump_cc_rev=0.0))
    assert plant["cylinder.A1"] == pytest.approx(math.pi * 0.040**2 / 4)
    assert plant["cylinder.A2"] == pytest.approx(math.pi * 0.040**2 / 4 - math.pi * (0.4 * 0.040) ** 2 / 4)
    assert plant["pump.D_p"] == pytest.approx(1e-6 / (2 * math.pi) * ir.PUMP_TOLERANCE)
    assert plant["cylinder.V_g1"] == plant["cylinder.V_g2"]
    assert plant["drive.Kp_i"] / plant["drive.Ki_i"] == pytest.approx(
        load_plant_params()["motor.L"] / load_plant_params()["motor.R"])
    assert set(gains) == {"control.pump.kp", "control.pump.ki", "control.valve.kp", "control.valve.ki"}
    assert not set(gains) & set(plant)
    load_plant_params(overrides=plant)  # every candidate value is a valid plant value


def test_the_firmware_gets_drawings_and_datasheets_never_a_copy_of_an_uncertain_plant_value():
    from test_nominal_vs_plant import COPY_REL

    plant, gains = ir.candidate(CFG, _u_for(bore_mm=0.3, pump_cc_rev=0.7))
    nom = ir.nominal_for(plant, gains)
    assert nom["cylinder.A1"] == plant["cylinder.A1"] and nom["cylinder.A2"] == plant["cylinder.A2"]  # drawing
    full = load_plant_params(overrides=plant)
    kd = full["valve.Cd"] * full["valve.W"] * math.sqrt(2 / full["fluid.rho"])
    for ours, theirs in ((nom["pump.D_p"], plant["pump.D_p"]), (nom["valve.K_d"], kd), (nom["load.m_t"], full["mass.m_t"])):
        assert abs(ours / theirs - 1.0) > COPY_REL
    assert nom["control.pump.kp"] == gains["control.pump.kp"]


def test_an_ambiguous_condition_counts_with_the_reading_the_candidate_explains_better():
    targets = [t for t in CFG.targets if t.condition == "table2-2" and t.controller == "pid"]
    res = {("table2-2", "pid"): {"max_N": 400.0, "mean_N": 200.0},      # far from 247.81 / 79.61
           ("table2-2-1hz", "pid"): {"max_N": 250.0, "mean_N": 80.0}}   # close
    s = ir.score(CFG, targets, res)
    assert s["readings"]["table2-2"]["chosen"] == "table2-2-1hz"
    assert s["objective"] == pytest.approx(s["readings"]["table2-2"]["table2-2-1hz"])
    assert s["readings"]["table2-2"]["table2-2"] > s["objective"]
    assert s["in_band"] == 2 and all(r["reading"] == "table2-2-1hz" for r in s["rows"])


def test_the_cells_of_the_fit_are_tables_1_and_2_on_both_readings_and_table_3_only_held_out():
    cells = ir.cells_of(CFG, CFG.targets)
    assert {c for c, _ in cells} == {"table1-1", "table1-2", "table2-1", "table2-2", "table2-2-1hz"}
    assert cells[: len({c for c, _ in cells})] == sorted((c, "pid") for c in {c for c, _ in cells})  # PID first
    assert {c for c, _ in ir.cells_of(CFG, CFG.heldout)} >= {"table3-1", "table3-2"}


def _quadratic(u):
    x = [float(v) for v in u]
    return {"objective": sum((v - 0.3) ** 2 for v in x), "rows": [], "readings": {}, "in_band": 0, "of": 0,
            "plant": {}, "gains": {}, "wall_s": 0.0, "cpu_s": 0.0, "u": x}


def test_the_fit_checkpoints_every_generation_and_resumes_where_it_stopped(tmp_path, monkeypatch):
    """Two runs of the command: the second continues the first's CMA-ES state and appends to its log."""
    import multiprocessing

    if multiprocessing.get_start_method() != "fork":
        pytest.skip("the stand-in objective reaches the workers only through fork")
    monkeypatch.setattr(ir, "_evaluate_u", _quadratic)
    pop = 4 + int(3 * math.log(len(CFG.params)))
    assert ir.run(CFG, tmp_path, 2 * pop, 2, None) == 0
    es = pickle.loads((tmp_path / "state.pkl").read_bytes())
    assert es.countiter == 2 and es.countevals == 2 * pop
    first_best = es.result.fbest
    assert ir.run(CFG, tmp_path, 4 * pop, 2, None) == 0
    es = pickle.loads((tmp_path / "state.pkl").read_bytes())
    assert es.countiter == 4 and es.result.fbest <= first_best
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["n"] for r in rows] == list(range(1, 4 * pop + 1))
    assert [r["generation"] for r in rows[::pop]] == [1, 2, 3, 4]
    assert ir.best_logged(tmp_path)["objective"] == min(r["objective"] for r in rows)


def test_writing_a_candidate_updates_both_files_and_keeps_them_loadable(tmp_path):
    import shutil

    from calibration_fit import PARAMS_FILE

    from dut_adapters.reference.nominal import DEFAULT_PATH, load_nominal_params

    plant_file, nominal_file = tmp_path / "plant.toml", tmp_path / "nominal.toml"
    shutil.copy(PARAMS_FILE, plant_file)
    shutil.copy(DEFAULT_PATH, nominal_file)
    plant, gains = ir.candidate(CFG, _u_for(bore_mm=0.6, rod_ratio=0.5, pump_cc_rev=0.4))
    ir.write_files(CFG, plant, gains, "identified: test", plant_file, nominal_file)
    from plant_emulator.model.params import load_plant_params

    written = load_plant_params(plant_file)
    for k, v in plant.items():
        assert written[k] == pytest.approx(v, rel=1e-5), k
        b = written.bands.get(k)
        assert b is None or b.contains(written[k]), k
    nom = load_nominal_params(nominal_file)
    for k, v in ir.nominal_for(plant, gains).items():
        assert nom[k] == pytest.approx(v, rel=1e-5), k
