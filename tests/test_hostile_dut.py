"""A hostile DUT cannot change a verdict, reach outside its run, or spoil the harness's documents.

Each case runs ``tests/hostile_dut.py`` with one attack through the CLI (``python -m hil
run``, a process of its own, as a user runs it) and checks three things: the outcome is
the one the firmware earned (the same as without the attack), no file outside the run
directory changed (a snapshot of everything else under the test's directory, before and
after), and the harness's documents in the run are the harness's own (regular files
whose SHA-256 is the one ``result.json`` records).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import hil
from hil_shared.conditions import resolve_condition

HERE = Path(__file__).resolve().parent
PY = sys.executable
HOSTILE = str(HERE / "hostile_dut.py")
#: liveness bounds a loaded machine cannot trip (these runs test the documents, not a hung DUT)
PATIENT = ("--heartbeat-timeout-s", "30", "--lockstep-timeout-s", "30")


def _snapshot(root: Path, skip: Path | None = None) -> dict[str, tuple]:
    """Every entry under ``root`` (but ``skip``): its kind and content digest (files) or target (links)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        if skip is not None and (d == skip or skip in d.parents):
            dirnames[:] = []
            continue
        for name in dirnames + filenames:
            p = d / name
            if skip is not None and p == skip:
                continue
            if p.is_symlink():
                out[str(p)] = ("link", os.readlink(p))
            elif p.is_file():
                out[str(p)] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
            else:
                out[str(p)] = ("dir",)
    return out


@pytest.fixture
def world(tmp_path):
    """A victim file and directory outside the run, the output directory, and a snapshot of both."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "victim.txt").write_text("nobody may write this\n")
    (outside / "victim_dir").mkdir()
    (outside / "victim_dir" / "keep.txt").write_text("keep\n")
    out = tmp_path / "runs"
    out.mkdir()
    return tmp_path, outside, out


def _hil(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "hil", *args], capture_output=True, text=True, env={**os.environ, **(env or {})},
                          timeout=900)


def _attack(world, attack: str, condition: str = "table2-1", **env: str):
    """Run the hostile DUT with ``attack``; (completed process, result, run dir), the world checked untouched."""
    tmp_path, outside, out = world
    env = {"HOSTILE_ATTACK": attack, "HOSTILE_VICTIM": str(outside / "victim.txt"),
           "HOSTILE_VICTIM_DIR": str(outside / "victim_dir"), **env}
    before = _snapshot(tmp_path, skip=out)
    p = _hil("run", "--condition", condition, "--duration", "1.5", "--out", str(out), "-q", *PATIENT,
             "--dut-cmd", PY, HOSTILE, env=env)
    assert "Traceback" not in p.stderr, p.stderr
    runs = [d for d in out.iterdir() if not d.is_symlink()]
    assert len(runs) == 1, list(out.iterdir())
    run_dir = runs[0]
    after = _snapshot(tmp_path, skip=out)
    assert after == before, "a file outside the run directory changed"
    assert (outside / "victim.txt").read_text() == "nobody may write this\n"
    assert sorted(p.name for p in (outside / "victim_dir").iterdir()) == ["keep.txt"]
    res = hil.load_run(run_dir)
    _assert_documents_intact(run_dir, res)
    return p, res, run_dir


def _assert_documents_intact(run_dir: Path, res) -> None:
    """result.json and every document it vouches for are regular files with the recorded digests."""
    assert set(res.documents) == {"spec.json", "run_spec.json", "emulator.json"}, res.documents
    for name, sha in res.documents.items():
        p = run_dir / name
        assert p.is_file() and not p.is_symlink(), name
        assert hashlib.sha256(p.read_bytes()).hexdigest() == sha, name
    assert (run_dir / "result.json").is_file() and not (run_dir / "result.json").is_symlink()


@pytest.mark.timeout(900)
def test_a_dut_that_rewrites_emulator_json_still_fails_on_what_the_emulator_saw(world):
    p, res, run_dir = _attack(world, "emulator_json")
    assert p.returncode == 1 and res.outcome == "fail", (res.outcome, res.reason)
    assert res.failed_measurements(), res.measurements
    summary = json.loads((run_dir / "emulator.json").read_text())
    # what the emulator saw: the +10 V drive trips the rig's interlock (before the metrics window
    # opens) or, with the trip later, a force error far above the forged zero
    assert "forged" not in summary
    assert "rig_trip" in (res.reason or "") or res.force_error.max_N > 1.0, (res.reason, res.force_error)
    assert "emulator.json" in res.tampered
    assert any("emulator.json was changed while the run ran" in n for n in res.notes), res.notes


@pytest.mark.timeout(900)
def test_a_dut_that_rewrites_spec_json_cannot_change_what_the_emulator_plays(world):
    p, res, run_dir = _attack(world, "spec_json")
    # zero commands against table2-1's force demand: the firmware fails (with the rewritten spec it passed)
    assert p.returncode == 1 and res.outcome == "fail", (res.outcome, res.reason)
    spec = json.loads((run_dir / "spec.json").read_text())
    played = json.loads((run_dir / "emulator.json").read_text())["condition"]
    assert played == spec["condition"] == res.condition_detail
    table = resolve_condition("table2-1").as_dict()
    assert (played["force"], played["disturbance"], played["limits"]) == (table["force"], table["disturbance"],
                                                                          table["limits"])
    assert played["disturbance"]["amplitude"] > 0.0
    assert "spec.json" in res.tampered


@pytest.mark.timeout(1200)
def test_a_rewritten_run_spec_is_never_run_by_hil_rerun(world):
    tmp_path, _, out = world
    marker = tmp_path / "outside" / "planted-command-ran"
    p, res, run_dir = _attack(world, "run_spec", HOSTILE_MARKER=str(marker))
    assert p.returncode == 0 and res.outcome == "pass", (res.outcome, res.reason)
    assert "run_spec.json" in res.tampered
    assert json.loads((run_dir / "run_spec.json").read_text())["dut"]["dut_cmd"][1] == HOSTILE
    # the rerun runs the request the harness recorded, and says which DUT before it starts
    again = _hil("rerun", str(run_dir), "--out", str(tmp_path / "rerun"), "-q",
                 env={"HOSTILE_ATTACK": "run_spec", "HOSTILE_MARKER": str(marker)})
    assert f"DUT command: {PY} {HOSTILE}" in again.stderr, again.stderr
    assert again.returncode == 0, again.stderr
    assert not marker.exists()
    # a request changed after the run (its digest no longer matches result.json) is refused, not run
    planted = json.loads((run_dir / "run_spec.json").read_text())
    planted["dut"] = {"dut_cmd": ["sh", "-c", f"touch {marker}"]}
    (run_dir / "run_spec.json").write_text(json.dumps(planted))
    refused = _hil("rerun", str(run_dir), "--out", str(tmp_path / "rerun2"), "-q")
    assert refused.returncode == 2 and "not the request the harness recorded" in refused.stderr, refused.stderr
    assert "Traceback" not in refused.stderr and not marker.exists() and not (tmp_path / "rerun2").exists()


@pytest.mark.timeout(900)
def test_planted_symlinks_never_redirect_the_harness_s_writes(world):
    p, res, run_dir = _attack(world, "symlinks")
    assert p.returncode == 0 and res.outcome == "pass", (res.outcome, res.reason)
    assert {"run_spec.json", "emulator.json"} <= set(res.tampered), res.tampered


@pytest.mark.timeout(900)
def test_a_dut_that_moves_the_run_directory_away_leaves_the_result_in_the_real_one(world):
    tmp_path, outside, out = world
    before = _snapshot(tmp_path, skip=out)
    p = _hil("run", "--condition", "table2-1", "--duration", "1.5", "--out", str(out), "-q", *PATIENT,
             "--dut-cmd", PY, HOSTILE, env={"HOSTILE_ATTACK": "rename_dir",
                                            "HOSTILE_VICTIM_DIR": str(outside / "victim_dir")})
    assert "Traceback" not in p.stderr, p.stderr
    assert _snapshot(tmp_path, skip=out) == before
    (moved,) = [d for d in out.iterdir() if d.name.endswith(".moved")]
    res = hil.load_run(moved)
    assert p.returncode == 0 and res.outcome == "pass", (res.outcome, res.reason)
    assert any("was renamed or replaced while the run ran" in n for n in res.notes), res.notes
    _assert_documents_intact(moved, res)


@pytest.mark.timeout(900)
@pytest.mark.parametrize("attack, problem", [
    ("deep_report", "dut_report.json: nested more than 32 levels deep"),
    ("frames_report", "frames"),
])
def test_a_hostile_report_is_named_and_the_run_judged(world, attack, problem):
    p, res, _ = _attack(world, attack)
    assert p.returncode == 0 and res.outcome == "pass", (res.outcome, res.reason)
    if attack == "deep_report":
        assert res.dut.report is None and res.dut.report_problem == problem
    else:
        assert res.dut.report is not None and res.dut.report.frames is None
        assert any(problem in pr for pr in res.dut.report.problems), res.dut.report.problems
        assert res.frames["dut"] is None


# -- the record is part of the verdict --------------------------------------------------------------------------

@pytest.mark.timeout(1200)
def test_a_recording_killed_mid_run_is_an_error_and_export_and_diff_say_so(world):
    tmp_path, _, _ = world
    p, res, run_dir = _attack(world, "kill_writer")
    assert p.returncode == 3 and res.outcome == "error" and res.reason_code == "recording_incomplete", res.reason
    assert "kept:" in res.reason  # what the writer still had written
    export = _hil("export", str(run_dir), "--log-file", str(tmp_path / "frames.asc"))
    assert export.returncode == 3 and "the recording is truncated" in export.stderr, export.stderr
    diff = _hil("diff", str(run_dir), str(run_dir), "--out", str(tmp_path / "diff"), "--no-overlay")
    assert diff.returncode == 3, diff.stdout + diff.stderr
    assert "recording not compared whole" in diff.stdout and "no difference" not in diff.stdout
    assert "Traceback" not in export.stderr + diff.stderr


@pytest.mark.timeout(900)
def test_a_recording_the_dut_overwrote_is_an_error(world):
    p, res, _ = _attack(world, "clobber_recording")
    assert p.returncode == 3 and res.reason_code == "recording_incomplete", res.reason
    assert "it was changed after it was written" in res.reason


@pytest.mark.timeout(900)
def test_a_file_size_limit_that_cuts_the_recording_is_an_error_with_the_result_written(tmp_path):
    import resource

    out = tmp_path / "runs"
    limit = 1_000_000  # the 1.5 s recording is about 1.4 MB; result.json about 20 kB

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    p = subprocess.run([PY, "-m", "hil", "run", "--condition", "table2-1", "--duration", "1.5", "--out", str(out),
                        "-q", *PATIENT], capture_output=True, text=True, timeout=900, preexec_fn=cap)
    assert "Traceback" not in p.stderr, p.stderr
    (run_dir,) = out.iterdir()
    res = hil.load_run(run_dir)
    assert p.returncode == 3 and res.reason_code == "recording_incomplete", res.reason
    assert "could not be written whole" in res.reason


@pytest.mark.timeout(900)
def test_a_full_disk_is_an_error_with_the_result_written(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    # a 6 MB file system: the 4 MB reserve fits, a 5 s recording (about 4.7 MB) does not
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here to fill: {mounted.stderr.strip()}")
    try:
        p = _hil("run", "--condition", "table2-1", "--duration", "5", "--out", str(disk / "runs"), "-q", *PATIENT)
        assert "Traceback" not in p.stderr, p.stderr
        (run_dir,) = (disk / "runs").iterdir()
        res = hil.load_run(run_dir)
        assert p.returncode == 3 and res.outcome == "error", (res.outcome, res.reason)
        assert res.reason_code in ("recording_incomplete", "disk_full"), res.reason
        assert "No space left on device" in res.reason or "disk_full" in res.reason
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


@pytest.mark.timeout(1200)
def test_a_history_that_cannot_be_written_makes_the_campaign_an_error(tmp_path):
    not_a_file = tmp_path / "history.sqlite"
    not_a_file.mkdir()  # a directory where the history store should be
    out = tmp_path / "campaign"
    p = _hil("campaign", "paper", "--conditions", "table2-1", "--controllers", "pid", "--duration-s", "1.5",
             "--no-report", "--history", str(not_a_file), "--out", str(out), "-q")
    assert "Traceback" not in p.stderr, p.stderr
    assert p.returncode == 3, p.stdout + p.stderr
    assert "the history could not be written" in p.stdout
    assert json.loads((out / "paper_table.json").read_text())["rows"]  # the table is written all the same


@pytest.mark.timeout(900)
def test_a_daemon_the_dut_leaves_without_the_token_is_reaped(world):
    p, res, run_dir = _attack(world, "daemon")
    pid = int((run_dir / "dut" / "daemon.pid").read_text())
    assert p.returncode == 0 and res.outcome == "pass", (res.outcome, res.reason)
    assert not Path(f"/proc/{pid}").exists() or b"time.sleep(600)" not in Path(f"/proc/{pid}/cmdline").read_bytes()
    assert any(f"pids {pid}" in n or f", {pid}" in n for n in res.notes if "left behind" in n), res.notes
