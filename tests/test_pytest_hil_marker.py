"""The hil marker and campaign files as test items, through pytester: real runs, short cells.

One test item per cell with the cell key as its id; a cell or a marked run that misses its limits
fails its test with the run's reason; the measurements are JUnit properties.
"""

from __future__ import annotations

import textwrap
import xml.etree.ElementTree as ET

import numpy  # noqa: F401 - loaded once, before pytester's in-process runs
import pytest

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.timeout(1800)

CAMPAIGN = """
version = 1
name = "inner"
duration_s = 1.5
seeds = [0, 1]
conditions = ["table2-1"]

[[firmware]]
name = "ref"
controller = "pid"
version = "ref-1"

[[limits.cell]]
where = { seed = 1 }
max_force_error_N = "<= 1"
"""

INNER = '''
import pytest
from hil.testing import campaign_cells


@pytest.mark.parametrize("cell", campaign_cells("inner.toml"))
def test_cells(cell, hil_run_cell):
    hil_run_cell(cell)


@pytest.mark.hil(condition="table2-1", dut="pid", duration_s=1.5, limits=["rms_force_error_N <= 300"])
def test_marked(hil_result):
    assert hil_result.outcome == "pass" and hil_result.dut.controller == "pid"


@pytest.mark.hil(condition="table2-1", duration_s=1.5, limits=["max_force_error_N <= 1"], check=False)
def test_marked_unchecked(hil_result):
    assert hil_result.outcome == "fail" and "max_force_error_N" in hil_result.reason
'''


def test_campaign_cells_and_the_marker_become_test_items_with_measurements(pytester):
    pytester.makefile(".toml", inner=textwrap.dedent(CAMPAIGN))
    pytester.makepyfile(test_inner=INNER)
    result = pytester.runpytest("--strict-markers", "--junitxml=junit.xml", "-p", "no:cacheprovider",
                                f"--hil-out={pytester.path / 'runs'}", "-v")
    result.assert_outcomes(passed=3, failed=1)
    result.stdout.fnmatch_lines(["*test_cells?ref/table2-1/s0/nominal/none? PASSED*",
                                 "*test_cells?ref/table2-1/s1/nominal/none? FAILED*"])
    result.stdout.fnmatch_lines(["*ref/table2-1/s1/nominal/none: FAIL: limits: max_force_error_N = *(limit <= 1)*"])
    cases = {c.get("name"): c for c in ET.parse(pytester.path / "junit.xml").getroot().iter("testcase")}
    props = {name: {p.get("name"): p.get("value") for p in case.iter("property")} for name, case in cases.items()}
    ok = props["test_cells[ref/table2-1/s0/nominal/none]"]
    assert ok["hil_outcome"] == "pass" and float(ok["hil_max_force_error_N"]) > 0
    assert float(props["test_marked"]["hil_rms_force_error_N"]) <= 300
    assert props["test_marked_unchecked"]["hil_outcome"] == "fail"


INNER_PAPER = '''
import pytest
from hil.testing import campaign_cells


@pytest.mark.parametrize("cell", campaign_cells("paper_mini.toml"))
def test_paper(cell, hil_run_cell):
    hil_run_cell(cell)
'''


def test_a_paper_files_cell_is_judged_against_its_baseline_run_by_the_papers_rule(pytester):
    """hil_run_cell on a [paper] cell runs the baseline of its condition too and judges the pair as
    hil campaign paper does: vl on table1-1 (no paper figure) within 10 % of pid's max and mean error."""
    import json

    from paper_files import paper_file_text

    # table1-1: the paper reports no vl there, so its rule judges vl
    pytester.makefile(".toml", paper_mini=paper_file_text(["table1-1"], {"pid": None, "vl": None}, "paper-mini"))
    pytester.makepyfile(test_paper=INNER_PAPER)
    runs = pytester.path / "runs"
    result = pytester.runpytest("--strict-markers", "-p", "no:cacheprovider", f"--hil-out={runs}", "-v", "-k", "vl")
    found = sorted(runs.rglob("result.json"))
    [pid_dir] = [p.parent for p in found if "paper-baselines" in p.parts]
    [vl_dir] = [p.parent for p in found if "paper-baselines" not in p.parts]
    errors = {d: {m["name"]: m["value"] for m in json.loads((d / "result.json").read_text())["measurements"]}
              for d in (pid_dir, vl_dir)}
    worse = [ix for ix in ("max", "mean") if errors[vl_dir][f"paper_{ix}_force_error_N"]
             > errors[pid_dir][f"paper_{ix}_force_error_N"] * 1.10]
    if worse:
        result.assert_outcomes(failed=1, deselected=1)
        result.stdout.fnmatch_lines([f"*vl/table1-1/sdefault/nominal/none: against the paper (rule): "
                                     f"{worse[0]} force error * N is *% above pid's * N*"])
    else:
        result.assert_outcomes(passed=1, deselected=1)
