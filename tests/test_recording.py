"""RunRecorder / read_recording: exact round trip, metadata, crash safety, bad files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil_shared.errors import HilError, RecordingError
from hil_shared.recording import TOPICS, frame_batch, read_recording
from plant_emulator.recording import RunRecorder

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from rec_fake_run import TRUTH_NAMES, expected_truth  # noqa: E402

N = 1234  # not a multiple of the batch size on purpose


def _write_all(path: Path, n: int = N, summary: dict | None = None) -> dict:
    meta = {"condition": "table1-1", "controller": "pid", "period_s": 1e-3,
            "params": {"beta_Pa": 1.2e9, "A1_m2": 1.13e-3}, "tags": ["a", "b"], "seed": 7}
    with RunRecorder(path, meta, TRUTH_NAMES) as rec:
        for k in range(n):
            t_s = k * 1e-3
            t_ns = k * 1_000_000
            rec.tick(k, t_ns, t_ns + 17 * k, 17 * k, k % 100 == 99)
            rec.frame(t_ns + 10, "tx", 0x110, False, 8, bytes([k % 256] * 8), "Sensors",
                      {"p1_mV": 1000.0 + k, "counter": k % 16})
            rec.frame(t_ns + 20, "rx", 0x18FF0001, True, 4, b"\x01\x02\x03\x04", None, None,
                      "bad_crc" if k % 50 == 0 else "ok")
            rec.truth(k, t_s, np.array(expected_truth(k)))
            rec.sensors(k, t_s, 1000.0 + k, 2000.0 - k, 500.0, 2500.5, 0.25 * k)
            rec.setpoint(k, t_s, 1000.0 * np.sin(k * 1e-3), 0.008)
            rec.command(k, t_s, 0.001 * k, -0.5, 0.5, None if k == 0 else k - 1,
                        None if k == 0 else 200.0 + k)
            if k % 300 == 0:
                rec.event(t_ns, "dut_state", {"state": "running", "k": k})
        rec.close(summary)
        rec.close(summary)  # second close: no-op
    return meta


def test_round_trip_exact_values_and_counts(tmp_path):
    path = tmp_path / "recording.mcap"
    meta = _write_all(path, summary={"max_force_error_N": 12.5, "ok": True})
    rec = read_recording(path)
    assert not rec.truncated and rec.truncation is None
    k = np.arange(N)

    assert rec.truth.n_rows == N
    np.testing.assert_array_equal(rec.truth["step"], k)
    np.testing.assert_array_equal(rec.truth["t_s"], k * 1e-3)
    expected = np.array([expected_truth(i) for i in range(N)])
    for j, name in enumerate(TRUTH_NAMES):
        np.testing.assert_array_equal(rec.truth[name], expected[:, j])

    np.testing.assert_array_equal(rec.sensors["p1_mV"], 1000.0 + k)
    np.testing.assert_array_equal(rec.sensors["p2_mV"], 2000.0 - k)
    np.testing.assert_array_equal(rec.sensors["xL_mV"], np.full(N, 2500.5))
    np.testing.assert_array_equal(rec.sensors["motor_speed_rpm"], 0.25 * k)
    np.testing.assert_array_equal(rec.setpoint["force_ref_N"], 1000.0 * np.sin(k * 1e-3))
    np.testing.assert_array_equal(rec.setpoint["x_L_ref_m"], np.full(N, 0.008))

    np.testing.assert_array_equal(rec.command["drive_V"], 0.001 * k)
    assert rec.command["answered_step"][0] == -1
    np.testing.assert_array_equal(rec.command["answered_step"][1:], k[1:] - 1)
    assert np.isnan(rec.command["latency_us"][0])
    np.testing.assert_array_equal(rec.command["latency_us"][1:], 200.0 + k[1:])

    np.testing.assert_array_equal(rec.ticks["step"], k)
    np.testing.assert_array_equal(rec.ticks["lateness_ns"], 17 * k)
    np.testing.assert_array_equal(rec.ticks["actual_ns"], k * 1_000_000 + 17 * k)
    assert int(rec.ticks["overrun"].sum()) == N // 100

    fr = rec.frames
    assert fr.n_rows == 2 * N
    tx = fr["direction"] == "tx"
    assert int(tx.sum()) == N
    np.testing.assert_array_equal(fr["t_ns"][tx], k * 1_000_000 + 10)
    assert set(fr["arbitration_id"][~tx]) == {0x18FF0001}
    assert fr["is_extended"][~tx].all() and not fr["is_extended"][tx].any()
    assert list(fr["data"][tx][:3]) == [bytes([0] * 8), bytes([1] * 8), bytes([2] * 8)]
    assert fr["data"][~tx][5] == b"\x01\x02\x03\x04" and fr["dlc"][~tx][5] == 4
    assert fr["signals"][tx][7] == {"p1_mV": 1007.0, "counter": 7}
    assert fr["signals"][~tx][0] is None and fr["name"][~tx][0] is None
    assert int((fr["status"] == "bad_crc").sum()) == len(range(0, N, 50))

    assert [e["detail"]["k"] for e in rec.events] == list(range(0, N, 300))
    assert rec.events[0]["kind"] == "dut_state"
    assert rec.summary == {"max_force_error_N": 12.5, "ok": True}
    assert rec.recorder_stats["dropped_calls"] == 0
    assert set(rec.message_counts) == set(TOPICS)

    for key, value in meta.items():
        assert rec.metadata[key] == value
    assert rec.metadata["truth_names"] == list(TRUTH_NAMES)


def test_metadata_record_and_schemas_for_other_tools(tmp_path):
    """Plain mcap (no code of ours) sees the metadata record, jsonschema schemas and json channels."""
    import json

    from mcap.reader import make_reader

    from hil_shared.protocol.codec import default_protocol

    path = tmp_path / "recording.mcap"
    _write_all(path, n=60)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        decoded = {f"/can/{name}" for name in default_protocol().names}  # one per DBC message
        assert set(topics) == set(TOPICS) | decoded
        per_step = {"/plant/truth", "/plant/sensors", "/plant/setpoint", "/plant/command", "/timing/tick",
                    "/plant/error"}
        for topic, ch in topics.items():
            schema = summary.schemas[ch.schema_id]
            if topic in per_step:  # fixed ROS 1 layouts: "type name" lines, a comment line per field
                assert (ch.message_encoding, schema.encoding) == ("ros1", "ros1msg"), topic
                assert schema.name.startswith("hil/")
            elif topic in decoded:
                assert (ch.message_encoding, schema.encoding) == ("ros1", "ros1msg"), topic
                assert schema.name == "pcds/" + topic.rsplit("/", 1)[1]
            else:
                assert (ch.message_encoding, schema.encoding) == ("json", "jsonschema"), topic
                assert json.loads(schema.data)["title"] == schema.name
        truth_text = summary.schemas[topics["/plant/truth"].schema_id].data.decode()
        fields = [ln.split() for ln in truth_text.splitlines() if ln and not ln.startswith("#")]
        assert fields[:2] == [["uint32", "step"], ["float64", "t_s"]]
        assert [f[1] for f in fields[2:]] == list(TRUTH_NAMES) and {f[0] for f in fields[2:]} == {"float64"}
        assert "# force_N: true plant value, unit N" in truth_text
        (md,) = list(reader.iter_metadata())
    assert md.name == "hil.run"
    assert md.metadata["condition"] == "table1-1"
    assert json.loads(md.metadata["params"]) == {"beta_Pa": 1.2e9, "A1_m2": 1.13e-3}
    assert summary.statistics.channel_message_counts[topics["/plant/truth"].id] >= 1


def test_non_finite_values_and_bad_calls_do_not_break_recording(tmp_path):
    path = tmp_path / "recording.mcap"
    with RunRecorder(path, {}, ("a_N", "b_m")) as rec:
        rec.truth(0, 0.0, [float("nan"), float("inf")])
        rec.truth(1, 1e-3, None)  # not a sequence: dropped, never raised
        rec.truth(2, 2e-3, [1.0, 2.0])
        rec.sensors(3, "not a time", 1, 2, 3, 4, 5)  # dropped by the writer
        rec.event(0, "fault", {"value": float("nan"), "arr": np.arange(3)})
    rec2 = read_recording(path)
    assert rec2.truth.n_rows == 2
    # per-step values are binary float64: NaN and inf come back as they went in
    assert np.isnan(rec2.truth["a_N"][0]) and np.isposinf(rec2.truth["b_m"][0])
    assert rec2.truth["b_m"][1] == 2.0
    assert rec2.sensors.n_rows == 0
    assert rec2.events[0]["detail"] == {"value": None, "arr": [0, 1, 2]}
    assert rec2.recorder_stats["dropped_calls"] == 2


@pytest.mark.parametrize("kill_writer", [False, True], ids=["caller-killed", "caller-and-writer-killed"])
def test_sigkill_leaves_readable_file_losing_less_than_a_second(tmp_path, kill_writer):
    """SIGKILL of the recording process: the writer process finishes the file with what it was shipped;
    SIGKILL of both: the file reads up to its last flushed chunk.  Either way < 1 s of data is lost."""
    path = tmp_path / "recording.mcap"
    proc = subprocess.Popen([sys.executable, str(HERE / "rec_fake_run.py"), str(path)],
                            stdout=subprocess.PIPE, text=True)
    last_printed = -1
    writer_pid = None
    try:
        deadline = time.monotonic() + 60
        first = proc.stdout.readline().split()
        assert first[0] == "writer", first
        writer_pid = int(first[1])
        # the writer is a process of its own that imports mcap and numpy first: on a loaded host that can take
        # longer than the 1.5 s below, and what it has not begun to write is only in the spool. The claim here
        # is about its flushing, so the 1.5 s are counted from the moment it has written the file's start.
        started = None
        while started is None or last_printed < started + 1500:  # 1.5 s of data once the writer is writing
            line = proc.stdout.readline()
            assert line, "fake run ended early"
            last_printed = int(line)
            if started is None and path.exists() and path.stat().st_size > 0:
                started = last_printed
            assert time.monotonic() < deadline, "fake run too slow to reach 1.5 s after the writer started"
        os.kill(proc.pid, signal.SIGKILL)
        if kill_writer:
            os.kill(writer_pid, signal.SIGKILL)
        proc.wait(timeout=10)
        for line in proc.stdout:  # lines written before the kill
            last_printed = int(line)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    last_step_run = last_printed + 9  # printed every 10 steps
    if not kill_writer:  # the orphaned writer finishes the file on its own
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                os.kill(writer_pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)

    rec = read_recording(path)
    if kill_writer:
        assert rec.truncated
        assert "footer" in rec.truncation
    else:
        assert not rec.truncated, rec.truncation
        assert "without close()" in rec.recorder_stats["note"]
    steps = rec.truth["step"]
    assert len(steps) > 0
    np.testing.assert_array_equal(steps, np.arange(len(steps)))  # contiguous from 0
    expected = np.array([expected_truth(i) for i in steps])
    np.testing.assert_array_equal(rec.truth["force_N"], expected[:, 0])
    lost_s = (last_step_run - steps[-1]) * 1e-3
    assert lost_s < 1.0, f"lost {lost_s:.3f} s of data"
    # every topic got as far, within one batch
    assert abs(int(rec.ticks["step"][-1]) - int(steps[-1])) <= 50
    assert rec.metadata["condition"] == "fake"
    assert rec.summary is None


def test_truncation_at_any_byte_is_clean(tmp_path):
    path = tmp_path / "recording.mcap"
    _write_all(path, n=600)
    data = path.read_bytes()
    full = read_recording(path).truth.n_rows
    seen = []
    for cut in (9, 40, len(data) // 3, len(data) // 2, len(data) - 100, len(data) - 3):
        p = tmp_path / f"cut{cut}.mcap"
        p.write_bytes(data[:cut])
        rec = read_recording(p)
        assert rec.truncated, cut
        assert rec.truth.n_rows <= full
        np.testing.assert_array_equal(rec.truth["step"], np.arange(rec.truth.n_rows))
        seen.append(rec.truth.n_rows)
    assert seen == sorted(seen)


@pytest.mark.parametrize("content", [b"", b"hello, this is not mcap at all", b"\x89PNG\r\n\x1a\n" + bytes(100)])
def test_not_mcap_raises_recording_error(tmp_path, content):
    p = tmp_path / "recording.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match="not an MCAP file") as info:
        read_recording(p)
    assert isinstance(info.value, HilError) and isinstance(info.value, OSError)


def test_missing_file_raises_recording_error(tmp_path):
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "nope.mcap")


def test_bad_arguments_are_rejected_up_front(tmp_path):
    with pytest.raises(RecordingError, match="chunk_seconds"):
        RunRecorder(tmp_path / "a.mcap", {}, ("x_m",), chunk_seconds=5.0)
    with pytest.raises(RecordingError, match="unique"):
        RunRecorder(tmp_path / "b.mcap", {}, ("x_m", "x_m"))


def test_lockstep_backpressure_bounds_the_backlog(tmp_path):
    """With max_backlog, a producer faster than the writer never gets more than that far ahead."""
    path = tmp_path / "recording.mcap"
    limit = 200
    n = 3000
    vals = [float(i) for i in range(60)]
    with RunRecorder(path, {}, tuple(f"v{i}_m" for i in range(60)), max_backlog=limit) as rec:
        for k in range(n):  # as fast as Python goes: faster than the writer
            rec.tick(k, k * 1000, k * 1000, 0, False)
            rec.truth(k, k * 1e-3, vals)
            for _ in range(6):
                rec.frame(k * 1000, "tx", 0x110, False, 8, bytes(8), None, None)
    r = read_recording(path)
    assert r.truth.n_rows == n and r.frames.n_rows == 6 * n
    assert r.recorder_stats["max_queue_backlog"] <= limit + 8 + 16


FORMAT2_FILE = Path(__file__).parent / "data" / "recording_format2_dbc.mcap"


def test_frames_are_binary_batches_now_and_a_format_2_file_of_json_batches_reads_the_same(tmp_path):
    """Format 3 writes /can/frames as binary column batches (frame_signals='dbc'); the same calls recorded by the
    format-2 writer (JSON batches, tests/data/recording_format2_dbc.mcap) read back frame for frame alike."""
    from mcap.reader import make_reader

    from hil_shared.protocol.codec import default_protocol

    proto = default_protocol()
    path = tmp_path / "recording.mcap"
    with RunRecorder(path, {"mode": "lockstep", "period_s": 1e-3}, ("force_N",), frame_signals="dbc") as rec:
        for k in range(5):  # the calls that made the format-2 file
            good = proto.encode("ForceSetpoint", {"ForceRef": 100.0 + k, "Step": k}, k)
            rec.tick(k, k * 1_000_000, k * 1_000_000 + 50, 0, False)
            rec.frame(k * 1_000_000 + 10, "tx", 0x112, False, 8, good, "ForceSetpoint", None, "ok")
            rec.frame(k * 1_000_000 + 20, "rx", 0x112, False, 8, bytes([good[0] ^ 0xFF]) + good[1:],
                      "ForceSetpoint", None, "bad_crc")
            rec.frame(k * 1_000_000 + 30, "rx", 0x7AB, False, 2, bytes([1, k]), None, None, "unknown_id")
            rec.truth(k, k * 1e-3, [10.0 * k])
    encodings = {}
    for p in (path, FORMAT2_FILE):
        with open(p, "rb") as f:
            summary = make_reader(f).get_summary()
        (ch,) = [c for c in summary.channels.values() if c.topic == "/can/frames"]
        encodings[p] = (ch.message_encoding, summary.schemas[ch.schema_id].name)
    assert encodings == {path: ("ros1", "hil/CanFrames"), FORMAT2_FILE: ("json", "hil.CanFrames")}
    new, old = read_recording(path), read_recording(FORMAT2_FILE)
    assert old.metadata["schema_version"] == 2 and new.metadata["schema_version"] == 3
    assert new.frames.n_rows == old.frames.n_rows == 15
    for col in new.frames:
        if col != "wall_ns":
            assert new.frames[col].tolist() == old.frames[col].tolist(), col
    fr = new.frames
    assert sorted(fr["status"].tolist()) == ["bad_crc"] * 5 + ["ok"] * 5 + ["unknown_id"] * 5
    unknown = fr["status"] == "unknown_id"
    assert set(fr["name"][unknown].tolist()) == {None} and set(fr["name"][~unknown].tolist()) == {"ForceSetpoint"}
    assert sorted(fr["data"][unknown].tolist()) == [bytes([1, k]) for k in range(5)]
    assert sorted(s["ForceRef"] for s in fr["signals"][fr["status"] == "ok"]) == pytest.approx([100, 101, 102, 103, 104])


def test_a_damaged_frame_batch_is_a_recording_error():
    good = frame_batch.encode({"t_ns": [1, 2], "wall_ns": [3, 4], "step": [0, 0], "direction": ["tx", "rx"],
                               "arbitration_id": [0x112, 0x7AB], "is_extended": [False, True], "dlc": [8, 2],
                               "data_hex": ["00" * 8, "0102"], "name": ["ForceSetpoint", None],
                               "status": ["ok", "unknown_id"]})
    back = frame_batch.decode(good)
    assert back["name"] == ["ForceSetpoint", None] and back["data_hex"] == ["00" * 8, "0102"]
    assert back["is_extended"] == [False, True] and back["arbitration_id"] == [0x112, 0x7AB]
    with pytest.raises(ValueError, match="past the end"):
        frame_batch.decode(good[:-30])
    with pytest.raises(ValueError, match="one entry per frame"):  # a column one entry short
        frame_batch.decode(good[:4].replace(b"\x02", b"\x01", 1) + good[4:12] + good[12:])
    with pytest.raises(ValueError, match="after the last field"):
        frame_batch.decode(good + b"\0")

def test_frame_signals_from_the_dbc_are_decoded_by_the_writer(tmp_path):
    """frame_signals='dbc': the caller's signals are ignored; the writer decodes the raw bytes (ok frames only)."""
    from hil_shared.protocol.codec import default_protocol

    proto = default_protocol()
    good = proto.encode("ForceSetpoint", {"ForceRef": 123.45, "Step": 7}, 3)
    bad = bytes([good[0] ^ 0xFF]) + good[1:]
    path = tmp_path / "recording.mcap"
    with RunRecorder(path, {}, ("force_N",), frame_signals="dbc") as rec:
        rec.frame(10, "tx", 0x112, False, 8, good, "ForceSetpoint", {"ignored": True}, "ok")
        rec.frame(20, "rx", 0x112, False, 8, bad, "ForceSetpoint", None, "bad_crc")
        rec.frame(30, "rx", 0x7AB, False, 2, b"\x01\x02", None, None, "unknown_id")
    fr = read_recording(path).frames
    assert fr.n_rows == 3
    sig = fr["signals"][0]
    assert sig["ForceRef"] == pytest.approx(123.45) and sig["Step"] == 7 and sig["Counter"] == 3
    assert fr["signals"][1] is None and fr["signals"][2] is None
    assert list(fr["status"]) == ["ok", "bad_crc", "unknown_id"]
    assert list(fr["name"]) == ["ForceSetpoint", "ForceSetpoint", None]
    assert fr["data"][2] == b"\x01\x02" and list(fr["dlc"]) == [8, 8, 2]
    assert not (tmp_path / "recording.mcap.spool").exists()  # the writer removed its spool


# ---------------------------------------------------------------------------
# A real lockstep run, read with the plain ``mcap`` package: one time base, compressed chunks,
# one message per step on the per-step topics.

PER_STEP = ("/plant/truth", "/plant/sensors", "/plant/setpoint", "/plant/command", "/timing/tick", "/plant/error")
PERIOD_NS = 1_000_000


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    """``hil run --condition table1-1 --controller pid --duration 2`` (lockstep): the run directory."""
    out = tmp_path_factory.mktemp("lockstep_run")
    hil = Path(sys.executable).with_name("hil")
    proc = subprocess.run([str(hil), "run", "--condition", "table1-1", "--controller", "pid", "--duration", "2",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (run_dir,) = [p for p in out.iterdir() if (p / "recording.mcap").is_file()]
    return run_dir


def _mcap_messages(path: Path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(ch.topic, msg.log_time, msg.publish_time, msg.data)
                for _, ch, msg in reader.iter_messages(log_time_order=False)]
    return summary, msgs


def test_lockstep_run_every_topic_on_simulated_time(lockstep_run):
    """Every message's log_time is simulated time: step n at n*T, frames and events of step n in [nT, (n+1)T)."""
    import json

    summary, msgs = _mcap_messages(lockstep_run / "recording.mcap")
    steps_done = 2000
    end_ns = steps_done * PERIOD_NS + PERIOD_NS
    seen = set()
    for topic, log, pub, data in msgs:
        seen.add(topic)
        assert 0 <= log <= end_ns, (topic, log)  # wall times of the run (seconds, ~1e9+ ns) would fail here
        if topic in PER_STEP:
            step = int.from_bytes(data[:4], "little")
            assert log == step * PERIOD_NS, (topic, step, log)
        elif topic == "/can/frames":  # the emulator's writer decodes the frames itself: binary batches
            batch = frame_batch.decode(data)
            assert log == batch["t_ns"][0] and pub == batch["t_ns"][-1]
            for t, step, wall in zip(batch["t_ns"], batch["step"], batch["wall_ns"]):
                if step >= 0:
                    assert step * PERIOD_NS <= t < (step + 1) * PERIOD_NS, (t, step)
                else:
                    assert 0 <= t < PERIOD_NS  # start-up handshake, before step 0: the message offsets only
                assert wall > 0
        elif topic == "/events":
            ev = json.loads(data)
            assert log == ev["t_ns"] and "wall_ns" in ev
    assert set(PER_STEP) | {"/can/frames", "/events", "/run/metadata", "/run/summary"} <= seen
    # the DUT's answer to step n is recorded inside step n, after the plant's frames of step n
    rec = read_recording(lockstep_run / "recording.mcap")
    fr = rec.frames
    cmd = (fr["name"] == "DutCommand") & (fr["status"] == "ok")
    assert int(cmd.sum()) == steps_done
    echo = np.array([s["StepEcho"] for s in fr["signals"][cmd]])
    np.testing.assert_array_equal(echo, fr["step"][cmd] % 1024)
    sent = (fr["name"] == "ForceSetpoint") & (fr["step"] >= 0)
    first_cmd_t = fr["t_ns"][cmd][:100]
    first_sp_t = fr["t_ns"][sent][:100]
    assert np.all(first_sp_t <= first_cmd_t)
    assert rec.time_base == "simulated" and rec.metadata["mode"] == "lockstep"
    np.testing.assert_array_equal(rec.truth["log_ns"], rec.truth["step"] * PERIOD_NS)


def test_lockstep_run_chunks_are_compressed(lockstep_run):
    summary, _ = _mcap_messages(lockstep_run / "recording.mcap")
    assert summary.chunk_indexes
    for ci in summary.chunk_indexes:
        assert ci.compression == "zstd"
        assert ci.compressed_size < ci.uncompressed_size
    packed = sum(ci.compressed_size for ci in summary.chunk_indexes)
    raw = sum(ci.uncompressed_size for ci in summary.chunk_indexes)
    assert packed < 0.6 * raw, (packed, raw)
    assert any(a.name == "pcds.dbc" for a in summary.attachment_indexes)  # frames decode without our code


def test_lockstep_run_plotted_signals_are_one_message_per_step(lockstep_run):
    """What a person plots (force ref and force, pressures, x_L, commands, sensor voltages) is a 1 kHz series."""
    from hil_shared.recording.topics import parse_ros1_schema

    summary, msgs = _mcap_messages(lockstep_run / "recording.mcap")
    channels = {c.topic: c for c in summary.channels.values()}
    plotted = {"/plant/setpoint": ("force_ref_N", "x_L_ref_m"),
               "/plant/truth": ("force_N", "p1_Pa", "p2_Pa", "load_position_m"),
               "/plant/command": ("drive_V", "valve1_V", "valve2_V"),
               "/plant/sensors": ("p1_mV", "p2_mV", "xL_mV")}
    for topic, fields in plotted.items():
        ch = channels[topic]
        schema = summary.schemas[ch.schema_id]
        dtype = parse_ros1_schema(schema.data.decode())
        assert set(fields) <= set(dtype.names), topic
        logs = [log for t, log, _, data in msgs if t == topic]
        sizes = {len(data) for t, _, _, data in msgs if t == topic}
        assert sizes == {dtype.itemsize}, topic  # one fixed-layout sample per message
        assert summary.statistics.channel_message_counts[ch.id] == len(logs) >= 2000, topic
        np.testing.assert_array_equal(np.diff(np.sort(logs))[:1999], PERIOD_NS)
    rec = read_recording(lockstep_run / "recording.mcap")
    assert rec.truth.n_rows == rec.setpoint.n_rows == rec.command.n_rows == 2000
    assert np.ptp(rec.setpoint["force_ref_N"]) > 500.0 and np.ptp(rec.truth["force_N"]) > 500.0


def test_independent_ros1_decoder_reads_the_per_step_topics(tmp_path):
    """The ROS 1 decoder of the mcap project (what Foxglove and the mcap CLI speak) decodes our messages."""
    mcap_ros1 = pytest.importorskip("mcap_ros1.decoder", reason="pip install mcap-ros1-support to run this")
    from mcap.reader import make_reader

    path = tmp_path / "recording.mcap"
    _write_all(path, n=30)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_ros1.DecoderFactory()])
        got = [(ch.topic, msg.log_time, m) for _, ch, msg, m in
               reader.iter_decoded_messages(topics=["/plant/truth", "/plant/command"])]
    truth = [m for t, _, m in got if t == "/plant/truth"]
    assert [m.step for m in truth] == list(range(30))
    assert [m.force_N for m in truth] == [expected_truth(k)[0] for k in range(30)]
    cmd = [m for t, _, m in got if t == "/plant/command"]
    assert cmd[0].answered_step == -1 and cmd[5].answered_step == 4 and cmd[5].latency_us == 205.0


def test_independent_ros1_decoder_reads_the_binary_frame_batches(tmp_path):
    """The same decoder reads /can/frames of format 3 from its ros1msg schema: the columns our reader returns."""
    mcap_ros1 = pytest.importorskip("mcap_ros1.decoder", reason="pip install mcap-ros1-support to run this")
    from mcap.reader import make_reader

    from hil_shared.protocol.codec import default_protocol

    proto = default_protocol()
    path = tmp_path / "recording.mcap"
    with RunRecorder(path, {"mode": "lockstep", "period_s": 1e-3}, ("force_N",), frame_signals="dbc") as rec:
        for k in range(20):
            rec.tick(k, k * 1_000_000, k * 1_000_000 + 5, 0, False)
            rec.frame(k * 1_000_000 + 10, "tx", 0x112, False, 8,
                      proto.encode("ForceSetpoint", {"ForceRef": float(k), "Step": k}, k), "ForceSetpoint", None, "ok")
            rec.frame(k * 1_000_000 + 20, "rx", 0x7AB, False, 3, bytes([k, 1, 2]), None, None, "unknown_id")
            rec.truth(k, k * 1e-3, [float(k)])
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_ros1.DecoderFactory()])
        batches = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/can/frames"])]
    fr = read_recording(path).frames
    assert sum(len(b.t_ns) for b in batches) == fr.n_rows == 40
    assert [t for b in batches for t in b.t_ns] == fr["t_ns"].tolist()
    assert [int(i) for b in batches for i in b.arbitration_id] == fr["arbitration_id"].tolist()
    assert [b.strings[i] for b in batches for i in b.status] == fr["status"].tolist()
    data = b"".join(bytes(b.data) for b in batches)
    assert data == b"".join(fr["data"].tolist())

def test_close_is_bounded_when_the_writer_gets_no_cpu(tmp_path):
    """A writer that cannot run (SIGSTOP: what a starved writer looks like) makes close() give up at its bound,
    report it, and leave the writer to finish the file on its own: nothing is lost."""
    path = tmp_path / "recording.mcap"
    rec = RunRecorder(path, {"mode": "lockstep", "period_s": 1e-3}, TRUTH_NAMES, close_timeout_s=0.5)
    for k in range(500):
        rec.tick(k, k * 1_000_000, k * 1000, 0, False)
        rec.sample(k, k * 1e-3, np.array(expected_truth(k)), 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    os.kill(rec.writer_pid, signal.SIGSTOP)
    try:
        with pytest.raises(RecordingError, match="still writing after close_timeout_s = 0.5 s"):
            rec.close({"ok": True})
        info = rec.stats["close"]
        assert info["timed_out"] is True and info["bound_s"] == 0.5 and info["close_s"] >= 0.5
    finally:
        os.kill(rec.writer_pid, signal.SIGCONT)
    deadline = time.monotonic() + 60
    while rec._proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    r = read_recording(path)
    assert not r.truncated and r.truth.n_rows == 500 and r.summary == {"ok": True}
    rec.close()  # a second close does nothing


def test_close_reports_its_duration_and_the_writer_takes_its_priority_back(tmp_path):
    """In realtime the writer runs nice'd; when close() begins it asks for the caller's priority back."""
    path = tmp_path / "recording.mcap"
    with RunRecorder(path, {"mode": "realtime", "period_s": 1e-3}, TRUTH_NAMES) as rec:
        assert os.getpriority(os.PRIO_PROCESS, rec.writer_pid) >= 0
        for k in range(200):
            rec.tick(k, k * 1_000_000, k * 1_000_000 + 5, 5, False)
            rec.sample(k, k * 1e-3, np.array(expected_truth(k)), 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    st = rec.stats
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert st["writer_nice_run"] == max(base, 19)
    if base >= 19:
        assert st["writer_priority_at_close"] == "unchanged"
    elif os.geteuid() == 0:  # privileged: the way back is always allowed
        assert st["writer_priority_at_close"] == f"restored to nice {base}"
    else:
        assert st["writer_priority_at_close"].startswith(("restored", "kept"))
    assert st["close"]["timed_out"] is False and st["close"]["close_s"] > 0
    assert st["writer_cpu_s"] > 0


def test_lockstep_run_has_a_decoded_channel_per_dbc_message_matching_the_applied_commands(lockstep_run):
    """Read with the mcap project's own ROS 1 decoder: /can/DutCommand.DriveCmd is what the plant applied."""
    import cantools
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    from hil_shared.protocol.codec import DEFAULT_DBC

    db = cantools.database.load_file(str(DEFAULT_DBC))
    decoded: dict[str, list] = {}
    command_V: dict[int, float] = {}
    with open(lockstep_run / "recording.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = {ch.topic for ch in reader.get_summary().channels.values()}
        assert {f"/can/{m.name}" for m in db.messages} <= topics
        assert "/can/frames" in topics  # the raw frames stay beside them
        for _, channel, message, ros in reader.iter_decoded_messages(topics=["/can/DutCommand", "/plant/command"]):
            if channel.topic == "/plant/command":
                command_V[ros.step] = ros.drive_V
            else:
                decoded.setdefault(channel.topic, []).append((message.log_time, ros))
    cmds = decoded["/can/DutCommand"]
    assert len(cmds) == 2000
    for log_ns, ros in cmds:
        assert ros.step * PERIOD_NS <= log_ns < (ros.step + 1) * PERIOD_NS
        assert ros.DriveCmd * 1e-3 == pytest.approx(command_V[ros.step], abs=1e-9), ros.step
    assert len({round(r.DriveCmd) for _, r in cmds}) > 50  # the commands move: not a constant compared to itself
    rec = read_recording(lockstep_run / "recording.mcap")
    assert set(rec.decoded) == {m.name for m in db.messages}
    assert rec.decoded["PlantAnalog"].n_rows == 2000
    np.testing.assert_array_equal(rec.decoded["DutCommand"]["Valve1Cmd"] * 1e-3, rec.command["valve1_V"])


def test_shipped_foxglove_layout_parses_and_plots_only_fields_of_a_real_recording(lockstep_run):
    import json

    from mcap.reader import make_reader

    from hil_shared.recording import foxglove
    from hil_shared.recording.topics import parse_ros1_schema

    shipped = json.loads(foxglove.LAYOUT_FILE.read_text())
    assert shipped == foxglove.layout()  # the file is the generator's output (python -m hil_shared.recording.foxglove)
    assert set(shipped["configById"]) >= set(foxglove.PLOTS) | set(foxglove.RAW)

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert sorted(panels(shipped["layout"])) == sorted(shipped["configById"])  # every panel placed once
    with open(lockstep_run / "recording.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        fixed = schema.encoding == "ros1msg" and schema.name != frame_batch.SCHEMA_NAME
        fields[ch.topic] = set(parse_ros1_schema(schema.data.decode()).names) if fixed else None
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    for path in foxglove.plotted_paths():
        topic, field = path.split(".")
        assert field in fields[topic], path
        assert counts[topic] >= 2000, path  # one message per sample: a line, not a point
    for topic in foxglove.RAW.values():
        assert topic in fields
