"""hil_reports.rerun_view: .rrd made from a synthetic recording (checked with rerun's own CLI) and from a real
lockstep run (read back with rerun's own reader, ``rerun.chunk.RrdReader``: every channel, its time range, its
extremes, and the file's size per simulated second)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import hil
from hil_shared.errors import RecordingError
from hil_shared.recording import read_recording
from hil_shared.rundir import RunDir
from plant_emulator.recording import RunRecorder
from hil_reports.rerun_view import ENVELOPE_STEPS, envelope_rows, make_rrd, pick_truth_columns, view

RERUN = str(Path(sys.executable).with_name("rerun"))
N = 1500
TRUTH = ("force_N", "p1_Pa", "p2_Pa", "x_p_m", "v_p_m_s", "x_L_m")


def _synthetic_run(run_dir: Path, n: int = N, close: bool = True) -> None:
    rec = RunRecorder(run_dir / "recording.mcap",
                      {"condition": "table1-1", "controller": "pid", "mode": "lockstep", "period_s": 1e-3},
                      TRUTH)
    for k in range(n):
        t = k * 1e-3
        t_ns = k * 1_000_000
        rec.tick(k, t_ns, t_ns + 3000, 3000, k == 700)
        rec.frame(t_ns + 100, "tx", 0x110, False, 8, bytes(8), "Sensors", None)
        rec.frame(t_ns + 400, "rx", 0x210, False, 8, bytes(8), "Command", None,
                  "bad_crc" if k in (100, 900) else "ok")
        f_ref = 1000.0 * np.sin(np.pi * t)
        rec.truth(k, t, [f_ref - 50.0, 5e5 + f_ref, 5e5, 0.001 * t, 0.001, 0.008 * np.sin(2 * np.pi * t)])
        rec.sensors(k, t, 1000.0, 1000.0, 500.0, 2500.0, 10.0)
        rec.setpoint(k, t, f_ref, 0.008 * np.sin(2 * np.pi * t))
        rec.command(k, t, 0.5, 0.1, -0.1, k, 300.0)
        if k in (0, 1200):
            rec.event(t_ns, "safe_stop" if k else "dut_state", {"k": k})
    if close:
        rec.close({"ok": True})


def _rows_per_entity(rrd: Path) -> dict[str, int]:
    out = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    rows: dict[str, int] = defaultdict(int)
    for m in re.finditer(r"with (\d+) rows .*? - (\S+) - data columns: \[([^\]]*)\]", out):
        if "Scalars:scalars" in m.group(3) or "TextLog:text" in m.group(3):
            rows[m.group(2)] += int(m.group(1))
    return dict(rows)


def test_make_rrd_verifies_and_has_entities_and_rows(tmp_path):
    _synthetic_run(tmp_path)
    rrd = make_rrd(tmp_path)
    assert rrd == tmp_path / "recording.rrd" and rrd.is_file()
    verify = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    rows = _rows_per_entity(rrd)
    for entity in ("/force/ref", "/force/actual", "/force/error", "/pressure/p1", "/pressure/p2",
                   "/position/x_p", "/position/x_L", "/position/x_L_ref", "/command/drive_V",
                   "/command/valve1_V", "/command/valve2_V", "/timing/lateness_us",
                   "/sensors/p1_mV"):
        assert rows.get(entity) == N, (entity, rows.get(entity))
    # the other plant states as envelopes: the constant v_p is one row per bucket and the last row
    assert rows["/truth/v_p_m_s"] == N // ENVELOPE_STEPS + 1
    assert make_rrd(tmp_path, tmp_path / "every.rrd", envelope_steps=None) == tmp_path / "every.rrd"
    assert _rows_per_entity(tmp_path / "every.rrd")["/truth/v_p_m_s"] == N
    assert rows["/events"] == 2
    assert rows["/can/anomalies"] == 2
    # the blueprint went into the file too
    out = subprocess.run([RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, check=True).stdout
    assert "BlueprintActivationCommand" in out and "ViewBlueprint" in out


def test_truncated_recording_converts_and_says_so(tmp_path):
    _synthetic_run(tmp_path, n=600)
    data = (tmp_path / "recording.mcap").read_bytes()
    (tmp_path / "recording.mcap").write_bytes(data[: len(data) * 2 // 3])
    rrd = make_rrd(tmp_path)
    rows = _rows_per_entity(rrd)
    assert 0 < rows["/force/actual"] < 600
    assert rows["/events"] == 2  # one event + the truncation note


def test_missing_recording_is_a_recording_error(tmp_path):
    with pytest.raises(RecordingError, match="no recording.mcap"):
        make_rrd(tmp_path)


def test_view_without_display_prints_command(tmp_path, capsys):
    _synthetic_run(tmp_path, n=100)
    rrd = view(tmp_path, open_viewer=False)
    out = capsys.readouterr().out
    assert f"rerun {rrd}" in out


def test_pick_truth_columns():
    roles = pick_truth_columns(["F_N", "p1_Pa", "p2_Pa", "p1_ref_Pa", "x_p_m", "x_L_m", "v_L_m_s"])
    assert roles == {"force": "F_N", "p1": "p1_Pa", "p2": "p2_Pa", "p1_ref": "p1_ref_Pa",
                     "x_p": "x_p_m", "x_L": "x_L_m"}


def test_envelope_rows_keep_each_buckets_extremes_and_the_ends():
    steps = np.arange(10, 32)  # buckets of 10: steps 10-19, 20-29, 30-31
    values = np.zeros(22)
    values[[3, 8]] = (-2.0, 5.0)  # steps 13, 18
    values[[12, 14]] = (7.0, np.nan)  # steps 22, 24: NaN counts as the highest
    values[[20, 21]] = (1.0, 1.0)  # the last bucket is flat
    keep = envelope_rows(steps, values, 10)
    assert keep.tolist() == [0, 3, 8, 10, 14, 20, 21]
    assert envelope_rows(steps[:0], values[:0], 10).tolist() == []


def _series(rrd: Path) -> tuple[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], dict[str, dict]]:
    """``{entity: (step, time_ns, value)}`` of every time series in ``rrd`` and its recording properties,
    read with rerun's own reader."""
    from rerun.chunk import RrdReader

    parts: dict[str, list] = defaultdict(list)
    props: dict[str, dict] = {}
    for chunk in RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if chunk.entity_path.startswith("/__properties"):
            props[chunk.entity_path] = {n: rb.column(n).to_pylist()[0] for n in names if "RowId" not in n}
        elif "time" in names:
            value = ([v[0] for v in rb.column("Scalars:scalars").to_pylist()] if "Scalars:scalars" in names
                     else [np.nan] * chunk.num_rows)
            parts[chunk.entity_path].append((rb.column("step").to_numpy(), rb.column("time").cast("int64").to_numpy(),
                                             np.asarray(value, dtype=np.float64)))
    out = {}
    for entity, ps in parts.items():
        step, t, v = (np.concatenate(c) for c in zip(*ps))
        order = np.argsort(t, kind="stable")
        out[entity] = (step[order], t[order], v[order])
    return out, props


def test_rrd_of_a_real_run_is_under_2_MB_per_simulated_second_and_keeps_every_channel(tmp_path):
    res = hil.run("table1-1", dut="pid", duration_s=1.5, out=str(tmp_path), startup_timeout_s=120.0,
                  lockstep_timeout_s=60.0, heartbeat_timeout_s=60.0)
    assert res.outcome in ("pass", "fail"), res.reason
    rec = read_recording(RunDir(res.run_dir).recording)
    n = rec.truth.n_rows
    assert n == 1500
    rrd = make_rrd(res.run_dir)
    assert rrd.stat().st_size / rec.duration_s <= 2e6, rrd.stat().st_size
    series, props = _series(rrd)
    t0, t1 = int(rec.truth["log_ns"][0]), int(rec.truth["log_ns"][-1])
    every_step = {"/force/ref", "/force/actual", "/force/error", "/pressure/p1", "/pressure/p2", "/position/x_p",
                  "/position/x_L", "/position/x_L_ref", "/command/drive_V", "/command/valve1_V",
                  "/command/valve2_V", "/timing/lateness_us", "/timing/command_latency_us",
                  *(f"/sensors/{s}" for s in ("p1_mV", "p2_mV", "ptank_mV", "xL_mV", "motor_speed_rpm"))}
    for entity in every_step:
        step, t, _ = series[entity]
        assert len(step) == n and step.tolist() == rec.truth["step"].tolist(), entity
        assert (t[0], t[-1]) == (t0, t1), entity
    np.testing.assert_array_equal(series["/force/actual"][2], rec.truth["force_N"])
    used = set(pick_truth_columns(rec.truth_names).values())
    others = [name for name in rec.truth_names if name not in used]
    assert len(others) > 40
    for name in others:  # every other truth column: its whole time range, its extremes exactly, far fewer rows
        step, t, v = series[f"/truth/{name}"]
        col = rec.truth[name]
        assert (t[0], t[-1]) == (t0, t1), name
        assert (v.min(), v.max()) == (col.min(), col.max()), name
        assert len(v) <= 2 * n // ENVELOPE_STEPS + 2, name
    # every event is there, and the file says how it was downsampled
    assert len(series["/events"][0]) == len(rec.events) > 0
    assert props["/__properties/downsampling"]["envelope_steps"] == [ENVELOPE_STEPS]
