"""One run: resolve the request, start emulator and DUT on one fresh bus, supervise, judge, write ``result.json``.

The data flow (``docs/architecture.md``): ``RunRequest`` -> ``resolve`` (everything
checked) -> ``spec.json`` -> emulator -> ``emulator.json``; DUT environment ->
DUT -> ``dut_report.json``; both -> :mod:`~hil.verdict` -> ``result.json``.

Supervision: the emulator ends a run by itself (finished, or a safe stop when the
DUT goes silent), so the harness never kills it for being slow to finish its own
work (closing the recording, writing its summary).  The only bound is the wall
clock on the whole run (:func:`~hil.spec.wall_timeout_s`); when it is hit
the outcome is ``error`` (``wall_timeout``) and the reason says what was still
running.  SIGINT and SIGTERM to the harness stop both children and still write
``result.json`` (``error``/``operator_stop``).
"""

from __future__ import annotations

import os
import select
import signal
import sys
import threading
import time
import traceback
from typing import TextIO

from hil_shared.documents import DocumentError, DutInfo, DutReport, EmulatorSummary, RunResult
from hil_shared.errors import DutError, HilError
from hil import result as result_mod
from hil.environment import undeclared_environment, undeclared_note, warn_undeclared
from hil.processes import EmulatorProcess, dut_adapter_for
from hil.progress import Progress
from hil.warm import worker_for
from hil.spec import ResolvedRun, RunRequest, resolve
from hil.verdict import Supervision
from hil_shared.process import children_of_this_process, exit_text, now_iso, stop_adopted, tail
from hil_shared import rundir
from hil_shared.rundir import RunDir
from hil import verdict as verdict_mod
from hil.custody import Custody
from hil.record_check import recording_problem
from hil_shared.conditions import redefinition_note

POLL_S = 0.05
#: disk set aside at the start of a run so that result.json fits even when the run fills the disk
RESULT_RESERVE_BYTES = 4 * 1024 * 1024
#: how often the harness looks for what a DUT's process left running (a /proc scan)
TREE_CHECK_S = 0.5


class _Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM to the harness, raised in the main thread so that everything is stopped and written."""


class _interruptible:
    """While a run is supervised (main thread only), the first SIGINT or SIGTERM interrupts it; every later one
    is counted, never raised, so that stopping the children and writing ``result.json`` always finish (each
    bounded by the stop timeout), however impatient the user."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self):
        self._old: dict = {}
        self.first: str | None = None
        self.more = 0
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):  # noqa: ARG001
        if self.first is None:
            self.first = signal.Signals(signum).name
            raise _Interrupted(self.first)
        self.more += 1

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def run(request: RunRequest, progress: bool | TextIO = False, watch=None) -> RunResult:
    """Run ``request``; ``result.json`` is in the run directory whatever happened.

    ``watch``: called with the run directory before the emulator starts; what it returns is
    ``close()``d when the run's processes have ended (the live view, :mod:`hil.live_view`).
    Raises :class:`~hil_shared.errors.ConfigError` before anything starts (and before
    any directory is made) for an invalid request.
    """
    r = resolve(request)
    with _interruptible() as guard:  # from the moment the run directory exists, a signal is an operator stop
        rd = RunDir.create(r.settings.out, f"{r.condition.id}-{r.dut.label()}").hold()
        watcher = watch(rd.path) if watch is not None else None
        try:
            return _run_resolved(r, rd, progress, guard)
        finally:
            rd.release()
            if watcher is not None:
                watcher.close()


def _run_resolved(r: ResolvedRun, rd: RunDir, progress: bool | TextIO, guard: "_interruptible") -> RunResult:
    s = r.settings
    bar = Progress.to(progress, f"{r.condition.id} {r.dut.label()} {s.mode}")
    sup = Supervision()
    stray = undeclared_environment()
    if stray:
        warn_undeclared(stray)
        sup.notes.append(undeclared_note(stray))
        sup.undeclared_environment = stray
    started_at = now_iso()
    t0 = time.monotonic()
    emu: EmulatorProcess | None = None
    adapter = None
    custody = Custody(rd)
    children_before = children_of_this_process()
    redefined = redefinition_note(r.condition)
    if redefined:
        sup.notes.append(redefined)
        print(f"hil: warning: {redefined}", file=sys.stderr)
    try:
        try:
            if not rd.reserve(RESULT_RESERVE_BYTES):
                sup.notes.append(f"could not set {RESULT_RESERVE_BYTES} bytes aside for result.json (the disk "
                                 f"is full?)")
            spec = custody.publish(rundir.SPEC, r.emulator_spec(str(rd.path)).to_json())
            custody.publish(rundir.RUN_SPEC, r.request.as_json())
            emu = EmulatorProcess(rd, r.bus.to_env(), spec, worker_for(s.mode)).start()
            sup.emulator_started = emu.started
            adapter = dut_adapter_for(r)
            try:
                adapter.start(r.bus, rd.path, dict(r.dut.dut_env))
                sup.dut_pid = _tell_dut_pid(rd, adapter)
                sup.dut_placement = _place_dut(r, sup.dut_pid)
            except DutError as err:
                sup.dut_start_failed = str(err)
            _supervise(r, emu, adapter, sup, t0, bar)
        finally:
            _stop_children(r, emu, adapter, sup, children_before)
    except (KeyboardInterrupt, _Interrupted) as err:
        sup.interrupted = str(err) if isinstance(err, _Interrupted) else "SIGINT"
        _stop_children(r, emu, adapter, sup, children_before)
    except Exception as err:  # noqa: BLE001 - whatever happened, stop everything and write the result
        sup.internal_error = f"{type(err).__name__}: {err}"
        sup.notes.append(traceback.format_exc(limit=5))
        _stop_children(r, emu, adapter, sup, children_before)
    bar.done()
    if guard.more:
        sup.notes.append(f"{guard.more} more signal(s) came while the run was being stopped and written: "
                         f"counted, not acted on")
    return _collect(r, rd, custody, emu, adapter, sup, started_at, time.monotonic() - t0)


def _supervise(r: ResolvedRun, emu: EmulatorProcess, adapter, sup: Supervision, t0: float, bar: Progress) -> None:
    """Wait for the emulator to end by itself, noting when the DUT ends; bounded by the run's wall time.

    The DUT has ended when its process has and nothing it started runs on: a
    launcher that exits while the firmware it started still runs is noted, and the
    DUT counts as running until that firmware ends too.  The wait sleeps on the
    DUT's pidfd, so its exit wakes the harness at once; the emulator is then told
    (:data:`~plant_emulator.stop_request.DUT_EXITED_SIGNAL`) and safe-stops with
    Reason ``dut_exited`` at its next step or wait, instead of waiting out its
    start-up or heartbeat bounds.
    """
    deadline = t0 + r.wall_timeout_s
    launcher_exit = None
    next_tree_check = 0.0
    exit_fd = _exit_fd(adapter) if adapter is not None and not sup.dut_start_failed else None
    try:
        while emu.poll() is None:
            now = time.monotonic()
            p = emu.progress
            bar.bar(p.get("progress") if p else None, p.get("total") if p else None)
            if adapter is not None and sup.dut_exit is None and not sup.dut_start_failed:
                status = adapter.poll() if launcher_exit is None else launcher_exit
                if status is not None and now >= next_tree_check:
                    lingering = adapter.lingering()
                    if lingering and launcher_exit is None:
                        launcher_exit = status
                        sup.notes.append(f"the DUT's process (pid {adapter.info().get('pid')}) ended with "
                                         f"{exit_text(status)} at {_at(p)}, {now - t0:.2f} s after the start, "
                                         f"while processes it started run on (pids {', '.join(map(str, lingering))}):"
                                         f" the DUT runs until they end")
                    if lingering:
                        next_tree_check = now + TREE_CHECK_S
                    else:
                        sup.dut_exit = status
                        sup.dut_ended_early = True
                        sup.dut_ended_wall_s = now - t0
                        sup.dut_ended_step = p.get("progress") if p else None
                        sup.dut_exit_seen_ns = time.monotonic_ns()
                        emu.tell_dut_exited()
                        sup.emulator_told_ns = time.monotonic_ns()
                        exit_fd = _close_fd(exit_fd)
            if now > deadline:
                dut = "" if sup.dut_exit is not None else " and the DUT"
                sup.wall_timeout = (f"the run did not end within its bound of {r.wall_timeout_s:.0f} s "
                                    f"(wall_timeout_s); still running: the emulator ({_at(p)}){dut}")
                return
            if exit_fd is not None and launcher_exit is None:
                select.select([exit_fd], [], [], POLL_S)  # wakes at the DUT's exit
            else:
                time.sleep(POLL_S)
        sup.emulator_ended_ns = time.monotonic_ns()
    finally:
        _close_fd(exit_fd)


def _tell_dut_pid(rd: RunDir, adapter) -> int | None:
    """``dut.pid``: the DUT process's pid, for the emulator's starvation watch (realtime; checked afterwards
    against the pid the harness holds, since the DUT can write in the run directory too)."""
    pid = adapter.info().get("pid")
    if isinstance(pid, int):
        rd.publish(rundir.DUT_PID, f"{pid}\n".encode())  # not redirectable by anything the DUT planted
        return pid
    return None


def _place_dut(r: ResolvedRun, pid: int | None) -> dict | None:
    """Realtime: the DUT's process on its CPUs at its SCHED_FIFO priority (:mod:`hil.placement`); what was done."""
    from hil.placement import dut_cpus, place_process

    dut = r.dut
    if r.settings.mode != "realtime":
        return None
    if not dut.dut_realtime:
        return {"applied": {}, "skipped": {"all": "dut_realtime is off: the DUT schedules itself"}}
    if pid is None:
        return {"applied": {}, "skipped": {"all": "no DUT process (external hardware)"}}
    cpus, why = dut_cpus(dut.dut_cpu, r.settings.cpu)
    placed = place_process(pid, cpus, dut.dut_rt_priority)
    placed["cpus_because"] = why
    return placed


def _exit_fd(adapter) -> int | None:
    """A pidfd of the DUT's process (readable once it has ended), None where there is none (no process,
    an older kernel): the supervision then polls every :data:`POLL_S`."""
    pid = adapter.info().get("pid")
    if not isinstance(pid, int) or not hasattr(os, "pidfd_open"):
        return None
    try:
        return os.pidfd_open(pid)
    except OSError:
        return None


def _close_fd(fd: int | None) -> None:
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass


def _at(progress: dict | None) -> str:
    return f"step {progress.get('progress')}/{progress.get('total')}" if progress else "before step 0"


def _wait_for_dut(adapter, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for the DUT's process and everything it started to end; True if they did."""
    deadline = time.monotonic() + timeout_s
    while True:
        if adapter.poll() is not None and not adapter.lingering():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(min(TREE_CHECK_S, POLL_S * 4))


def _stop_children(r: ResolvedRun, emu: EmulatorProcess | None, adapter, sup: Supervision,
                   children_before: set[int] = frozenset()) -> None:
    """Emulator first (its safe stop tells the DUT to exit), then the DUT: its grace to exit, then SIGTERM."""
    s = r.settings
    if emu is not None and emu.poll() is None:
        sup.notes.append("emulator stopped by the harness (SIGTERM)")
        emu.stop(s.stop_timeout_s)
    elif emu is not None:
        emu.stop(s.stop_timeout_s)  # reaps the reader thread and anything left in its group
    if adapter is not None:
        try:
            if not sup.dut_start_failed and not _wait_for_dut(adapter, s.dut_exit_grace_s):
                sup.notes.append("the DUT did not exit by itself after the run: stopped (SIGTERM)")
                sup.dut_stopped_by_harness = adapter.poll() is None
            adapter.stop(s.stop_timeout_s)
        except HilError as err:
            sup.notes.append(f"stopping the DUT failed: {err}")
        strays = adapter.info().get("strays_stopped")
        if strays:
            sup.notes.append(f"stopped {len(strays)} process(es) the DUT had started outside its process group "
                             f"(pids {', '.join(map(str, strays))})")
        if sup.dut_exit is None:
            sup.dut_exit = adapter.poll()
    adopted = stop_adopted(children_before, {p for p in (emu.process.pid if emu else None,
                                                         (adapter.info().get("pid") if adapter else None)) if p})
    if adopted:
        sup.notes.append(f"stopped {len(adopted)} process(es) left behind without the run's token (a daemon the DUT "
                         f"started, re-parented to the harness; pids {', '.join(map(str, adopted))})")


def _emulator_summary(emu: EmulatorProcess | None) -> tuple[dict | None, EmulatorSummary | None, str | None]:
    """The summary the emulator sent on its private channel: ``(raw, summary, problem)``; never the file."""
    sent = emu.summary if emu is not None else None
    if sent is None:
        return None, None, "it sent no summary on its channel (its stdout)"
    data, problem = sent
    if problem is not None:
        return None, None, problem
    try:
        return data, EmulatorSummary.parse(data, "emulator summary"), None
    except DocumentError as err:
        return None, None, str(err)


def _collect(r: ResolvedRun, rd: RunDir, custody: Custody, emu, adapter, sup: Supervision, started_at: str,
             wall_s: float) -> RunResult:
    rd.free_reserve()
    raw, summary, problem = _emulator_summary(emu)
    if raw is not None:
        custody.hold(rundir.EMULATOR_SUMMARY, raw)
    try:
        tampered = custody.restore()  # every DUT process is gone: the harness's own copies go back in place
    except OSError as err:  # a full disk: the verdict still rests on the copies held
        tampered = []
        sup.notes.append(f"the harness's documents could not all be written again: {err.strerror or err}")
    for name in tampered:
        sup.notes.append(f"{name} was changed while the run ran (not by the harness): replaced by the harness's "
                         f"own copy; the verdict rests on that copy")
    if rd.moved():
        sup.notes.append(f"the run directory {rd.path} was renamed or replaced while the run ran: the harness "
                         f"wrote its documents into the directory it created")
    sup.recording_problem = recording_problem(rd, summary, r.settings.record)
    report, report_problem = DutReport.read(rd.dut_report, rd.dut_stdout)
    if emu is not None:
        sup.emulator_exit = emu.poll()
    sup.dut_stderr_tail = tail(rd.dut_stderr)
    sup.emulator_stderr_tail = tail(rd.emulator_stderr)
    info = adapter.info() if adapter is not None else {"adapter": r.dut.dut_adapter}
    dut = DutInfo(adapter=info.get("adapter"), label=r.dut.label(), name=r.dut.label(),
                  firmware_version=r.dut.firmware_version or (report.version if report is not None else None),
                  controller=None if (r.dut.dut_cmd or r.dut.external or r.dut.dut_lib) else (r.dut.controller
                                                                            or r.request.reference.controller),
                  argv=info.get("argv"), pid=info.get("pid"), exit_code=info.get("exit_code"),
                  signal=info.get("signal"), started_at=info.get("started_at"), ended_at=info.get("ended_at"),
                  stopped_by_harness=bool(info.get("stopped_by_harness")), report=report,
                  report_problem=report_problem if adapter is not None and r.dut.external is None else None)
    res = result_mod.build(r, rd, summary, problem, dut, report, sup, started_at, wall_s)
    res.documents, res.tampered = custody.digests(), tampered
    _publish_result(rd, res)
    return res


def _publish_result(rd: RunDir, res: RunResult) -> None:
    """``result.json``; on a full disk as much of it as fits (outcome ``error``, reason ``disk_full``)."""
    try:
        rd.publish_json(rundir.RESULT, res.to_json())
        return
    except OSError as err:
        why = err.strerror or str(err)
    text = f"result.json could not be written whole ({why}); this is its short form"
    if res.outcome != "error":
        res.outcome, res.exit_code = "error", verdict_mod.EXIT_ERROR
        res.reason_code, res.reason = "disk_full", f"disk_full: {text}"
    res.notes.append(text)
    short = {k: v for k, v in res.to_json().items()
             if k in ("format", "outcome", "exit_code", "run_dir", "condition", "reason_code", "reason", "failure",
                      "measurements", "notes", "documents", "tampered", "steps", "force_window")}
    try:
        rd.publish_json(rundir.RESULT, short, indent=None)
    except OSError as err:
        print(f"hil: {rd.path}: result.json cannot be written ({err.strerror or err}): {res.outcome}: {res.reason}",
              file=sys.stderr)
