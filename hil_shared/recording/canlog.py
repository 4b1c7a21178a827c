"""CAN log interop: a run's frames as python-can messages, written and read in the usual log formats.

The recording keeps every frame the plant sent (``tx``) and received (``rx``) on
the recording's time base (simulated time in lockstep).  :func:`frames_of`
turns them into :class:`can.Message` objects (``is_rx`` from the plant's point
of view, timestamps in seconds: the run's start date plus the time base, in
time order); :func:`export_frames` writes them with python-can's own writers
(Vector ``.asc``, ``.blf``, candump ``.log``, ``.csv``, PEAK ``.trc``), which
every CAN tool reads.  The ASC header carries the start date (UTC), not the
moment of the export, so a log is a function of its recording and start date:
two identical lockstep runs exported with one start date give the same bytes
for the frames that simulated time governs (``frames="stepped"``, see
:func:`stepped_messages`).  :func:`dut_commands`
extracts the DUT's answers, step by step, from a recording or from any such log
(a log recorded on the real rig included), for an open-loop replay.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Iterator

import can
import numpy as np

from hil_shared.errors import ConfigError, RecordingError
from hil_shared.recording.reader import Recording, read_recording
from hil_shared.rundir import RunDir

#: format name -> (file suffix, python-can writer class name)
FORMATS = {"asc": (".asc", "ASCWriter"), "blf": (".blf", "BLFWriter"), "log": (".log", "CanutilsLogWriter"),
           "csv": (".csv", "CSVWriter"), "trc": (".trc", "TRCWriter")}
LOG_SUFFIXES = tuple(suffix for suffix, _ in FORMATS.values())


#: which frames an export holds: all of them, or those that simulated time governs (see stepped_messages)
FRAME_SETS = ("all", "stepped")


def stepped_messages(dbc: str | os.PathLike | None = None) -> tuple[str, ...]:
    """The messages sent once per control step: those with the DBC's shortest ``GenMsgCycleTime``.

    In lockstep their number, content and (simulated) times follow from the step
    alone.  The slower ones (``PlantStatus``, ``DutHeartbeat``) and the start-up
    handshake run on the two processes' wall clocks, so how many there are
    differs from one run to the next.
    """
    from hil_shared.protocol.codec import Protocol

    msgs = [m for m in Protocol(dbc).db.messages if m.cycle_time]
    fastest = min(m.cycle_time for m in msgs)
    return tuple(m.name for m in msgs if m.cycle_time == fastest)


def start_of(rec: Recording) -> float:
    """The run's start as a Unix time (s): ``start_unix_s`` of the metadata; 0 for recordings without it."""
    v = rec.metadata.get("start_unix_s")
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else 0.0


def parse_start_date(text: str) -> float:
    """A start date as a Unix time: seconds since 1970 (``1766222400``, as ``SOURCE_DATE_EPOCH``) or ISO 8601
    (``2026-12-20T10:00:00Z``; no zone = UTC)."""
    try:
        return float(text)
    except ValueError:
        pass
    try:
        dt = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    except ValueError as err:
        raise ConfigError(f"start date {text!r}: expected seconds since 1970 or an ISO 8601 date "
                          f"such as 2026-12-20T10:00:00Z") from err
    return (dt if dt.tzinfo else dt.replace(tzinfo=timezone.utc)).timestamp()


def frames_of(rec: Recording, direction: str = "both", channel: int | str = 1, start_s: float = 0.0,
              frames: str = "all") -> Iterator[can.Message]:
    """The recording's frames as python-can messages in time order (malformed frames included, as they were
    on the bus); timestamps are ``start_s`` plus the time base.  ``frames="stepped"``: only the
    :func:`stepped_messages` from step 0 on."""
    f = rec.frames
    want = {"both": ("tx", "rx"), "tx": ("tx",), "rx": ("rx",)}[direction]
    if frames not in FRAME_SETS:
        raise ConfigError(f"frames {frames!r}: expected one of {', '.join(FRAME_SETS)}")
    keep = set(stepped_messages()) if frames == "stepped" else None
    t_ns = f["t_ns"]
    for i in np.argsort(t_ns, kind="stable").tolist():
        d = str(f["direction"][i])
        if d not in want:
            continue
        if keep is not None and (f["name"][i] not in keep or int(f["step"][i]) < 0):
            continue
        data = bytes(f["data"][i])
        yield can.Message(timestamp=start_s + int(t_ns[i]) * 1e-9, arbitration_id=int(f["arbitration_id"][i]),
                          is_extended_id=bool(f["is_extended"][i]), dlc=int(f["dlc"][i]), data=data,
                          is_rx=(d == "rx"), channel=channel, check=False)


class DatedASCWriter(can.ASCWriter):
    """python-can's ASC writer with the run's start date in both header lines (UTC) and timestamps relative to
    it, instead of the moment of the export and the first frame's time."""

    def __init__(self, file, start_s: float, **kwargs) -> None:
        self._start_dt = datetime.fromtimestamp(start_s, tz=timezone.utc)
        super().__init__(file, **kwargs)
        self.started = self.last_timestamp = start_s
        self.file.write(f"Begin Triggerblock {self._format_header_datetime(self._start_dt)}\n")
        self.header_written = True
        self.log_event("Start of measurement", start_s)

    def _format_header_datetime(self, dt: datetime) -> str:  # noqa: ARG002 - always the run's start
        return super()._format_header_datetime(self._start_dt)


def export_frames(run_dir_or_recording: str | os.PathLike, out: str | os.PathLike, fmt: str | None = None,
                  direction: str = "both", start_s: float | None = None, frames: str = "all"
                  ) -> tuple[Path, int]:
    """Write the run's frames to ``out`` in ``fmt`` (default: from ``out``'s suffix); returns (path, frames).

    ``start_s``: the log's start date as a Unix time (default: the run's, :func:`start_of`);
    ``frames``: ``all`` or ``stepped`` (:func:`frames_of`).
    """
    src = Path(run_dir_or_recording)
    out = Path(out)
    if fmt is None:
        fmt = next((name for name, (suffix, _) in FORMATS.items() if out.suffix == suffix), None)
        if fmt is None:
            raise ConfigError(f"{out}: cannot tell the log format from the suffix; use one of "
                              f"{', '.join(s for s, _ in FORMATS.values())} or give the format")
    if fmt not in FORMATS:
        raise ConfigError(f"log format {fmt!r}: expected one of {', '.join(FORMATS)}")
    mcap = RunDir(src).recording if src.is_dir() else src
    if not mcap.is_file():
        raise ConfigError(f"{src}: no recording to export ({mcap.name} missing; was the run made with --no-record?)")
    rec = read_recording(mcap)
    start = start_of(rec) if start_s is None else float(start_s)
    n = 0
    writer = DatedASCWriter(str(out), start) if fmt == "asc" else getattr(can, FORMATS[fmt][1])(str(out))
    try:
        for msg in frames_of(rec, direction, start_s=start, frames=frames):
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    if rec.truncated:
        raise RecordingError(f"{mcap}: the recording is truncated ({rec.truncation}): the {n} frames written to "
                             f"{out} are only what it kept")
    return out, n


def read_log(path: str | os.PathLike) -> Iterator[can.Message]:
    """Messages of a CAN log in any format python-can reads (by suffix)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"CAN log {p}: not a file")
    from can.io.blf import BLFParseError

    try:
        yield from can.LogReader(str(p))
    except (ValueError, OSError, EOFError, struct.error, zlib.error, BLFParseError) as err:  # a damaged log
        raise ConfigError(f"CAN log {p}: cannot be read: {type(err).__name__}: {err}") from err


def dut_commands_from_recording(rec: Recording) -> dict[int, tuple[float, float, float]]:
    """``{step: (drive_V, valve1_V, valve2_V)}``: what the DUT answered to each step, from the command table."""
    cmd = rec.command
    delay = int(rec.metadata.get("actuation_delay_steps") or 0)
    answered = cmd["answered_step"]
    out: dict[int, tuple[float, float, float]] = {}
    for i in range(cmd.n_rows):
        k = int(answered[i])
        if k < 0:
            continue
        # the command applied at step n is the answer to step n - delay
        j = i + delay
        if j < cmd.n_rows and int(cmd["step"][j]) == int(cmd["step"][i]) + delay:
            out[k] = (float(cmd["drive_V"][j]), float(cmd["valve1_V"][j]), float(cmd["valve2_V"][j]))
    return out


def dut_commands_from_frames(messages: Iterable[can.Message], dbc: str | None = None
                             ) -> dict[int, tuple[float, float, float]]:
    """``{step: commands}`` from the DutCommand frames of a log (steps unwrapped from StepEcho, in order)."""
    from hil_shared.protocol.codec import Protocol

    proto = Protocol(dbc)
    cmd_id = proto.frame_id("DutCommand")
    modulo = proto.modulo("DutCommand", "StepEcho")
    out: dict[int, tuple[float, float, float]] = {}
    last = None
    for msg in messages:
        if msg.arbitration_id != cmd_id or msg.is_extended_id:
            continue
        d = proto.decode(msg)
        if d.status != "ok":
            continue
        echo = int(d.signals["StepEcho"])
        step = echo if last is None else last + ((echo - last) % modulo)
        last = step
        out[step] = (d.signals["DriveCmd"] * 1e-3, d.signals["Valve1Cmd"] * 1e-3, d.signals["Valve2Cmd"] * 1e-3)
    return out


def dut_commands(source: str | os.PathLike) -> dict[int, tuple[float, float, float]]:
    """The DUT's answers per step from a run directory, a recording or a CAN log."""
    p = Path(source)
    if p.is_dir() or p.suffix == ".mcap":
        return dut_commands_from_recording(read_recording(RunDir(p).recording if p.is_dir() else p))
    if p.suffix in LOG_SUFFIXES:
        return dut_commands_from_frames(read_log(p))
    raise ConfigError(f"{p}: expected a run directory, a recording (.mcap) or a CAN log "
                      f"({', '.join(LOG_SUFFIXES)})")


def replay_commands(source: str | os.PathLike) -> dict[int, tuple[float, float, float]]:
    """The command table a replay answers with; ConfigError, naming why, for a source that cannot be replayed.

    Refused: a recording that is missing, unreadable or truncated (the writer did not
    finish it: a replay would answer the lost steps with zeros), and a source with no
    recorded DUT command at all (a replay of it would only send zeros and judge them).
    """
    p = Path(source)
    where = RunDir(p).recording if p.is_dir() else p
    try:
        if p.is_dir() or p.suffix == ".mcap":
            rec = read_recording(where)
            if rec.truncated:
                raise ConfigError(f"cannot replay {p}: {where.name} is truncated ({rec.truncation}); a replay would "
                                  f"answer the steps it lost with zeros")
            table = dut_commands_from_recording(rec)
        else:
            table = dut_commands(p)
    except RecordingError as err:
        raise ConfigError(f"cannot replay {p}: {err}") from None
    if not table:
        raise ConfigError(f"cannot replay {p}: {where.name} holds no DUT command answering a step (a run whose DUT "
                          f"never got ready, or a log without DutCommand frames); a replay would only send zeros")
    return table


def commands_array(table: dict[int, tuple[float, float, float]], n_steps: int) -> np.ndarray:
    """``(n_steps, 3)`` volts, zeros where a step has no recorded answer."""
    arr = np.zeros((n_steps, 3))
    for k, v in table.items():
        if 0 <= k < n_steps:
            arr[k] = v
    return arr
