"""The emulator's loop against scripted DUTs, in this process on python-can's virtual bus (no processes).

Same code as a real run (session, loop, link, codec, the DUT runtime's node and
loop); the DUT is a shipped test double (:mod:`dut_adapters.launch.doubles`) running in a
thread.  What only separate processes can show lives in ``test_emulator_run.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from dut_adapters.launch.doubles import ConstantFirmware, DoubleOptions, ScriptedNode
from hil.inprocess import run_inprocess
from hil_shared.recording import read_recording


def _double(**script):
    o = DoubleOptions(**script)

    def node(fw, opts, proto, send):
        return ScriptedNode(fw, opts, proto, send, o)
    return ConstantFirmware(o), node


def _run(tmp_path, condition="table1-1", name="run", **kw):
    script = {k: kw.pop(k) for k in list(kw) if k in DoubleOptions.__dataclass_fields__}
    fw, node = _double(**script)
    return run_inprocess(condition, fw, node_factory=node, run_dir=tmp_path / name, **kw)


def test_lockstep_answers_every_step_and_both_sides_count_the_same_frames(tmp_path):
    r = _run(tmp_path, duration_s=0.5, drive=1.0, valve1=0.5)
    s = r.summary
    assert r.exit_code == 0 and s.ok and s.steps.planned == s.steps.done == s.steps.answered == 500
    plant = s.frames["by_message"]
    dut = r.dut_report["frames"]["by_message"]
    for name in ("PlantAnalog", "PlantMotion", "ForceSetpoint"):
        assert plant[name]["sent"] == dut[name]["received"] == 500, name
    assert plant["DutCommand"]["received"] == dut["DutCommand"]["sent"] == 500
    assert s.frames["lost"] == 0 and r.dut_report["frames"]["lost"] == 0
    assert r.dut_report["exit_reason"] == "plant_finished"
    cmd = read_recording(r.run_dir / "recording.mcap").command
    assert np.all(cmd["drive_V"][1:] == pytest.approx(1.0)) and np.all(cmd["valve1_V"][1:] == pytest.approx(0.5))


def test_a_dut_that_stops_answering_is_safe_stopped_at_that_step_and_reported_alive(tmp_path):
    r = _run(tmp_path, duration_s=1.0, lockstep_timeout_s=0.5, drive=1.0, silent_after=100)
    s = r.summary
    assert r.exit_code == 3 and not s.ok
    assert s.safe_stop.reason == "command_timeout" and s.safe_stop.step == 100
    assert s.safe_stop.t_s == pytest.approx(0.1) and s.safe_stop.dut_alive is True
    assert s.steps.done == 100 and s.final_commands_V == {"drive_V": 0.0, "valve1_V": 0.0, "valve2_V": 0.0}
    assert r.dut_report["plant"]["state"] == "safe_stop"
    rec = read_recording(r.run_dir / "recording.mcap")
    after = rec.command["step"] >= 100
    assert np.count_nonzero(after) > 0 and np.all(rec.command["drive_V"][after] == 0.0)
    assert any(e["kind"] == "safe_stop" for e in rec.events)


def test_without_a_dut_the_startup_timeout_says_nothing_was_heard(tmp_path):
    r = run_inprocess("table1-1", None, run_dir=tmp_path / "run", startup_timeout_s=0.3)
    s = r.summary
    assert r.exit_code == 3 and s.safe_stop.reason == "startup_timeout" and s.steps.done == 0
    assert "nothing at all was heard on the bus" in s.safe_stop.text
    assert s.frames["by_message"]["PlantStatus"]["sent"] >= 1
    assert not read_recording(r.run_dir / "recording.mcap").truncated


def test_a_dut_that_never_gets_ready_is_named_by_its_heartbeat_state(tmp_path):
    r = _run(tmp_path, startup_timeout_s=0.5, record=False, no_ready=True)
    assert r.summary.safe_stop.reason == "startup_timeout"
    assert "heartbeat says init, never ready" in r.summary.safe_stop.text


def test_a_fault_heartbeat_stops_the_run(tmp_path):
    r = _run(tmp_path, duration_s=2.0, record=False, fault_at=50)
    s = r.summary
    assert r.exit_code == 3 and s.safe_stop.reason == "dut_fault" and 50 <= s.safe_stop.step < 2000
    assert any(e["kind"] == "dut_state" and e["to"] == "fault" for e in s.events)


def test_a_lost_heartbeat_stops_the_run(tmp_path):
    r = _run(tmp_path, duration_s=60.0, heartbeat_timeout_s=0.4, record=False, heartbeat_stop_after=100)
    s = r.summary
    assert s.safe_stop.reason == "heartbeat_timeout" and 100 <= s.safe_stop.step < 60000
    assert "no DutHeartbeat for" in s.safe_stop.text


def test_a_scheduled_actuator_fault_is_applied_at_its_step(tmp_path):
    r = _run(tmp_path, duration_s=0.3, record=False,
             faults=[{"at_s": 0.1, "valve1_stuck_at": 0.5}, {"at_s": 0.2}])
    assert r.exit_code == 0
    faults = [e for e in r.summary.events if e["kind"] == "fault"]
    assert [(f["step"], f["set"]) for f in faults] == [(100, {"valve1_stuck_at": 0.5}), (200, {})]


def test_lockstep_runs_with_the_same_seed_are_identical(tmp_path):
    traces = []
    for name in ("a", "b"):
        r = _run(tmp_path, "table3-1", name=name, duration_s=0.4, seed=7, kp=0.002)
        assert r.exit_code == 0
        rec = read_recording(r.run_dir / "recording.mcap")
        traces.append((rec.truth["force_N"], rec.sensors["p1_mV"], rec.command["drive_V"], r.summary.force_error))
    (fa, pa, da, ea), (fb, pb, db, eb) = traces
    assert len(fa) == 400
    assert np.array_equal(fa, fb) and np.array_equal(pa, pb) and np.array_equal(da, db) and ea == eb
    assert np.ptp(da) > 0  # the P loop acted on the sensor values


def test_actuation_delay_applies_the_command_d_steps_later(tmp_path):
    r = _run(tmp_path, duration_s=0.1, actuation_delay_steps=3, drive=2.0)
    cmd = read_recording(r.run_dir / "recording.mcap").command
    assert np.all(cmd["drive_V"][:3] == 0.0) and np.all(cmd["drive_V"][3:] == pytest.approx(2.0))
    assert r.summary.timing.actuation_delay_steps == 3


def test_the_recorded_force_error_agrees_with_the_summary(tmp_path):
    r = _run(tmp_path, duration_s=1.5, kp=0.002)
    from hil_shared.metrics import force_error_stats

    rec = read_recording(r.run_dir / "recording.mcap")
    assert rec.truth.n_rows == rec.command.n_rows == rec.setpoint.n_rows == 1500
    fe = force_error_stats(rec.setpoint["t_s"], rec.setpoint["force_ref_N"], rec.truth["force_N"], 1.0)
    assert fe["max_N"] == pytest.approx(r.summary.force_error.max_N)
