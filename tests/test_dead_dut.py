"""A dead DUT is seen at once (issue 19, item 7): through ``hil run``, its exit or signal ends the run as
``error``/``dut_exited`` with the exit status or signal and its last stderr lines, and the harness records how
fast: ``timing.dut_exit`` in ``result.json`` (the harness's pidfd wake-up, its signal to the emulator, the
emulator's safe stop, all on one CLOCK_MONOTONIC).  Before, a DUT exiting with code 2 at t = 0.07 s gave a
15 s wait for its ready heartbeat, and a crash mid-run waited out the heartbeat bound.

The bounds asserted are the harness's own records, not the test's wall time; the liveness bounds of the run
(start-up, heartbeat, lockstep answer) are set far longer than the 200 ms asked, so that only the new
detection can stop the run in time.
"""

import json
import sys
from pathlib import Path

import pytest

from hil.cli import main

HERE = Path(__file__).parent
#: the longest the harness may take from the DUT's exit to telling the emulator, and to the emulator's stop
DETECTION_BOUND_S = 0.2
#: liveness bounds that cannot end these runs in time by themselves
PATIENT = ("--heartbeat-timeout-s", "30", "--lockstep-timeout-s", "30", "--startup-timeout-s", "60")


def _hil_run(tmp_path, program: str, *args):
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--duration", "3", "--out", str(out), "-q", *PATIENT,
                 *args, "--dut-cmd", sys.executable, str(HERE / program)])
    (run_dir,) = out.iterdir()
    return code, json.loads((run_dir / "result.json").read_text())


def test_a_dut_exiting_with_code_2_at_start_up_ends_the_run_at_once_as_dut_exited(tmp_path):
    code, r = _hil_run(tmp_path, "bad_dut_dies_at_start.py")
    assert code == 3 and r["outcome"] == "error" and r["reason_code"] == "dut_exited", r["reason"]
    assert "DUT process ended with exit code 2" in r["reason"]
    assert "cannot open the calibration table | bad_dut_dies_at_start: giving up" in r["reason"]  # its stderr
    assert r["dut"]["exit_code"] == 2
    seen = r["timing"]["dut_exit"]
    assert seen["emulator_told_after_s"] is not None and 0 <= seen["emulator_told_after_s"] <= DETECTION_BOUND_S
    # the emulator stopped before step 0 because it was told, not after its 60 s start-up bound; how long it
    # took is its own start-up (imports and model loading: seconds on a loaded machine), recorded, not bounded
    assert r["safe_stop"]["reason"] == "dut_exited" and r["safe_stop"]["step"] == 0
    assert seen["stop_step"] == 0 and seen["run_stopped_after_s"] is not None
    assert r["steps"]["done"] == 0


@pytest.mark.parametrize("program, env, what", [
    ("bad_dut_exits.py", {"BAD_AFTER_STEPS": "500"}, "exit code 3"),
    ("bad_dut_killed.py", {"BAD_AFTER_STEPS": "500"}, "signal SIGKILL"),
])
def test_a_dut_dying_mid_run_is_seen_and_the_run_stopped_within_200_ms(tmp_path, monkeypatch, program, env, what):
    for name, value in env.items():  # the DUT inherits the harness's environment
        monkeypatch.setenv(name, value)
    code, r = _hil_run(tmp_path, program)
    assert code == 3 and r["reason_code"] == "dut_exited", r["reason"]
    assert f"DUT process ended with {what}" in r["reason"]
    seen = r["timing"]["dut_exit"]
    assert 0 <= seen["emulator_told_after_s"] <= DETECTION_BOUND_S, seen
    assert 0 <= seen["run_stopped_after_s"] <= DETECTION_BOUND_S, seen
    # the plant stopped at the first step the dead DUT did not answer (lockstep: nothing ran on without it)
    assert r["safe_stop"]["step"] == seen["stop_step"] == 500
    assert r["safe_stop"]["reason"] == "dut_exited"
