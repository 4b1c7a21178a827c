"""Progress for long work: a bar that updates in place on a terminal, a line every few seconds otherwise.

One class serves a single run (:meth:`Progress.bar` with step counts) and a
campaign (:meth:`Progress.line` per finished cell, with an ETA).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Progress output to ``stream`` (None: silent)."""

    def __init__(self, stream: TextIO | None, label: str = "", every_s: float = 2.0) -> None:
        self.stream = stream
        self.label = label
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._last = 0.0
        self._shown = False
        self._text = ""

    @classmethod
    def to(cls, progress: bool | TextIO | None, label: str = "") -> "Progress":
        """``True`` -> stderr, a stream -> that stream, False/None -> silent."""
        stream = sys.stderr if progress is True else (progress or None)
        return cls(stream, label)

    def bar(self, step: int | None, total: int | None, note: str = "") -> None:
        """A single updating line (TTY), else a line every ``every_s``."""
        if self.stream is None:
            return
        now = time.monotonic()
        if now - self._last < (0.1 if self.tty else self.every_s):
            return
        self._last = now
        if step is None:
            text = f"{self.label}: {note or 'starting'}"
        elif total:
            frac = min(max(step / total, 0.0), 1.0)
            text = f"{self.label}: [{'#' * int(frac * 30):<30}] {100 * frac:5.1f}% step {step}/{total} {note}".rstrip()
        else:
            text = f"{self.label}: step {step} {note}".rstrip()
        if self.tty:
            self.stream.write("\r\x1b[2K" + text)
        elif text == self._text:  # a log, not a terminal: the same line once (was "starting" every 2 s)
            return
        else:
            self.stream.write(text + "\n")
        self._text = text
        self.stream.flush()
        self._shown = True

    def line(self, text: str) -> None:
        """One line of its own (ends an updating bar first)."""
        if self.stream is None:
            return
        self.done()
        self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.stream is not None and self.tty and self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


def eta_text(elapsed_s: float, done: float, total: float) -> str:
    """``ETA 12 s`` from the work done so far (any unit: steps, simulated seconds, cells)."""
    if done <= 0 or total <= done:
        return "ETA -" if done <= 0 else "ETA 0 s"
    return f"ETA {elapsed_s / done * (total - done):.0f} s"
