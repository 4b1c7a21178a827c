"""The emulator process against a tiny test DUT, both real processes on a real udp_multicast bus.

Only what needs separate processes and real sockets: the process boundary, the
realtime clock, signals, exit statuses.  The loop's logic (safe stops, start-up,
faults, determinism) is tested in this process on the virtual bus
(``test_emulator_inprocess.py``).  Every test gets its own bus (a unique ff11::
group and port).  No assertion depends on wall-clock time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil_shared.bus import BusConfig
from hil_shared.recording import read_recording

HERE = Path(__file__).resolve().parent
TEST_DUT = HERE / "emu_dut_simple.py"
PROC_TIMEOUT_S = 120


def _env(bus: BusConfig) -> dict:
    env = dict(os.environ)
    env.update(bus.to_env())
    return env


def run_pair(tmp_path: Path, emu_args: list[str], dut_args: list[str] | None = (), *, name: str = "run",
             terminate_emulator_after_s: float | None = None):
    """Run emulator (+ test DUT unless ``dut_args`` is None); returns (exit code, summary, dut report, run dir)."""
    bus = BusConfig().resolved()
    env = _env(bus)
    run_dir = tmp_path / name
    report = tmp_path / f"{name}-dut.json"
    emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--run-dir", str(run_dir), *emu_args],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    dut = None
    if dut_args is not None:
        dut = subprocess.Popen([sys.executable, str(TEST_DUT), "--report", str(report), *dut_args], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if terminate_emulator_after_s is not None:
            deadline = time.monotonic() + PROC_TIMEOUT_S
            # wait until the run has started (the DUT answered something), then SIGTERM the emulator
            while time.monotonic() < deadline and emu.poll() is None:
                line = emu.stdout.readline()
                if line.startswith("{") and json.loads(line).get("progress", 0) > 0:
                    break
            emu.send_signal(signal.SIGTERM)
        out, err = emu.communicate(timeout=PROC_TIMEOUT_S)
        if dut is not None:
            dut.wait(timeout=30)
    finally:
        for p in (emu, dut):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    summary_path = run_dir / "emulator.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    dut_report = json.loads(report.read_text()) if report.exists() else None
    return emu.returncode, summary, dut_report, run_dir, err


def test_lockstep_across_two_processes_answers_every_step_and_frame_counts_agree(tmp_path):
    code, s, dut, run_dir, err = run_pair(tmp_path, ["--condition", "table1-1", "--duration", "1.5"],
                                          ["--kp", "0.002"])
    assert code == 0, err
    N = 1500
    assert s["ok"] is True and s["steps"] == {"planned": N, "done": N, "answered": N}
    plant = s["frames"]["by_message"]
    for name in ("PlantAnalog", "PlantMotion", "ForceSetpoint"):
        assert plant[name]["sent"] == dut["received"][name]["received"] == N, name
        assert dut["received"][name]["lost"] == 0
    assert plant["DutCommand"]["received"] == dut["sent"]["DutCommand"] == N
    assert s["frames"]["lost"] == 0 and s["frames"]["own_echo"] > 0  # udp_multicast loops our frames back
    rec = read_recording(run_dir / "recording.mcap")
    assert not rec.truncated and rec.truth.n_rows == N
    assert int(np.count_nonzero(rec.frames["direction"] == "rx")) == plant["DutCommand"]["received"] + \
        plant["DutHeartbeat"]["received"]
    assert s["pid"] != os.getpid()


@pytest.mark.hil_realtime
def test_realtime_safe_stop_after_command_timeout_periods(tmp_path):
    code, s, dut, _, err = run_pair(
        tmp_path, ["--condition", "table1-1", "--duration", "2", "--mode", "realtime",
                   "--command-timeout-periods", "300", "--no-record"],
        ["--silent-after", "200"])
    # (300 periods, not the default 5: a Python DUT on a loaded 2-core machine can stall for a while)
    assert code == 3, err
    stop = s["safe_stop"]
    assert stop["reason"] == "command_timeout", stop
    # the DUT answered at most its first 200 steps (fewer if some answers came late, none at all on a
    # starved machine), then went silent: the stop comes at the 300th unanswered period in a row, so at
    # step 299 (nothing ever answered) to 499 (steps 0-199 answered)
    assert 299 <= stop["step"] <= 500 and "300 periods" in stop["text"]
    assert s["timing"]["missed_commands"] >= 300
    assert s["final_commands_V"] == {"drive_V": 0.0, "valve1_V": 0.0, "valve2_V": 0.0}


@pytest.mark.hil_realtime
def test_realtime_run_reports_sane_timing(tmp_path):
    code, s, dut, _, err = run_pair(tmp_path, ["--condition", "table1-1", "--duration", "2", "--mode", "realtime",
                                               "--command-timeout-periods", "1000"], ["--kp", "0.002"])
    stop = (s or {}).get("safe_stop") or {}
    if code == 3 and stop.get("reason") == "command_timeout":
        # the machine itself starved the DUT process for a whole second: no timing figure means anything then
        pytest.skip(f"this machine stalled the DUT for >= 1000 periods ({stop.get('text')}; load average "
                    f"{os.getloadavg()[0]:.1f})")
    assert code == 0, err
    assert s["mode"] == "realtime" and s["steps"]["done"] == 2000
    t = s["timing"]
    late = t["lateness_us"]
    assert late["n"] == 2001  # ticks 0..2000
    assert 0 <= late["p50"] <= late["p99"] <= late["p99_9"] <= late["max"]
    lat = t["command_latency_us"]
    assert lat["n"] == s["steps"]["answered"] == 2000 - t["missed_commands"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"]
    rt = t["realtime_measures"]
    assert set(rt) == {"applied", "skipped"}
    assert set(rt["applied"]) | set(rt["skipped"]) >= {"sched_fifo", "mlockall", "cpu_affinity", "gc"}
    assert s["realtime_factor"] > 0


def test_sigterm_is_a_safe_operator_stop_with_summary(tmp_path):
    code, s, _, run_dir, err = run_pair(tmp_path, ["--condition", "table1-1", "--duration", "30", "--progress"],
                                        [], terminate_emulator_after_s=0.0)
    assert code == 3, err
    assert s["safe_stop"]["reason"] == "operator_stop"
    assert 0 < s["steps"]["done"] < 30000
    assert not read_recording(run_dir / "recording.mcap").truncated


@pytest.mark.parametrize("args, needle", [
    (["--condition", "no-such-condition"], "no-such-condition"),
    (["--condition", "table1-1", "--plant-set", "pump.D_p=__import__('os')"], "not a number"),
])
def test_configuration_errors_exit_2_and_write_no_recording(tmp_path, args, needle):
    code, s, _, run_dir, err = run_pair(tmp_path, args, None)
    assert code == 2
    assert needle in err
    assert s["ok"] is False and s["error"]["code"] == "config_error"
    assert not (run_dir / "recording.mcap").exists()
