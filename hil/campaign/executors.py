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

``local`` gives the processes that run two or more lockstep cells a warm emulator
worker (:mod:`hil.warm`, ``warm_emulators``): each cell's emulator is forked from it
instead of started as a fresh Python.

A new executor (a batch system) is a subclass with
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
    warm_emulators: bool = setting(True, "local: lockstep cells get their emulator forked by a warm worker "
                                   "process (imports and compiled model loaded once; the DUT is a fresh process "
                                   "per cell as always) instead of a fresh Python each", type=bool, scopes=H,
                                   env="HIL_WARM_EMULATORS")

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
    """This machine: inline for one job, else ``jobs`` spawned worker processes.

    With ``warm`` each process that runs two or more lockstep cells gets their emulators from a
    warm worker (:mod:`hil.warm`), stopped with that process.
    """

    name = "local"

    def __init__(self, jobs: int = 1, warm: bool = True) -> None:
        self.jobs = max(1, int(jobs))
        self.parallel = self.jobs > 1
        self.warm = bool(warm)

    def describe(self) -> str:
        return f"local, {self.jobs} at a time" + (", warm emulator workers" if self.warm else "")

    def _warm_for(self, cells: Sequence["CellSpec"], processes: int) -> bool:
        """Whether warm workers pay: each of ``processes`` gets two or more lockstep cells on average."""
        lockstep = sum(1 for c in cells if c.request.settings.mode == "lockstep")
        return self.warm and lockstep >= 2 * processes

    def run(self, cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        """Every cell's outcome; after the first SIGINT/SIGTERM (or a cell that came back interrupted) the queue
        stops: running cells end as operator stops, the rest are yielded as ``None`` (not run)."""
        if self.jobs <= 1 or len(cells) <= 1:
            yield from self._inline(cells, runner, self._warm_for(cells, 1))
        else:
            yield from self._pool(cells, runner)

    @staticmethod
    def _inline(cells: Sequence["CellSpec"], runner: Runner, warm: bool = False) -> Iterator[Outcome]:
        from hil import warm as warm_workers

        own = warm and not warm_workers.enabled()
        if own:
            warm_workers.enable()
        try:
            yield from LocalExecutor._each(cells, runner)
        finally:
            if own:
                warm_workers.disable()

    @staticmethod
    def _each(cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        from hil.campaign import stop

        stopped = False
        for i, c in enumerate(cells):
            if stopped or stop.requested():
                yield i, None
                continue
            try:
                got = runner(c)
            except KeyboardInterrupt:
                stopped, got = True, None
            except Exception as err:  # noqa: BLE001 - the engine turns it into an error cell
                got = err
            stopped = stopped or interrupted(got)
            if stopped:
                stop.request()
            yield i, got

    def _pool(self, cells: Sequence["CellSpec"], runner: Runner) -> Iterator[Outcome]:
        import multiprocessing
        from concurrent.futures import CancelledError, ProcessPoolExecutor, as_completed

        ctx = multiprocessing.get_context("spawn")
        stop, pids = ctx.Event(), ctx.SimpleQueue()
        workers = min(self.jobs, len(cells))

        def outcome(fut):
            try:
                return fut.result()
            except CancelledError:
                return None
            except Exception as err:  # noqa: BLE001
                return None if stop.is_set() else err

        # a worker ends with the campaign (killed or SIGTERM'd): SIGKILL, since a run in the worker would take a
        # SIGTERM as an operator stop and go on to the next cell; the run's emulator (SIGTERM: its recording is
        # closed) and DUT end with the worker in turn
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                 initargs=(stop, pids, os.getpid(), self._warm_for(cells, workers)),
                                 mp_context=ctx) as pool:
            futures = {pool.submit(_unless_stopped, runner, c): i for i, c in enumerate(cells)}
            pending = set(futures)
            try:
                for fut in as_completed(futures):
                    pending.discard(fut)
                    got = outcome(fut)
                    yield futures[fut], got
                    if interrupted(got):  # a worker's run took the signal first (Ctrl-C reaches the whole group)
                        raise KeyboardInterrupt
            except KeyboardInterrupt:
                from hil.campaign import stop as campaign_stop

                campaign_stop.request()
                with _signals_counted():
                    stop.set()  # queued cells are not started; running ones are stopped as by Ctrl-C
                    while not pids.empty():
                        try:
                            os.kill(pids.get(), signal.SIGINT)
                        except ProcessLookupError:
                            pass
                    for fut in pending:
                        fut.cancel()
                    for fut in as_completed(pending):
                        yield futures[fut], outcome(fut)


#: set in each pool worker (:func:`_worker_init`): the campaign asked its queue to stop
_STOP: Any = None


def _worker_init(stop, pids, campaign_pid: int, warm: bool = False) -> None:
    """A pool worker: dies with the campaign (``campaign_pid``: a campaign killed while this worker was still
    importing is seen here too), ignores SIGINT between cells (a run takes it during a cell), says its pid so
    that the campaign can stop its run, and knows the campaign's stop flag; with ``warm`` it starts its warm
    emulator worker (:mod:`hil.warm`), which dies with it."""
    global _STOP
    from hil_shared.process import end_with_parent

    end_with_parent(signal.SIGKILL, parent=campaign_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STOP = stop
    if warm:
        from hil import warm as warm_workers

        warm_workers.enable()
    pids.put(os.getpid())


def _unless_stopped(runner: Runner, cell: "CellSpec"):
    """Run ``cell`` unless the campaign's queue was stopped (then None: not run)."""
    if _STOP is not None and _STOP.is_set():
        return None
    return runner(cell)


def interrupted(got: Any) -> bool:
    """True for a cell whose run was stopped by the operator (SIGINT/SIGTERM)."""
    res = getattr(got, "result", None)
    return getattr(res, "reason_code", None) == "operator_stop"


class _signals_counted:
    """While the queue winds down, further SIGINT/SIGTERM to the campaign are ignored (main thread only)."""

    def __enter__(self):
        import threading

        self._old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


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


#: the most a run directory sent back by a worker may hold, its files together (a gzip archive of zeros expands
#: a thousandfold: the sizes the members declare are checked before a byte is written)
MAX_RUN_ARCHIVE_BYTES = 1 << 30
#: the most members (files and directories) such an archive may have
MAX_RUN_ARCHIVE_MEMBERS = 10_000


def _refuse(why: str) -> HilError:
    return HilError(f"worker archive: {why}; nothing was unpacked")


def _checked_members(tar: tarfile.TarFile, max_bytes: int) -> tuple[str, list[tarfile.TarInfo]]:
    """``(run directory name, members)`` of a worker's archive, each member checked as it is read.

    One directory at the top and everything under it; only directories and plain files
    (no links, devices, sparse files, absolute names or ``..``); every file at most
    ``max_bytes`` (a JSON document at most the bounded reader's
    :data:`~hil_shared.rundir.MAX_DOCUMENT_BYTES`), all of them together at most
    ``max_bytes``.  The first member that breaks a rule stops the reading, so a bomb is
    never expanded past its first oversized header.
    """
    from pathlib import PurePosixPath

    from hil_shared.rundir import MAX_DOCUMENT_BYTES

    top: str | None = None
    members: list[tarfile.TarInfo] = []
    total = 0
    while True:
        m = tar.next()
        if m is None:
            break
        parts = PurePosixPath(m.name).parts
        if m.name.startswith("/") or ".." in parts or not (m.isfile() or m.isdir()) or m.issparse():
            raise _refuse(f"refusing {m.name!r} (only plain files and directories under one run directory)")
        if top is None:
            if not m.isdir() or len(parts) != 1:
                raise _refuse(f"its first member {m.name!r} is not a run directory (a directory at the top)")
            top = parts[0]
        elif len(parts) < 2 or parts[0] != top:
            raise _refuse(f"{m.name!r} is outside the run directory {top!r} (one run directory per archive)")
        if len(members) >= MAX_RUN_ARCHIVE_MEMBERS:
            raise _refuse(f"more than {MAX_RUN_ARCHIVE_MEMBERS} members")
        if m.isfile():
            limit = MAX_DOCUMENT_BYTES if m.name.endswith(".json") else max_bytes
            if m.size > limit:
                raise _refuse(f"{m.name!r} declares {m.size} bytes, more than the {limit} allowed")
            total += m.size
            if total > max_bytes:
                raise _refuse(f"its files declare more than the {max_bytes} bytes a run directory may hold")
        members.append(m)
    if top is None:
        raise _refuse("it is empty")
    return top, members


def unpack_run(cell_run: "CellRun", archive: bytes, root: Path, max_bytes: int = MAX_RUN_ARCHIVE_BYTES
               ) -> "CellRun":
    """Unpack a run directory sent back by a worker under ``root``; point the cell (and its result.json) at it.

    The archive is untrusted: it is refused (HilError, nothing written) unless it is one
    run directory of plain files within the bounds of :func:`_checked_members`.  It is
    unpacked into a temporary directory under ``root`` and renamed into place whole.
    """
    import zlib

    from hil_shared.documents import RunResult
    from hil_shared.rundir import RunDir

    root.mkdir(parents=True, exist_ok=True)
    try:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
            name, members = _checked_members(tar, max_bytes)
            target = root / name
            if target.exists():  # a local run of the same second: keep both
                target = root / f"{name}-w{secrets.token_hex(2)}"
            tmp = Path(tempfile.mkdtemp(prefix=".unpack-", dir=root))
            try:
                try:
                    tar.extractall(tmp, members=members, filter="data")
                except TypeError:  # Python < 3.11.4: no extraction filters (the members were checked above)
                    tar.extractall(tmp, members=members)
                os.replace(tmp / name, target)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    except (tarfile.TarError, EOFError, zlib.error) as err:
        raise _refuse(f"cannot be read or unpacked as a gzip tar archive ({type(err).__name__}: {err})") from None
    cell_run.run_dir = target
    res_path = RunDir(target).result
    if cell_run.result is not None:
        cell_run.result.run_dir = str(target)
    try:
        doc = RunResult.load(res_path)  # the bounded, typed reader: a worker's documents are untrusted
        doc.run_dir = str(target)
        doc.write(res_path)
    except HilError:
        pass  # missing or damaged: the cell's outcome already says what was wrong with it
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
    "local": lambda s, jobs: LocalExecutor(jobs, s.warm_emulators),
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
