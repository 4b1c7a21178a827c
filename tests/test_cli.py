"""The ``hil`` command line: subcommand table, parsing into a request, exit statuses, help."""

import json
import sys

import pytest

from hil.cli import SUBCOMMANDS, build_parser, main
from hil.cli.run import request_from_args
from hil.result import summary_table, verdict_line
from hil_shared.documents import Measurement, RunResult


def test_subcommand_table_lists_every_command():
    assert list(SUBCOMMANDS) == ["run", "campaign", "conditions", "emulate", "view", "export", "replay", "rerun",
                                 "report", "diff", "trends"]


def test_every_subcommand_help_names_itself_and_the_exit_statuses(capsys):
    for name in SUBCOMMANDS:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert f"hil {name}" in out, name
        if name != "emulate":
            assert "0 pass, 1 fail" in out and "3 error" in out, name


def test_version(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert "pcds-hil" in capsys.readouterr().out


def test_conditions_lists_the_paper_conditions_and_their_limits(capsys):
    assert main(["conditions"]) == 0
    out = capsys.readouterr().out
    for cid in ("table1-1", "table1-2", "table2-1", "table2-2", "table3-1", "table3-2"):
        assert cid in out
    assert "safe_stop == 0" in out
    assert main(["conditions", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["table2-1"]["disturbance"]["amplitude"] == 0.008


def test_conditions_file_error_is_exit_2_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "c.toml"
    bad.write_text("[x]\nforce = { kind = 'triangle' }\n")
    assert main(["conditions", "--conditions-file", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "configuration error" in err and "c.toml" in err and "triangle" in err


@pytest.mark.parametrize("args, needle", [
    (["--condition", "nope", "--controller", "pid"], "no condition 'nope'"),
    (["--condition", "table1-1", "--controller", "nope"], "'nope'"),
    (["--condition", "table1-1", "--controller", "pid", "--nominal-set", "x.y=1"], "x.y"),
    (["--condition", "table1-1", "--controller", "pid", "--duration", "0.5"], "settle_s"),
    (["--condition", "table1-1", "--controller", "pid", "--external", "ecu"], "one of controller, dut_cmd"),
    (["--condition", "table1-1", "--limit", "rms_force_error_N<=x"], "is not a number"),
    (["--condition", "table1-1", "--mode", "fast"], "invalid choice"),
])
def test_run_configuration_errors_exit_2_with_the_reason(tmp_path, capsys, args, needle):
    assert main(["run", *args, "--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_run_arguments_become_a_request():
    p = build_parser(only="run")
    args = p.parse_args(["run", "--condition", "table2-2", "--mode", "realtime", "--duration", "3",
                         "--plant-set", "pump.D_p=6e-7", "--nominal-set", "load.K=2e6", "--seed", "4",
                         "--bus-interface", "socketcan", "--bus-channel", "vcan0", "--limit", "safe_stop off",
                         "--dut-cmd", sys.executable, "fw.py", "--gain", "2"])
    req = request_from_args(args)
    s = req.settings
    assert s.condition == "table2-2" and s.mode == "realtime" and s.duration_s == 3.0 and s.seed == 4
    assert req.dut.dut_cmd == (sys.executable, "fw.py", "--gain", "2") and req.dut.controller is None
    assert s.plant_set == {"pump.D_p": 6e-7} and req.reference.nominal_set == {"load.K": 2000000.0}
    assert s.bus.interface == "socketcan" and s.bus.channel == "vcan0" and s.limit == ("safe_stop off",)


def test_summary_shows_failing_measurements_first_and_the_verdict_line():
    res = RunResult(outcome="fail", exit_code=1, run_dir="/x", condition="table1-1", reason_code="limits",
                    reason="limits: rms_force_error_N = 6000 N (limit <= 300)",
                    measurements=[Measurement("safe_stop", 0, "", "== 0", "pass"),
                                  Measurement("rms_force_error_N", 6000.0, "N", "<= 300", "fail")])
    text = summary_table(res)
    assert text.index("rms_force_error_N") < text.index("safe_stop") and "FAIL" in text
    assert verdict_line(res).startswith("FAIL: table1-1") and "6000 N (limit <= 300)" in verdict_line(res)


def test_view_of_a_missing_directory_is_a_config_error(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_emulate_passes_its_arguments_to_the_emulator(tmp_path, capsys):
    assert main(["emulate", "--condition", "nope", "--run-dir", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err


def test_export_help_names_only_the_options_export_takes(capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    text = capsys.readouterr().out
    assert "--log-file" in text and "--log-file's suffix" in text and "--out" not in text
    assert main(["export", str(tmp_path), "--out", str(tmp_path / "x.asc")]) == 2
    assert "unrecognized arguments: --out" in capsys.readouterr().err


def test_arguments_after_dashdash_go_to_the_dut_lib_firmware_and_are_refused_without_one(tmp_path, capsys):
    lib = tmp_path / "libfw.so"
    lib.write_bytes(b"")
    args = build_parser().parse_args(["run", "--condition", "table1-1", "--dut-lib", str(lib)])
    from hil.cli import apply_firmware_args

    apply_firmware_args(args, ["--sign", "-1"])
    req = request_from_args(args)
    assert req.dut.dut_lib == str(lib) and req.dut.dut_lib_args == ("--sign", "-1") and req.dut.dut_cmd is None
    assert req.describe_dut() == f"shared library: {lib} -- --sign -1"
    assert main(["run", "--condition", "table1-1", "--controller", "pid", "--", "--sign", "-1"]) == 2
    assert "name it with --dut-cmd or --dut-lib" in capsys.readouterr().err


@pytest.mark.parametrize("command, says", [("diff", "diff.md"), ("trends", "summary.md"), ("report", "index.html")])
def test_out_help_says_what_the_command_writes_there(command, says, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    out_help = text.split("--out DIR ", 1)[1].split(" --", 1)[0]
    assert f"{command}: " in out_help and says in out_help.split(f"{command}: ", 1)[1].split(";")[0]
