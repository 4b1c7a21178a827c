"""Host starvation is ``error``, not ``fail`` (issue 19, item 5): a realtime miss is judged by who had the CPU
around it (``plant_emulator.starvation``: the DUT's run-queue wait from /proc/PID/task/*/schedstat, the
emulator's own wait and lateness).

* A DUT starved on purpose -- CPU hogs pinned on its core at a higher weight (nice -20) while it runs at
  normal priority (the harness's realtime placement turned off: the DUT schedules itself, at SCHED_FIFO up
  to step 50 so that its start-up is not what a loaded machine judges, then at normal priority) -- ends
  ``error``/``host_overloaded`` with the figures.
* A DUT that burns 2 ms per step on its own core, placed by the harness (SCHED_FIFO on the CPU the emulator's
  loop does not use: nothing at normal priority takes that CPU from it), ends ``fail``: it had the CPU and
  was computing.

Both through ``hil run`` in realtime on a real bus.  The hogs (``tests/cpu_hogs.py``) are started by this test
and spin only from the DUT's trigger (step 50) to the end of the run; each also ends by itself when the test process goes.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from hil.cli import main

sys.path.insert(0, str(Path(__file__).parent))
from cpu_hogs import cpu_hogs  # noqa: E402

HERE = Path(__file__).parent
BAD_AT = 50
#: the core the starved DUT and the hogs share (the emulator's loop is pinned to the last CPU)
STARVED_CPU = 0
HOGS = 3
#: the test DUT answers every step with zero commands, so its force figures are the open-loop ones (about 1.3 kN
#: on table1-1, outside the condition's limits whatever the host does); the starved-DUT test judges who caused
#: the misses, so it gives the force figures limits an open loop meets and keeps every miss limit as it is
OPEN_LOOP_LIMITS = ("--limit", "max_force_error_N<=5000", "--limit", "rms_force_error_N<=5000")
pytestmark = [pytest.mark.hil_realtime,
              pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs: one for the emulator's "
                                 "loop, one for the DUT")]


def _realtime_run(tmp_path, *args) -> tuple[int, dict]:
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--mode", "realtime", "--duration", "2", "--out", str(out), "-q",
                 "--startup-timeout-s", "60", *args, "--dut-cmd", sys.executable, str(HERE / "dut_cpu_bound.py")])
    (run_dir,) = out.iterdir()
    return code, json.loads((run_dir / "result.json").read_text())


def test_a_dut_starved_by_hogs_on_its_core_is_an_error_host_overloaded_not_a_fail(tmp_path, monkeypatch):
    trigger = tmp_path / "starve-now"
    monkeypatch.setenv("BAD_AFTER_STEPS", str(BAD_AT))
    monkeypatch.setenv("STARVE_TRIGGER", str(trigger))
    monkeypatch.setenv("PIN_CPU", str(STARVED_CPU))
    monkeypatch.setenv("SELF_FIFO", "1")
    with cpu_hogs(HOGS, cpu=STARVED_CPU, nice=-20, trigger=trigger):
        code, r = _realtime_run(tmp_path, "--no-dut-realtime", *OPEN_LOOP_LIMITS)
    # (on a machine loaded by others the DUT may be starved before the hogs start: the same verdict, as it must)
    print(f"hogs started: {trigger.exists()}; {r['reason']}")
    assert code == 3 and r["outcome"] == "error" and r["reason_code"] == "host_overloaded", r["reason"]
    host = r["timing"]["host"]
    assert host["measured"] and host["dut_pid"] == r["dut"]["pid"]
    assert host["dut_waiting_misses"] >= 1 and host["host_misses"] >= 1
    assert host["dut_wait_total_us"] >= 500.0  # at least half a period of run-queue wait, summed over the run
    assert "waited for a CPU" in r["reason"] and "run-queue wait" in r["reason"]
    assert r["timing"]["dut_placement"]["skipped"]  # the harness left the DUT's scheduling alone


def test_a_dut_burning_2_ms_per_step_on_its_own_core_fails(tmp_path, monkeypatch):
    monkeypatch.setenv("BAD_AFTER_STEPS", str(BAD_AT))
    monkeypatch.setenv("BURN_MS_PER_STEP", "2")
    code, r = _realtime_run(tmp_path)
    assert code == 1 and r["outcome"] == "fail" and r["reason_code"] == "limits", r["reason"]
    assert r["safe_stop"]["reason"] == "command_timeout" and r["safe_stop"]["dut_alive"] is True
    host = r["timing"]["host"]
    assert host["measured"] and host["stop"]["cause"] == "dut", host
    stopping = [f for f in host["listed"] if host["stop"]["steps"][0] <= f["step"] <= host["stop"]["steps"][1]]
    assert stopping and all(f["cause"] == "dut" for f in stopping)
    placed = r["timing"]["dut_placement"]["applied"]
    assert placed.get("sched_fifo") == 5 and STARVED_CPU in placed.get("cpu_affinity", [])
