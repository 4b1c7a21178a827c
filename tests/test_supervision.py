"""Process supervision: the harness waits for its children's own completion, bounds a run by wall time only,
and leaves no process behind -- not what a DUT forked, not what left its session, not when ``hil run`` is killed.

Real processes throughout: the real emulator (behind a wrapper where it must be slow or hang on purpose),
the reference DUT or small programs in ``tests/`` that fork, daemonise or launch, and ``hil run`` as a
subprocess where signals to the harness itself are the point.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hil
from hil import processes
from hil_shared.process import ENV_TOKEN, ManagedProcess
from hil_shared.recording import read_recording

HERE = Path(__file__).resolve().parent
PY = sys.executable
#: liveness bounds a loaded machine cannot trip, for tests not about a hung DUT (the 0.5 s default heartbeat
#: bound declared a starved DUT hung at load 12)
PATIENT = dict(heartbeat_timeout_s=30.0, lockstep_timeout_s=30.0)


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2] not in "ZX"


def _wait_gone(pids, timeout_s: float = 60.0) -> list[int]:
    """The pids of ``pids`` still alive after up to ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = [p for p in pids if _alive(p)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)


def _with_token(token: str) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                env = Path(f"/proc/{name}/environ").read_bytes().split(b"\0")
            except OSError:
                continue
            if f"{ENV_TOKEN}={token}".encode() in env and _alive(int(name)):
                out.append(int(name))
    return out


def _slow_emulator(monkeypatch, **env: str) -> None:
    """Run this test's emulators through ``tests/slow_emulator.py`` with ``env`` (HIL_TEST_EMULATOR_*)."""
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setattr(processes, "emulator_argv",
                        lambda: [PY, str(HERE / "slow_emulator.py"), "--spec", "-", "--progress", "--summary-stdout"])


# -- the harness waits for the emulator's own completion, bounded only by the run's wall time ---------------

def test_an_emulator_slow_to_exit_after_its_summary_is_waited_for_not_killed(tmp_path, monkeypatch):
    # the emulator's summary and recording are written, then its process takes 8 s more to end: longer than
    # the DUT's exit grace plus the stop timeout (the old runner's fixed 2.5 s grace killed it here)
    _slow_emulator(monkeypatch, HIL_TEST_EMULATOR_DELAY_AFTER_S="8")
    r = hil.run("table2-1", dut="pid", duration_s=1.5, out=str(tmp_path), dut_exit_grace_s=1.0, stop_timeout_s=2.0,
                **PATIENT)
    assert r.outcome == "pass", r.reason
    assert r.emulator["exit_code"] == 0 and r.emulator["ok"] is True
    assert not any("emulator stopped by the harness" in n for n in r.notes), r.notes
    assert r.timing["run_wall_s"] >= 8.0
    assert r.dut.exit_code == 0 and r.dut.report.exit_reason == "plant_finished"
    assert not read_recording(Path(r.run_dir) / "recording.mcap").truncated


def test_hitting_the_wall_bound_is_an_error_naming_what_was_still_running(tmp_path, monkeypatch):
    _slow_emulator(monkeypatch, HIL_TEST_EMULATOR_HANG="1")
    r = hil.run("table2-1", dut="pid", duration_s=1.5, out=str(tmp_path), wall_timeout_s=4.0, stop_timeout_s=2.0,
                dut_exit_grace_s=1.0)
    assert r.outcome == "error" and r.reason_code == "wall_timeout" and r.exit_code == 3
    assert "did not end within its bound of 4 s" in r.reason
    assert "still running: the emulator (before step 0) and the DUT" in r.reason
    assert "emulator stopped by the harness (SIGTERM)" in r.notes
    assert r.emulator["exit_code"] == -signal.SIGTERM
    assert r.dut.stopped_by_harness  # it waited for a plant that never came: stopped after the grace


# -- nothing left behind -------------------------------------------------------------------------------------

@pytest.mark.parametrize("setsid", [False, True], ids=["same-group", "own-session"])
def test_stop_kills_what_a_program_left_running_after_it_exited(tmp_path, setsid):
    pid_file = tmp_path / "child.pid"
    argv = [PY, str(HERE / "forking_program.py"), str(pid_file)] + (["--setsid"] if setsid else [])
    mp = ManagedProcess(argv, name="forker").start()
    assert mp.wait(60) == 0  # the leader is gone ...
    child = int(pid_file.read_text())
    assert _alive(child) and mp.lingering() == [child]  # ... its child runs on, found by its token
    mp.stop(timeout_s=2.0)
    assert _wait_gone([child], 10.0) == []
    assert mp.lingering() == [] and _with_token(mp.token) == []
    assert mp.strays_stopped == ([child] if setsid else [])  # only what had left the group counts as a stray


def test_an_exec_failure_is_an_error_at_start_naming_the_program(tmp_path):
    from hil_shared.errors import HilError

    script = tmp_path / "fw.sh"
    script.write_text("#!/no/such/interpreter\n")
    script.chmod(0o755)
    with pytest.raises(HilError, match=r"cannot start DUT '.*fw.sh'.*No such file or directory"):
        ManagedProcess([str(script)], name="DUT").start()


@pytest.mark.parametrize("setsid", [False, True], ids=["same-group", "own-session"])
def test_a_launcher_that_exits_while_its_child_runs_the_dut_is_judged_on_what_the_child_did(tmp_path, setsid):
    argv = [PY, str(HERE / "dut_launcher.py")] + (["--setsid"] if setsid else [])
    r = hil.run("table2-1", dut=argv, duration_s=2.0, out=str(tmp_path), dut_exit_grace_s=5.0, **PATIENT)
    assert r.outcome == "pass", r.reason
    assert r.reason_code is None and r.exit_code == 0
    assert r.dut.exit_code == 0 and not r.dut.stopped_by_harness
    # the launched firmware wrote the report the harness read
    assert r.dut.report is not None and r.dut.report.exit_reason == "plant_finished"
    assert r.steps.answered == r.steps.done == 2000
    [note] = [n for n in r.notes if "while processes it started run on" in n]
    assert f"pid {r.dut.pid}" in note and "exit code 0" in note
    launched = int((Path(r.run_dir) / "dut" / "dut.stdout").read_text().split("launched ")[1].split()[0])
    assert _wait_gone([launched], 10.0) == []


def test_a_dut_that_leaves_a_daemon_behind_has_it_stopped_after_the_run(tmp_path):
    code = ("import subprocess, sys, runpy; "
            "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(300)'], start_new_session=True); "
            "sys.argv = ['reference', '--controller', 'pid']; runpy.run_module('dut_adapters.reference', "
            "run_name='__main__')")
    r = hil.run("table2-1", dut=[PY, "-c", code], duration_s=1.5, out=str(tmp_path), dut_exit_grace_s=2.0,
                **PATIENT)
    assert r.outcome == "pass", r.reason
    [note] = [n for n in r.notes if "outside its process group" in n]
    pid = int(note.split("(pids ")[1].rstrip(")"))
    assert _wait_gone([pid], 10.0) == []


# -- signals to hil run itself ----------------------------------------------------------------------------------

def _start_hil_run(tmp_path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "hil.cli", "run", "--condition", "table1-1", "--out",
                             str(tmp_path / "runs"), "-q", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _wait_for_steps(tmp_path, hil_proc: subprocess.Popen, timeout_s: float = 240.0) -> Path:
    """The run directory, once its emulator has reported progress past step 0 (its stdout copy)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert hil_proc.poll() is None, hil_proc.communicate()
        for run_dir in (tmp_path / "runs").glob("*"):
            out = run_dir / "emulator.stdout"
            if out.exists():
                for line in out.read_text().splitlines():
                    if line.startswith("{") and json.loads(line).get("progress", 0) > 0:
                        return run_dir
        time.sleep(0.2)
    raise AssertionError("the run never got going")


def test_sigterm_to_hil_run_stops_both_children_and_writes_an_operator_stop_result(tmp_path):
    proc = _start_hil_run(tmp_path, "--duration", "60")
    run_dir = _wait_for_steps(tmp_path, proc)
    children = _children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    r = json.loads((run_dir / "result.json").read_text())
    assert r["outcome"] == "error" and r["reason_code"] == "operator_stop" and r["exit_code"] == 130
    assert "interrupted (SIGTERM)" in r["reason"]
    assert 0 < r["steps"]["done"] < 60000
    rec = read_recording(run_dir / "recording.mcap")
    assert not rec.truncated and rec.truth.n_rows >= r["steps"]["done"]
    assert "ERROR" in err and "operator_stop" in err  # the last line says what happened
    assert _wait_gone(children, 30.0) == []


def test_kill_9_of_hil_run_takes_the_emulator_and_the_dut_with_it(tmp_path):
    proc = _start_hil_run(tmp_path, "--duration", "60")
    _wait_for_steps(tmp_path, proc)
    children = _children(proc.pid)
    assert len(children) >= 2  # the emulator and the DUT
    grandchildren = [g for c in children for g in _children(c)]  # e.g. the emulator's recording writer
    proc.kill()
    proc.communicate(timeout=60)
    assert _wait_gone(children + grandchildren, 60.0) == []
