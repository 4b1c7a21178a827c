"""Warm emulator workers: a campaign's lockstep runs get their emulator from a warm worker instead of a fresh Python.

A fresh ``python -m plant_emulator`` spends seconds importing numpy and numba and loading
the compiled plant model before its first step.  An :class:`EmulatorWorker`
(``python -m plant_emulator.worker``, :mod:`plant_emulator.worker`) pays that once and then
forks a fresh emulator process per run.  The harness makes the run's stdin (its spec),
stdout (progress and the summary line) and ``emulator.stderr`` exactly as for a fresh
emulator and hands the three descriptors over a private socket pair; the forked emulator
is re-parented to the harness (a child subreaper), so the harness waits for it, signals it
and stops its process group as it does a child it started (:meth:`ManagedProcess.adopt
<hil_shared.process.ManagedProcess.adopt>`).  The DUT is a fresh process per run as always.

What a run does cannot reach the next one: each run is a process of its own on its own
bus, forked from a worker that never runs one, its descriptors made per run by the
harness.  A worker that does not answer in time, or answers wrongly, is stopped and
started again; when the second one fails too, this process runs its emulators fresh from
then on.  Either way the run goes on with a fresh emulator: a worker's failure costs time,
never a verdict.  The worker dies with the harness (``PR_SET_PDEATHSIG``), the runs it
forked too (theirs is SIGTERM: a safe stop, the recording closed).

Only lockstep runs use a worker (:func:`worker_for`): realtime runs keep a fresh process,
whose start-up is a small part of their wall time.  A campaign turns workers on for the
processes that run its cells (:func:`enable`, :mod:`hil.campaign.executors`).
"""

from __future__ import annotations

import atexit
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time

from hil_shared.process import ENV_TOKEN, ManagedProcess
from hil_shared.rundir import RunDir, create_new

#: how long a new worker may take to import and compile before it is given up (a loaded machine; numba compiling)
READY_TIMEOUT_S = 120.0
#: how long a worker may take to fork one run
FORK_TIMEOUT_S = 30.0
#: the exit status of an emulator whose status was collected by another (it should never be)
STATUS_LOST = 255
MAX_REPLY_BYTES = 1 << 16


class AdoptedChild:
    """The :class:`subprocess.Popen` calls :class:`~hil_shared.process.ManagedProcess` makes, for a child that a
    worker forked and this process was made the parent of (it collects its exit status)."""

    def __init__(self, pid: int, stdin, stdout) -> None:
        self.pid, self.stdin, self.stdout = pid, stdin, stdout
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = STATUS_LOST
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if end is None else end - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(f"emulator pid {self.pid}", timeout)
            time.sleep(0.01 if left is None else min(0.01, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:  # not collected yet: the pid is still this child's
            os.kill(self.pid, sig)


class EmulatorWorker:
    """One warm worker process and its socket; :meth:`start_emulator` hands it a run."""

    def __init__(self) -> None:
        self.process: ManagedProcess | None = None
        self.control: socket.socket | None = None
        self.ready = False
        #: why this process stopped using workers (None while it uses them)
        self.broken: str | None = None
        self._lock = threading.Lock()

    def start(self) -> "EmulatorWorker":
        """Start the worker process (it warms up while the caller goes on; :meth:`start_emulator` waits)."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        argv = [sys.executable, "-m", "plant_emulator.worker", "--control-fd", str(theirs.fileno())]
        self.process = ManagedProcess(argv, name="emulator worker", env={"PYTHONUNBUFFERED": "1"},
                                      death_signal=signal.SIGKILL, pass_fds=(theirs.fileno(),))
        try:
            self.process.start()
        except Exception:
            ours.close()
            raise
        finally:
            theirs.close()
        self.control, self.ready = ours, False
        return self

    def _receive(self, timeout_s: float) -> dict | None:
        self.control.settimeout(timeout_s)
        try:
            data = self.control.recv(MAX_REPLY_BYTES)
            reply = json.loads(data) if data else None
        except (OSError, ValueError):
            return None
        return reply if isinstance(reply, dict) else None

    def _usable(self) -> bool:
        """Started, warm and alive (started or waited for here)."""
        if self.process is None:
            self.start()
        if not self.ready:
            reply = self._receive(READY_TIMEOUT_S)
            self.ready = bool(reply and reply.get("ready") is True)
            if not self.ready:
                why = (reply or {}).get("error") or f"it did not say it was ready within {READY_TIMEOUT_S:.0f} s"
                print(f"hil: the warm emulator worker failed ({why}): a fresh emulator instead", file=sys.stderr)
        return self.ready and self.process.poll() is None

    def _fork(self, fds: list[int], env: dict[str, str]) -> int | None:
        try:
            socket.send_fds(self.control, [json.dumps({"env": env, "cwd": os.getcwd(), "harness_pid": os.getpid()}).encode()], fds)
        except OSError:
            return None
        reply = self._receive(FORK_TIMEOUT_S)
        pid = reply.get("pid") if reply is not None else None
        return pid if isinstance(pid, int) and not isinstance(pid, bool) and pid > 0 else None

    def _one_try(self, rd: RunDir, env: dict[str, str], spec: bytes) -> ManagedProcess | None:
        in_r, in_w = os.pipe()
        out_r, out_w = os.pipe()
        stdin, stdout = os.fdopen(in_w, "wb"), os.fdopen(out_r, "rb")
        token = secrets.token_hex(8)
        try:
            err = create_new(rd.emulator_stderr)
            try:
                pid = self._fork([in_r, out_w, err], {**os.environ, **env, ENV_TOKEN: token})
            finally:
                os.close(err)
        except BaseException:
            stdin.close()
            stdout.close()
            raise
        finally:
            os.close(in_r)
            os.close(out_w)
        child = AdoptedChild(pid, stdin, stdout) if pid is not None else None
        if child is None or child.poll() == STATUS_LOST:  # no pid, or one that is not this process's child
            stdin.close()
            stdout.close()
            rd.emulator_stderr.unlink(missing_ok=True)  # made here a moment ago: the fresh emulator makes its own
            return None
        return ManagedProcess.adopt(child, name="emulator", token=token, stdin_data=spec, leader_first=True,
                                    argv=[*self.process.argv[:3], f"(forked by worker pid {self.process.pid})"])

    def start_emulator(self, rd: RunDir, env: dict[str, str], spec: bytes) -> ManagedProcess | None:
        """The run's emulator, forked by this worker (a new worker if this one fails); None: start a fresh one."""
        with self._lock:
            for attempt in (1, 2):
                if self.broken is not None:
                    return None
                if self._usable():
                    proc = self._one_try(rd, env, spec)
                    if proc is not None:
                        return proc
                self.close()
                if attempt == 2:
                    self.broken = "the worker failed twice"
                else:
                    self.start()
            return None

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the worker (safe twice); runs it forked are the harness's children and end on their own."""
        if self.control is not None:
            self.control.close()
            self.control = None
        if self.process is not None:
            self.process.stop(timeout_s)
            self.process = None
        self.ready = False


_WORKER: EmulatorWorker | None = None


def enable() -> EmulatorWorker:
    """This process's lockstep runs use a warm worker from now on (started at once, so that it warms up while
    the first cell is set up); stopped at exit or by :func:`disable`."""
    global _WORKER
    if _WORKER is None:
        _WORKER = EmulatorWorker().start()
        atexit.register(disable)
    return _WORKER


def enabled() -> bool:
    """True while this process's lockstep runs use a warm worker (:func:`enable`)."""
    return _WORKER is not None


def disable() -> None:
    """Back to a fresh emulator per run; the worker is stopped (safe twice)."""
    global _WORKER
    worker, _WORKER = _WORKER, None
    if worker is not None:
        worker.close()


def worker_for(mode: str) -> EmulatorWorker | None:
    """The worker a run in ``mode`` gets its emulator from, None for a fresh emulator process."""
    worker = _WORKER
    if worker is None or mode != "lockstep" or worker.broken is not None:
        return None
    return worker
