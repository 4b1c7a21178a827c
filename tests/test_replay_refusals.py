"""``hil replay`` refuses a source it cannot replay before anything starts: exit 2, a reason, no run directory.

The sources are real: one short lockstep run's directory, copied and damaged (its
recording missing, overwritten with garbage, cut short), and the directory of a
real run whose DUT never got ready, so its recording holds no DUT command.  Each
replay goes through ``hil``'s entry point; the ``--out`` directory must stay
absent, which is how we know no emulator and no DUT were started.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from hil.cli import main
from hil.verdict import EXIT_CONFIG, EXIT_ERROR

SHORT = ("--condition", "table1-1", "--duration", "1.2", "--mode", "lockstep", "-q")


def _only_run(out: Path) -> Path:
    (run_dir,) = out.iterdir()
    return run_dir


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs")
    assert main(["run", *SHORT, "--out", str(out)]) == 0
    return _only_run(out)


def _copy(run_dir: Path, where: Path) -> Path:
    dest = where / "copy"
    shutil.copytree(run_dir, dest)
    return dest


def _refused(source: Path, out: Path, capsys) -> str:
    code = main(["replay", str(source), "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG, err
    assert "Traceback" not in err
    assert not out.exists(), "a run directory was made: the replay started before it refused"
    return err


def test_a_missing_recording_is_refused_before_the_replay_starts(recorded_run, tmp_path, capsys):
    src = _copy(recorded_run, tmp_path)
    (src / "recording.mcap").unlink()
    err = _refused(src, tmp_path / "out", capsys)
    assert f"cannot replay {src}" in err and "No such file" in err


def test_a_recording_that_is_not_mcap_is_refused_before_the_replay_starts(recorded_run, tmp_path, capsys):
    src = _copy(recorded_run, tmp_path)
    (src / "recording.mcap").write_bytes(b"garbage" * 500)
    err = _refused(src, tmp_path / "out", capsys)
    assert "is not an MCAP file" in err


def test_a_truncated_recording_is_refused_rather_than_answered_with_zeros(recorded_run, tmp_path, capsys):
    src = _copy(recorded_run, tmp_path)
    data = (src / "recording.mcap").read_bytes()
    (src / "recording.mcap").write_bytes(data[: len(data) // 3])
    err = _refused(src, tmp_path / "out", capsys)
    assert "recording.mcap is truncated" in err and "answer the steps it lost with zeros" in err


def test_a_run_without_any_recorded_command_is_refused_naming_why(tmp_path, capsys):
    runs = tmp_path / "runs"
    code = main(["run", *SHORT, "--out", str(runs), "--startup-timeout-s", "1", "--dut-cmd", sys.executable,
                 str(Path(__file__).with_name("bad_dut_never_ready.py"))])
    assert code == EXIT_ERROR and "startup_timeout" in capsys.readouterr().err
    err = _refused(_only_run(runs), tmp_path / "out", capsys)
    assert "holds no DUT command answering a step" in err and "would only send zeros" in err


def test_the_undamaged_run_still_replays(recorded_run, tmp_path, capsys):
    # the check refuses only what cannot be replayed: the source run itself replays and passes
    assert main(["replay", str(recorded_run), "--out", str(tmp_path / "out"), "-q"]) == 0
    assert len(list((tmp_path / "out").iterdir())) == 1


@pytest.mark.parametrize("name, data, why", [
    ("damaged.blf", b"\x00" * 64 + b"not a BLF file" * 50, "cannot be read: BLFParseError"),
    ("damaged.asc", b"\xff\xfe" + b"\x80" * 500, "cannot be read: UnicodeDecodeError"),
    ("empty.asc", b"date Fri Dec 25 12:00:00 2026\nbase hex  timestamps absolute\n", "holds no DUT command"),
], ids=["damaged-blf", "damaged-asc", "no-dut-commands"])
def test_a_can_log_that_cannot_be_replayed_is_refused_before_the_replay_starts(tmp_path, capsys, name, data, why):
    log = tmp_path / name
    log.write_bytes(data)
    code = main(["replay", str(log), "--condition", "table1-1", "--out", str(tmp_path / "out"), "-q"])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG and why in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()
