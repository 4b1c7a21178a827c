"""Where a campaign's cells run: pluggable executors behind one small interface.

:func:`~hil.campaign.engine.run_cells` hands its cells to an
:class:`Executor` and gets back, in the order they finish, ``(index, CellRun)``
or ``(index, exception)``.  What the engine does with them (progress, turning a
broken worker into an ``error`` cell, keeping the order) is the same whichever
executor ran them.

=========  ====================================================================
``local``  this machine: in this process for one job, else a process pool of
           ``jobs`` workers (``spawn``), as the engine always did
``dask``   Dask distributed: a scheduler given as ``tcp://host:8786``, or a
           :class:`distributed.LocalCluster` of worker processes on this
           machine when none is given.  Each cell is one task: its emulator
           and its DUT run as child processes of one worker, on that worker's
           host-local bus.
=========  ====================================================================

A new executor (a warm-worker pool, a batch system) is a subclass with
:meth:`Executor.run` and an entry in :data:`EXECUTORS`.

Run directories from remote workers.  Before the first cell the client writes a
token file into the campaign's run directory root; a worker that reads the same
token at the same path shares the file system with the client and writes its run
directory there directly.  A worker that does not (``dask_transfer=auto``, or
always with ``return``) runs the cell in a temporary directory of its own, sends
the run directory back as a tar archive with the result, and the client unpacks
it where a local run would have put it, so the table, the report and the history
are the same as a local run's.

The settings here are declared once (:class:`ExecutorSettings`) and borrowed by
the campaign's settings and the pytest plugin's options.
"""

from __future__ import annotations

import dataclasses
import io
import os
import secrets
import signal
import shutil
import tarfile
import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

from hil_shared import settings
from hil_shared.errors import ConfigError, HilError
from hil_shared.settings import setting

if TYPE_CHECKING:  # the types only (cells imports nothing of the campaign)
    from hil.campaign.cells import CellRun, CellSpec

H = ("harness",)
EXECUTOR_CHOICES = ("local", "dask")
TRANSFER_CHOICES = ("auto", "shared", "return")
#: the token file a worker looks for to tell whether it shares the client's file system
TOKEN_NAME = ".hil-executor-token"

Runner = Callable[["CellSpec"], "CellRun"]
Outcome = tuple[int, Any]  # (index of the cell, its CellRun or the exception its worker raised)


@dataclass(frozen=True)
class ExecutorSettings:
    """Which executor runs a campaign's cells, and how it reaches its workers."""

    executor: str = setting("local", "where cells run: local (a process pool on this machine) or dask "
                            "(Dask distributed workers)", type=str, choices=EXECUTOR_CHOICES, scopes=H)
    scheduler: str | None = setting(None, "dask: scheduler address, e.g. tcp://host:8786 (default: a "
                                    "LocalCluster of worker processes on this machine)", type=str, scopes=H,
                                    env="HIL_DASK_SCHEDULER", metavar="ADDRESS")
    dask_workers: int | None = setting(None, "dask LocalCluster: worker processes (default: the jobs, "
                                       "else min(2, cores))", type=int, min=1, max=256, scopes=H)
    dask_transfer: str = setting("auto", "dask: run directories written on a file system shared with this "
                                 "machine, sent back as archives (return), or found out per worker (auto)",
                                 type=str, choices=TRANSFER_CHOICES, scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "executor settings")
        if self.scheduler is not None and self.executor != "dask":
            raise ConfigError(f"executor settings: --scheduler {self.scheduler} needs --executor dask "
                              f"(got {self.executor})")


class Executor(ABC):
    """Runs cells somewhere; yields ``(index, CellRun | exception)`` as each finishes."""

    name: str = "?"
    #: cells run side by side (the reference DUT then waits in select instead of busy-polling)
    parallel: bool = False

    @abstractmethod
    def run(self, cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        """Run every cell with ``runner``; yield each outcome once, in the order they finish."""

    def describe(self) -> str:
        return self.name

    def close(self) -> None:
        """Release workers (safe to call twice)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class LocalExecutor(Executor):
    """This machine: inline for one job, else ``jobs`` spawned worker processes."""

    name = "local"

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(1, int(jobs))
        self.parallel = self.jobs > 1

    def describe(self) -> str:
        return f"local, {self.jobs} at a time"

    def run(self, cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        if self.jobs <= 1 or len(cells) <= 1:
            for i, c in enumerate(cells):
                try:
                    yield i, runner(c)
                except Exception as err:  # noqa: BLE001 - the engine turns it into an error cell
                    yield i, err
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from hil_shared.process import end_with_parent

        # a worker ends with the campaign (killed or SIGTERM'd): SIGKILL, since a run in the worker would take a
        # SIGTERM as an operator stop and go on to the next cell; the run's emulator (SIGTERM: its recording is
        # closed) and DUT end with the worker in turn
        with ProcessPoolExecutor(max_workers=min(self.jobs, len(cells)), initializer=end_with_parent,
                                 initargs=(signal.SIGKILL,),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(runner, c): i for i, c in enumerate(cells)}
            for fut in as_completed(futures):
                try:
                    yield futures[fut], fut.result()
                except Exception as err:  # noqa: BLE001
                    yield futures[fut], err


# -- dask ------------------------------------------------------------------------------


def _runs_root(cell: "CellSpec") -> Path:
    return Path(cell.request.settings.out).resolve()


def _pack(run_dir: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        tar.add(run_dir, arcname=run_dir.name)
    return buf.getvalue()


def run_cell_on_worker(cell: "CellSpec", runner: Runner, token_path: str, token: str,
                       transfer: str) -> tuple["CellRun", bytes | None]:
    """A dask task: run one cell on this worker; send its run directory back when the file system is not shared.

    Top level so that it pickles by reference; it runs on the worker.
    """
    shared = transfer == "shared"
    if transfer == "auto":
        try:
            shared = Path(token_path).read_text() == token
        except OSError:
            shared = False
    if shared:
        return runner(cell), None
    scratch = Path(tempfile.mkdtemp(prefix="hil-cell-"))
    try:
        local = dataclasses.replace(cell, request=dataclasses.replace(
            cell.request, settings=dataclasses.replace(cell.request.settings, out=str(scratch))))
        result = runner(local)
        archive = _pack(Path(result.run_dir)) if result.run_dir is not None and Path(result.run_dir).is_dir() else None
        return result, archive
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def unpack_run(cell_run: "CellRun", archive: bytes, root: Path) -> "CellRun":
    """Unpack a run directory sent back by a worker under ``root``; point the cell (and its result.json) at it."""
    from hil_shared.documents import RunResult
    from hil_shared.rundir import RunDir

    root.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        names = {m.name.split("/", 1)[0] for m in tar.getmembers()}
        if len(names) != 1:
            raise HilError(f"worker archive holds {sorted(names)}, expected one run directory")
        (name,) = names
        target = root / name
        if target.exists():  # a local run of the same second: keep both
            target = root / f"{name}-w{secrets.token_hex(2)}"
        bad = [m.name for m in tar.getmembers() if m.name.startswith("/") or ".." in Path(m.name).parts
               or not (m.isfile() or m.isdir())]
        if bad:
            raise HilError(f"worker archive: refusing {bad[0]!r} (only plain files under one run directory)")
        tmp = Path(tempfile.mkdtemp(prefix=".unpack-", dir=root))
        try:
            try:
                tar.extractall(tmp, filter="data")
            except TypeError:  # Python < 3.11.4: no extraction filters (the members were checked above)
                tar.extractall(tmp)
            os.replace(tmp / name, target)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    cell_run.run_dir = target
    res_path = RunDir(target).result
    if cell_run.result is not None:
        cell_run.result.run_dir = str(target)
    if res_path.is_file():
        try:
            doc = RunResult.load(res_path)
            doc.run_dir = str(target)
            doc.write(res_path)
        except HilError:
            pass  # the cell's outcome already says what was wrong with it
    return cell_run


class DaskExecutor(Executor):
    """Dask distributed: a remote scheduler, or a LocalCluster of worker processes on this machine."""

    name = "dask"
    parallel = True

    def __init__(self, scheduler: str | None = None, workers: int | None = None, transfer: str = "auto") -> None:
        try:
            import distributed  # noqa: F401
        except ImportError as err:
            raise ConfigError("--executor dask needs Dask distributed: pip install 'pcds-hil[dask]'") from err
        if transfer not in TRANSFER_CHOICES:
            raise ConfigError(f"dask transfer {transfer!r}: expected one of {', '.join(TRANSFER_CHOICES)}")
        self.scheduler = scheduler
        self.workers = workers or max(1, min(2, os.cpu_count() or 1))
        self.transfer = transfer
        self._cluster = None
        self._client = None

    def describe(self) -> str:
        where = self.scheduler or f"LocalCluster of {self.workers} worker processes"
        return f"dask, {where}"

    def client(self):
        """The distributed Client (started on first use)."""
        if self._client is None:
            from distributed import Client, LocalCluster

            try:
                if self.scheduler:
                    self._client = Client(self.scheduler, timeout="30s")
                else:
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                 host="127.0.0.1", dashboard_address=None,
                                                 silence_logs=40, worker_dashboard_address=None)
                    self._client = Client(self._cluster)
            except (OSError, TimeoutError) as err:
                self.close()
                raise HilError(f"dask: cannot reach the scheduler {self.scheduler or '(LocalCluster)'}: {err}") from err
        return self._client

    def run(self, cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        if not cells:
            return
        from distributed import as_completed

        client = self.client()
        tokens: dict[Path, tuple[str, str]] = {}
        for c in cells:
            root = _runs_root(c)
            if root not in tokens:
                root.mkdir(parents=True, exist_ok=True)
                token = secrets.token_hex(16)
                (root / TOKEN_NAME).write_text(token)
                tokens[root] = (str(root / TOKEN_NAME), token)
        futures = {}
        for i, c in enumerate(cells):
            path, token = tokens[_runs_root(c)]
            fut = client.submit(run_cell_on_worker, c, runner, path, token, self.transfer, pure=False,
                                key=f"hil-cell-{i}-{c.condition}-{c.controller}-{secrets.token_hex(3)}")
            futures[fut] = i
        try:
            for fut in as_completed(list(futures)):
                i = futures[fut]
                try:
                    cell_run, archive = fut.result()
                    if archive is not None:
                        cell_run = unpack_run(cell_run, archive, _runs_root(cells[i]))
                    yield i, cell_run
                except Exception as err:  # noqa: BLE001 - the engine turns it into an error cell
                    yield i, err
        finally:
            for root in tokens:
                (root / TOKEN_NAME).unlink(missing_ok=True)

    def close(self) -> None:
        for obj in (self._client, self._cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # noqa: BLE001 - closing is best effort
                    pass
        self._client = self._cluster = None


#: executor name -> factory(settings, jobs); a new executor adds a line here
EXECUTORS: dict[str, Callable[[ExecutorSettings, int], Executor]] = {
    "local": lambda s, jobs: LocalExecutor(jobs),
    "dask": lambda s, jobs: DaskExecutor(s.scheduler, s.dask_workers or (jobs if jobs > 1 else None),
                                         s.dask_transfer),
}


def make_executor(s: ExecutorSettings | Any, jobs: int) -> Executor:
    """The executor ``s.executor`` names (``s``: ExecutorSettings, or any settings object that borrows them)."""
    name = getattr(s, "executor", "local")
    if name not in EXECUTORS:
        raise ConfigError(f"executor {name!r}: expected one of {', '.join(EXECUTORS)}")
    if not isinstance(s, ExecutorSettings):
        s = ExecutorSettings(**{f.name: getattr(s, f.name) for f in dataclasses.fields(ExecutorSettings)
                                if hasattr(s, f.name)})
    return EXECUTORS[name](s, jobs)
