"""A campaign's stop: the first SIGINT or SIGTERM stops its queue; every later one is counted, never raised.

Inside :class:`CampaignStop` (``hil campaign`` wraps the whole campaign in it, main
thread only) the first signal raises KeyboardInterrupt where the campaign waits for its
cells; the executor then starts no further cell, lets the running ones end as operator
stops (each run writes its result.json), and the campaign writes the table of what ran,
with the rest marked not run.  A cell that came back stopped (Ctrl-C in a terminal
reaches the runs first) stops the queue the same way (:func:`request`).  From then on
signals are only counted, so the table, the report and the history are always written.
"""

from __future__ import annotations

import signal
import threading

_current: "CampaignStop | None" = None


class CampaignStop:
    def __init__(self) -> None:
        self.requested = False
        self.more = 0
        self._old: dict = {}

    def __enter__(self) -> "CampaignStop":
        global _current
        _current = self
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        if not self.requested:
            self.requested = True
            raise KeyboardInterrupt(signal.Signals(signum).name)
        self.more += 1

    def __exit__(self, *exc) -> None:
        global _current
        for sig, old in self._old.items():
            signal.signal(sig, old)
        _current = None


def request() -> None:
    """The queue must stop (a cell came back stopped): later signals to the campaign are only counted."""
    if _current is not None:
        _current.requested = True


def requested() -> bool:
    return _current is not None and _current.requested
