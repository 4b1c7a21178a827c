"""Is the run's recording whole?  The record is part of the verdict (``docs/results.md``, ``recording_incomplete``).

The emulator's recording writer counts and digests (SHA-256) every byte it writes
(``plant_emulator/recording/writer.py``); the emulator sends those figures to the harness on
its private channel, inside its summary.  Once every DUT process has ended the harness
reads ``recording.mcap`` (through its hold on the run directory, no symlink followed) and
compares: a recording the writer could not finish (a full disk, a file-size limit, a
killed writer), one that is missing, or one changed by anyone but the writer, makes the
run ``error`` with reason ``recording_incomplete`` and says what was kept.
"""

from __future__ import annotations

from typing import Any, Mapping

from hil_shared.documents import EmulatorSummary
from hil_shared.rundir import RECORDING, RunDir


def _kept(rd: RunDir, stats: Any) -> str:
    """What the recording holds: the writer's counts, else what a reader finds in the file (an error path only)."""
    messages = stats.get("messages") if isinstance(stats, Mapping) else None
    where = "written"
    if not isinstance(messages, Mapping) or not messages:
        from hil_shared.errors import HilError
        from hil_shared.recording import read_recording

        try:
            rec = read_recording(rd.recording)
        except HilError as err:
            return f"nothing readable ({err})"
        messages, where = rec.message_counts, f"readable in the file ({rec.truncation or 'complete'})"
    total = sum(v for v in messages.values() if isinstance(v, int))
    return f"{total} messages {where}: " + ", ".join(f"{k} {v}" for k, v in sorted(messages.items()) if v)


def recording_problem(rd: RunDir, summary: EmulatorSummary | None, recorded: bool) -> str | None:
    """None when the run's recording is whole (or none was asked for), else what is wrong and what was kept."""
    if not recorded or summary is None or summary.error:
        return None  # no run was played: the emulator's own error is the reason
    rec = summary.recording if isinstance(summary.recording, Mapping) else None
    if rec is None:
        return "the emulator reported no recording although one was asked for"
    stats = rec.get("stats") if isinstance(rec.get("stats"), Mapping) else {}
    if rec.get("error"):
        return f"the recording could not be written whole: {rec['error']}; kept: {_kept(rd, stats)}"
    size, sha = stats.get("bytes"), stats.get("sha256")
    if not isinstance(size, int) or not isinstance(sha, str):
        return f"the recording writer reported no size and digest of {RECORDING}; kept: {_kept(rd, stats)}"
    found = rd.digest_of(RECORDING)
    if found is None:
        return f"{RECORDING} is missing or not a regular file (the writer wrote {size} bytes)"
    if found != (size, sha):
        return (f"{RECORDING} is not what the recording writer wrote ({found[0]} bytes on disk, {size} written; "
                f"SHA-256 {'differs' if found[1] != sha else 'matches'}): it was changed after it was written")
    return None
