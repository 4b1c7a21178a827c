"""The paper campaign's cell verdicts do not depend on where the metric window starts (issue 10, point 4).

In-process (``benchmarks/calibrate.py``: plant, the reference firmware's measurement path and
controller in one loop, the figures of a lockstep ``hil run``): every asserted cell of the
campaign file and its PID baseline run once with their traces; the force error is then
taken over windows starting at 0.5, 0.75, 1.0, 1.25 and 1.5 s (the conditions' own start is
1.0 s) and each start's rows are judged with the campaign's own bands
(:func:`hil.campaign.build_rows`).  The verdict of every cell must be the same for
every start.

With the paper's printed forms (issue 18) it holds: no cell's verdict flips between 0.5 and
1.5 s.  That is not because the start transient is gone -- the compensated cells still ring
after the ramp (table2-1 VL+PL mean 23.6 N over a 3 s run against 18.0 N over 5 s,
docs/calibration.md) -- but because no asserted figure but one (table2-2 VL+PL max) sits near
a band edge any more: they are outside at every start.  Under round 4's forms it failed
(table2-1 PL, VL+PL and VL flipped at 0.5 s).  The bands are not widened for it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import calibrate  # noqa: E402

from hil.campaign import CellRun, build_rows, load_campaign_data  # noqa: E402
from hil_shared.metrics import force_error_stats  # noqa: E402

DATA = load_campaign_data()
STARTS_S = (0.5, 0.75, 1.0, 1.25, 1.5)


@pytest.fixture(scope="module")
def traces():
    cells = sorted({(c, k) for c, k in DATA.cells} | {(c, DATA.baseline) for c, _ in DATA.cells})
    return calibrate.run_cells(cells, jobs=2, trace=True)


def _verdicts(traces, start_s: float) -> dict[tuple[str, str], str | None]:
    runs = []
    for (cond, ctrl), r in traces.items():
        s = force_error_stats(r["t_s"], r["force_ref_N"], r["force_N"], start_s)
        runs.append(CellRun(cond, ctrl, "pass", None, s["max_N"], s["mean_N"]))
    runs.sort(key=lambda c: c.controller != DATA.baseline)  # baselines first, as a campaign runs them
    return {(r["condition"], r["controller"]): (r["verdict"], r["max_reduction_pct"], r["mean_reduction_pct"])
            for r in build_rows(runs, DATA) if r["verdict"] is not None}


def test_cell_verdicts_do_not_flip_for_window_starts_from_half_a_second_to_one_and_a_half(traces):
    by_start = {s: _verdicts(traces, s) for s in STARTS_S}
    nominal = by_start[1.0]
    assert set(nominal) == set(DATA.cells)
    flips = []
    for cell, (verdict, _, _) in nominal.items():
        seen = {s: by_start[s][cell] for s in STARTS_S}
        print(f"{cell[0]}/{cell[1]}: " + "; ".join(f"{s:g} s {v} {mx:.1f}/{'-' if mn is None else f'{mn:.1f}'}"
                                               for s, (v, mx, mn) in seen.items()))
        if len({v for v, _, _ in seen.values()}) > 1:
            flips.append(f"{cell[0]}/{cell[1]}: " + ", ".join(f"{s:g} s {v}" for s, (v, _, _) in seen.items()))
    assert not flips, "verdicts depend on the window start:\n" + "\n".join(flips)
