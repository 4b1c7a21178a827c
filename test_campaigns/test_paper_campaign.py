"""The paper campaign as pytest: every condition x controller, reductions against the PID baseline.

Each test is a full run through the emulator and DUT processes (real udp_multicast
bus), lockstep unless ``--hil-mode realtime``.  Every cell runs once per session
(``campaign`` fixture); each run must pass its condition's limits, and a
compensated controller's max and mean force-error reductions against the PID
baseline are asserted where the campaign file (``paper.toml``) has a threshold.
The session ends with the table of ours beside the paper's (terminal summary +
JSON, see conftest.py).
"""

from __future__ import annotations

import math

import pytest

from hil_shared.conditions import get_condition
from hil.campaign import CampaignVerdict, CellRun, build_rows, format_table, load_campaign_data
from dut_adapters.reference.control import OUR_CONTROLLERS, PAPER_CONTROLLERS
from hil.campaign.data import CampaignData, Threshold

DATA = load_campaign_data()
CONDITIONS = DATA.conditions
CONTROLLERS = DATA.controllers


# -- the campaign file ---------------------------------------------------------------

def test_campaign_file_is_well_formed():
    """Every cell names a matrix condition and a compensated controller, with a sourced band and its basis."""
    assert DATA.baseline == "pid" and DATA.baseline in CONTROLLERS
    assert DATA.cells, "no thresholds at all"
    for (cond, ctrl), t in DATA.cells.items():
        assert cond in CONDITIONS, f"threshold for a condition outside the matrix: {cond!r}"
        assert ctrl in CONTROLLERS and ctrl != DATA.baseline
        assert ctrl in PAPER_CONTROLLERS, f"{cond}/{ctrl}: only the paper's forms are held to the paper"
        assert t.basis in ("claim", "reported") and t.source.strip() and t.tolerance.strip()
        for band in (t.max_band, t.mean_band):
            if band is None:
                continue
            lo, hi = band
            assert 0.0 < lo < 100.0 and (hi is None or lo < hi <= 100.0)
            assert (hi is not None) == (t.basis == "reported"), (cond, ctrl, t.basis, band)
    assert {c for c, _ in DATA.cells} == set(CONDITIONS)  # every paper condition has an asserted cell
    assert set(OUR_CONTROLLERS) <= set(CONTROLLERS)  # ours are tabled beside the paper forms
    f = DATA.fuzz
    assert 0 <= f.worse_rel < 1 and f.worse_abs_N >= 0 and f.force_error_bound_N > 2000.0


def test_bands_are_the_papers_figures_plus_minus_the_tolerance():
    """'reported' bands are the paper's per-condition figure +- 10 points; 'claim' ones start at a claim's bound."""
    for (cond, ctrl), t in DATA.cells.items():
        for ix, band in (("max", t.max_band), ("mean", t.mean_band)):
            if band is None:
                continue
            if t.basis == "reported":
                paper = DATA.paper_figures(cond, ctrl)[f"{ix}_reduction_pct"]
                assert band == pytest.approx((paper - 10.0, paper + 10.0)), (cond, ctrl, ix)
            else:
                bounds = [c[f"{ix}_reduction_pct_min"] for c in DATA.claims
                          if c["controller"] == ctrl and cond in c["conditions"]
                          and c.get(f"{ix}_reduction_pct_min") is not None]
                assert bounds and band[0] == pytest.approx(bounds[0]) and band[1] is None, (cond, ctrl, ix, bounds)


def test_the_papers_reductions_agree_with_its_errors():
    for (cond, ctrl), fig in DATA.paper.items():
        pid = DATA.paper_figures(cond, "pid")
        if ctrl != "pid" and "max_reduction_pct" in fig and "max_force_error_N" in fig:
            red = (pid["max_force_error_N"] - fig["max_force_error_N"]) / pid["max_force_error_N"] * 100
            assert abs(red - fig["max_reduction_pct"]) < 0.05, (cond, ctrl)
    for cond in ("table2-1", "table2-2"):
        for ctrl in ("pid", "vl", "pl", "vlpl"):
            assert DATA.paper_figures(cond, ctrl), (cond, ctrl)


def _cell(cond, ctrl, mx, mn, outcome="pass"):
    return CellRun(cond, ctrl, outcome, None if outcome != "error" else "dut_exited: ...",
                   paper_max_force_error_N=mx, paper_mean_force_error_N=mn)


def test_threshold_check_judges_reductions_against_the_same_campaigns_pid():
    """The check passes at the band's edges, fails just outside either edge, and cannot pass when a run errored."""
    data = CampaignData(path=DATA.path, baseline="pid", conditions=("c",), controllers=("pid", "pl"),
                        cells={("c", "pl"): Threshold("c", "pl", (50.0, 70.0), (40.0, None), "reported", "test",
                                                      "test band")}, paper={}, paper_source="", claims=())
    rows = build_rows([_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 100.0, 60.0)], data)
    pl = rows[1]
    assert pl["max_reduction_pct"] == pytest.approx(50.0) and pl["mean_reduction_pct"] == pytest.approx(40.0)
    assert pl["passed"] is True and pl["verdict"] == "inside" and rows[0]["passed"] is None
    assert pl["band"] == {"max": [50.0, 70.0], "mean": [40.0, None]} and pl["form"] == "paper"
    assert CampaignVerdict.of(rows).outcome == "pass"

    rows = build_rows([_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 101.0, 60.0)], data)
    v = CampaignVerdict.of(rows)
    assert v.outcome == "fail" and len(v.thresholds_failed) == 1
    assert "max-error reduction 49.50 % < 50 %" in v.thresholds_failed[0]

    # far better than the paper's rig is outside the band too
    rows = build_rows([_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 40.0, 60.0)], data)
    v = CampaignVerdict.of(rows)
    assert rows[1]["verdict"] == "outside" and v.outcome == "fail"
    assert "max-error reduction 80.00 % > 70 %" in v.thresholds_failed[0]

    rows = build_rows([_cell("c", "pid", 200.0, 100.0, "error"), _cell("c", "pl", 10.0, 6.0)], data)
    assert rows[1]["max_reduction_pct"] is None and rows[1]["passed"] is False
    v = CampaignVerdict.of(rows)
    assert v.outcome == "error" and "c/pid" in v.line()


def test_a_cell_outside_its_band_fails_the_campaign_and_is_counted_in_the_conformance():
    """N of M paper figures: one per band of each asserted cell; one figure outside fails the campaign."""
    data = CampaignData(path=DATA.path, baseline="pid", conditions=("c", "d"), controllers=("pid", "pl"),
                        cells={("c", "pl"): Threshold("c", "pl", (50.0, 70.0), (40.0, None), "reported", "t", "t"),
                               ("d", "pl"): Threshold("d", "pl", (10.0, 30.0), None, "reported", "t", "t")},
                        paper={}, paper_source="", claims=())
    runs = [_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 100.0, 50.0),  # 50 % / 50 %: both inside
            _cell("d", "pid", 200.0, 100.0), _cell("d", "pl", 100.0, 90.0)]  # 50 %: outside [10, 30]
    v = CampaignVerdict.of(build_rows(runs, data))
    assert (v.figures, v.figures_inside) == (3, 2) and not v.conforms
    assert v.outcome == "fail" and v.exit_code == 1
    assert v.conformance_line().startswith("paper conformance FAIL: 2 of 3 paper figures inside their bands")
    assert "d/pl max 50.00 % outside [10, 30] %" in v.conformance_line()
    assert "2 of 3 paper figures inside their bands" in v.line() and "d/pl" in v.line()
    assert v.as_dict()["conformance"] == {"figures": 3, "inside": 2, "outside": ["d/pl max 50.00 % outside [10, 30] %"],
                                          "passed": False, "line": v.conformance_line()}
    # all three inside: the campaign passes and says so
    runs[3] = _cell("d", "pl", 160.0, 90.0)  # 20 %
    v = CampaignVerdict.of(build_rows(runs, data))
    assert (v.figures, v.figures_inside, v.outcome) == (3, 3, "pass") and v.conforms
    assert v.conformance_line() == "paper conformance PASS: 3 of 3 paper figures inside their bands"


def test_a_cell_the_paper_does_not_report_is_judged_against_the_same_conditions_baseline():
    """The declared rule: at most worse_pct (10 %) above PID on the same condition, max and mean."""
    assert DATA.unreported.worse_pct == 10.0  # declared in paper.toml [unreported]
    data = CampaignData(path=DATA.path, baseline="pid", conditions=("c",), controllers=("pid", "pl"), cells={},
                        paper={}, paper_source="", claims=())
    rows = build_rows([_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 220.0, 110.0)], data)  # exactly 10 % worse
    assert rows[1]["judged_by"] == "rule" and rows[1]["passed"] is True and rows[0]["judged_by"] is None
    assert CampaignVerdict.of(rows).outcome == "pass"
    rows = build_rows([_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 264.0, 90.0)], data)  # max 32 % worse
    v = CampaignVerdict.of(rows)
    assert rows[1]["passed"] is False and v.outcome == "fail" and (v.ruled, len(v.rule_failed)) == (1, 1)
    assert "c/pl: max force error 264.0 N is 32.0 % above pid's 200.0 N" in v.rule_failed[0]
    assert "0/1 unreported cells within the rule" in v.line()
    assert "FAIL (rule)" in format_table(rows)


# -- the campaign -------------------------------------------------------------------------

CELLS = DATA.matrix_cells()


def _assert_run_passed(cell, what: str) -> None:
    assert cell.outcome == "pass", f"{what}: run {cell.outcome}: {cell.reason} (run dir {cell.run_dir})"
    for name in ("paper_max_force_error_N", "paper_mean_force_error_N"):
        v = getattr(cell, name)
        assert v is not None and math.isfinite(v), f"{what}: {name} = {v!r}"
    assert cell.paper_mean_force_error_N <= cell.paper_max_force_error_N


#: Paper figures inside their band on the calibrated plant with the paper's printed forms (issue 18: pt without a
#: load-torque term, vl with eq. 38's A1 A2 s term and the spool-direction gains; docs/controllers.md), the
#: paper's force measurement (paper_*_force_error_N), lockstep, seed 0, each condition's own duration (in-process,
#: the same figures): pinned, so a change that moves one out of its band fails its test.  The other asserted
#: figures are outside today; their tests check that the campaign judges them so (red).  Measured there: 1 of 18
#: paper figures inside (table2-2 VL+PL max 79.6 % with the 10 Hz compensator filter; 66.2 % with 20 Hz).  Before
#: the printed forms (round 4: pt with the load torque, vl with the leakage-only G_pc) these were 6 of 18.
PINNED_FIGURES: dict[tuple[str, str], tuple[str, ...]] = {("table2-2", "vlpl"): ("max",)}
#: unreported cells within the rule (at most 10 % worse than PID) on that campaign: every one of the 26 since the
#: compensator filter is at 10 Hz (docs/controllers.md, "Choosing the compensator filter"), so all are pinned; with
#: 20 Hz, 21 of 26 were (table1-1 VL, table3-1 PL and VL+PL, table3-2 VL and VL+PL broke it)
PINNED_RULE: set[tuple[str, str]] = {c for c in CELLS if DATA.threshold(*c) is None and c[1] != DATA.baseline}


def _inside(red, band) -> bool:
    lo, hi = band
    return red is not None and red >= lo and (hi is None or red <= hi)


@pytest.mark.hil_campaign
@pytest.mark.parametrize("condition,controller", CELLS, ids=[f"{a}-{b}" for a, b in CELLS])
def test_paper_cell(condition, controller, campaign, hil_record_run, request):
    """One cell on real runs: both pass their limits; the cell's judgement (its paper band, or the unreported-cell
    rule against PID) is what the band or rule says, and a miss fails the campaign and is named in its verdict;
    pinned figures (in their band today) must stay there."""
    threshold = campaign.data.threshold(condition, controller)
    baseline = campaign.data.baseline
    if (controller != baseline and threshold is None
            and request.config.getoption("--campaign-cells") == "asserted"):
        pytest.skip(f"{condition}/{controller}: no threshold (--campaign-cells=asserted)")
    get_condition(condition)  # a ConfigError here names the bad id
    campaign.prefetch(request.session.items, request.config.getoption("--campaign-cells"))
    base = campaign.run(condition, baseline)
    if base.run_dir is not None:
        hil_record_run(base.run_dir)
    _assert_run_passed(base, f"{condition}/{baseline} baseline")
    if controller == baseline:
        return
    cell = campaign.run(condition, controller)
    if cell.run_dir is not None:
        hil_record_run(cell.run_dir)
    name = f"{condition}/{controller}"
    if cell.outcome == "fail":
        # the firmware ran and missed one of the run's own limits: that is the campaign's judgement to
        # make -- a failed cell, named with its reason -- and a pinned cell may never get there
        rows = build_rows([base, cell], campaign.data)
        verdict = CampaignVerdict.of(rows)
        assert rows[1]["outcome"] == "fail" and verdict.outcome == "fail", verdict.line()
        assert any(f.startswith(name + ":") and cell.reason in f for f in verdict.runs_failed), verdict.runs_failed
        assert (condition, controller) not in PINNED_RULE and (condition, controller) not in PINNED_FIGURES, (
            f"{name}: a pinned cell's run failed: {cell.reason}")
        return
    _assert_run_passed(cell, name)
    rows = build_rows([base, cell], campaign.data)
    row = rows[1]
    verdict = CampaignVerdict.of(rows)
    if threshold is None:
        allowed = 1.0 + campaign.data.unreported.worse_pct / 100.0
        within = (cell.paper_max_force_error_N <= base.paper_max_force_error_N * allowed
                  and cell.paper_mean_force_error_N <= base.paper_mean_force_error_N * allowed)
        assert row["judged_by"] == "rule" and row["passed"] is within, row
        assert (verdict.outcome == "pass") is within and (name in verdict.line()) is not within, verdict.line()
        if (condition, controller) in PINNED_RULE:
            assert within, f"{name} left the unreported-cell rule it met: " + "; ".join(row["failures"])
        return
    reductions = {"max": row["max_reduction_pct"], "mean": row["mean_reduction_pct"]}
    bands = {ix: b for ix, b in threshold.bands() if b is not None}
    inside = {ix: _inside(reductions[ix], b) for ix, b in bands.items()}
    assert {f["index"]: f["inside"] for f in row["figures"]} == inside, row["figures"]
    assert (verdict.figures, verdict.figures_inside) == (len(bands), sum(inside.values()))
    assert (verdict.outcome == "pass") is all(inside.values()) and row["passed"] is all(inside.values())
    assert (name in verdict.conformance_line()) is not all(inside.values()), verdict.conformance_line()
    for ix in PINNED_FIGURES.get((condition, controller), ()):
        assert inside[ix], (f"{name}: pinned paper figure left its band ({threshold.describe()}): "
                            + "; ".join(row["failures"]))


def test_variant_cells_rerun_the_asserted_cells_on_seeded_plants(tmp_path):
    """--variants N: every asserted cell and its baseline again on N plants from the bands, the same for each cell."""
    from hil.campaign import CampaignSettings, make_cells

    cs = CampaignSettings(conditions=("table2-1",), controllers=("pt", "pl"), variants=2)
    cells = make_cells(cs, DATA, tmp_path)
    nominal = [(c.condition, c.controller) for c in cells if c.variant is None]
    varied = [(c.controller, c.variant) for c in cells if c.variant is not None]
    assert nominal == [("table2-1", "pid"), ("table2-1", "pt"), ("table2-1", "pl")]
    assert varied == [("pid", 0), ("pid", 1), ("pl", 0), ("pl", 1)]  # pt is not asserted on table2-1
    plants = {(c.controller, c.variant): dict(c.request.settings.plant_set) for c in cells if c.variant is not None}
    assert plants[("pid", 0)] == plants[("pl", 0)] != plants[("pid", 1)]
    assert "motor.T_c" in plants[("pid", 0)]
    again = make_cells(cs, DATA, tmp_path)
    assert [dict(c.request.settings.plant_set) for c in again] == [dict(c.request.settings.plant_set) for c in cells]


def test_rows_report_the_worst_reduction_over_the_variants():
    data = CampaignData(path=DATA.path, baseline="pid", conditions=("c",), controllers=("pid", "pl"),
                        cells={("c", "pl"): Threshold("c", "pl", (40.0, 60.0), None, "reported", "t", "t")},
                        paper={}, paper_source="", claims=())
    runs = [_cell("c", "pid", 200.0, 100.0), _cell("c", "pl", 100.0, 50.0)]
    for i, (b, m) in enumerate(((200.0, 90.0), (100.0, 70.0))):  # reductions 55 % and 30 %
        runs += [CellRun("c", "pid", "pass", None, b, 1.0, variant=i), CellRun("c", "pl", "pass", None, m, 1.0, variant=i)]
    rows = build_rows(runs, data)
    assert [(r["controller"]) for r in rows] == ["pid", "pl"]  # variants are columns, not rows
    pl = rows[1]
    assert pl["verdict"] == "inside"  # the verdict is the nominal plant's
    assert [v["max_reduction_pct"] for v in pl["variants"]] == pytest.approx([55.0, 30.0])
    assert pl["worst_max_reduction_pct"] == pytest.approx(30.0)
    assert "worst max/mean red % (variants)" in format_table(rows)
