"""One declaration per measurement (``hil_shared/measurements.py``): every view derives from it, each name is
written in one source module, and documents written before the declarations still load."""

from __future__ import annotations

import fnmatch
import re
from pathlib import Path

import pytest

from hil_shared import limits, measurements
from hil_shared.documents import EmulatorSummary, RunResult

ROOT = Path(__file__).resolve().parent.parent
SOURCE_PACKAGES = ("hil", "hil_shared", "plant_emulator", "dut_adapters", "reports")
DECLARING = "hil_shared/measurements.py"

#: modules that may name a measurement besides its declaration, and why.  A measurement not named here must
#: appear in its declaration alone: adding one (with its limit) touches one module.
#: - readers that pick a figure out of result.json's measurements by name (campaign tables, history, reports)
_FORCE_READERS = ("hil/campaign/*", "hil/history.py", "reports/*", "hil_shared/limits.py")
#: - the same word for another fact: the summary's safe-stop record and timing counters, the protocol's
#:   DUT-fault reason, the loop's counters; and the verdict's host-starvation rule, which adjusts these by name
_COUNTER_WORDS = ("plant_emulator/*", "dut_adapters/*", "hil_shared/documents.py", "hil_shared/recording/*",
                  "hil/result.py", "hil/verdict.py", "reports/*")
#: - the response figures keep their measurement's name as their key where they are computed and plotted
_RESPONSE = ("hil_shared/response.py", "reports/bode.py")
ALSO_NAMED_IN = {
    **{n: _FORCE_READERS for n in ("max_force_error_N", "mean_force_error_N", "rms_force_error_N",
                                   "paper_max_force_error_N", "paper_mean_force_error_N")},
    "rms_force_error_N": (*_FORCE_READERS, "hil_shared/run_settings.py"),  # its --limit example (EXAMPLE_LIMIT)
    "pressure_max_Pa": ("hil/campaign/file.py", "reports/run_plots.py"),  # a campaign file's example; limit lines
    "pressure_min_Pa": ("reports/run_plots.py",),
    **{n: _COUNTER_WORDS for n in ("safe_stop", "dut_fault", "missed_commands", "overruns")},
    "answered_fraction": ("hil/verdict.py", "reports/diff.py", "hil_shared/limits.py"),
    "frames_lost": ("reports/diff.py",),
    **{n: _RESPONSE for n in ("rise_time_s", "overshoot_pct", "settling_time_s", "steady_state_error_N",
                              "bandwidth_Hz", "phase_margin_deg")},
}


def _sources() -> dict[str, str]:
    files = [p for pkg in SOURCE_PACKAGES for p in sorted((ROOT / pkg).rglob("*"))
             if p.is_file() and p.suffix in (".py", ".c", ".h") and "tests" not in p.parts]
    return {p.relative_to(ROOT).as_posix(): p.read_text(errors="replace") for p in files}


def _modules_naming(name: str, sources: dict[str, str]) -> list[str]:
    word = re.compile(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])")
    return sorted(path for path, text in sources.items() if word.search(text))


@pytest.fixture(scope="module")
def sources():
    return _sources()


@pytest.mark.parametrize("name", [d.name for d in measurements.DECLARED])
def test_each_declared_measurement_is_written_in_its_declaration_and_only_the_listed_readers(name, sources):
    where = _modules_naming(name, sources)
    assert DECLARING in where
    allowed = ALSO_NAMED_IN.get(name, ())
    extra = [m for m in where if m != DECLARING and not any(fnmatch.fnmatch(m, pat) for pat in allowed)]
    assert extra == [], f"{name} is also written in {extra}: derive it from hil_shared.measurements"


def test_the_low_chamber_pressure_and_every_unlisted_measurement_appear_in_one_source_module(sources):
    alone = [d.name for d in measurements.DECLARED if d.name not in ALSO_NAMED_IN]
    assert "low_chamber_pressure_mean_Pa" in alone and len(alone) >= 5
    assert {name: _modules_naming(name, sources) for name in alone} == {name: [DECLARING] for name in alone}


def test_the_walk_sees_the_c_kit_and_the_split_emulator(sources):
    """The grep above reads the modules it is meant to read (a walk that found nothing would pass it)."""
    assert {"plant_emulator/summary.py", "plant_emulator/cli.py", "plant_emulator/assembly.py", "hil/verdict.py",
            "hil/docs_gen.py", "hil_shared/documents.py"} <= set(sources)
    assert any(p.startswith("dut_adapters/c/") and p.endswith(".c") for p in sources)


def test_limits_measurements_and_default_limits_are_views_of_the_declarations():
    assert list(limits.MEASUREMENTS) == [d.name for d in measurements.DECLARED]
    assert limits.MEASUREMENTS["low_chamber_pressure_mean_Pa"] == ("Pa", measurements.BY_NAME[
        "low_chamber_pressure_mean_Pa"].description)
    assert sorted(limits.DEFAULT_LIMITS) == sorted([
        "safe_stop == 0", "dut_fault == 0", "answered_fraction >= 0.999", "pressure_min_Pa >= 2e4",
        "low_chamber_pressure_mean_Pa <= 2e6"])
    assert {lim.name for lim in limits.defaults()} == {d.name for d in measurements.DECLARED if d.limit}


def test_a_declaration_says_where_its_value_comes_from():
    assert {d.source for d in measurements.DECLARED} == set(measurements.SOURCES)
    assert [d.name for d in measurements.DECLARED if d.source == "plant"] == [
        "pressure_max_Pa", "pressure_min_Pa", "low_chamber_pressure_mean_Pa"]
    with pytest.raises(ValueError, match="source 'rig'"):
        measurements.Declared("x", "", "", "rig", value=lambda s, r: 0)
    with pytest.raises(ValueError, match="a plant figure has `plant`"):
        measurements.Declared("x", "", "", "plant", value=lambda s, r: 0)


def test_an_emulator_summary_from_before_figures_reads_its_plant_figures():
    old = {"format": "hil.emulator/2", "ok": True, "pressure_min_Pa": 4.5e5, "pressure_max_Pa": 3.6e6,
           "low_chamber_pressure_mean_Pa": 6.0e5, "force_error": {"max_N": 444.0, "samples": 10}}
    s = EmulatorSummary.parse(old, "old emulator.json")
    assert s.figures == {"pressure_min_Pa": 4.5e5, "pressure_max_Pa": 3.6e6, "low_chamber_pressure_mean_Pa": 6.0e5}
    v = measurements.values(s, None)
    assert (v["pressure_min_Pa"], v["low_chamber_pressure_mean_Pa"], v["max_force_error_N"]) == (4.5e5, 6.0e5, 444.0)
    assert EmulatorSummary.parse(s.to_json(), "new emulator.json").figures == s.figures  # the new layout round-trips


def _old_result() -> dict:
    """A result.json as written before force_window: the force figures twice, the pressures twice."""
    ms = [{"name": "max_force_error_N", "value": 444.0, "unit": "N", "limit": "<= 900", "outcome": "pass"},
          {"name": "mean_force_error_N", "value": 200.0, "unit": "N"},
          {"name": "rms_force_error_N", "value": 229.0, "unit": "N"},
          {"name": "paper_max_force_error_N", "value": 450.0, "unit": "N"},
          {"name": "pressure_max_Pa", "value": 3.6e6, "unit": "Pa"}]
    return {"format": "hil.result/2", "outcome": "pass", "exit_code": 0, "run_dir": "r", "condition": "table1-1",
            "measurements": ms, "pressure_max_Pa": 3.6e6, "pressure_min_Pa": 4.5e5,
            "force_error": {"max_N": 444.0, "mean_N": 200.0, "rms_N": 229.0, "samples": 6001, "nonfinite": 0,
                            "window_from_s": 1.0}}


def test_a_result_json_from_before_force_window_loads_with_its_window_and_figures():
    res = RunResult.parse(_old_result(), "old result.json")
    assert (res.force_window.samples, res.force_window.window_from_s) == (6001, 1.0)
    assert (res.force_error.max_N, res.force_error.mean_N, res.force_error.rms_N) == (444.0, 200.0, 229.0)
    assert res.paper_force_error.max_N == 450.0 and res.max_force_error_N == 444.0
    assert res.value("pressure_max_Pa") == 3.6e6
    new = res.to_json()
    assert "force_error" not in new and "pressure_max_Pa" not in new  # each figure once: in measurements
    with pytest.raises(AttributeError, match="no attribute 'not_a_measurement'"):
        res.not_a_measurement  # noqa: B018


def test_the_docs_measurement_table_has_a_row_per_declaration_with_its_default_limit():
    rows = measurements.table_markdown().splitlines()[2:]
    assert len(rows) == len(measurements.DECLARED)
    low = next(r for r in rows if r.startswith("| `low_chamber_pressure_mean_Pa` |"))
    assert "| Pa | plant | <= 2e6 |" in low
    assert "<!-- gen:measurements-table -->" in (ROOT / "docs" / "results.md").read_text()
