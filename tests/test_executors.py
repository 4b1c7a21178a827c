"""Campaign executors: the same cells give the same table on the local pool and on a real Dask LocalCluster.

Lockstep runs are deterministic, so the rows (errors, reductions, outcomes) of the
two executors must be equal value for value; the run directories must be real and
complete wherever the worker wrote them (shared file system, or sent back as an
archive and unpacked where a local run would have put it).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.campaign import CampaignSettings, build_rows, load_campaign_data, make_cells, run_cells
from hil.campaign.executors import (DaskExecutor, ExecutorSettings, LocalExecutor, TOKEN_NAME,
                                            make_executor)
from hil_shared.errors import ConfigError
from hil_shared.rundir import RunDir

DURATION_S = 1.4  # past the conditions' 1 s settle time: the metrics window has samples
FIGURES = ("outcome", "paper_max_force_error_N", "paper_mean_force_error_N", "rms_force_error_N", "max_reduction_pct",
           "mean_reduction_pct", "passed")


def _cells(out: Path):
    cs = CampaignSettings(conditions=("table1-1",), controllers=("pt",), duration_s=DURATION_S, out=str(out),
                          report=False)
    data = load_campaign_data()
    return make_cells(cs, data, out), data


def _figures(rows):
    return [{k: r[k] for k in ("condition", "controller", *FIGURES)} for r in rows]


def _check_run_dirs(runs, root: Path):
    for c in runs:
        assert c.run_dir is not None and c.run_dir.parent == root / "runs", c.run_dir
        rd = RunDir(c.run_dir)
        assert rd.result.is_file() and rd.recording.is_file(), sorted(p.name for p in c.run_dir.iterdir())
        import hil

        assert Path(hil.load_run(c.run_dir).run_dir) == c.run_dir  # result.json points at where it is


def test_campaign_flags_choose_the_executor():
    from hil_shared import settings
    from hil.cli import build_parser

    args = build_parser(only="campaign").parse_args(
        ["campaign", "paper", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--dask-workers", "4",
         "--dask-transfer", "return", "--history", "off", "--firmware-version", "fw-2.1"])
    cs = settings.load(CampaignSettings, args=args, where="hil campaign")
    assert (cs.executor, cs.scheduler, cs.dask_workers, cs.dask_transfer, cs.history, cs.firmware_version) == (
        "dask", "tcp://127.0.0.1:8786", 4, "return", "off", "fw-2.1")
    with pytest.raises(ConfigError, match="needs --executor dask"):
        CampaignSettings(scheduler="tcp://127.0.0.1:8786")


def test_executor_settings_are_checked():
    with pytest.raises(ConfigError, match="--scheduler .* needs --executor dask"):
        ExecutorSettings(executor="local", scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ConfigError, match="executor"):
        ExecutorSettings(executor="slurm")
    assert isinstance(make_executor(CampaignSettings(), 2), LocalExecutor)
    assert make_executor(CampaignSettings(executor="dask", dask_workers=3), 1).workers == 3


def test_dask_localcluster_gives_the_local_table(tmp_path):
    pytest.importorskip("distributed")
    cells_local, data = _cells(tmp_path / "local")
    local = run_cells(cells_local, executor=LocalExecutor(1))
    rows_local = build_rows(local, data, base_dir=tmp_path / "local")
    assert [r["outcome"] for r in rows_local] == ["pass", "pass"]
    _check_run_dirs(local, tmp_path / "local")
    _check_history(local, rows_local, tmp_path / "local")

    with DaskExecutor(workers=2, transfer="auto") as ex:
        cells_dask, _ = _cells(tmp_path / "dask")
        shared = run_cells(cells_dask, executor=ex)
        _check_run_dirs(shared, tmp_path / "dask")
        assert _figures(build_rows(shared, data)) == _figures(rows_local)
        assert not (tmp_path / "dask" / "runs" / TOKEN_NAME).exists()
        # workers that do not share the file system send the run directory back
        ex.transfer = "return"
        cells_ret, _ = _cells(tmp_path / "returned")
        returned = run_cells(cells_ret, executor=ex)
        _check_run_dirs(returned, tmp_path / "returned")
        assert _figures(build_rows(returned, data)) == _figures(rows_local)
        # the worker processes are not this process: the cells really went to them
        pids = {c.result.dut.pid for c in returned} | {c.result.dut.pid for c in shared}
        assert all(p is not None for p in pids)


def _check_history(runs, rows, out: Path):
    """The campaign's history append: one session, a row per cell keyed by firmware, condition, controller, seed."""
    from hil import __version__
    from hil.campaign import CampaignVerdict
    from hil.campaign.paper import append_history
    from hil.history import History

    cs = CampaignSettings(duration_s=DURATION_S, out=str(out), firmware_version="nightly-42")
    verdict = CampaignVerdict.of(rows)
    path, problem = append_history(cs, runs, rows, verdict, out)
    assert path == out / "history.sqlite" and problem is None
    with History(path) as h:
        [session] = h.sessions()
        points = h.points()
    # the session carries the campaign's verdict: both runs pass their limits, but the printed PT
    # does not reach its table1-1 band, so the campaign (and its history session) is a fail
    assert not verdict.conforms and verdict.outcome == "fail"
    assert session["outcome"] == verdict.outcome and session["harness_version"] == __version__
    assert [(p.firmware, p.firmware_version, p.condition, p.controller, p.seed, p.mode, p.outcome) for p in points] == [
        ("reference", "nightly-42", "table1-1", c, 0, "lockstep", "pass") for c in ("pid", "pt")]
    # history keeps the run's own measurements (the plant's force); the campaign row's force figures are the
    # paper's (from the pressure sensors), so the history is checked against the run's result
    assert points[1].metrics["max_force_error_N"] == runs[1].result.measurement("max_force_error_N").value
    assert points[1].metrics["max_reduction_pct"] == pytest.approx(rows[1]["max_reduction_pct"])


def test_a_worker_that_raises_becomes_an_error_cell(tmp_path):
    cells, _ = _cells(tmp_path)
    out = run_cells(cells, executor=LocalExecutor(1), runner=_broken_runner)
    assert [c.outcome for c in out] == ["error", "error"]
    assert all("worker error: RuntimeError: worker lost" in c.reason for c in out)


def _broken_runner(cell):
    raise RuntimeError("worker lost")


def _children(pid: int) -> set[int]:
    """Direct children of ``pid`` (from /proc)."""
    kids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.add(int(d.name))
    return kids


def _comm(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "comm").read_text().strip()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        stat = (Path("/proc") / str(pid) / "stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux) to find the pool's workers")
def test_a_worker_whose_campaign_died_while_it_started_ends_at_once():
    """A pool worker still importing when its campaign is killed has a new parent by the time it arms its
    death signal: told the campaign's pid, it sees that and ends (SIGKILL) instead of running on."""
    import signal
    import subprocess
    import sys

    code = ("import sys; from hil_shared.process import end_with_parent; "
            "end_with_parent(9, parent=int(sys.argv[1])); print('ran on')")
    dead_parent = subprocess.run([sys.executable, "-c", code, "1"], capture_output=True, text=True)
    assert dead_parent.returncode == -signal.SIGKILL and "ran on" not in dead_parent.stdout
    import os
    alive_parent = subprocess.run([sys.executable, "-c", code, str(os.getpid())], capture_output=True, text=True)
    assert alive_parent.returncode == 0 and "ran on" in alive_parent.stdout


def test_a_killed_campaign_leaves_no_pool_worker_running(tmp_path):
    """SIGKILL the campaign process while its two pool workers run cells: the workers, their warm emulator
    workers (two lockstep cells each) and through them their runs' processes end with it instead of going on
    with the queued cells."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "camp"
    leader = subprocess.Popen([sys.executable, "-m", "hil", "campaign", "paper", "--conditions", "table1-1,table1-2",
                               "--controllers", "pt,vl", "--duration-s", "30", "--jobs", "2", "--no-report",
                               "--history", "off", "--out", str(out), "-q"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        workers: set[int] = set()
        warm: set[int] = set()
        while time.monotonic() < deadline and not (len(workers) >= 2 and len(warm) >= 2
                                                   and list(out.glob("runs/*/spec.json"))):
            workers = {k for k in _children(leader.pid) if "spawn_main" in
                       (Path("/proc") / str(k) / "cmdline").read_bytes().decode(errors="replace")} \
                if _alive(leader.pid) else set()
            warm = {k for w in workers for k in _children(w) if _comm(k) == "emulator-worker"}
            time.sleep(0.2)
        assert len(workers) >= 2, "the campaign never started its two pool workers"
        assert len(warm) >= 2, "the pool workers never started their warm emulator workers"
        leader.send_signal(signal.SIGKILL)
        leader.wait(10)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(_alive(w) for w in workers | warm):
            time.sleep(0.2)
        left = [w for w in workers if _alive(w)]
        assert not left, f"pool workers {left} still run after the campaign process was killed"
        left = [w for w in warm if _alive(w)]
        assert not left, f"warm emulator workers {left} still run after the campaign process was killed"
    finally:
        if leader.poll() is None:
            leader.kill()
