"""reports.rerun_view: .rrd made from a synthetic recording, checked with rerun's own CLI."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from hil_shared.errors import RecordingError
from plant_emulator.recording import RunRecorder
from reports.rerun_view import make_rrd, pick_truth_columns, view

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
                   "/sensors/p1_mV", "/truth/v_p_m_s"):
        assert rows.get(entity) == N, (entity, rows.get(entity))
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
