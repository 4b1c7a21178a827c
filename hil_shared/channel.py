"""The emulator's private channel to the harness: its spec in on stdin, its summary out on stdout.

A DUT can write any file of the run directory (it runs as the same user), so what
the emulator runs and what it reports must not travel through files there
(``docs/security.md``).  The harness starts the emulator with ``--spec -``: the
:class:`~hil_shared.documents.EmulatorSpec` arrives on a pipe that only the two of
them hold.  With ``--summary-stdout`` the emulator ends by printing its
:class:`~hil_shared.documents.EmulatorSummary` as one line on its stdout (a pipe the
harness reads), marked with :data:`SUMMARY_MARK`, and writes no ``emulator.json``: the
harness judges that copy and publishes it as ``emulator.json`` itself once every DUT
process has ended.  Both ends go
through :func:`~hil_shared.rundir.parse_json_bounded` (size and nesting bounded).
"""

from __future__ import annotations

import json
import sys
from typing import Any, BinaryIO

from hil_shared.rundir import MAX_DOCUMENT_BYTES, jsonable, parse_json_bounded

#: the spec file argument that means "read the spec from stdin"
SPEC_FROM_STDIN = "-"
#: the start of the one stdout line that carries the emulator's summary
SUMMARY_MARK = b"HIL-SUMMARY "


def read_spec(stream: BinaryIO | None = None) -> tuple[Any, str | None]:
    """The spec the harness wrote to ``stream`` (stdin), bounded: ``(value, None)`` or ``(None, why)``."""
    stream = stream if stream is not None else sys.stdin.buffer
    raw = stream.read(MAX_DOCUMENT_BYTES + 1)
    return parse_json_bounded(raw, "spec (stdin)")


def summary_line(document: dict) -> bytes:
    """The summary as the one marked line the emulator prints (compact JSON, no newline inside)."""
    return SUMMARY_MARK + json.dumps(jsonable(document), separators=(",", ":"), allow_nan=False).encode() + b"\n"


def parse_summary_line(line: bytes) -> tuple[Any, str | None] | None:
    """``(value, problem)`` for a marked summary line, None for any other line."""
    if not line.startswith(SUMMARY_MARK):
        return None
    return parse_json_bounded(line[len(SUMMARY_MARK):], "emulator summary (stdout)")
