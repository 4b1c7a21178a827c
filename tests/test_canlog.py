"""CAN log interop: export a run's frames in the usual formats and read them back; replay and rerun a run."""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

import hil
from hil_shared.conditions import get_condition
from hil.cli import main
from hil_shared.recording import read_recording
from hil_shared.recording.canlog import FORMATS, dut_commands, frames_of, start_of

COND = get_condition("table1-1").with_overrides(id="short", duration_s=1.2, settle_s=0.5, ramp_s=0.2)


@pytest.fixture(scope="module")
def pid_run(tmp_path_factory):
    res = hil.run(COND, dut="pid", out=str(tmp_path_factory.mktemp("runs")))
    assert res.outcome == "pass", res.reason
    return res


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_export_writes_a_log_python_can_reads_back_frame_for_frame(pid_run, tmp_path, fmt, capsys):
    out = tmp_path / f"frames{FORMATS[fmt][0]}"
    assert main(["export", pid_run.run_dir, "--log-file", str(out)]) == 0
    assert f"frames written to {out}" in capsys.readouterr().out
    rec = read_recording(f"{pid_run.run_dir}/recording.mcap")
    # timestamps are the run's start date plus the time base; python-can's ASC reader gives them relative
    want = list(frames_of(rec, start_s=0.0 if fmt == "asc" else start_of(rec)))
    got = list(can.LogReader(str(out)))
    assert len(got) == len(want) > 3 * 1200
    for w, g in zip(want, got):
        assert (g.arbitration_id, bytes(g.data), g.is_extended_id) == (w.arbitration_id, bytes(w.data),
                                                                      w.is_extended_id)
        assert g.timestamp == pytest.approx(w.timestamp, abs=1e-5 if fmt != "blf" else 2e-5)
    if fmt in ("asc", "blf", "trc"):  # these formats carry the direction
        assert [g.is_rx for g in got[:200]] == [w.is_rx for w in want[:200]]


def test_export_refuses_a_directory_without_a_recording_or_an_unknown_suffix(tmp_path, capsys):
    assert main(["export", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    (tmp_path / "run").mkdir()
    assert main(["export", str(tmp_path / "run"), "--log-file", str(tmp_path / "x.txt")]) == 2
    assert "cannot tell the log format" in capsys.readouterr().err


def test_replay_of_a_lockstep_run_gives_the_recorded_plant_response_bit_for_bit(pid_run, tmp_path, capsys):
    code = main(["replay", pid_run.run_dir, "--out", str(tmp_path), "-q", "--json"])
    res = json.loads(capsys.readouterr().out.split("\nrun directory:")[0])
    assert code == 0 and res["outcome"] == "pass", res["reason"]
    assert res["dut"]["argv"][1:4] == ["-m", "dut_adapters.launch.doubles", "--replay"]
    a = read_recording(f"{pid_run.run_dir}/recording.mcap")
    b = read_recording(f"{res['run_dir']}/recording.mcap")
    for col in a.truth_names:
        assert np.array_equal(a.truth[col], b.truth[col]), col
    assert np.array_equal(a.command["drive_V"], b.command["drive_V"])
    assert res["measurements"] == pid_run.to_json()["measurements"]


def test_replay_from_an_exported_can_log_drives_the_same_commands(pid_run, tmp_path):
    log = tmp_path / "run.asc"
    assert main(["export", pid_run.run_dir, "--log-file", str(log)]) == 0
    from_log = dut_commands(log)
    from_run = dut_commands(pid_run.run_dir)
    assert from_log.keys() == from_run.keys() and len(from_run) == 1200
    assert all(np.allclose(from_log[k], from_run[k], atol=1e-9) for k in from_run)
    cond_file = tmp_path / "c.toml"
    from hil_shared.conditions import condition_toml

    cond_file.write_text(condition_toml(COND))
    code = main(["replay", str(log), "--condition", "short", "--conditions-file", str(cond_file),
                 "--out", str(tmp_path / "runs"), "-q"])
    assert code == 0
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert hil.load_run(run_dir).force_error.max_N == pytest.approx(pid_run.force_error.max_N, rel=1e-12)


def test_rerun_runs_a_new_dut_against_the_recorded_spec(pid_run, tmp_path, capsys):
    code = main(["rerun", pid_run.run_dir, "--controller", "pl", "--out", str(tmp_path), "-q", "--json"])
    res = json.loads(capsys.readouterr().out.split("\nrun directory:")[0])
    assert code in (0, 1) and res["outcome"] != "error", res["reason"]
    assert res["dut"]["controller"] == "pl" and res["condition"] == "short"
    assert res["condition_detail"]["duration_s"] == 1.2 and res["seed"] == pid_run.seed
    same = main(["rerun", pid_run.run_dir, "--out", str(tmp_path), "-q", "--json"])
    again = json.loads(capsys.readouterr().out.split("\nrun directory:")[0])
    assert same == 0 and again["measurements"] == pid_run.to_json()["measurements"]  # lockstep: deterministic


@pytest.fixture(scope="module")
def second_pid_run(tmp_path_factory):
    """The same lockstep run once more (same condition, DUT and seed)."""
    res = hil.run(COND, dut="pid", out=str(tmp_path_factory.mktemp("runs_again")))
    assert res.outcome == "pass", res.reason
    return res


@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_two_identical_lockstep_runs_export_byte_identical_logs(pid_run, second_pid_run, tmp_path, fmt):
    """Frame times come from simulated time (step + a fixed offset per message), not from the wall clock."""
    logs = []
    for k, run in enumerate((pid_run, second_pid_run)):
        out = tmp_path / f"run{k}.{fmt}"
        assert main(["export", run.run_dir, "--log-file", str(out), "--frames", "stepped",
                     "--start-date", "2026-12-20T10:00:00Z"]) == 0
        logs.append(out.read_bytes())
    assert len(logs[0]) > 1000
    assert logs[0] == logs[1]


def test_lockstep_log_times_are_step_plus_a_fixed_offset_per_message(pid_run, tmp_path):
    from hil_shared.protocol.codec import default_protocol

    out = tmp_path / "stepped.asc"
    assert main(["export", pid_run.run_dir, "--log-file", str(out), "--frames", "stepped"]) == 0
    got = list(can.LogReader(str(out)))
    analog = default_protocol().frame_id("PlantAnalog")
    t = np.array([m.timestamp for m in got if m.arbitration_id == analog])
    assert len(t) == 1200
    np.testing.assert_allclose(np.diff(t), 1e-3, atol=1e-6)  # was min 0.027 / max 1.978 ms on wall time
    by_id = {}
    for m in got:
        by_id.setdefault(m.arbitration_id, []).append(round(m.timestamp * 1e6) % 1000)
    offsets = {aid: set(v) for aid, v in by_id.items()}
    assert all(len(v) == 1 for v in offsets.values()), offsets  # one offset per message, every step
    assert len({next(iter(v)) for v in offsets.values()}) == len(offsets)  # and a different one each


def test_log_header_carries_the_run_start_date_not_1970(pid_run, tmp_path):
    from datetime import datetime, timezone

    out = tmp_path / "frames.asc"
    assert main(["export", pid_run.run_dir, "--log-file", str(out)]) == 0
    head = out.read_text().splitlines()[:4]
    start = read_recording(f"{pid_run.run_dir}/recording.mcap").metadata["start_unix_s"]
    year = datetime.fromtimestamp(start, tz=timezone.utc).strftime("%a %b %d %H:%M:%S")
    assert head[0].startswith(f"date {year}") and head[3].startswith(f"Begin Triggerblock {year}"), head
    assert "1970" not in "".join(head)
    blf = tmp_path / "frames.blf"
    assert main(["export", pid_run.run_dir, "--log-file", str(blf)]) == 0
    with can.BLFReader(str(blf)) as r:
        assert r.start_timestamp == pytest.approx(start, abs=1e-3)


def test_export_refuses_a_start_date_it_cannot_read(pid_run, tmp_path, capsys):
    assert main(["export", pid_run.run_dir, "--log-file", str(tmp_path / "x.asc"),
                 "--start-date", "yesterday"]) == 2
    assert "start date 'yesterday'" in capsys.readouterr().err
