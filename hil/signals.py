"""The ``hil`` process's own signal handling: SIGINT and SIGTERM are one operator stop.

The first SIGINT or SIGTERM raises KeyboardInterrupt in the main thread (the command
stops what it runs, writes what it must and exits 130); later ones are counted, not
raised, so that winding down is never cut short by an impatient user.  A run
(:mod:`hil.runner`) and a campaign (:mod:`hil.campaign.stop`) install their own handlers
of the same kind on top while they run.
"""

from __future__ import annotations

import signal
import threading

#: signals that stop ``hil`` as Ctrl-C does
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def interrupt_on_signals() -> None:
    """Install the handlers (main thread only; a no-op elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        return
    state = {"interrupted": False}

    def handler(signum, frame):  # noqa: ARG001
        if not state["interrupted"]:
            state["interrupted"] = True
            raise KeyboardInterrupt(signal.Signals(signum).name)
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)
