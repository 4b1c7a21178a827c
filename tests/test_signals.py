"""Signals as a user sends them: 1, 2 or 5 Ctrl-C (or SIGTERM) at start-up, mid-run and during close.

Every case runs ``python -m hil`` as a process of its own, waits for the phase (start-up
begins when hil's own handlers are in place, which /proc shows as SIGTERM caught), sends
the signals 0.3 s apart (an impatient user), and checks: exit status 130, a ``result.json``
(``operator_stop``) in every run directory that was made, and no process of the run
left (found by a marker in the environment every descendant inherits) once the stop
timeout has passed.  The campaign cases run a 2-job campaign with queued cells: its
queue stops at the first signal, the table lists what ran and marks the rest not run,
and no operator stop goes into the history as a firmware result.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
PY = sys.executable
STOP_TIMEOUT_S = 5.0
#: liveness bounds (not what these tests are about): the phases below are waited for, never timed
PATIENT = ("--heartbeat-timeout-s", "60", "--lockstep-timeout-s", "60")


def _marked_processes(marker: str) -> list[int]:
    needle = f"HIL_TEST_MARK={marker}".encode()
    found = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            env = Path(f"/proc/{name}/environ").read_bytes().split(b"\0")
            state = Path(f"/proc/{name}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in env and state not in (b"Z", b"X"):
            found.append(int(name))
    return found


def _catches_sigterm(pid: int) -> bool:
    """hil's own handlers are in place (the interpreter alone does not catch SIGTERM): start-up has begun."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


def _wait_for(predicate, bound_s: float = 600.0) -> None:
    """Wait for a phase of the run to begin (a patient bound: a loaded machine is slow to get there)."""
    deadline = time.monotonic() + bound_s
    while not predicate():
        assert time.monotonic() < deadline, "the phase never began"
        time.sleep(0.05)


def _start(args: list[str], tmp_path: Path, **env: str) -> tuple[subprocess.Popen, str]:
    marker = secrets.token_hex(6)
    p = subprocess.Popen([PY, "-m", "hil", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "HIL_TEST_MARK": marker, **env}, start_new_session=True)
    return p, marker


def _send(p: subprocess.Popen, sig: int, count: int, group: bool = False) -> None:
    for _ in range(count):
        if p.poll() is not None:
            return
        (os.killpg if group else os.kill)(p.pid, sig)
        time.sleep(0.3)


def _finish(p: subprocess.Popen, marker: str) -> str:
    _, err = p.communicate(timeout=900)
    assert "Traceback" not in err, err
    deadline = time.monotonic() + STOP_TIMEOUT_S + 10.0  # the stop timeout, and the reaping after it
    left = _marked_processes(marker)
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = _marked_processes(marker)
    assert left == [], f"processes of the run left running: {left}"
    return err


def _run_dirs(out: Path) -> list[Path]:
    return sorted(d for d in out.iterdir() if d.is_dir()) if out.exists() else []


def _running(out: Path) -> bool:
    """A run (of a campaign too: its runs are in ``out/runs``) is under way: its emulator prints progress."""
    return any(f.stat().st_size > 0 for f in out.glob("**/emulator.stdout")) if out.exists() else False


def _closing(out: Path) -> bool:
    return any((d / "dut" / "dut_report.json").exists() for d in _run_dirs(out))


PHASES = {
    "start-up": lambda out: True,
    "mid-run": _running,
    "close": _closing,
}


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("count", [1, 2, 5])
@pytest.mark.parametrize("phase", list(PHASES))
def test_ctrl_c_to_a_run_at_any_phase_ends_130_with_the_result_written_and_nothing_left(tmp_path, phase, count):
    out = tmp_path / "runs"
    p, marker = _start(["run", "--condition", "table2-1", "--duration", "4", "--out", str(out), "-q", *PATIENT,
                        "--stop-timeout-s", str(STOP_TIMEOUT_S), "--dut-exit-grace-s", "30",
                        "--dut-cmd", PY, str(HERE / "hostile_dut.py")], tmp_path, HOSTILE_ATTACK="linger")
    _wait_for(lambda: _catches_sigterm(p.pid) or p.poll() is not None)
    _wait_for(lambda: PHASES[phase](out) or p.poll() is not None)
    assert p.poll() is None, "the run ended before the signal"
    _send(p, signal.SIGINT, count)
    _finish(p, marker)
    assert p.returncode == 130
    for d in _run_dirs(out):  # a run directory made is a run judged (at start-up, none may have been made yet)
        res = json.loads((d / "result.json").read_text())
        assert res["outcome"] == "error" and res["reason_code"] == "operator_stop" and res["exit_code"] == 130
    if phase != "start-up":
        assert len(_run_dirs(out)) == 1


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("phase", ["start-up", "mid-run"])
def test_sigterm_to_a_run_is_an_operator_stop_like_ctrl_c(tmp_path, phase):
    out = tmp_path / "runs"
    p, marker = _start(["run", "--condition", "table2-1", "--duration", "4", "--out", str(out), "-q", *PATIENT,
                        "--stop-timeout-s", str(STOP_TIMEOUT_S)], tmp_path)
    _wait_for(lambda: _catches_sigterm(p.pid) or p.poll() is not None)
    _wait_for(lambda: PHASES[phase](out) or p.poll() is not None)
    _send(p, signal.SIGTERM, 1)
    _finish(p, marker)
    assert p.returncode == 130
    for d in _run_dirs(out):
        assert json.loads((d / "result.json").read_text())["reason_code"] == "operator_stop"


def _campaign(tmp_path: Path, out: Path):
    return _start(["campaign", "paper", "--conditions", "table2-1,table2-2", "--controllers", "pid,pl",
                   "--jobs", "2", "--duration-s", "4", "--no-report", "--out", str(out), "-q"], tmp_path)


@pytest.mark.timeout(1800)
@pytest.mark.parametrize("count", [1, 2, 5])
def test_ctrl_c_to_a_two_job_campaign_stops_its_queue_and_writes_the_table(tmp_path, count):
    out = tmp_path / "campaign"
    p, marker = _campaign(tmp_path, out)
    _wait_for(lambda: _running(out) or p.poll() is not None)
    assert p.poll() is None
    _send(p, signal.SIGINT, count, group=True)  # what Ctrl-C in a terminal does: the whole foreground group
    _finish(p, marker)
    assert p.returncode == 130
    table = json.loads((out / "paper_table.json").read_text())
    rows = table["rows"]
    reasons = [str(r.get("reason") or "") for r in rows]
    assert len(rows) >= 4
    assert any(r.startswith("not_run") for r in reasons), reasons  # the queued cells never started
    assert table["verdict"]["line"].startswith("campaign INTERRUPTED"), table["verdict"]["line"]
    for run in _run_dirs(out / "runs"):  # every cell that started wrote its result
        assert json.loads((run / "result.json").read_text())["reason_code"] in (None, "limits", "operator_stop"), run
    db = sqlite3.connect(out / "history.sqlite")
    stored = [row[0] or "" for row in db.execute("SELECT reason FROM cells")]
    db.close()
    assert not any(s.startswith(("operator_stop", "not_run")) for s in stored), stored


@pytest.mark.timeout(1800)
def test_sigterm_to_a_campaign_at_start_up_ends_130_with_a_table(tmp_path):
    out = tmp_path / "campaign"
    p, marker = _campaign(tmp_path, out)
    _wait_for(lambda: _catches_sigterm(p.pid) or p.poll() is not None)  # importing, checking every cell
    _send(p, signal.SIGTERM, 1)
    _finish(p, marker)
    assert p.returncode == 130
    if _run_dirs(out / "runs"):  # a campaign that started cells wrote its table
        rows = json.loads((out / "paper_table.json").read_text())["rows"]
        assert all(str(r.get("reason") or "").startswith(("operator_stop", "not_run")) for r in rows), rows


def test_a_stop_that_lands_while_the_handlers_are_installed_ends_130(monkeypatch, capsys):
    """The first SIGTERM can arrive the moment hil's handler is in place, before interrupt_on_signals() has
    returned (seen once in CI at load 5: the process died by SIGINT, -2, instead of exiting 130)."""
    import hil.__main__ as entry
    import hil.signals

    def installs_then_is_interrupted():
        raise KeyboardInterrupt("SIGTERM")

    monkeypatch.setattr(hil.signals, "interrupt_on_signals", installs_then_is_interrupted)
    assert entry._main() == 130
    assert "hil: interrupted" in capsys.readouterr().err
