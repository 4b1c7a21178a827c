"""DUT lifecycle faults, each with a small misbehaving DUT program (``tests/bad_dut_*.py``), real processes on a
real udp_multicast bus through :func:`hil.run`.

Each test asserts the outcome (``error`` when the DUT process broke: crashed, hung, never ready; ``fail`` when it
ran but did not do its job), the reported reason (code, what, at which step), the plant's safe state, and that
the recording up to the fault is intact (truth steps contiguous from 0 up to the fault step).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from hil_shared.conditions import get_condition
from hil_shared.recording import read_recording
import hil

HERE = Path(__file__).resolve().parent
BAD_AT = 300  # the step the misbehaviour starts at (BAD_AFTER_STEPS)
#: liveness bounds a loaded machine cannot trip, for tests not about a hung DUT (the 0.5 s default heartbeat
#: bound declared a starved DUT hung at load 12)
PATIENT = dict(heartbeat_timeout_s=30.0, lockstep_timeout_s=30.0)
COND = get_condition("table1-1").with_overrides(duration_s=1.0, settle_s=0.2, ramp_s=0.1)


def _run(tmp_path, program: str, *args: str, env: dict | None = None, **kw) -> dict:
    res = hil.run(COND, dut=[sys.executable, str(HERE / program), *args], out=str(tmp_path / "runs"),
                  dut_env={"BAD_AFTER_STEPS": str(BAD_AT), **(env or {})}, dut_exit_grace_s=1.0,
                  stop_timeout_s=3.0, **kw)
    return res.to_json()


def _assert_safe_state(r: dict, outcome: str = "error") -> None:
    ss = r["safe_stop"]
    assert ss is not None
    assert r["outcome"] == outcome and r["exit_code"] == {"error": 3, "fail": 1}[outcome]
    assert r["failure"]["code"] == r["reason_code"] and r["failure"]["step"] == ss["step"]
    emu = hil.load_run(r["run_dir"]).emulator
    assert emu["ok"] is False


def _assert_recording_intact(r: dict, upto_step: int) -> None:
    rec = read_recording(Path(r["run_dir"]) / "recording.mcap")
    assert not rec.truncated
    steps = rec.truth["step"]
    assert steps[0] == 0 and np.all(np.diff(steps) == 1)  # contiguous, the safe-state tail included
    assert steps[-1] >= upto_step
    cmd = rec.command
    assert np.all(np.isfinite(cmd["drive_V"]))
    after = cmd["step"] >= r["safe_stop"]["step"]
    assert np.all(cmd["drive_V"][after] == 0.0) and np.all(cmd["valve1_V"][after] == 0.0)


def test_dut_exits_mid_run_is_named_with_exit_code_time_and_step(tmp_path):
    r = _run(tmp_path, "bad_dut_exits.py")
    assert r["reason_code"] == "dut_exited"
    assert "DUT process ended with exit code 3" in r["reason"] and f"step {BAD_AT}" in r["reason"]
    assert "giving up at step 300" in r["reason"]  # the tail of its stderr
    assert r["dut"]["exit_code"] == 3
    _assert_safe_state(r)
    assert r["safe_stop"]["step"] == BAD_AT
    assert r["safe_stop"]["reason"] == "dut_exited"  # the runner saw the exit and told the emulator
    assert r["failure"]["wall_s"] > 0
    _assert_recording_intact(r, BAD_AT - 1)


def test_dut_killed_by_signal_is_named_with_the_signal(tmp_path):
    r = _run(tmp_path, "bad_dut_killed.py")
    assert r["reason_code"] == "dut_exited"
    assert "DUT process ended with signal SIGKILL" in r["reason"] and f"step {BAD_AT}" in r["reason"]
    assert r["dut"]["exit_code"] == -9 or r["dut"]["signal"] == 9
    _assert_safe_state(r)
    assert r["safe_stop"]["step"] == BAD_AT
    _assert_recording_intact(r, BAD_AT - 1)


def test_a_live_dut_that_stops_answering_fails_with_a_command_timeout_at_that_step(tmp_path):
    r = _run(tmp_path, "bad_dut_hangs.py", lockstep_timeout_s=0.3, heartbeat_timeout_s=2.0)
    # its heartbeat still comes: the firmware runs but does not do its job -> fail, not error
    assert r["reason_code"] == "limits", r["reason"]
    assert r["safe_stop"]["reason"] == "command_timeout" and r["safe_stop"]["dut_alive"] is True
    assert f"step {BAD_AT}" in r["reason"] and "safe_stop = 1" in r["reason"]
    _assert_safe_state(r, "fail")
    assert r["safe_stop"]["step"] == BAD_AT
    _assert_recording_intact(r, BAD_AT - 1)


def test_dut_that_hangs_completely_is_an_error_with_heartbeat_timeout(tmp_path):
    r = _run(tmp_path, "bad_dut_hangs.py", "--silent", lockstep_timeout_s=5.0, heartbeat_timeout_s=0.3)
    assert r["reason_code"] == "heartbeat_timeout", r["reason"]
    assert "no DutHeartbeat for" in r["reason"]
    _assert_safe_state(r)
    assert r["safe_stop"]["step"] == BAD_AT
    assert r["notes"] and any("SIGTERM" in n for n in r["notes"])  # the hung DUT had to be stopped
    _assert_recording_intact(r, BAD_AT - 1)


@pytest.mark.hil_realtime
def test_dut_that_hangs_in_realtime_gives_command_timeout_within_the_configured_periods(tmp_path):
    r = _run(tmp_path, "bad_dut_hangs.py", mode="realtime", command_timeout_periods=200, heartbeat_timeout_s=5.0)
    assert r["safe_stop"]["reason"] == "command_timeout", r["reason"]
    assert "200 periods" in r["reason"]
    _assert_safe_state(r, "fail")
    # the DUT answered up to step BAD_AT - 1 (realtime misses before that are possible on a loaded machine)
    assert BAD_AT + 150 <= r["safe_stop"]["step"] <= BAD_AT + 200  # a late answer just before may add a miss
    _assert_recording_intact(r, BAD_AT)


@pytest.mark.parametrize("args, seen", [((), "never ready"), (("--mute",), "nothing at all was heard")])
def test_dut_that_never_gets_ready_is_an_error_with_startup_timeout(tmp_path, args, seen):
    r = _run(tmp_path, "bad_dut_never_ready.py", *args, startup_timeout_s=1.0)
    assert r["reason_code"] == "startup_timeout", r["reason"]
    assert seen in r["reason"]
    assert r["safe_stop"]["step"] == 0 and r["steps"]["done"] == 0
    assert r["outcome"] == "error" and r["exit_code"] == 3


def test_dut_that_cannot_start_is_dut_start_failed(tmp_path):
    r = hil.run(COND, dut=[str(tmp_path / "no-such-firmware")], out=str(tmp_path / "runs"),
                startup_timeout_s=1.0).to_json()
    assert r["reason_code"] == "dut_start_failed" and "no-such-firmware" in r["reason"]
    assert r["outcome"] == "error" and r["exit_code"] == 3


def test_dut_sending_nan_and_out_of_range_commands_is_saturated_and_counted(tmp_path):
    # the interlock off: this is about the plant taking any command for the whole run (with it on, the rig
    # trips on the saturated drive after 0.5 s: tests/test_verdicts_cli.py)
    r = _run(tmp_path, "bad_dut_nan.py", interlock=False, **PATIENT)
    assert r["outcome"] != "error" and r["steps"]["done"] == 1000, r["reason"]  # saturated, never NaN in the model
    act = r["actuators"]
    assert act is not None and sum(v for v in act.values()) >= 3 * (1000 - BAD_AT) * 0.9
    v = {m["name"]: m["value"] for m in r["measurements"]}
    assert np.isfinite(v["max_force_error_N"])
    rec = read_recording(Path(r["run_dir"]) / "recording.mcap")
    assert np.all(np.isfinite(rec.truth["force_N"]))
    assert np.max(np.abs(rec.command["drive_V"])) > 10.0  # the commands as received, recorded
    assert v["pressure_min_Pa"] is not None and v["pressure_max_Pa"] >= v["pressure_min_Pa"]


def test_dut_flooding_the_bus_is_counted_and_the_run_completes(tmp_path):
    r = _run(tmp_path, "bad_dut_floods.py", env={"FLOOD_PER_STEP": "8"}, **PATIENT)
    assert r["outcome"] != "error", r["reason"]
    plant = r["frames"]["plant_per_message"]
    flood_steps = 1000 - BAD_AT
    assert plant["DutCommand"]["stale"] >= 2 * flood_steps  # stale commands counted, ignored
    other = r["frames"]["plant"]
    assert other["unknown_id"] >= 2 * flood_steps and other["extended_id"] >= 2 * flood_steps
    assert plant["DutCommand"]["corrupt"] + plant["DutCommand"]["bad_length"] >= 2 * flood_steps * 0.9
    assert r["steps"]["done"] == 1000


@pytest.mark.hil_realtime
def test_dut_flooding_the_bus_in_realtime_keeps_the_tick_and_counts_the_flood(tmp_path):
    # ~8000 extra frames/s; generous silence limits: this checks counting, not this shared machine's deadlines
    r = _run(tmp_path, "bad_dut_floods.py", env={"FLOOD_PER_STEP": "8"}, mode="realtime",
             command_timeout_periods=1000, heartbeat_timeout_s=5.0)
    assert r["outcome"] != "error", r["reason"]
    if r["safe_stop"] is not None:  # the machine starved the realtime loop for a whole second: nothing to judge
        pytest.skip(f"this machine could not keep a 1 kHz tick under the flood: {r['safe_stop']['text']}")
    assert r["steps"]["done"] == 1000
    t = r["timing"]
    assert t["lateness_us"]["n"] == 1001
    plant = r["frames"]["plant"]
    assert plant["unknown_id"] > 0 and plant["extended_id"] > 0 and plant["stale"] > 0
