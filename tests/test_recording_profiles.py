"""Recording profiles: a lean campaign recording loses nothing, since ``hil rerun`` regenerates the run in full.

One real lockstep run (emulator and reference DUT processes, udp_multicast) recorded with the
``lean`` profile, then ``hil rerun --recording-profile full`` of it: the full recording's truth,
rounded to float32 and without the flow and volume diagnostics, is the lean one value for value,
the sensor values, commands and frames are the same, and so are the run's measurements.
"""

from __future__ import annotations

import numpy as np
import pytest

import hil
from hil.cli import main as hil_main
from hil_shared.recording.reader import read_recording
from hil_shared.rundir import RunDir
from plant_emulator.model.plant import DIAGNOSTIC_NAMES, TRUTH_NAMES, recorded_truth

PATIENT = {"startup_timeout_s": 120.0, "lockstep_timeout_s": 60.0, "heartbeat_timeout_s": 60.0}


def test_lean_profile_keeps_every_truth_value_but_the_diagnostics():
    names, index = recorded_truth("lean")
    assert set(names) == set(TRUTH_NAMES[1:]) - set(DIAGNOSTIC_NAMES)
    assert [TRUTH_NAMES[i] for i in index] == list(names)
    assert any(n.startswith("q_") for n in DIAGNOSTIC_NAMES) and any(n.startswith("vol_") for n in DIAGNOSTIC_NAMES)
    assert "force_N" in names and "p1_Pa" in names and "piston_bristle_m" in names
    full, none = recorded_truth("full")
    assert full == TRUTH_NAMES[1:] and none is None
    with pytest.raises(hil.ConfigError, match="recording profile 'tiny'"):
        recorded_truth("tiny")


def test_a_lean_lockstep_run_is_regenerated_bit_for_bit_by_hil_rerun(tmp_path, capsys):
    lean = hil.run("table1-1", dut="pid", duration_s=1.5, out=str(tmp_path / "lean"), recording_profile="lean",
                   **PATIENT)
    assert lean.outcome in ("pass", "fail"), lean.reason
    code = hil_main(["rerun", str(lean.run_dir), "--recording-profile", "full", "--out", str(tmp_path / "full"),
                     "--quiet"])
    capsys.readouterr()
    full_dir = next(p for p in (tmp_path / "full").iterdir() if p.is_dir())
    full = hil.load_run(full_dir)
    assert code == full.exit_code and full.outcome == lean.outcome

    a, b = read_recording(RunDir(lean.run_dir).recording), read_recording(RunDir(full_dir).recording)
    assert a.metadata["recording_profile"] == "lean" and b.metadata["recording_profile"] == "full"
    assert a.truth_names == recorded_truth("lean")[0] and b.truth_names == TRUTH_NAMES[1:]
    assert a.truth.n_rows == b.truth.n_rows == 1500
    np.testing.assert_array_equal(a.truth["step"], b.truth["step"])
    np.testing.assert_array_equal(a.truth["t_s"], b.truth["t_s"])
    for name in a.truth_names:  # float32 of the full run's float64, exactly
        np.testing.assert_array_equal(a.truth[name], b.truth[name].astype(np.float32).astype(np.float64),
                                      err_msg=name)
    for table in ("sensors", "setpoint", "command"):
        ta, tb = getattr(a, table), getattr(b, table)
        for col in ta:
            if col not in ("log_ns", "latency_us"):  # latency is wall time
                np.testing.assert_array_equal(ta[col], tb[col], err_msg=f"{table}.{col}")
    step_frames = ("PlantAnalog", "PlantMotion", "ForceSetpoint")  # PlantStatus goes out on the wall clock

    def sent(rec):
        f = rec.frames
        return [bytes(x) for x, d, n in zip(f["data"], f["direction"], f["name"]) if d == "tx" and n in step_frames]
    assert sent(a) == sent(b) and len(sent(a)) == 4500
    got = {m.name: m.value for m in lean.measurements}
    again = {m.name: m.value for m in full.measurements}
    assert got == again and got["max_force_error_N"] > 0
    # and the lean file is the smaller one
    assert RunDir(lean.run_dir).recording.stat().st_size < 0.7 * RunDir(full_dir).recording.stat().st_size


def _indexes_and_messages(path):
    """(chunk indexes, message index records, chunks, messages) of a file, as plain ``mcap`` reads it."""
    from mcap.reader import make_reader
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = sum(1 for _ in reader.iter_messages())  # without a chunk index: read front to back
    assert messages == sum(summary.statistics.channel_message_counts.values()) > 0
    return (len(summary.chunk_indexes), sum(isinstance(r, MessageIndex) for r in records),
            sum(isinstance(r, Chunk) for r in records), messages)


def test_a_lean_recording_has_no_mcap_indexes_and_every_reader_still_gets_every_message(tmp_path):
    runs = {p: hil.run("table1-1", dut="pid", duration_s=1.2, out=str(tmp_path / p), recording_profile=p, **PATIENT)
            for p in ("lean", "full")}
    lean, full = (_indexes_and_messages(RunDir(runs[p].run_dir).recording) for p in ("lean", "full"))
    assert lean[:2] == (0, 0) and lean[2] > 0  # chunks, but no chunk index and no message index
    assert full[0] == full[2] > 0 and full[1] > 0
    assert lean[3] > 10 * 1200  # ten per-step topics and the frames
    a, b = (read_recording(RunDir(runs[p].run_dir).recording) for p in ("lean", "full"))
    assert a.metadata["mcap_indexed"] is False and b.metadata["mcap_indexed"] is True
    assert not a.truncated and a.truth.n_rows == b.truth.n_rows == 1200
    for rec in (a, b):
        assert int(((rec.frames["name"] == "PlantAnalog") & (rec.frames["direction"] == "tx")).sum()) == 1200
    assert a.decoded.keys() == b.decoded.keys() and a.decoded["DutCommand"].n_rows > 0
