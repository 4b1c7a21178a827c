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
