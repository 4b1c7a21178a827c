"""How the emulator is asked to stop a run early: by the operator (SIGTERM, SIGINT) or by the harness that saw
the DUT process end (SIGUSR1).

A signal handler only *records* the request (:class:`StopRequest`); the loop checks it at every step and at
every bounded wait and ends the run with a safe stop whose PlantStatus Reason is ``operator_stop`` or
``dut_exited``.  A handler that raised instead could be swallowed by a library's broad ``except`` (inside a
frame decode) and lose a frame.

This module imports nothing heavy, so ``python -m plant_emulator`` arms the handlers
(:func:`arm`) before it loads numpy and numba: a DUT that dies 70 ms after the start must not kill an
emulator that is still importing.
"""

from __future__ import annotations

import signal
import threading
import time

__all__ = ["StopRequest", "DUT_EXITED_SIGNAL", "PROCESS_REQUEST", "arm", "disarm", "armed_early"]

#: the signal the harness sends the emulator when the DUT's process (and everything it started) has ended
DUT_EXITED_SIGNAL = signal.SIGUSR1
#: PlantStatus Reason of each stop signal
REASONS = {signal.SIGTERM: "operator_stop", signal.SIGINT: "operator_stop", DUT_EXITED_SIGNAL: "dut_exited"}


class StopRequest:
    """Set from a signal handler (``request(name)``), checked by the loop at every step and wait.

    ``code`` is the PlantStatus Reason the safe stop will carry, ``at_ns`` the moment
    (``time.perf_counter_ns``, CLOCK_MONOTONIC) the request arrived.  The first request wins.
    """

    __slots__ = ("signame", "code", "text", "at_ns")

    def __init__(self) -> None:
        self.signame: str | None = None
        self.code = "operator_stop"
        self.text = ""
        self.at_ns: int | None = None

    def request(self, signame: str, code: str = "operator_stop", text: str | None = None) -> None:
        if self.signame is not None:
            return
        self.code = code
        self.text = text or f"stopped by {signame}"
        self.at_ns = time.perf_counter_ns()
        self.signame = signame  # last: the loop tests this one

    def request_for_signal(self, signum: int) -> None:
        sig = signal.Signals(signum)
        code = REASONS.get(sig, "operator_stop")
        text = ("the harness saw the DUT process end (SIGUSR1)" if code == "dut_exited"
                else f"stopped by {sig.name}")
        self.request(sig.name, code, text)


#: this process's request: what :func:`arm` connects the signals to
PROCESS_REQUEST = StopRequest()


def armed_early() -> bool:
    """True once :func:`arm` connected the signals to :data:`PROCESS_REQUEST` (``python -m plant_emulator``)."""
    return _ARMED[0]


_ARMED = [False]


def arm(request: StopRequest | None = None) -> dict:
    """Connect SIGTERM, SIGINT and :data:`DUT_EXITED_SIGNAL` to ``request`` (default :data:`PROCESS_REQUEST`);
    returns the handlers replaced (for :func:`disarm`); main thread only (elsewhere: nothing, ``{}``)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    target = request or PROCESS_REQUEST
    if target is PROCESS_REQUEST:
        _ARMED[0] = True

    def handler(signum, frame):  # noqa: ARG001
        target.request_for_signal(signum)
    old = {}
    for sig in REASONS:
        old[sig] = signal.signal(sig, handler)
    return old


def disarm(old: dict) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)
