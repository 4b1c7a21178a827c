"""hil_reports.build_report / markdown_summary from a small synthetic campaign."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from plant_emulator.recording import RunRecorder
from hil_reports import build_report, markdown_summary

TRUTH = ("force_N", "p1_Pa", "p2_Pa", "x_p_m", "x_L_m")


def _make_run(run_dir: Path, controller: str, err_amp: float, n: int = 800, mode: str = "lockstep") -> dict:
    """A run of table2-1 whose force error is err_amp * sin(...)."""
    with RunRecorder(run_dir / "recording.mcap",
                     {"condition": "table2-1", "controller": controller, "period_s": 1e-3, "mode": mode},
                     TRUTH) as rec:
        for k in range(n):
            t = k * 1e-3
            x_l = 0.008 * np.sin(2 * np.pi * t)
            rec.tick(k, k * 1_000_000, k * 1_000_000 + 1000 * (k % 7), 1000 * (k % 7), False)
            rec.setpoint(k, t, 0.0, x_l)
            rec.truth(k, t, [-err_amp * np.sin(2 * np.pi * t), 5e5, 5e5, 0.0, x_l])
            rec.command(k, t, 0.0, 0.0, 0.0, k, 200.0)
    f_err = err_amp * np.abs(np.sin(2 * np.pi * np.arange(n) * 1e-3))
    result = {
        "condition": "table2-1", "controller": controller, "mode": mode, "duration_s": n * 1e-3,
        "max_force_error_N": float(f_err.max()), "mean_force_error_N": float(f_err.mean()),
        "rms_force_error_N": float(np.sqrt((f_err ** 2).mean())),
        "timing": {"period_s": 1e-3, "lateness_us": {"p50": 3.0, "p99": 6.0, "p99_9": 6.0, "max": 6.0},
                   "overruns": 0, "command_latency_us": {"p50": 200.0, "p99": 210.0}},
        "frames": {"plant": {"sent": 2 * n, "received": n - 3, "lost": 3, "stale": 1, "corrupt": 0},
                   "dut": {"sent": n, "received": 2 * n, "lost": 0, "stale": 0, "corrupt": 2}},
        "ok": True, "reason": None,
    }
    (run_dir / "result.json").write_text(json.dumps(result))
    return result


@pytest.fixture
def campaign(tmp_path):
    pid = _make_run(tmp_path / "runs" / "pid", "pid", 160.0)
    vl = _make_run(tmp_path / "runs" / "vl", "vl", 120.0, mode="realtime")  # the one with tick lateness
    red_max = (pid["max_force_error_N"] - vl["max_force_error_N"]) / pid["max_force_error_N"] * 100
    red_mean = (pid["mean_force_error_N"] - vl["mean_force_error_N"]) / pid["mean_force_error_N"] * 100
    rows = [
        {"condition": "table2-1", "controller": "pid", "paper_max_force_error_N": pid["max_force_error_N"],
         "paper_mean_force_error_N": pid["mean_force_error_N"], "max_reduction_pct": None, "mean_reduction_pct": None,
         "published_max_force_error_N": 171.82, "published_mean_force_error_N": 61.19,
         "published_max_reduction_pct": None, "published_mean_reduction_pct": None,
         "threshold": None, "passed": None, "run_dir": "runs/pid"},
        {"condition": "table2-1", "controller": "vl", "paper_max_force_error_N": vl["max_force_error_N"],
         "paper_mean_force_error_N": vl["mean_force_error_N"], "max_reduction_pct": red_max,
         "mean_reduction_pct": red_mean, "published_max_force_error_N": 143.57, "published_mean_force_error_N": 44.40,
         "published_max_reduction_pct": 16.44, "published_mean_reduction_pct": 27.44,
         "threshold": {"max_reduction_pct_min": 30.0}, "passed": False,
         "run_dir": str(tmp_path / "runs" / "vl")},  # absolute on purpose
    ]
    path = tmp_path / "results.json"
    verdict = {"outcome": "fail", "line": "campaign FAIL: 2/2 runs passed, 0/1 asserted cells met their thresholds"}
    path.write_text(json.dumps({"campaign": "paper", "rows": rows, "verdict": verdict,
                                "paper": {"source": "the paper", "claims": [{"text": "a claim"}]}}))
    return path, rows


class _Page(HTMLParser):
    """Collects tables (id -> rows of cell texts), hrefs and img srcs."""

    def __init__(self):
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.links: list[str] = []
        self._table = None
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._table = self.tables.setdefault(a.get("id"), [])
        elif tag == "tr" and self._table is not None:
            self._table.append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        elif tag == "a":
            self.links.append(a["href"])
        elif tag == "img":
            self.links.append(a["src"])

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._table[-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _row(table: list[list[str]], *first: str) -> dict[str, str]:
    header = table[0]
    for r in table[1:]:
        if r[: len(first)] == list(first):
            return dict(zip(header, r))
    raise AssertionError(f"no row {first} in {table}")


def test_report_tables_match_results_and_links_exist(campaign, tmp_path):
    path, rows = campaign
    out = tmp_path / "report"
    index = build_report(path, out, rrd="always")
    assert index == out / "index.html"
    page = _Page()
    page.feed(index.read_text())

    t4 = page.tables["paper-table4"]
    pid = _row(t4, "table2-1", "PID")
    assert pid["max error (N) ours"] == f"{rows[0]['paper_max_force_error_N']:.2f}"
    assert pid["max error (N) paper"] == "171.82"
    vl = _row(t4, "table2-1", "VL.")
    assert vl["max-error reduction (%) ours"] == f"{rows[1]['max_reduction_pct']:.2f}"
    assert vl["max-error reduction (%) paper"] == "16.44"
    t5 = page.tables["paper-table5"]
    assert _row(t5, "table2-1", "VL.")["mean error (N) ours"] == f"{rows[1]['paper_mean_force_error_N']:.2f}"
    assert _row(t5, "table2-1", "VL.")["mean-error reduction (%) paper"] == "27.44"

    res = page.tables["results"]
    assert _row(res, "table2-1", "VL.")["verdict"] == "FAIL"
    assert _row(res, "table2-1", "PID")["paper mean error (N)"] == f"{rows[0]['paper_mean_force_error_N']:.2f}"
    frames = _row(page.tables["frames"], "table2-1", "PID")
    assert frames["plant lost"] == "3" and frames["dut corrupt"] == "2" and frames["plant sent"] == "1600"
    timing = _row(page.tables["timing"], "table2-1", "VL.")
    assert timing["p99 (us)"] == "6.00" and timing["cmd latency p50 (us)"] == "200.00"
    assert "problems" not in page.tables  # nothing missing

    assert page.links, "no links"
    targets = [(out / href).resolve() for href in page.links]
    for t in targets:
        assert t.is_file(), t
    names = {t.name for t in targets}
    assert {"recording.mcap", "recording.rrd", "result.json", "force_table2-1.png", "lateness.png"} <= names
    assert sum(t.name == "recording.rrd" for t in targets) == 2
    assert (out / "figures" / "force_table2-1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "lateness of the realtime runs" in index.read_text()

    md = (out / "summary.md").read_text()
    assert md == markdown_summary(path)


def test_markdown_summary_numbers(campaign):
    path, rows = campaign
    md = markdown_summary(json.loads(path.read_text()) | {})  # dict input works too
    assert "campaign FAIL: 2/2 runs passed, 0/1 asserted cells" in md
    vl_line = next(line for line in md.splitlines() if line.startswith("| table2-1 | VL."))
    assert f"{rows[1]['paper_max_force_error_N']:.2f} / 143.57" in vl_line
    assert f"{rows[1]['max_reduction_pct']:.2f} / 16.44" in vl_line
    assert "FAIL" in vl_line


def test_lockstep_campaign_draws_no_lateness_plot(tmp_path):
    _make_run(tmp_path / "runs" / "pid", "pid", 160.0)
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"campaign": "paper", "rows": [
        {"condition": "table2-1", "controller": "pid", "outcome": "pass", "run_dir": "runs/pid"}]}))
    index = build_report(path, tmp_path / "report", rrd="never")
    assert not (tmp_path / "report" / "figures" / "lateness.png").exists()
    assert "No realtime runs" in index.read_text()


def test_an_older_paper_table_reads_with_the_papers_figures_as_published(tmp_path):
    """Format /2 named the paper's figures paper_*; they load as published_*, and no paper_* is left to be
    read as ours (paper_max_force_error_N is the run's paper measurement now)."""
    from hil_reports.campaign_table import load_campaign

    row = {"condition": "table2-1", "controller": "vl", "max_force_error_N": 150.0,
           "paper_max_force_error_N": 143.57, "paper_max_reduction_pct": 16.44}
    old = load_campaign({"campaign": "paper", "format": "hil.paper_table/2", "rows": [row]}, tmp_path).rows[0].data
    assert old["published_max_force_error_N"] == 143.57 and old["published_max_reduction_pct"] == 16.44
    assert "paper_max_force_error_N" not in old and old["max_force_error_N"] == 150.0
    new = load_campaign({"campaign": "paper", "format": "hil.paper_table/3", "rows": [row]}, tmp_path).rows[0].data
    assert new == row
