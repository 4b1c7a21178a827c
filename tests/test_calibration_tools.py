"""The calibration tools' contracts: one cell in-process, robustness over plant variants, the fit's objective.

These run the in-process cell runner of ``benchmarks/`` on short conditions (no bus,
no processes); the figures themselves are in docs/calibration.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import calibrate  # noqa: E402
import calibration_fit as fit  # noqa: E402
import calibration_robustness as rob  # noqa: E402
import torque_budget  # noqa: E402


def test_run_cell_uses_the_dut_nominal_file_not_the_plant():
    a = calibrate.run_cell("table2-1", "pl", None, None, duration_s=1.5)
    b = calibrate.run_cell("table2-1", "pl", None, {"motor.J": 3.0e-4}, duration_s=1.5)  # firmware believes otherwise
    assert a["max_N"] != b["max_N"]
    c = calibrate.run_cell("table2-1", "pl", {"mass.K": 4e6}, None, duration_s=1.5)  # the plant is otherwise
    assert c["max_N"] != a["max_N"]


def test_the_pumps_load_torque_not_the_shafts_dynamics_takes_the_motor_torque_in_force_tracking():
    """Why the printed PT (eq. 67, built on eq. 5 without a load torque) cannot take over the PID's work.

    Eq. 4's balance on the plant's truth: the gear pump's D_p (p1 - p2) is about the whole
    motor torque; J dw/dt + B w, all that an unloaded-motor feedforward supplies, is a few %.
    """
    b = torque_budget.torque_budget("table1-1", "pid", duration_s=2.5)
    assert b["pump_load_Nm"] > 0.9 * b["motor_Nm"] > 0.0
    assert b["unloaded_share"] < 0.1
    assert b["friction_Nm"] < 0.2 * b["motor_Nm"]


def test_cell_robustness_reports_the_worst_variant_beside_the_nominal():
    variants = [{"motor.T_c": 0.03, "motor.T_s": 0.04}, {"motor.T_c": 0.2, "motor.T_s": 0.3}]
    r = rob.cell_robustness("table2-1", "pl", variants=variants, duration_s=2.0)
    rows = [r["nominal"]] + r["variants"]
    assert len(r["variants"]) == 2 and r["variants"][1]["plant"]["motor.T_c"] == 0.2
    assert r["worst"]["max_N"] == max(x["max_N"] for x in rows)
    assert r["worst"]["max_red_pct"] == min(x["max_red_pct"] for x in rows)
    assert r["worst"]["mean_red_pct"] == min(x["mean_red_pct"] for x in rows)


def test_nominal_perturbations_move_every_listed_key_by_the_given_fraction():
    base = calibrate.load_nominal()
    draws = rob.nominal_perturbations(3, rel=0.3, seed=5)
    assert draws == rob.nominal_perturbations(3, rel=0.3, seed=5)
    for d in draws:
        assert set(d) == set(rob.PERTURBED_NOMINAL_KEYS)
        for k, v in d.items():
            assert v / base[k] == pytest.approx(1.3) or v / base[k] == pytest.approx(0.7)


def test_fit_objective_weights_targets_outside_their_band():
    inside, edge, outside = fit.objective([0.5]), fit.objective([1.0]), fit.objective([2.0])
    assert inside == pytest.approx(0.25) and edge == pytest.approx(1.0)
    assert outside == pytest.approx(4.0 + 4.0 * 1.0)
    assert fit.objective([None]) >= 100.0  # a failed cell


def test_fit_config_loads_and_maps_the_unit_cube_into_the_bands():
    cfg = fit.load_config()
    base = {"motor.L": 0.004, "motor.R": 1.2, "motor.T_c": 0.1}
    lo = fit.plant_overrides(cfg, [0.0] * len(cfg.params), base)
    hi = fit.plant_overrides(cfg, [1.0] * len(cfg.params), base)
    for p in cfg.params:
        if p.kind == "value":
            assert lo[p.key] == pytest.approx(p.lo) and hi[p.key] == pytest.approx(p.hi)
    ratio = next(p for p in cfg.params if p.kind == "ratio")
    assert hi[ratio.key] == pytest.approx(ratio.hi * hi[ratio.of])
    assert set(cfg.fixed) <= set(lo)
    assert {("table2-1", "pid"), ("table2-1", "pl")} <= set(cfg.plant_cells)


def test_the_paper_figures_come_from_the_campaign_file_alone(tmp_path):
    """Calibration and campaign read one copy of the paper's numbers (hil/campaign/paper.toml [paper])."""
    from hil.campaign.data import load_campaign_data

    data = load_campaign_data()
    for t in fit.load_config().targets:
        if t.kind == "relative":
            assert t.paper == data.paper_figures(t.condition, t.controller)[f"{t.index}_force_error_N"]
        elif t.kind == "reduction":
            assert t.paper == data.paper_figures(t.condition, t.controller)[f"{t.index}_reduction_pct"]
    assert calibrate.PAPER["table2-1"]["vlpl"] == (data.paper_figures("table2-1", "vlpl")["max_force_error_N"],
                                                   data.paper_figures("table2-1", "vlpl")["mean_force_error_N"])
    assert set(calibrate.PAPER_REDUCTIONS) == {k for k, v in data.paper.items() if "max_reduction_pct" in v}
    own = tmp_path / "fit.toml"
    own.write_text(fit.DEFAULT_CONFIG.read_text().replace('index = "max"\n', 'index = "max"\npaper = 1.0\n', 1))
    with pytest.raises(fit.ConfigError, match="stated once, in the campaign file"):
        fit.load_config(own)
