"""CAN log interop: a run's frames as python-can messages, written and read in the usual log formats.

The recording keeps every frame the plant sent (``tx``) and received (``rx``) on
the recording's time base (simulated time in lockstep).  :func:`frames_of`
turns them into :class:`can.Message` objects (``is_rx`` from the plant's point
of view, timestamps in seconds on that time base); :func:`export_frames` writes
them with python-can's own writers (Vector ``.asc``, ``.blf``, candump ``.log``,
``.csv``, PEAK ``.trc``), which every CAN tool reads.  :func:`dut_commands`
extracts the DUT's answers, step by step, from a recording or from any such log
(a log recorded on the real rig included), for an open-loop replay.
"""

from __future__ import annotations

import os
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


def frames_of(rec: Recording, direction: str = "both", channel: int | str = 1) -> Iterator[can.Message]:
    """The recording's frames as python-can messages (malformed frames included, as they were on the bus)."""
    f = rec.frames
    want = {"both": ("tx", "rx"), "tx": ("tx",), "rx": ("rx",)}[direction]
    for i in range(f.n_rows):
        d = str(f["direction"][i])
        if d not in want:
            continue
        data = bytes(f["data"][i])
        yield can.Message(timestamp=int(f["t_ns"][i]) * 1e-9, arbitration_id=int(f["arbitration_id"][i]),
                          is_extended_id=bool(f["is_extended"][i]), dlc=int(f["dlc"][i]), data=data,
                          is_rx=(d == "rx"), channel=channel, check=False)


def export_frames(run_dir_or_recording: str | os.PathLike, out: str | os.PathLike, fmt: str | None = None,
                  direction: str = "both") -> tuple[Path, int]:
    """Write the run's frames to ``out`` in ``fmt`` (default: from ``out``'s suffix); returns (path, frames)."""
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
    writer_cls = getattr(can, FORMATS[fmt][1])
    n = 0
    writer = writer_cls(str(out))
    try:
        for msg in frames_of(rec, direction):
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
    try:
        yield from can.LogReader(str(p))
    except (ValueError, OSError) as err:
        raise ConfigError(f"CAN log {p}: cannot be read: {err}") from err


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


def commands_array(table: dict[int, tuple[float, float, float]], n_steps: int) -> np.ndarray:
    """``(n_steps, 3)`` volts, zeros where a step has no recorded answer."""
    arr = np.zeros((n_steps, 3))
    for k, v in table.items():
        if 0 <= k < n_steps:
            arr[k] = v
    return arr
