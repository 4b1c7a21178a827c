"""The history store and ``hil trends``: synthetic nights with one regression, flagged, and the exit status.

Six nights of a two-condition, three-controller campaign; every figure moves by a
few percent from night to night (noise well inside the 10 % band); on the last night
table2-1/vl's max force error rises by 35 % (a firmware regression) and
table1-1/pt's run errors.  ``hil trends`` must flag exactly those two series.
"""

from __future__ import annotations

import json
import random

import pytest

from hil_shared.errors import ConfigError
from hil.cli import main
from hil.history import CellRecord, History, TrendsSettings, find_regressions

CONDITIONS = ("table1-1", "table2-1")
CONTROLLERS = ("pid", "pt", "vl")
BASE = {"pid": 400.0, "pt": 200.0, "vl": 300.0}


def _night(h: History, night: int, rng: random.Random, regress: bool) -> None:
    records = []
    for cond in CONDITIONS:
        for ctrl in CONTROLLERS:
            max_n = BASE[ctrl] * (1 + rng.uniform(-0.03, 0.03))
            outcome = "pass"
            if regress and (cond, ctrl) == ("table2-1", "vl"):
                max_n = BASE[ctrl] * 1.35
            if regress and (cond, ctrl) == ("table1-1", "pt"):
                outcome = "error"
            red = None if ctrl == "pid" else (BASE["pid"] - max_n) / BASE["pid"] * 100
            metrics = {"max_force_error_N": max_n, "mean_force_error_N": max_n / 3}
            if red is not None:
                metrics["max_reduction_pct"] = red
            records.append(CellRecord(firmware="reference", firmware_version=f"fw-1.{night}", condition=cond,
                                      controller=ctrl, seed=0, mode="lockstep", outcome=outcome,
                                      reason="heartbeat_timeout" if outcome == "error" else None, metrics=metrics))
    h.append(records, kind="campaign paper", label=f"night {night}", started_at=f"2026-12-{night + 1:02d}T02:00:00")


@pytest.fixture
def history(tmp_path):
    path = tmp_path / "nightly" / "history.sqlite"
    rng = random.Random(7)
    with History(path) as h:
        for night in range(1, 7):
            _night(h, night, rng, regress=night == 6)
    return path


def test_history_keeps_every_cell_with_its_key(history):
    with History(history) as h:
        assert len(h.sessions()) == 6
        points = h.points()
    assert len(points) == 6 * len(CONDITIONS) * len(CONTROLLERS)
    p = points[-1]
    assert (p.firmware, p.firmware_version, p.condition, p.controller, p.seed, p.mode) == (
        "reference", "fw-1.6", "table2-1", "vl", 0, "lockstep")
    assert p.harness_version and p.metrics["max_force_error_N"] == pytest.approx(405.0)


def test_find_regressions_flags_the_worse_metric_and_the_errored_run(history):
    with History(history) as h:
        trends = find_regressions(h.points(), TrendsSettings())
    regs = {(r.series[1], r.series[2], r.metric) for t in trends for r in t.regressions}
    assert regs == {("table2-1", "vl", "max_force_error_N"), ("table2-1", "vl", "mean_force_error_N"),
                    ("table2-1", "vl", "max_reduction_pct"), ("table1-1", "pt", "outcome")}
    vl = next(r for t in trends for r in t.regressions if r.metric == "max_force_error_N")
    assert vl.value == pytest.approx(405.0) and vl.median == pytest.approx(300.0, rel=0.03)
    assert (vl.firmware_version, vl.previous_version) == ("fw-1.6", "fw-1.5")
    assert all(t.judged for t in trends)
    # a band wider than the changes lets them through; the errored run is flagged whatever the band
    with History(history) as h:
        wide = find_regressions(h.points(), TrendsSettings(band_pct=200.0))
    assert {(r.series[2], r.metric) for t in wide for r in t.regressions} == {("pt", "outcome")}


def test_hil_trends_writes_summary_figures_and_exits_nonzero_on_request(history, tmp_path, capsys):
    out = tmp_path / "trends"
    assert main(["trends", "--history", str(history), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "REGRESSION table2-1/vl seed 0 lockstep: max_force_error_N 405" in text
    assert "4 regression(s)" in text
    summary = (out / "summary.md").read_text()
    assert summary.startswith("## HIL trends\n\n**4 regression(s)** in 2 of 6 series")
    assert "| table2-1/vl seed 0 lockstep | max_force_error_N | **405** |" in summary
    assert "fw-1.6 (fw-1.5)" in summary
    doc = json.loads((out / "trends.json").read_text())
    assert len(doc["regressions"]) == 4
    for cond in CONDITIONS:
        assert (out / f"trends_{cond}.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["trends", "--history", str(history), "--out", str(out), "--fail-on-regression"]) == 1


def test_no_regression_exits_zero_even_with_fail_on_regression(tmp_path, capsys):
    path = tmp_path / "h.sqlite"
    rng = random.Random(3)
    with History(path) as h:
        for night in range(1, 6):
            _night(h, night, rng, regress=False)
    assert main(["trends", "--history", str(path), "--out", str(tmp_path / "t"), "--fail-on-regression"]) == 0
    assert "no regressions" in capsys.readouterr().out


def test_too_short_a_history_is_not_judged(tmp_path):
    path = tmp_path / "h.sqlite"
    with History(path) as h:
        for night in range(1, 3):
            _night(h, night, random.Random(night), regress=night == 2)
        trends = find_regressions(h.points(), TrendsSettings(min_history=3))
    assert not any(t.judged or t.regressions for t in trends)


def test_bad_history_paths_are_config_errors(tmp_path, capsys):
    assert main(["trends", "--history", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "t")]) == 2
    assert "no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.sqlite"
    junk.write_text("this is not a database")
    with pytest.raises(ConfigError, match="not a history store"):
        History(junk)
    assert main(["trends", "--history", str(junk), "--out", str(tmp_path / "t")]) == 2


def test_trend_figures_count_sessions_in_whole_numbers_and_keep_a_long_title_inside(tmp_path):
    from hil_reports.run_plots import fitted_title, pyplot
    from hil_reports.trends_plots import draw_trends

    path = tmp_path / "history.sqlite"
    rng = random.Random(7)
    with History(path) as h:
        for night in (1, 2):  # two sessions: matplotlib's own ticks would read 1.0, 1.2, ..., 2.0
            _night(h, night, rng, regress=False)
        trends = find_regressions(h.points(), TrendsSettings(min_history=1))
    fig = draw_trends("table1-1", trends, ["max_force_error_N", "mean_force_error_N"], window=5, band_pct=10.0,
                      band_abs=1.0)
    fig.canvas.draw()
    ax = fig.axes[-1]
    lo, hi = ax.get_xlim()
    assert [float(t) for t in ax.get_xticks() if lo <= t <= hi] == [1.0, 2.0]
    long = "table1-1 / my_firmware: FAIL (rig_trip: " + "the rig's safety interlock tripped, " * 12 + ")"
    fig.suptitle(fitted_title(fig, long, 10), fontsize=10, x=0.01, ha="left")
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent(fig.canvas.get_renderer())
    assert fitted_title(fig, long, 10).count("\n") >= 2
    assert 0 <= box.x0 and box.x1 <= fig.bbox.width  # every line of the title is on the figure
    pyplot().close(fig)
