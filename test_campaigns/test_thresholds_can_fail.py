"""The campaign's threshold check can fail: a deliberately wrong compensator is caught.

Real runs of table2-1 (where the paper reports PL. at 57.32 % / 63.61 %): the
reference PID baseline, the correct PL. controller, and PL. with the sign of its
load compensator G_xc3 flipped (``wrong_dut.py``, started through ``dut_cmd``
exactly as a user's firmware would be).  The check must report the wrong one
as failing its threshold, and its reductions must be clearly below the correct
controller's, so the failure is the compensator's and not the campaign's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from hil.campaign import (CampaignSettings, CampaignVerdict, build_rows, load_campaign_data, make_cells,
                                  run_cells)

WRONG_DUT = Path(__file__).with_name("wrong_dut.py")
CONDITION = "table2-1"
DURATION_S = 3.0


@pytest.fixture(scope="module")
def runs(hil_out):
    """Baseline, correct PL. and sign-flipped PL. on the same condition (run once for the module)."""
    out = hil_out / "thresholds-can-fail"
    data = load_campaign_data()
    wrong_cmd = (sys.executable, str(WRONG_DUT), "--sign-error", "G_xc3", "--controller", "{controller}")
    cs = CampaignSettings(conditions=(CONDITION,), controllers=("pl",), duration_s=DURATION_S)
    cells = make_cells(cs, data, out)
    wrong = [c for c in make_cells(CampaignSettings(conditions=(CONDITION,), controllers=("pl",),
                                                    duration_s=DURATION_S, dut_cmd=wrong_cmd), data, out / "wrong")
             if c.controller == "pl"]
    pid, right, bad = run_cells(cells + wrong)
    return pid, right, bad


@pytest.mark.hil_campaign
def test_sign_flipped_G_xc3_fails_the_threshold_check(runs, hil_record_run):
    pid, right, bad = runs
    for c in runs:
        if c.run_dir is not None:
            hil_record_run(c.run_dir)
        assert c.ok, f"{c.controller}: run errored: {c.reason} ({c.run_dir})"
    assert bad.result.dut.argv[1] == str(WRONG_DUT), "the wrong DUT must have run through dut_cmd"
    data = load_campaign_data()
    th = data.threshold(CONDITION, "pl")
    assert th is not None and th.max_reduction_pct_min is not None

    rows = build_rows([pid, bad], data)
    verdict = CampaignVerdict.of(rows)
    assert verdict.outcome == "fail" and len(verdict.thresholds_failed) == 1
    assert verdict.thresholds_failed[0].startswith(f"{CONDITION}/pl: ") and "reduction" in verdict.thresholds_failed[0]
    wrong_row = rows[1]
    assert wrong_row["passed"] is False
    assert wrong_row["max_reduction_pct"] < th.max_reduction_pct_min

    right_row = build_rows([pid, right], data)[1]
    assert right_row["max_reduction_pct"] > wrong_row["max_reduction_pct"] + 20.0, (right_row, wrong_row)
    assert right_row["mean_reduction_pct"] > wrong_row["mean_reduction_pct"] + 20.0, (right_row, wrong_row)
