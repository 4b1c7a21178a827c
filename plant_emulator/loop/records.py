"""What one emulator run produces and how it stops: per-step arrays, the outcome, safe-stop signals.

Shared by every part of :mod:`plant_emulator.loop`; no behaviour beyond the
containers and the loop's timing constants.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from plant_emulator.stop_request import StopRequest

import numpy as np

__all__ = ["StepLog", "Outcome", "Stop", "OperatorStop", "StopRequest", "STATUS_PERIOD_NS", "PROGRESS_PERIOD_NS",
           "END_REPEATS", "END_SPACING_S", "SAFE_TAIL_S", "FOREIGN_STOP_S"]

STATUS_PERIOD_NS = 20_000_000
PROGRESS_PERIOD_NS = 100_000_000
END_REPEATS = 5
END_SPACING_S = 0.02
SAFE_TAIL_S = 0.1  # simulated time the plant keeps integrating in its safe state after a stop
#: wall time a run goes on after the first foreign frame (its count then shows how busy the other node is) before
#: it ends with a safe stop ``foreign_traffic``: a run on a shared bus is an error whatever follows, so it ends early
FOREIGN_STOP_S = 0.2


class StepLog:
    """Preallocated per-step arrays of one run (``n`` steps planned)."""

    def __init__(self, n: int, period_s: float) -> None:
        self.n = n
        self.t_s = np.arange(n) * period_s
        self.force_ref_N = np.zeros(n)
        self.x_L_ref_m = np.zeros(n)
        self.force_N = np.full(n, np.nan)  # true force at t_n (start of step n)
        self.p1_Pa = np.full(n, np.nan)
        self.p2_Pa = np.full(n, np.nan)
        self.p1_mV = np.full(n, np.nan)  # pressure sensor voltages sent in step n
        self.p2_mV = np.full(n, np.nan)
        self.drive_V = np.zeros(n)  # commands applied over [t_n, t_n + T]
        self.valve1_V = np.zeros(n)
        self.valve2_V = np.zeros(n)
        self.answered = np.zeros(n, dtype=bool)  # a command answering step n arrived in time
        self.latency_ns = np.full(n, np.nan)  # its arrival - ForceSetpoint n sent
        self.sent_ns = np.zeros(n, dtype=np.int64)  # ForceSetpoint n sent
        # ticks 0..n (tick n+1 ends step n): planned (realtime) / started (lockstep), lateness (realtime only)
        self.planned_ns = np.zeros(n + 1, dtype=np.int64)
        self.lateness_ns = np.full(n + 1, np.nan)
        self.steps_done = 0  # steps integrated with DUT commands
        self.tail_steps = 0  # steps integrated in the safe state after a stop


@dataclass
class Outcome:
    """How the run ended."""

    ok: bool = False
    code: str | None = None  # None, or a PlantStatus Reason name / internal code
    text: str | None = None
    step: int | None = None
    t_s: float | None = None
    events: list = field(default_factory=list)
    wall_start_ns: int = 0
    wall_end_ns: int = 0
    missed_commands: int = 0
    final_commands_V: tuple = (0.0, 0.0, 0.0)
    faults: dict | None = None  # FaultInjector.summary(): scheduled, applied, bus counts
    fault_suppressed_steps: int = 0  # steps whose ForceSetpoint an injected bus fault kept from the DUT
    #: at a safe stop: whether DUT heartbeats were still arriving (alive but wrong, vs. hung or gone)
    dut_alive: bool | None = None
    #: realtime: every step whose answer missed its tick, and the run of them that made a command-timeout stop
    missed_steps: list = field(default_factory=list)
    stop_steps: range | None = None


class Stop(Exception):
    """A safe stop: reason code (PlantStatus Reason name) and text."""

    def __init__(self, code: str, text: str) -> None:
        super().__init__(text)
        self.code = code
        self.text = text


class OperatorStop(Stop):
    """A stop asked from outside the loop: by an operator (SIGTERM/SIGINT, Reason ``operator_stop``) or by the
    harness that saw the DUT process end (Reason ``dut_exited``); see :mod:`plant_emulator.stop_request`."""

    def __init__(self, request: "StopRequest | str") -> None:
        if isinstance(request, str):
            super().__init__("operator_stop", f"stopped by {request}")
        else:
            super().__init__(request.code, request.text)
