"""``ProcessAdapter``: any executable as the DUT, run without a shell.

The harness tells the process the bus and the run through environment
variables (documented in ``docs/dut.md``):

=================== =========================================================
``HIL_CAN_INTERFACE`` python-can interface (``udp_multicast``, ``socketcan``...)
``HIL_CAN_CHANNEL``   channel (multicast group, ``vcan0``, ``can0``)
``HIL_CAN_PORT``      UDP port (udp_multicast only)
``HIL_CAN_BITRATE``   bit rate, bit/s
``HIL_CAN_OPTIONS``   extra python-can keyword arguments as JSON (if any)
``HIL_DBC``           path of the protocol DBC
``HIL_PERIOD_S``      control period, s
``HIL_RUN_DIR``       the run directory
``HIL_DUT_REPORT``    where to write the DUT's report (one JSON object)
``CAN_INTERFACE``     python-can's own variables, the same bus: ``can.Bus()``
``CAN_CHANNEL``       with no arguments joins it (``CAN_CONFIG``: JSON of the
``CAN_CONFIG``        port, hop limit, FD flag and options; ``BusConfig.to_env``)
=================== =========================================================

stdout and stderr go to ``run_dir/dut.stdout`` and ``run_dir/dut.stderr``.
The process is a :class:`~hil_shared.process.ManagedProcess`: its own session, so
SIGTERM/SIGKILL reach any children it started as well, and descendants that left
the session are found by their inherited token and stopped with it; it dies
with the harness (``PR_SET_PDEATHSIG``, SIGKILL).  A DUT whose program is a
launcher (it starts the firmware and exits) is running as long as what it
launched runs: :meth:`ProcessAdapter.lingering` names those processes.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Sequence

from hil_shared import rundir
from hil_shared.bus import BusConfig
from hil_shared.errors import DutError, HilError
from hil_shared.process import ManagedProcess
from hil_shared.protocol.codec import DEFAULT_DBC, ENV_DBC
from hil_shared.run_settings import ENV_PERIOD

from .base import DutAdapter


class ProcessAdapter(DutAdapter):
    """A DUT that is a local process started from ``argv`` (a list; no shell, no quoting)."""

    kind = "process"

    def __init__(self, argv: Sequence[str], *, period_s: float = 1e-3, dbc_path: str | Path | None = None,
                 cwd: str | Path | None = None) -> None:
        super().__init__()
        if isinstance(argv, (str, bytes)) or not argv or not all(isinstance(a, str) for a in argv):
            raise DutError(f"ProcessAdapter: argv must be a non-empty list of strings, got {argv!r}")
        self.argv = list(argv)
        self.period_s = float(period_s)
        self.dbc_path = Path(dbc_path) if dbc_path is not None else DEFAULT_DBC
        self.cwd = cwd
        self.process: ManagedProcess | None = None
        self.report_path: Path | None = None
        self.stdout_path: Path | None = None
        self.stderr_path: Path | None = None

    def environment(self, bus_config: BusConfig, run_dir: Path) -> dict[str, str]:
        """The HIL_* variables this DUT gets (on top of the harness's own environment)."""
        env = bus_config.to_env()
        env.update({
            ENV_DBC: str(self.dbc_path),
            ENV_PERIOD: repr(self.period_s),
            rundir.ENV_RUN_DIR: str(run_dir),
            rundir.ENV_DUT_REPORT: str(rundir.RunDir(run_dir).dut_report),
        })
        return env

    def _start(self, bus_config: BusConfig, run_dir: Path, env: dict[str, str]) -> None:
        full_env = self.environment(bus_config, run_dir)
        full_env.update(env)
        rd = rundir.RunDir(run_dir)
        self.report_path = Path(full_env[rundir.ENV_DUT_REPORT])
        self.stdout_path, self.stderr_path = rd.dut_stdout, rd.dut_stderr
        self.process = ManagedProcess(self.argv, name="DUT", env=full_env, stdout=self.stdout_path,
                                      stderr=self.stderr_path, cwd=self.cwd)
        try:
            self.process.start()
        except HilError as e:
            self._exit_status = 127
            raise DutError(str(e)) from e

    def _poll(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def _terminate(self) -> None:
        if self.process is not None:
            self.process.signal_tree(signal.SIGTERM)

    def _kill(self) -> None:
        if self.process is not None:
            self.process.signal_tree(signal.SIGKILL)

    def _lingering(self) -> list[int]:
        return self.process.lingering() if self.process is not None else []

    def _cleanup(self) -> None:
        if self.process is not None:
            self.process.stop(1.0)

    def _info(self) -> dict:
        return {
            "pid": self.process.pid if self.process is not None else None,
            "argv": self.argv,
            "stdout": str(self.stdout_path) if self.stdout_path else None,
            "stderr": str(self.stderr_path) if self.stderr_path else None,
            "report": str(self.report_path) if self.report_path else None,
            "strays_stopped": list(self.process.strays_stopped) if self.process is not None else [],
        }

    def __repr__(self) -> str:
        pid = self.process.pid if self.process is not None else None
        return f"ProcessAdapter(argv={self.argv!r}, pid={pid})"
