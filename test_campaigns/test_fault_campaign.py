"""Fault campaign: every injected fault kind against the DUT, asserting its reaction.

Each run is short (1 s of simulated time, lockstep), the fault starts at
``FAULT_AT_S`` (step 400).  The DUT is the reference DUT (PID) unless
``--hil-dut-cmd`` (or ``HIL_FAULT_DUT_CMD``) gives another argv (split like a shell would, but run
without one), so a team can run the same campaign against its own firmware::

    pytest test_campaigns/test_fault_campaign.py --hil-dut-cmd "./build/fw_host --x"
    HIL_FAULT_DUT_CMD="./build/fw_host --x" pytest test_campaigns/test_fault_campaign.py

The reaction asserted per fault (see docs/faults.md for the table): a fault the
DUT must detect ends the run in a safe stop with Reason ``dut_fault`` within a
stated number of steps, with the DUT's heartbeat FaultCode named; a fault it
must ride through completes the run with the fault counted (and the force error
grown where the fault degrades control).  DUT-side assertions (its report) are
skipped for a DUT that writes no report.
"""

from __future__ import annotations

import os
import shlex

import numpy as np
import pytest

from hil_shared.conditions import get_condition

FAULT_AT_S = 0.4
FAULT_STEP = 400
STEPS = 1000
COND = get_condition("table1-1").with_overrides(duration_s=STEPS * 1e-3, settle_s=0.2, ramp_s=0.1, limits=())
#: a detected fault ends the run with a safe stop, which is the reaction under test here, not a failure
REACTION_LIMITS = ["safe_stop off", "dut_fault off"]
#: detection budget, in steps after the fault starts, of a detecting reaction (reference DUT defaults)
SENSOR_STEPS = 3  # --sensor-fault-samples 3
MISSING_STEPS = 20  # --max-missing-steps 20
CORRUPT_ROW = 20  # --max-corrupt-in-row 20
STALE_STEPS = 50  # --max-stale-steps 50


@pytest.fixture(scope="module")
def run_fault(hil_out, hil_dut_cmd):
    import hil

    dut_cmd = hil_dut_cmd
    if dut_cmd is None and os.environ.get("HIL_FAULT_DUT_CMD"):
        dut_cmd = shlex.split(os.environ["HIL_FAULT_DUT_CMD"])

    def go(*faults: dict, name: str) -> dict:
        res = hil.run(COND, dut=dut_cmd or "pid", mode="lockstep", faults=list(faults), limit=REACTION_LIMITS,
                      out=str(hil_out / "fault_campaign" / name), dut_exit_grace_s=1.0)
        return res.to_json()

    return go


@pytest.fixture(scope="module")
def baseline(run_fault):
    r = run_fault(name="baseline")
    assert r["outcome"] == "pass" and r["safe_stop"] is None, r["reason"]
    return r


def _dut(r: dict) -> dict:
    """The DUT's report (empty when it wrote none)."""
    return r["dut"].get("report") or {}


def _assert_detected(r: dict, fault_name: str, budget_steps: int) -> int:
    """Safe stop with Reason dut_fault within ``budget_steps`` of the fault start; returns the reaction in steps."""
    ss = r["safe_stop"]
    assert r["outcome"] != "error" and ss is not None and ss["reason"] == "dut_fault", r["reason"]
    assert next(m for m in r["measurements"] if m["name"] == "dut_fault")["value"] == 1
    reaction = ss["step"] - FAULT_STEP
    assert 0 <= reaction <= budget_steps, (reaction, r["reason"])
    dut = _dut(r)
    if dut:
        assert dut["state"] == "fault" and dut["fault"]["name"] == fault_name, dut["fault"]
        assert dut["exit_reason"] == "plant_safe_stop"
    events = r["faults"]["events"]
    assert events and events[0]["step"] == FAULT_STEP
    return reaction


def _assert_ridden_through(r: dict) -> None:
    assert r["outcome"] == "pass" and r["safe_stop"] is None, r["reason"]
    assert r["steps"]["done"] == STEPS
    assert [e["step"] for e in r["faults"]["events"] if e["kind"] == "fault"] == [FAULT_STEP]


# ----------------------------------------------------------------------------- sensor faults

@pytest.mark.parametrize("channel, mode, extra, fault_code", [
    ("p1", "open", {}, 1), ("p2", "short", {}, 1), ("xL", "open", {}, 1), ("ptank", "short", {}, 1),
])
def test_sensor_open_or_short_is_detected_sensor_out_of_range(run_fault, channel, mode, extra, fault_code):
    r = run_fault({"kind": "sensor", "channel": channel, "mode": mode, "at_s": FAULT_AT_S, **extra},
                  name=f"sensor-{channel}-{mode}")
    _assert_detected(r, "sensor_out_of_range", SENSOR_STEPS)
    dut = _dut(r)
    if dut:
        assert dut["fault"]["code"] == fault_code


@pytest.mark.parametrize("mode, extra", [("stuck_at", {}), ("offset", {"offset_mV": 400.0}),
                                         ("gain", {"gain": 1.3}), ("noise", {"sigma_mV": 100.0})])
def test_in_range_sensor_fault_is_ridden_through_with_a_larger_force_error(run_fault, baseline, mode, extra):
    r = run_fault({"kind": "sensor", "channel": "p1", "mode": mode, "at_s": FAULT_AT_S, **extra},
                  name=f"sensor-p1-{mode}")
    _assert_ridden_through(r)  # plausible voltages: no plausibility check can see them
    assert _rms(r) > _rms(baseline)
    from hil_shared.recording import read_recording
    from pathlib import Path

    rec = read_recording(Path(r["run_dir"]) / "recording.mcap")
    p1 = rec.sensors["p1_mV"]
    after = rec.sensors["step"] >= FAULT_STEP
    if mode == "stuck_at":
        assert np.all(p1[after] == p1[after][0])


def test_sensor_fault_with_until_s_ends_and_both_edges_are_events(run_fault):
    r = run_fault({"kind": "sensor", "channel": "p1", "mode": "offset", "offset_mV": 200.0, "at_s": FAULT_AT_S,
                   "until_s": 0.6}, name="sensor-p1-offset-window")
    assert r["outcome"] == "pass", r["reason"]
    kinds = [(e["kind"], e["step"]) for e in r["faults"]["events"]]
    assert kinds == [("fault", FAULT_STEP), ("fault_end", 600)]


# ----------------------------------------------------------------------------- bus faults

def test_dropped_force_setpoints_are_counted_lost_on_the_dut_side_and_the_run_completes(run_fault):
    r = run_fault({"kind": "bus", "message": "ForceSetpoint", "mode": "drop", "fraction": 0.2,
                   "at_s": FAULT_AT_S}, name="bus-drop-setpoint")
    _assert_ridden_through(r)
    dropped = r["faults"]["bus_counts"]["ForceSetpoint"]["dropped"]
    assert 0.1 * (STEPS - FAULT_STEP) < dropped < 0.3 * (STEPS - FAULT_STEP)
    assert r["faults"]["suppressed_setpoint_steps"] == dropped  # the plant did not wait for those answers
    assert r["frames"]["plant_per_message"]["ForceSetpoint"]["sent"] == STEPS - dropped
    if _dut(r):
        assert r["frames"]["dut_per_message"]["ForceSetpoint"]["lost"] == dropped
        assert r["dut"]["report"]["steps"]["answered"] == STEPS - dropped


def test_dropped_sensor_frames_are_detected_frames_missing(run_fault):
    r = run_fault({"kind": "bus", "message": "PlantAnalog", "mode": "drop", "at_s": FAULT_AT_S},
                  name="bus-drop-analog")
    _assert_detected(r, "frames_missing", MISSING_STEPS)


def test_delayed_sensor_frames_are_detected_frames_stale(run_fault):
    r = run_fault({"kind": "bus", "message": "PlantMotion", "mode": "delay", "steps": 3, "at_s": FAULT_AT_S},
                  name="bus-delay-motion")
    _assert_detected(r, "frames_stale", STALE_STEPS + 3)
    if _dut(r):
        assert r["frames"]["dut_per_message"]["PlantMotion"]["stale"] >= STALE_STEPS


def test_duplicated_frames_are_counted_repeated_and_the_run_completes(run_fault):
    r = run_fault({"kind": "bus", "message": "PlantMotion", "mode": "duplicate", "at_s": FAULT_AT_S},
                  name="bus-duplicate-motion")
    _assert_ridden_through(r)
    assert r["faults"]["bus_counts"]["PlantMotion"]["duplicated"] == STEPS - FAULT_STEP
    if _dut(r):
        assert r["frames"]["dut_per_message"]["PlantMotion"]["repeated"] == STEPS - FAULT_STEP


def test_corrupted_crc_is_detected_e2e_error(run_fault):
    r = run_fault({"kind": "bus", "message": "PlantAnalog", "mode": "corrupt_crc", "at_s": FAULT_AT_S},
                  name="bus-corrupt-analog")
    _assert_detected(r, "e2e_error", CORRUPT_ROW)
    if _dut(r):
        assert r["frames"]["dut_per_message"]["PlantAnalog"]["corrupt"] >= CORRUPT_ROW


def test_frozen_counter_is_counted_repeated_and_stale(run_fault):
    r = run_fault({"kind": "bus", "message": "PlantAnalog", "mode": "freeze_counter", "at_s": FAULT_AT_S,
                   "until_s": 0.6}, name="bus-freeze-analog")
    assert r["outcome"] == "pass", r["reason"]  # 1 step in 16 the frozen counter matches: never 50 stale in a row
    assert r["faults"]["bus_counts"]["PlantAnalog"]["counter_frozen"] >= 180
    if _dut(r):
        by = r["frames"]["dut_per_message"]["PlantAnalog"]
        assert by["repeated"] >= 180 and by["stale"] >= 180


# ----------------------------------------------------------------------------- actuator faults

@pytest.mark.parametrize("settings", [{"valve1_stuck_at": 0.3}, {"drive_torque_limit_Nm": 0.05}])
def test_actuator_fault_is_ridden_through_force_error_grows_event_recorded(run_fault, baseline, settings):
    r = run_fault({"kind": "actuator", "at_s": FAULT_AT_S, **settings}, name="actuator-" + next(iter(settings)))
    _assert_ridden_through(r)
    assert r["faults"]["events"][0]["set"] == settings
    assert _rms(r) > _rms(baseline)


def test_tank_pressure_lost_is_detected_on_the_tank_sensor_or_ridden_through(run_fault):
    r = run_fault({"kind": "actuator", "at_s": FAULT_AT_S, "tank_pressure_lost": True}, name="actuator-tank")
    assert r["faults"]["events"][0]["set"] == {"tank_pressure_lost": True}
    assert r["outcome"] != "error", r["reason"]
    if r["safe_stop"] is None:
        assert r["steps"]["done"] == STEPS
    else:
        assert r["safe_stop"]["reason"] == "dut_fault", r["reason"]
        if _dut(r):
            fault = _dut(r)["fault"]
            assert fault["name"] == "sensor_out_of_range" and "TankVoltage" in fault["detail"]


def _rms(result: dict) -> float:
    """The run's RMS force error (its result.json measurement)."""
    return next(m["value"] for m in result["measurements"] if m["name"] == "rms_force_error_N")
