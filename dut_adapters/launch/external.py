"""``ExternalAdapter``: a DUT already running on real hardware (an ECU on a real bus).

There is nothing to start or stop: the emulator watches the DUT's heartbeat,
which is the whole contract (docs/dut.md).  :meth:`poll` never reports an exit;
:meth:`stop` returns at once.  The adapter exists so that the runner and the
result file treat hardware and processes alike.
"""

from __future__ import annotations

from pathlib import Path

from hil_shared.bus import BusConfig

from hil_shared.process import now_iso as _now_iso

from .base import DutAdapter


class ExternalAdapter(DutAdapter):
    """A DUT the harness does not own; ``description`` says which (e.g. "ECU rev B on can0")."""

    kind = "external"

    def __init__(self, description: str = "external DUT") -> None:
        super().__init__()
        self.description = description

    def _start(self, bus_config: BusConfig, run_dir: Path, env: dict[str, str]) -> None:
        pass

    def _poll(self) -> int | None:
        return None

    def _terminate(self) -> None:
        pass

    def _kill(self) -> None:
        pass

    def wait(self, timeout_s: float) -> int | None:
        """Nothing to wait for: returns None at once."""
        return None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """Nothing to stop (the emulator's PlantStatus tells the DUT the run ended)."""
        self._stopped = True
        if self._started:
            self.ended_at = self.ended_at or _now_iso()
        return None

    def _info(self) -> dict:
        return {"description": self.description}

    def __repr__(self) -> str:
        return f"ExternalAdapter({self.description!r})"
