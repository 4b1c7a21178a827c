"""No false failures under load, and lockstep results that do not depend on it.

The test saturates the machine itself: four busy processes on top of whatever
else runs (2 cores here), started before and stopped after the loaded half, in a
``finally`` (and each hog ends by itself when the test process goes, so even a
killed test leaves none behind).  The same lockstep runs -- two ``hil.run`` runs
and a small campaign (the PID baseline and a compensator on one condition, two
at a time through the campaign engine) -- are made once without the hogs and
once with them.
Asserted: every reference run passes (zero false failures: the harness must wait
for slow children, not fail them), and each loaded run's recording has the same
plant truth and the same commands, bit for bit, as its unloaded twin (lockstep is
deterministic whatever the machine does).  Wall times and load averages are
printed, never asserted.  Short runs (1.5 s simulated) keep this to a few minutes
(about 6 at load average 15-20 before the hogs; 2-3 on a quiet machine).

The runs use patient liveness bounds (:data:`PATIENT`).  With the defaults
(DutHeartbeat within 0.5 s, each lockstep answer within 1 s) a DUT process
starved by a machine at load average 17-22 was declared hung
(``heartbeat_timeout: no DutHeartbeat for 0.851 s``): in lockstep those bounds
only detect a hung DUT, so CI and loaded machines should widen them
(``--heartbeat-timeout-s``, ``--lockstep-timeout-s``); what this test checks is
that nothing else in the harness fails a good run under load.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import hil
from hil.campaign import CellSpec, run_cells
from hil.campaign.engine import default_jobs
from hil.spec import request_from_kwargs
from hil_shared.recording import read_recording

sys.path.insert(0, str(Path(__file__).parent))
from cpu_hogs import cpu_hogs  # noqa: E402

HOGS = 4
DURATION_S = 1.5
RUNS = (("table1-1", "pid"), ("table2-2", "vlpl"))
CAMPAIGN = (("table2-1", "pid"), ("table2-1", "pl"))
#: liveness bounds for a loaded machine (see the module docstring); lockstep figures do not depend on them
PATIENT = dict(heartbeat_timeout_s=30.0, lockstep_timeout_s=30.0, startup_timeout_s=120.0)
COMMANDS = ("drive_V", "valve1_V", "valve2_V")


def _lockstep_runs(out: Path) -> dict:
    """The runs of one half: ``{label: (outcome, reason, run_dir)}``."""
    got = {}
    for cond, ctrl in RUNS:
        r = hil.run(cond, dut=ctrl, duration_s=DURATION_S, out=str(out / "runs"), **PATIENT)
        got[f"{cond}/{ctrl}"] = (r.outcome, r.reason, Path(r.run_dir))
    cells = [CellSpec(cond, ctrl, request_from_kwargs(cond, dut=ctrl, duration_s=DURATION_S,
                                                      out=str(out / "campaign"), **PATIENT)) for cond, ctrl in CAMPAIGN]
    for cell in run_cells(cells, jobs=default_jobs("lockstep")):
        got[f"campaign {cell.condition}/{cell.controller}"] = (cell.outcome, cell.reason, cell.run_dir)
    return got


def _traces(run_dir: Path) -> dict[str, np.ndarray]:
    rec = read_recording(run_dir / "recording.mcap")
    assert not rec.truncated, run_dir
    out = {f"truth.{name}": np.asarray(rec.truth[name]) for name in rec.truth_names if name != "t_s"}
    out.update({f"command.{name}": np.asarray(rec.command[name]) for name in COMMANDS})
    return out


@pytest.mark.timeout(1800)
def test_saturated_machine_gives_no_false_failures_and_bit_identical_lockstep_results(tmp_path, capsys):
    t0 = time.monotonic()
    quiet = _lockstep_runs(tmp_path / "quiet")
    quiet_s, quiet_load = time.monotonic() - t0, os.getloadavg()[0]
    with cpu_hogs(HOGS):
        time.sleep(2.0)  # let the hogs take the cores
        t1 = time.monotonic()
        loaded = _lockstep_runs(tmp_path / "loaded")
        loaded_s, loaded_load = time.monotonic() - t1, os.getloadavg()[0]
    with capsys.disabled():
        print(f"\nload test: {len(quiet)} runs unloaded in {quiet_s:.0f} s (load average {quiet_load:.1f}), "
              f"with {HOGS} CPU hogs in {loaded_s:.0f} s (load average {loaded_load:.1f})")
    assert set(quiet) == set(loaded)
    false_failures = [f"{label}: {outcome}: {reason}" for half in (quiet, loaded)
                      for label, (outcome, reason, _) in half.items() if outcome != "pass"]
    assert not false_failures, false_failures
    for label in quiet:
        a, b = _traces(quiet[label][2]), _traces(loaded[label][2])
        assert a.keys() == b.keys()
        for name in a:
            assert np.array_equal(a[name], b[name], equal_nan=True), f"{label}: {name} differs under load"
