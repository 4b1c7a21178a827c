"""Campaign files: parsing and its errors, the matrix they expand to, limits per layer, the plan, relative limits.

No runs here (the campaign runs are in test_campaigns/test_campaign_file_runs.py).
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import pytest

from hil.campaign.baseline import Baseline, BaselineCell, compare, relative_limits
from hil.campaign.examples import NIGHTLY
from hil.campaign.file import load_campaign_file, parse_relative
from hil.campaign.matrix import expand, plan_text, plant_variants
from hil_shared.errors import ConfigError
from paper_files import paper_file_text

FW = str(Path(__file__).resolve().parent / "fw_scaled_pid.py")


def write(tmp_path: Path, body: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


MATRIX = f"""
version = 1
name = "acme-nightly"
duration_s = 1.5
seeds = [0, 1]
conditions = ["table1-1", "table2-1", "table3-1"]

[[firmware]]
name = "acme"
cmd = ["{{python}}", "{FW}", "--gain-scale", "1.0"]
version = "2.0.0"

[[plant]]
name = "band"
draws = 2
seed = 7

[[faults]]
name = "none"
[[faults]]
name = "drop"
faults = [{{ kind = "bus", message = "ForceSetpoint", mode = "drop", fraction = 0.02, at_s = 0.5 }}]

[limits]
pressure_max_Pa = "<= 9.5e6"
[limits.condition.table2-1]
max_force_error_N = "<= 300"
[[limits.cell]]
where = {{ plant = "band-1", condition = "table2-1", faults = "drop" }}
max_force_error_N = "<= 320"

[baseline]
max_force_error_N = "<= 1.05 x baseline"
"""


def test_the_matrix_is_firmware_x_conditions_x_seeds_x_plants_x_faults(tmp_path):
    cf = load_campaign_file(write(tmp_path, MATRIX))
    cells = expand(cf, tmp_path / "out")
    assert len(cells) == 1 * 3 * 2 * 2 * 2
    assert len({c.key for c in cells}) == 24 and len({c.cell_id for c in cells}) == 24
    assert cells[0].key == "acme/table1-1/s0/band-0/none"
    assert cells[-1].key == "acme/table3-1/s1/band-1/drop"
    for c in cells:
        s, d = c.request.settings, c.request.dut
        assert d.dut_cmd == (sys.executable, FW, "--gain-scale", "1.0")  # {python} is this interpreter
        assert d.dut_name == "acme" and d.firmware_version == "2.0.0" and d.label() == "acme"
        assert s.seed == c.labels["seed"] and s.duration_s == 1.5 and s.mode == "lockstep"
        assert s.condition == c.labels["condition"]
        assert Path(s.out) == tmp_path / "out" / "cells" / c.cell_id
        assert list(s.faults) == ([] if c.labels["faults"] == "none" else
                                  [{"kind": "bus", "message": "ForceSetpoint", "mode": "drop", "fraction": 0.02,
                                    "at_s": 0.5}])


def test_plant_draws_are_the_uncertainty_bands_seeded_draws(tmp_path):
    from plant_emulator.model.uncertainty import draw_variants

    cf = load_campaign_file(write(tmp_path, MATRIX))
    variants = plant_variants(cf)
    assert [v[0] for v in variants] == ["band-0", "band-1"]
    assert [v[2] for v in variants] == draw_variants(2, seed=7)
    assert variants[0][2] != variants[1][2]
    by_plant = {c.labels["plant"]: dict(c.request.settings.plant_set) for c in expand(cf, tmp_path)}
    assert by_plant["band-1"] == draw_variants(2, seed=7)[1]


def test_limits_layer_condition_then_campaign_then_condition_then_cell(tmp_path):
    cf = load_campaign_file(write(tmp_path, MATRIX))
    cells = {c.key: c for c in expand(cf, tmp_path)}
    assert cells["acme/table1-1/s0/band-0/none"].request.settings.limit == ("pressure_max_Pa <= 9.5e+06",)
    assert cells["acme/table2-1/s0/band-0/drop"].request.settings.limit == (
        "pressure_max_Pa <= 9.5e+06", "max_force_error_N <= 300")
    assert cells["acme/table2-1/s1/band-1/drop"].request.settings.limit == (
        "pressure_max_Pa <= 9.5e+06", "max_force_error_N <= 320")
    from hil.spec import resolve

    lims = {lim.name: lim for lim in resolve(cells["acme/table2-1/s1/band-1/drop"].request).limits}
    assert lims["max_force_error_N"].value == 320.0  # the cell's limit replaced the condition's 380
    assert lims["rms_force_error_N"].value == 160.0  # the condition's own limit stays
    assert lims["safe_stop"].value == 0.0  # the defaults for every run stay


def test_plan_lists_every_cell_and_an_estimate(tmp_path):
    cf = load_campaign_file(write(tmp_path, MATRIX))
    cells = expand(cf, tmp_path)
    text = plan_text(cf, cells, jobs=2, probe_s=0.12)
    lines = [ln for ln in text.splitlines() if ln.startswith("  ") and ln.split()[0].isdigit()]
    assert len(lines) == 24
    assert "acme 2.0.0 = " in text and FW in text
    assert "36.0 s simulated in 24 cells, 2 at a time" in text
    assert "max_force_error_N <= 1.05 x baseline" in text


def test_version_cmd_runs_once_and_its_first_line_is_the_version(tmp_path):
    body = MATRIX.replace('version = "2.0.0"', f'version_cmd = ["{{python}}", "{FW}", "--print-version", '
                                                f'"--fw-version", "3.1.4-rc2"]')
    cf = load_campaign_file(write(tmp_path, body))
    cells = expand(cf, tmp_path)
    assert {c.request.dut.firmware_version for c in cells} == {"3.1.4-rc2"}


def test_a_version_cmd_that_fails_is_a_configuration_error(tmp_path):
    body = MATRIX.replace('version = "2.0.0"', 'version_cmd = ["{python}", "-c", "import sys; sys.exit(3)"]')
    cf = load_campaign_file(write(tmp_path, body))
    with pytest.raises(ConfigError, match="version_cmd exited 3"):
        expand(cf, tmp_path)


@pytest.mark.parametrize("change, message", [
    (("version = 1", "version = 7"), "version = 7; expected 1"),
    (('name = "acme-nightly"', 'name = "acme nightly"'), "expected a name"),
    (('seeds = [0, 1]', 'seeds = [0, 0]'), "a seed appears twice"),
    (('"table3-1"]', '"table9-9"]'), "table9-9"),
    (('version = "2.0.0"', 'version = "2.0.0"\ncontroller = "pid"'), "exactly one of cmd"),
    (('draws = 2\nseed = 7', 'seed = 7'), "only with draws"),
    (('[limits]\n', '[limits]\nmax_force_error = "<= 3"\n'), "no measurement 'max_force_error'"),
    (('max_force_error_N = "<= 1.05 x baseline"', 'max_force_error_N = "about the same"'), "OP \\[FACTOR x\\]"),
    (('[[plant]]', 'colour = "red"\n[[plant]]'), "unknown top-level key|unknown key"),
    (('where = { plant = "band-1"', 'where = { rig = "band-1"'), "unknown key\\(s\\) rig"),
    (('[limits.condition.table2-1]', '[limits.condition.table2-2]'), "not a condition of this campaign"),
])
def test_bad_campaign_files_are_refused_naming_the_key(tmp_path, change, message):
    old, new = change
    assert old in MATRIX
    with pytest.raises(ConfigError, match=message):
        load_campaign_file(write(tmp_path, MATRIX.replace(old, new, 1)))


def test_relative_limits_parse_and_judge_against_the_same_cell():
    lim = parse_relative("max_force_error_N", "<= 1.05 x baseline + 2", "here")
    assert (lim.op, lim.factor, lim.offset) == ("<=", 1.05, 2.0)
    assert lim.bound(100.0) == pytest.approx(107.0)
    assert relative_limits(["rms_force_error_N<=baseline - 1"])[0].offset == -1.0
    base = Baseline("b", {"fw/c/s0/p/f": BaselineCell("fw/c/s0/p/f", "pass", {"max_force_error_N": 100.0})},
                    firmware=("fw",))
    [ok] = compare({"max_force_error_N": 106.9}, base.cell("fw/c/s0/p/f"), [lim])
    [bad] = compare({"max_force_error_N": 107.1}, base.cell("fw/c/s0/p/f"), [lim])
    [missing] = compare({"max_force_error_N": 50.0}, base.cell("fw/c/s1/p/f"), [lim])
    assert (ok.outcome, bad.outcome, missing.outcome) == ("pass", "fail", "fail")
    assert missing.why == "the baseline has no such cell"
    # last release's campaign under another firmware name: matched by the rest of the key
    assert base.cell("fw-next/c/s0/p/f") is base.cells["fw/c/s0/p/f"]


def test_the_shipped_example_is_a_complete_campaign_file(tmp_path):
    cf = load_campaign_file(NIGHTLY)
    cells = expand(cf, tmp_path)
    assert {c.labels["condition"] for c in cells} == {"table1-1", "table2-1", "step-500"}
    assert {c.labels["plant"] for c in cells} == {"nominal", "band-0", "band-1"}
    assert len(cells) == 1 * 3 * 2 * 3 * 2 and cf.baseline
    from hil.spec import resolve

    for c in cells[:: 7]:
        resolve(c.request)  # every setting of the example is one the harness accepts


def _result(run_dir: Path, max_error_N: float, outcome: str = "pass"):
    from hil_shared.documents import Measurement, RunResult

    run_dir.mkdir(parents=True, exist_ok=True)
    res = RunResult(outcome=outcome, exit_code=0 if outcome == "pass" else 1, run_dir=str(run_dir),
                    condition="table1-1", reason=None if outcome == "pass" else "limits: x",
                    measurements=[Measurement("max_force_error_N", max_error_N, "N", "<= 900", "pass"),
                                  Measurement("rms_force_error_N", max_error_N / 2, "N", None, "pass")])
    res.write(run_dir / "result.json")
    return res


def test_hil_run_baseline_adds_judged_comparisons_and_fails_a_worse_run(tmp_path):
    from hil.campaign.baseline import judge_run, load_baseline
    from hil_shared.documents import RunResult

    base = load_baseline(_result(tmp_path / "release", 400.0).run_dir)
    lims = relative_limits(["max_force_error_N <= 1.05 x baseline"])
    better = judge_run(_result(tmp_path / "good", 410.0), base, lims)
    worse = judge_run(_result(tmp_path / "bad", 430.0), base, lims)
    assert better.outcome == "pass" and worse.outcome == "fail" and worse.reason_code == "baseline"
    assert "max_force_error_N = 430 N (limit <= 1.05 x baseline = 420; baseline 400)" in worse.reason
    again = RunResult.load(tmp_path / "bad" / "result.json")  # written back: the run directory says so too
    m = again.measurement("max_force_error_N_vs_baseline")
    assert (again.outcome, m.value, m.outcome) == ("fail", 430.0, "fail") and "= <= 420" in m.limit


def test_a_baseline_that_is_not_one_is_refused_before_anything_runs(tmp_path):
    from hil.campaign.baseline import load_baseline

    with pytest.raises(ConfigError, match="no such directory"):
        load_baseline(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="neither a campaign directory"):
        load_baseline(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "campaign.json").write_text('{"format": "other/1"}')
    with pytest.raises(ConfigError, match="not a campaign document"):
        load_baseline(tmp_path / "bad")


def test_a_history_session_is_a_baseline_by_id_or_label(tmp_path):
    from hil.campaign.baseline import load_baseline
    from hil.history import CellRecord, History

    db = tmp_path / "h.sqlite"
    with History(db) as h:
        for version, err in (("1.4.0", 400.0), ("1.5.0", 450.0)):
            rec = CellRecord(firmware="./fw", firmware_version=version, condition="table1-1", controller="acme",
                             seed=0, mode="lockstep", outcome="pass", metrics={"max_force_error_N": err},
                             dut_name="acme", cell_key="acme/table1-1/s0/nominal/none")
            h.append([rec], kind="campaign nightly", label=version)
    newest = load_baseline(f"history:{db}")
    release = load_baseline(f"history:{db}#1.4.0")
    assert newest.cell("acme/table1-1/s0/nominal/none").values["max_force_error_N"] == 450.0
    assert release.cell("acme/table1-1/s0/nominal/none").values["max_force_error_N"] == 400.0
    assert load_baseline(f"history:{db}#1").cells.keys() == release.cells.keys()
    with pytest.raises(ConfigError, match="no session with id or label '2.0'; labels: 1.4.0, 1.5.0"):
        load_baseline(f"history:{db}#2.0")


def test_cli_plan_takes_firmware_args_after_the_double_dash_and_refuses_paper_flags(tmp_path, capsys):
    from hil.cli import main
    from hil.verdict import EXIT_CONFIG

    path = write(tmp_path, MATRIX)
    assert main(["campaign", str(path), "--plan", "--out", str(tmp_path / "o"), "--", "--gain-scale", "0.7"]) == 0
    out = capsys.readouterr().out
    assert f"{FW} --gain-scale 1.0 --gain-scale 0.7" in out and "24 cells:" in out
    assert not (tmp_path / "o").exists()  # the plan runs nothing and writes nothing
    assert main(["campaign", str(path), "--plan", "--controllers", "pid"]) == EXIT_CONFIG
    assert "--controllers belong(s) to hil campaign paper" in capsys.readouterr().err
    assert main(["campaign", "paper", "--junit", str(tmp_path / "j.xml")]) == EXIT_CONFIG
    assert "--junit belong(s) to campaign files judged by limits" in capsys.readouterr().err


def test_hil_report_of_a_campaign_file_directory_shows_cells_and_baseline_side_by_side(tmp_path, capsys):
    from hil.campaign.runner import FileCampaignVerdict, campaign_document
    from hil.cli import main
    from hil_shared.rundir import write_json

    cf = load_campaign_file(write(tmp_path, MATRIX))
    row = {"key": "acme/table1-1/s0/band-0/none", "firmware": "acme", "firmware_version": "2.0.0",
           "condition": "table1-1", "seed": 0, "plant": "band-0", "faults": "none", "outcome": "pass",
           "verdict": "fail", "reason": "baseline: max_force_error_N = 485.1 N (limit <= 1.05 x baseline = 386.8)",
           "measurements": {"max_force_error_N": 485.1}, "run_dir": "cells/x/run-1",
           "baseline": [{"name": "max_force_error_N", "limit": "max_force_error_N <= 1.05 x baseline",
                         "value": 485.1, "baseline_value": 368.4, "bound": 386.82, "outcome": "fail", "why": ""}]}
    doc = campaign_document(cf, [row], FileCampaignVerdict.of([row], "release/"),
                            baseline={"source": "release/", "version": "1.4.0", "limits": [row["baseline"][0]["limit"]]})
    (tmp_path / "night").mkdir()
    write_json(tmp_path / "night" / "campaign.json", doc)
    assert main(["report", str(tmp_path / "night")]) == 0
    page = (tmp_path / "night" / "report" / "index.html").read_text()
    assert "acme/table1-1/s0/band-0/none" in page and "Against the baseline release/" in page
    assert "368.4" in page and "485.1" in page and "baseline firmware 1.4.0" in page
    assert 'href="../cells/x/run-1"' in page
    assert "campaign acme-nightly FAIL: 0/1 cells passed" in page


# -- the paper campaign is a campaign file ---------------------------------------------------------------

PAPER_FORMS = ("pid", "pt", "vl", "pl", "vlpl", "fl")


def test_the_paper_campaign_is_the_shipped_campaign_file_and_its_data_reads_its_cells(tmp_path):
    """paper_campaign.toml expands to the cells the paper campaign runs; the data's matrix is read from it."""
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data

    cf = load_campaign_file(DEFAULT_CAMPAIGN_FILE)
    assert cf.name == "paper" and cf.paper is not None and cf.paper.baseline == "pid"
    assert cf.paper.figures == DEFAULT_CAMPAIGN_FILE.parent / "paper.toml"
    cells = expand(cf, tmp_path)
    pairs = [(str(c.labels["condition"]), c.firmware.controller) for c in cells]
    assert len(pairs) == 6 * len(PAPER_FORMS) + 3 * 2  # ours run on the two conditions of the form they extend
    data = load_campaign_data()
    assert data.campaign_path == DEFAULT_CAMPAIGN_FILE and data.path == cf.paper.figures
    assert sorted(pairs) == sorted(data.matrix_cells())
    assert data.conditions_of["fl+"] == ("table3-1", "table3-2") and "pid" not in data.conditions_of
    from hil.spec import resolve

    for c in cells[::9]:
        resolve(c.request)


def test_hil_campaign_paper_plan_prints_the_shipped_files_cells_and_runs_nothing(tmp_path, capsys):
    from hil.cli import main
    from hil.verdict import EXIT_CONFIG

    assert main(["campaign", "paper", "--plan", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "campaign paper (" in out and "42 cells:" in out and "fl+/table3-2/" in out
    assert "against pid on the same condition" in out and not (tmp_path / "o").exists()
    assert main(["campaign", "paper", "--plan", "--conditions", "table1-1"]) == EXIT_CONFIG
    assert "it takes no --conditions" in capsys.readouterr().err


#: the test's own [paper] file: pl on table2-1 only
PAPER_FILE = paper_file_text(["table2-1", "table2-2"], {"pid": None, "pl": ["table2-1"]})


def test_a_paper_campaign_file_of_your_own_gives_its_cells_and_the_figures_it_names(tmp_path):
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data

    data = load_campaign_data(write(tmp_path, PAPER_FILE))
    assert data.matrix_cells() == [("table2-1", "pid"), ("table2-1", "pl"), ("table2-2", "pid")]
    assert data.threshold("table2-1", "pl").max_band == pytest.approx((47.32, 67.32))


@pytest.mark.parametrize("change, message", [
    (("[paper]", "seeds = [0, 1]\n[paper]"), "options of hil campaign paper\\): unknown key\\(s\\) seeds"),
    (('baseline = "pid"', 'baseline = "pl"'), "firmware 'pl' is the baseline: it runs on every condition"),
    (('baseline = "pid"', 'baseline = "pi"'), "paper.baseline = 'pi': expected one of the firmware"),
    (('name = "pl"\ncontroller = "pl"', 'name = "pl-2"\ncontroller = "pl"'), "named by its id"),
    (('conditions = ["table2-1"]', 'conditions = ["table3-1"]'), "table3-1 not among the campaign's conditions"),
    (('figures = "', 'figures = "nowhere/'), "paper.figures = .*no such file"),
])
def test_bad_paper_campaign_files_are_refused_naming_the_key(tmp_path, change, message):
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data

    body = PAPER_FILE
    assert change[0] in body
    with pytest.raises(ConfigError, match=message):
        load_campaign_data(write(tmp_path, body.replace(*change, 1)))


def test_the_figures_file_alone_is_refused_and_a_file_without_paper_is_not_the_paper_campaign(tmp_path):
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data
    from hil.campaign.runner import run_campaign_file

    with pytest.raises(ConfigError, match="no \\[matrix\\]: a figures file without one is read through"):
        load_campaign_data(DEFAULT_CAMPAIGN_FILE.parent / "paper.toml")
    with pytest.raises(ConfigError, match="without \\[paper\\]"):
        load_campaign_data(NIGHTLY)
    from hil.campaign.runner import FileCampaignSettings

    with pytest.raises(ConfigError, match="judged against the paper's figures, not by limits and a baseline: "
                                          "--baseline, --junit do\\(es\\) not apply"):
        run_campaign_file(DEFAULT_CAMPAIGN_FILE, FileCampaignSettings(out=str(tmp_path / "o"), baseline="x",
                                                                      junit=str(tmp_path / "j.xml")))
    assert not (tmp_path / "o").exists()


def test_a_paper_cell_is_the_campaign_file_expansion_with_the_paper_options_on_its_run(tmp_path):
    """The paper campaign's cells come from the campaign-file expansion: the [paper] file's firmware and
    conditions as the options select them, baseline first, every option of hil campaign paper on the run."""
    from dut_adapters.reference.options import ReferenceOptions
    from hil.campaign import CampaignSettings, load_campaign_data
    from hil.campaign.paper_matrix import make_cells, paper_cells
    from hil.spec import DutChoice
    from hil_shared.run_settings import RunSettings

    cs = CampaignSettings(conditions=("table2-2,table2-1",), controllers=("vlpl+", "vl"), seed=3,
                          limit=("rms_force_error_N<=300",), plant_set={"fluid.beta_e": 1.0e9},
                          nominal_set={"load.K": 4.0e6}, duration_s=1.5)
    out = tmp_path / "campaign"
    cells = paper_cells(cs, load_campaign_data(), out)
    assert [c.key for c in cells] == [f"{f}/{c}/sdefault/nominal/none" for c in ("table2-2", "table2-1")
                                      for f in ("pid", "vlpl+", "vl")]
    specs = make_cells(cs, load_campaign_data(), out)
    assert [(c.condition, c.controller, c.variant) for c in specs] == [
        (c, f, None) for c in ("table2-2", "table2-1") for f in ("pid", "vlpl+", "vl")]
    vl = next(c for c in cells if c.key == "vl/table2-1/sdefault/nominal/none").request
    assert vl.settings == RunSettings(condition="table2-1", mode="lockstep", duration_s=1.5, seed=3,
                                      plant_set={"fluid.beta_e": 1.0e9}, limit=("rms_force_error_N<=300",),
                                      recording_profile="lean", out=str(out / "runs"))
    assert vl.dut == DutChoice(controller="vl")  # no dut_name: the run calls it by its controller id
    assert vl.reference == ReferenceOptions(controller="vl", nominal_set={"load.K": 4.0e6})
    mine = paper_cells(CampaignSettings(conditions=("table2-1",), controllers=("pl",),
                                        dut_cmd=("{python}", "fw.py", "--law", "{controller}")),
                       load_campaign_data(), out)
    assert [c.request.dut.dut_cmd for c in mine] == [(sys.executable, "fw.py", "--law", "pid"),
                                                     (sys.executable, "fw.py", "--law", "pl")]
    assert all(c.request.reference == ReferenceOptions() for c in mine)


def test_a_firmware_entry_runs_on_the_conditions_it_names(tmp_path):
    body = MATRIX.replace('version = "2.0.0"', 'version = "2.0.0"\nconditions = ["table3-1"]', 1)
    cells = expand(load_campaign_file(write(tmp_path, body)), tmp_path, versions={"acme": "2.0.0"})
    assert {c.labels["condition"] for c in cells} == {"table3-1"} and len(cells) == 2 * 2 * 2
