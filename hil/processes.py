"""The run's two children: the emulator process and the DUT (through its adapter), one lifecycle each.

:class:`EmulatorProcess` is ``python -m plant_emulator --spec RUN_DIR/spec.json``
as a :class:`~hil_shared.process.ManagedProcess`, with a reader thread that keeps its
newest progress line and copies its stdout to ``emulator.stdout``.
:func:`dut_adapter_for` picks the DUT's adapter (the reference DUT goes through
the same :class:`~dut_adapters.launch.process.ProcessAdapter` your firmware does).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from pathlib import Path

from dut_adapters.launch.base import DutAdapter
from hil.spec import ResolvedRun, reference_dut_argv
from hil_shared.process import ManagedProcess
from hil_shared.protocol.codec import DEFAULT_DBC
from hil_shared.rundir import RunDir
from plant_emulator.stop_request import DUT_EXITED_SIGNAL


class _OutputReader(threading.Thread):
    """Reads the emulator's stdout: keeps the newest progress line and its summary, copies the rest to a file.

    The summary line (:data:`hil_shared.channel.SUMMARY_MARK`) is what the harness
    judges: it came through this pipe, which no DUT holds, not through a file the DUT
    could have rewritten.
    """

    def __init__(self, pipe, copy_path: Path) -> None:
        super().__init__(name="emulator-stdout", daemon=True)
        self.pipe = pipe
        self.copy_path = copy_path
        self.progress: dict | None = None
        #: ``(value, problem)`` of the summary line, None until it came
        self.summary: tuple | None = None

    def run(self) -> None:
        from hil_shared.channel import parse_summary_line

        from hil_shared.rundir import create_new

        with os.fdopen(create_new(self.copy_path), "wb", buffering=0) as copy:
            for raw in iter(lambda: self.pipe.readline(MAX_LINE_BYTES), b""):
                summary = parse_summary_line(raw)
                if summary is not None:
                    self.summary = summary
                    continue
                try:
                    copy.write(raw)
                    copy.flush()
                except OSError:  # a full disk: keep reading (the summary line still has to come)
                    pass
                line = raw.strip()
                if line.startswith(b"{") and b"progress" in line:
                    try:
                        data = json.loads(line)
                    except ValueError:
                        continue
                    if isinstance(data, dict) and "progress" in data:
                        self.progress = data
        try:
            self.pipe.close()
        except OSError:
            pass


#: the longest stdout line read whole (the summary line; a few hundred kB at most)
MAX_LINE_BYTES = 32 * 1024 * 1024


def emulator_argv() -> list[str]:
    """The emulator's command line: its spec on stdin, its summary on stdout (:mod:`hil_shared.channel`)."""
    from hil_shared.channel import SPEC_FROM_STDIN

    return [sys.executable, "-m", "plant_emulator", "--spec", SPEC_FROM_STDIN, "--progress", "--summary-stdout"]


class EmulatorProcess:
    """The emulator of one run; ``spec`` is the bytes of its ``spec.json`` (given on its stdin).

    With a ``worker`` (:class:`hil.warm.EmulatorWorker`) the emulator is forked by that warm
    worker instead of started fresh (a fresh one when the worker fails); ``started`` says which.
    """

    def __init__(self, rd: RunDir, env: dict[str, str], spec: bytes, worker=None) -> None:
        self.rd = rd
        self.env, self.spec, self.worker = {**env, "PYTHONUNBUFFERED": "1"}, spec, worker
        #: how the emulator was started: "warm worker" or "fresh process" (None before start)
        self.started: str | None = None
        self.process = ManagedProcess(emulator_argv(), stdin_data=spec,
                                      name="emulator", env=self.env,
                                      stderr=rd.emulator_stderr, pipe_stdout=True,
                                      # harness gone: safe stop, recording closed; a stop goes to the
                                      # emulator, never straight to its recording writer
                                      death_signal=signal.SIGTERM, leader_first=True)
        self.reader: _OutputReader | None = None

    def start(self) -> "EmulatorProcess":
        forked = self.worker.start_emulator(self.rd, self.env, self.spec) if self.worker is not None else None
        if forked is not None:
            self.process, self.started = forked, "warm worker"
        else:
            self.process.start()
            self.started = "fresh process"
        self.reader = _OutputReader(self.process.stdout, self.rd.emulator_stdout)
        self.reader.start()
        return self

    @property
    def progress(self) -> dict | None:
        return self.reader.progress if self.reader is not None else None

    @property
    def summary(self) -> tuple | None:
        """``(value, problem)`` of the summary the emulator sent on its stdout; None if it sent none."""
        return self.reader.summary if self.reader is not None else None

    def poll(self) -> int | None:
        return self.process.poll()

    def wait(self, timeout_s: float) -> int | None:
        return self.process.wait(timeout_s)

    def tell_dut_exited(self) -> None:
        """Tell the emulator that the DUT's process has ended: it safe-stops with Reason ``dut_exited``."""
        self.process.send_signal(DUT_EXITED_SIGNAL)

    def stop(self, timeout_s: float) -> int | None:
        """SIGTERM (the emulator safe-stops, closes its recording, writes its summary), SIGKILL after the timeout."""
        status = self.process.stop(timeout_s)
        if self.reader is not None:
            self.reader.join(timeout=2.0)
        return status


def dut_adapter_for(r: ResolvedRun) -> DutAdapter:
    """The adapter that runs this run's DUT."""
    from dut_adapters.launch.registry import make_adapter

    dut = r.dut
    if dut.external is not None:
        return make_adapter("external", dut.external)
    if dut.dut_lib is not None:
        return make_adapter("sharedlib", dut.dut_lib, fw_args=dut.dut_lib_args, period_s=r.settings.period_s,
                            dbc_path=DEFAULT_DBC)
    argv = list(dut.dut_cmd) if dut.dut_cmd else reference_dut_argv(r)
    return make_adapter(dut.dut_adapter if dut.dut_cmd else "process", argv, period_s=r.settings.period_s,
                        dbc_path=DEFAULT_DBC)
