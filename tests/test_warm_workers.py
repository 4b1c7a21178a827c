"""Warm emulator workers (hil.warm, plant_emulator.worker): a run whose emulator a warm worker forked is the run.

Real lockstep runs (emulator and reference DUT processes on udp_multicast).  The run a
warm worker serves second equals the same run started cold: every measurement, and the
recorded series value for value.  A worker that a hostile DUT froze is replaced and the
next run's verdict is still its own; a worker that never gets ready leaves the runs to
fresh emulators, which judge them the same.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import hil
from hil import warm
from hil_shared.recording.reader import read_recording
from hil_shared.rundir import RunDir

PATIENT = {"startup_timeout_s": 120.0, "lockstep_timeout_s": 60.0, "heartbeat_timeout_s": 60.0}
DURATION_S = 1.5
HOSTILE = Path(__file__).with_name("hostile_warm_dut.py")


def _run(out: Path, dut="pid"):
    return hil.run("table1-1", dut=dut, duration_s=DURATION_S, out=str(out), **PATIENT)


def _started(res) -> str:
    return json.loads(RunDir(res.run_dir).result.read_text())["emulator"]["started"]


def _measurements(res) -> dict:
    return {m.name: m.value for m in res.measurements}


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    assert not warm.enabled()
    res = _run(tmp_path_factory.mktemp("cold"))
    assert res.outcome in ("pass", "fail"), res.reason
    assert _started(res) == "fresh process"
    return res


@pytest.fixture
def warm_worker():
    worker = warm.enable()
    try:
        yield worker
    finally:
        warm.disable()
    assert not warm.enabled()


def test_a_warm_workers_second_run_equals_that_run_cold(cold, warm_worker, tmp_path):
    first = _run(tmp_path / "first", dut="vl")
    second = _run(tmp_path / "second")
    assert _started(first) == _started(second) == "warm worker"
    assert first.outcome in ("pass", "fail") and second.outcome == cold.outcome, second.reason
    assert _measurements(second) == _measurements(cold) and _measurements(cold)["max_force_error_N"] > 0
    assert second.run_dir != cold.run_dir

    a, b = read_recording(RunDir(cold.run_dir).recording), read_recording(RunDir(second.run_dir).recording)
    assert a.truth_names == b.truth_names and a.truth.n_rows == b.truth.n_rows == round(DURATION_S * 1000)
    for name in ("step", "t_s", *a.truth_names):
        np.testing.assert_array_equal(a.truth[name], b.truth[name], err_msg=name)
    for table in ("sensors", "setpoint", "command"):
        ta, tb = getattr(a, table), getattr(b, table)
        assert list(ta) == list(tb)
        for col in ta:
            if col not in ("log_ns", "latency_us"):  # wall times
                np.testing.assert_array_equal(ta[col], tb[col], err_msg=f"{table}.{col}")

    def sent(rec):
        f = rec.frames
        steps = ("PlantAnalog", "PlantMotion", "ForceSetpoint")  # PlantStatus goes out on the wall clock
        return [bytes(x) for x, d, n in zip(f["data"], f["direction"], f["name"]) if d == "tx" and n in steps]
    assert sent(a) == sent(b) and len(sent(a)) == 3 * round(DURATION_S * 1000)


def test_a_worker_frozen_by_a_hostile_dut_is_replaced_and_the_next_verdict_is_its_own(cold, warm_worker, tmp_path,
                                                                                    monkeypatch):
    monkeypatch.setattr(warm, "FORK_TIMEOUT_S", 10.0)
    frozen = warm_worker.process.pid
    hostile = _run(tmp_path / "hostile", dut=[sys.executable, str(HOSTILE), str(os.getpid())])
    assert hostile.outcome == "error" and _started(hostile) == "warm worker"
    stopped = RunDir(hostile.run_dir).dut_stderr.read_text()
    assert stopped.startswith("hostile_warm_dut: stopped [") and frozen in json.loads(stopped.split("stopped ", 1)[1]), stopped
    after = _run(tmp_path / "after")
    assert _started(after) == "warm worker" and warm_worker.process.pid != frozen
    assert not Path(f"/proc/{frozen}").exists() or "Z" in Path(f"/proc/{frozen}/stat").read_text().split()[2]
    assert after.outcome == cold.outcome and _measurements(after) == _measurements(cold), after.reason


def test_a_worker_that_never_gets_ready_leaves_the_run_to_a_fresh_emulator(cold, tmp_path, monkeypatch):
    monkeypatch.setattr(warm, "READY_TIMEOUT_S", 0.01)
    worker = warm.enable()
    try:
        res = _run(tmp_path / "run")
        assert worker.broken is not None and warm.worker_for("lockstep") is None
    finally:
        warm.disable()
    assert _started(res) == "fresh process"
    assert res.outcome == cold.outcome and _measurements(res) == _measurements(cold), res.reason


def test_only_lockstep_runs_get_a_worker(warm_worker):
    assert warm.worker_for("lockstep") is warm_worker
    assert warm.worker_for("realtime") is None
