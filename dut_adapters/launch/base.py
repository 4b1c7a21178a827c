"""The DUT adapter interface: how the harness starts, watches and stops a DUT.

Modelled on python-can's ``BusABC`` and OpenHTF's plugs: one abstract class
with an explicit lifecycle; the base class does the shared bookkeeping
(times, state checks, idempotent stop, context manager) and a concrete adapter
fills in small private hooks.

Lifecycle::

    adapter.start(bus_config, run_dir, env)   # once
    adapter.poll()                             # None while running, else the exit status
    adapter.lingering()                        # what the DUT left running after its process ended
    adapter.wait(timeout_s)                    # exit status, or None if still running
    adapter.stop(timeout_s)                    # SIGTERM, SIGKILL after timeout_s; safe twice
    adapter.info()                             # pid, argv, exit_code, signal, started/ended

``with adapter: ...`` stops it on the way out, whatever happened inside.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Mapping

from hil_shared.bus import BusConfig
from hil_shared.errors import DutError
from hil_shared.process import now_iso as _now_iso


class DutAdapter(ABC):
    """One DUT, however it runs.  Subclasses implement the ``_start``/``_poll``/``_terminate``/``_kill`` hooks."""

    #: registry name (``process``, ``external``, ...)
    kind: str = "abstract"

    def __init__(self) -> None:
        self.started_at: str | None = None
        self.ended_at: str | None = None
        self._started = False
        self._stopped = False
        self._exit_status: int | None = None
        self._stop_requested = False
        self.bus_config: BusConfig | None = None
        self.run_dir: Path | None = None

    # -- public lifecycle ----------------------------------------------
    def start(self, bus_config: BusConfig, run_dir: str | Path, env: Mapping[str, str] | None = None) -> None:
        """Start (or attach to) the DUT on ``bus_config``; files go to ``run_dir``."""
        if self._started:
            raise DutError(f"{self!r}: start() called twice")
        self.bus_config = bus_config.resolved()
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._started = True
        self.started_at = _now_iso()
        self._start(self.bus_config, self.run_dir, dict(env or {}))

    def poll(self) -> int | None:
        """The DUT's exit status if it has ended, else None (never blocks)."""
        if not self._started:
            return None
        if self._exit_status is None:
            status = self._poll()
            if status is not None:
                self._exit_status = status
                self.ended_at = self.ended_at or _now_iso()
        return self._exit_status

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for the DUT to end by itself; its exit status or None."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            status = self.poll()
            if status is not None or not self._started:
                return status
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.01)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """Ask the DUT to end (SIGTERM or the adapter's equivalent), kill it after ``timeout_s``.

        Safe to call twice and before :meth:`start`; returns the exit status
        (None for a DUT the harness does not own, e.g. external hardware).
        """
        if not self._started or self._stopped:
            return self._exit_status
        self._stopped = True
        try:
            if self.poll() is None:
                self._stop_requested = True
                self._terminate()
                if self.wait(timeout_s) is None:
                    self._kill()
                    self.wait(max(timeout_s, 1.0))
        finally:
            self.ended_at = self.ended_at or _now_iso()
            self._cleanup()
        return self._exit_status

    def lingering(self) -> list[int]:
        """Pids of processes the DUT started that still run although its own process ended (else [])."""
        if not self._started or self._stopped:
            return []
        return self._lingering()

    @property
    def running(self) -> bool:
        return self._started and self.poll() is None

    @property
    def stop_requested(self) -> bool:
        """True if the harness asked the DUT to end (rather than it ending by itself)."""
        return self._stop_requested

    def info(self) -> dict:
        """What the result file records about the DUT."""
        status = self._exit_status
        out = {
            "adapter": self.kind,
            "pid": None,
            "argv": None,
            "exit_code": status if status is not None and status >= 0 else None,
            "signal": -status if status is not None and status < 0 else None,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
            "stopped_by_harness": self._stop_requested,
        }
        out.update(self._info())
        return out

    def __enter__(self) -> "DutAdapter":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- hooks -----------------------------------------------------------
    @abstractmethod
    def _start(self, bus_config: BusConfig, run_dir: Path, env: dict[str, str]) -> None:
        """Start the DUT."""

    @abstractmethod
    def _poll(self) -> int | None:
        """Exit status (negative: killed by that signal) or None while running."""

    @abstractmethod
    def _terminate(self) -> None:
        """Ask politely (SIGTERM)."""

    @abstractmethod
    def _kill(self) -> None:
        """Force it (SIGKILL)."""

    def _cleanup(self) -> None:
        """Release files and handles after the DUT ended (optional)."""

    def _lingering(self) -> list[int]:
        """Processes the DUT left running after its own ended (optional; by default none are known)."""
        return []

    def _info(self) -> dict:
        """Adapter-specific fields of :meth:`info` (optional)."""
        return {}
