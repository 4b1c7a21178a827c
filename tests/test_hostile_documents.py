"""Every hostile document a tool reads is a clear error (exit 2, the file and the problem named), never a traceback.

One bounded reader (``hil_shared.rundir.read_json_bounded`` / ``hil_shared.config.read_toml``)
bounds size and nesting for every JSON and TOML document; these cases go through the CLI
with documents nested 2,000 levels deep (Python's parsers recurse), of the wrong type, or
planted as symlinks, and through the history store with a value of the wrong type.
"""

from __future__ import annotations

import json
import os
import sqlite3

import pytest

from hil.cli import main
from hil.history import CellRecord, History
from hil_shared.errors import ConfigError
from hil_shared.rundir import RunDir, read_json_bounded, write_json

DEEP_JSON = '{"format": "hil.result/2", "x": ' + "[" * 2000 + "]" * 2000 + "}"
DEEP_TOML = "[conditions.deep]\nvalue = " + "[" * 2000 + "]" * 2000 + "\n"


def _assert_clear_error(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "RecursionError" not in err, err
    for n in needles:
        assert n in err, err
    return err


def test_a_deeply_nested_json_document_is_refused_by_the_reader(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text(DEEP_JSON)
    assert read_json_bounded(p) == (None, "deep.json: nested more than 32 levels deep")
    # 33 levels, which the C parser takes without recursing too deep, are caught by the walk after it
    p.write_text("[" * 33 + "]" * 33)
    assert read_json_bounded(p) == (None, "deep.json: nested more than 32 levels deep")
    p.write_text("[" * 32 + "]" * 32)
    assert read_json_bounded(p)[1] is None


def test_the_reader_follows_no_symlink_planted_for_a_document(tmp_path):
    (tmp_path / "real.json").write_text("{}")
    os.symlink(tmp_path / "real.json", tmp_path / "link.json")
    assert read_json_bounded(tmp_path / "link.json") == (None, "link.json: a symbolic link, not a regular file")


def test_a_write_goes_around_planted_temporary_symlinks_and_replaces_a_planted_target(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("untouched")
    run = tmp_path / "run"
    run.mkdir()
    for name in (f"result.json.tmp{os.getpid()}", "result.json"):
        os.symlink(victim, run / name)
    write_json(run / "result.json", {"ok": 1})
    assert victim.read_text() == "untouched"
    assert not (run / "result.json").is_symlink() and json.loads((run / "result.json").read_text()) == {"ok": 1}
    (run / "emulator.json").mkdir()  # a directory planted under a document's name goes
    (run / "emulator.json" / "inside").write_text("x")
    RunDir(run).hold().publish_json("emulator.json", {"ok": 2})
    assert json.loads((run / "emulator.json").read_text()) == {"ok": 2}
    assert sorted(p.name for p in run.iterdir()) == ["emulator.json", "result.json", f"result.json.tmp{os.getpid()}"]


def test_hil_report_of_a_deeply_nested_result_is_exit_2(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    RunDir(run).result.write_text(DEEP_JSON)
    _assert_clear_error(capsys, main(["report", str(run)]), "nested more than 32 levels deep")


def test_hil_diff_of_a_deeply_nested_result_is_exit_2(tmp_path, capsys):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        RunDir(tmp_path / name).result.write_text(DEEP_JSON)
    _assert_clear_error(capsys, main(["diff", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "d")]),
                        "nested more than 32 levels deep")


def test_hil_report_of_a_deeply_nested_campaign_table_is_exit_2(tmp_path, capsys):
    (tmp_path / "paper_table.json").write_text('{"rows": ' + "[" * 2000 + "]" * 2000 + "}")
    _assert_clear_error(capsys, main(["report", str(tmp_path)]), "nested more than 32 levels deep")


def test_a_deeply_nested_conditions_file_is_exit_2(tmp_path, capsys):
    f = tmp_path / "deep.toml"
    f.write_text(DEEP_TOML)
    code = main(["run", "--conditions-file", str(f), "--condition", "deep", "--out", str(tmp_path / "runs"), "-q"])
    _assert_clear_error(capsys, code, str(f), "nested more than 32 levels deep")
    assert not (tmp_path / "runs").exists()


def test_a_deeply_nested_plant_file_is_exit_2(tmp_path, capsys):
    f = tmp_path / "plant.toml"
    f.write_text("[pump]\nD_p = " + "[" * 2000 + "]" * 2000 + "\n")
    code = main(["run", "--condition", "table2-1", "--plant-params", str(f), "--out", str(tmp_path / "runs"), "-q"])
    _assert_clear_error(capsys, code, "nested more than 32 levels deep")


def test_a_history_value_of_the_wrong_type_is_a_clear_error_in_hil_trends(tmp_path, capsys):
    path = tmp_path / "history.sqlite"
    with History(path) as h:
        for night in range(3):
            h.append([CellRecord(firmware="fw", firmware_version=None, condition="table1-1", controller="pid", seed=0, mode="lockstep",
                                 outcome="pass", metrics={"max_force_error_N": 300.0 + night})])
    db = sqlite3.connect(path)
    db.execute("UPDATE metrics SET value = 'lots' WHERE rowid = 2")
    db.commit()
    db.close()
    with History(path) as h, pytest.raises(ConfigError, match="max_force_error_N is 'lots'"):
        h.points()
    code = main(["trends", "--history", str(path), "--out", str(tmp_path / "t")])
    _assert_clear_error(capsys, code, "expected a number")


def test_an_output_path_over_the_system_limit_is_exit_2(tmp_path, capsys):
    long_out = str(tmp_path / ("x" * 5000))
    _assert_clear_error(capsys, main(["run", "--condition", "table2-1", "--out", long_out, "-q"]),
                        "File name too long")
    _assert_clear_error(capsys, main(["campaign", "paper", "--out", str(tmp_path / ("y/" * 2100)), "-q"]),
                        "File name too long")


def test_a_long_dut_label_still_makes_a_run_directory_of_a_legal_name(tmp_path):
    label = "table2-1-" + "firmware_" * 60  # a DUT command line of 500 characters
    rd = RunDir.create(tmp_path, label)
    assert rd.path.is_dir() and len(rd.path.name) < 255
    assert rd.path.name.startswith("table2-1-firmware_")
    other = RunDir.create(tmp_path, label[:-1] + "X")  # two long labels that differ only at the end stay apart
    assert other.path.name[:140] == rd.path.name[:140] and other.path.name != rd.path.name


def test_a_conditions_file_that_redefines_a_built_in_condition_is_named(tmp_path):
    from hil_shared.conditions import condition_toml, redefinition_note, resolve_condition

    builtin = resolve_condition("table1-1")
    assert redefinition_note(builtin) is None
    assert redefinition_note(resolve_condition("table1-1", duration_s=1.0, seed=3)) is None  # run overrides
    same = tmp_path / "same.toml"
    same.write_text(condition_toml(builtin))
    assert redefinition_note(resolve_condition("table1-1", [same])) is None
    looser = tmp_path / "looser.toml"  # the same condition with a limit no firmware can miss
    text = condition_toml(builtin)
    looser.write_text(text + 'limits = ["max_force_error_N <= 99999"]\n' if "limits" not in text
                      else text.replace("limits = [", 'limits = ["max_force_error_N <= 99999", ', 1))
    note = redefinition_note(resolve_condition("table1-1", [looser]))
    assert note is not None and str(looser) in note and "'table1-1'" in note
