"""Reading a recording back: :func:`read_recording` -> :class:`Recording` of column :class:`Table` s.

Reads with MCAP's non-seeking stream reader (chunk CRCs checked) and stops
cleanly at the first damaged or missing record, so a recording cut short by a
crash reads up to its last complete chunk.  Per-step topics (ROS 1 fixed
layouts, formats 2 and 3) are decoded for a whole channel at once with the dtype parsed
from the schema stored in the file; format 1 files (JSON column batches) read too, and
``/can/frames`` in JSON batches (formats 1, 2) or binary ones (format 3).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from hil_shared.errors import RecordingError
from hil_shared.recording import frame_batch
from hil_shared.recording.mcap_file import MAGIC
from hil_shared.recording.topics import (DBC_ATTACHMENT, METADATA_RECORD_NAME, STEP_NAMES, TOPIC_COMMAND, TOPIC_EVENTS, TOPIC_FRAMES,
                                  TOPIC_METADATA, TOPIC_SENSORS, TOPIC_SETPOINT, TOPIC_SUMMARY, TOPIC_TICK,
                                  TOPIC_TRUTH, TOPICS, parse_ros1_schema)


class Table(Mapping):
    """Column arrays of one topic: ``table["force_N"]`` is a numpy array.

    A read-only mapping from column name to array; all arrays have
    :attr:`n_rows` entries.  Attribute access works too (``table.t_s``).
    """

    def __init__(self, columns: dict[str, np.ndarray]) -> None:
        self._cols = columns

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self._cols[key]
        except KeyError:
            raise KeyError(f"no column {key!r}; columns are {list(self._cols)}") from None

    def __getattr__(self, key: str) -> np.ndarray:
        cols = self.__dict__.get("_cols", {})
        if key in cols:
            return cols[key]
        raise AttributeError(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)

    @property
    def n_rows(self) -> int:
        """Number of samples (rows)."""
        for v in self._cols.values():
            return len(v)
        return 0

    def __repr__(self) -> str:
        return f"Table({self.n_rows} rows: {', '.join(self._cols)})"


@dataclass
class Recording:
    """A recording read back: column tables per topic, events, metadata, summary.

    Every per-step table has ``log_ns``, the MCAP log time of its rows (the
    recording's time base, ``metadata["time_base"]``); frames and events carry
    ``t_ns`` on that time base and ``wall_ns`` on the run clock.
    ``truncated`` is True when the file ends without its MCAP footer or is
    damaged part-way; ``truncation`` then says where and why.
    """

    path: Path
    metadata: dict
    truth_names: tuple[str, ...]
    frames: Table
    truth: Table
    sensors: Table
    setpoint: Table
    command: Table
    ticks: Table
    events: list[dict]
    summary: dict | None
    truncated: bool
    truncation: str | None = None
    message_counts: dict[str, int] = field(default_factory=dict)
    recorder_stats: dict | None = None
    #: ``{message name: Table}`` of the DBC-decoded channels (``/can/<Message>``): ``step``, one column per
    #: signal in physical units, ``log_ns``; only the intact frames (empty for files before these channels)
    decoded: dict[str, Table] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Simulated time covered by the truth topic (0 when empty)."""
        t = self.truth["t_s"]
        return float(t[-1] - t[0]) if len(t) else 0.0

    @property
    def time_base(self) -> str:
        """``"simulated"`` or ``"run_clock"`` (format 1 files: ``"mixed"``)."""
        return str(self.metadata.get("time_base", "mixed"))


class _Channel:
    """What was read of one channel: its topic, encoding, dtype (ros1) and message payloads."""

    def __init__(self, topic: str, encoding: str, dtype: np.dtype | None) -> None:
        self.topic = topic
        self.encoding = encoding
        self.dtype = dtype
        self.data: list[bytes] = []
        self.log_ns: list[int] = []


def _float_array(values: list) -> np.ndarray:
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):  # nulls
        return np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)


def _int_array(values: list, fill: int = -1) -> np.ndarray:
    try:
        return np.asarray(values, dtype=np.int64)
    except (TypeError, ValueError):
        return np.asarray([fill if v is None else v for v in values], dtype=np.int64)


def _concat(batches: list[dict], key: str) -> list:
    out: list = []
    for b in batches:
        out.extend(b.get(key, ()))
    return out


def _fixed_rows(ch: _Channel | None) -> np.ndarray | None:
    """A ros1 channel's messages as one structured array (None if absent or not fixed-layout)."""
    if ch is None or ch.encoding != "ros1" or ch.dtype is None:
        return None
    size = ch.dtype.itemsize
    if any(len(d) != size for d in ch.data):
        raise RecordingError(f"read_recording: a message on {ch.topic} does not match its schema "
                             f"({size} bytes expected)")
    return np.frombuffer(b"".join(ch.data), dtype=ch.dtype)


def _step_table(ch: _Channel | None, names: Sequence[str], int_cols: Sequence[str] = ()) -> Table:
    rows = _fixed_rows(ch)
    if rows is not None:
        cols = {"step": rows["step"].astype(np.int64), "t_s": rows["t_s"].astype(np.float64)}
        for n in names:
            cols[n] = rows[n].astype(np.int64 if n in int_cols else np.float64)
        cols["log_ns"] = np.asarray(ch.log_ns, dtype=np.int64)
        return Table(cols)
    batches = [json.loads(d) for d in ch.data] if ch is not None else []  # format 1: JSON column batches
    cols = {"step": _int_array(_concat(batches, "step")), "t_s": _float_array(_concat(batches, "t_s"))}
    for n in names:
        vals = _concat(batches, n)
        cols[n] = _int_array(vals) if n in int_cols else _float_array(vals)
    cols["log_ns"] = np.round(cols["t_s"] * 1e9).astype(np.int64)
    return Table(cols)


def _tick_table(ch: _Channel | None) -> Table:
    rows = _fixed_rows(ch)
    if rows is not None:
        cols = {n: rows[n].astype(np.int64) for n in ("step", "planned_ns", "actual_ns", "lateness_ns")}
        cols["overrun"] = rows["overrun"] != 0
        cols["log_ns"] = np.asarray(ch.log_ns, dtype=np.int64)
        return Table(cols)
    tb = [json.loads(d) for d in ch.data] if ch is not None else []
    cols = {n: _int_array(_concat(tb, n)) for n in ("step", "planned_ns", "actual_ns", "lateness_ns")}
    cols["overrun"] = np.asarray(_concat(tb, "overrun"), dtype=bool)
    cols["log_ns"] = cols["planned_ns"].copy()
    return Table(cols)


def _frame_signals(fb: list[dict], dbc: bytes | None) -> np.ndarray:
    """The frames' decoded signals: stored ones, or decoded now with the DBC attached to the file."""
    if not fb:
        return np.asarray([], dtype=object)
    if "signals" in fb[0] or dbc is None:
        return np.asarray(_concat(fb, "signals") or [None] * sum(len(b.get("t_ns", ())) for b in fb),
                          dtype=object)
    from hil_shared.recording.frame_signals import FrameSignals, protocol_for_dbc

    payloads = [bytes.fromhex(x) for x in _concat(fb, "data_hex")]
    status = np.asarray(_concat(fb, "status"), dtype=object)
    sig = FrameSignals(protocol_for_dbc(dbc)).decode(
        _int_array(_concat(fb, "arbitration_id")), np.asarray(_concat(fb, "is_extended"), dtype=bool),
        status == "ok", payloads)
    out = np.empty(len(sig), dtype=object)
    out[:] = sig
    return out


def _channel_dtype(encoding: str, schema) -> np.dtype | None:
    """The fixed layout of a ros1 channel (None: JSON, or the frame batches of format 3)."""
    if encoding != "ros1" or schema is None or schema.name == frame_batch.SCHEMA_NAME:
        return None
    return parse_ros1_schema(schema.data.decode())


def _frame_batches(ch: _Channel | None) -> list[dict]:
    """The column batches of ``/can/frames``: JSON (formats 1, 2; given signals) or binary (format 3)."""
    if ch is None:
        return []
    if ch.encoding != "ros1":
        return [json.loads(d) for d in ch.data]
    try:
        return [frame_batch.decode(d) for d in ch.data]
    except ValueError as err:  # UnicodeDecodeError too
        raise RecordingError(f"read_recording: a message on {ch.topic} is not a frame batch ({err})") from err


def _frame_table(ch: _Channel | None, dbc: bytes | None) -> Table:
    fb = _frame_batches(ch)
    t_ns = _int_array(_concat(fb, "t_ns"))
    return Table({
        "t_ns": t_ns,
        "wall_ns": _int_array(_concat(fb, "wall_ns")) if fb and "wall_ns" in fb[0] else t_ns.copy(),
        "step": _int_array(_concat(fb, "step")) if fb and "step" in fb[0] else np.full(len(t_ns), -1, np.int64),
        "direction": np.asarray(_concat(fb, "direction"), dtype="<U2"),
        "arbitration_id": _int_array(_concat(fb, "arbitration_id")),
        "is_extended": np.asarray(_concat(fb, "is_extended"), dtype=bool),
        "dlc": _int_array(_concat(fb, "dlc")),
        "data": np.asarray([bytes.fromhex(x) for x in _concat(fb, "data_hex")] or [], dtype=object),
        "name": np.asarray(_concat(fb, "name"), dtype=object),
        "signals": _frame_signals(fb, dbc),
        "status": np.asarray(_concat(fb, "status"), dtype=str) if fb else np.asarray([], dtype="<U1"),
    })


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a ``recording.mcap`` (complete or cut short) into column arrays.

    Raises :class:`RecordingError` when the file does not exist, is not MCAP, or
    a per-step topic does not match its own schema.  Tables: ``frames`` (t_ns,
    wall_ns, step, direction, arbitration_id, is_extended, dlc, data [bytes],
    name, signals [dict or None], status), ``truth`` (step, t_s, one column per
    truth name, log_ns), ``sensors``, ``setpoint``, ``command``
    (``answered_step`` -1 where unknown, ``latency_us`` NaN), ``ticks`` (step,
    planned_ns, actual_ns, lateness_ns, overrun, log_ns).
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    p = Path(path)
    try:
        f = open(p, "rb")
    except OSError as err:
        raise RecordingError(f"read_recording: cannot open {str(p)!r}: {err}") from err
    with f:
        head = f.read(8)
        if head != MAGIC:
            raise RecordingError(f"read_recording: {str(p)!r} is not an MCAP file "
                                 f"(starts with {head[:8]!r}, expected the MCAP magic)")
        f.seek(0)
        size = p.stat().st_size
        reader = StreamReader(f, validate_crcs=True)
        schemas: dict[int, Schema] = {}
        by_id: dict[int, _Channel] = {}
        chan_meta: dict[str, dict] = {}
        meta_record: dict | None = None
        dbc: bytes | None = None
        saw_footer = saw_data_end = False
        truncation = None
        try:
            for rec in reader.records:
                if isinstance(rec, Message):
                    ch = by_id.get(rec.channel_id)
                    if ch is not None:
                        ch.data.append(rec.data)
                        ch.log_ns.append(rec.log_time)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    if rec.id in by_id:
                        continue
                    schema = schemas.get(rec.schema_id)
                    try:
                        dtype = _channel_dtype(rec.message_encoding, schema)
                    except (ValueError, UnicodeDecodeError) as err:
                        raise RecordingError(f"read_recording: {str(p)!r}: topic {rec.topic}: "
                                             f"schema not understood ({err})") from err
                    by_id[rec.id] = _Channel(rec.topic, rec.message_encoding, dtype)
                    chan_meta[rec.topic] = dict(rec.metadata)
                elif isinstance(rec, Metadata) and rec.name == METADATA_RECORD_NAME:
                    meta_record = dict(rec.metadata)
                elif isinstance(rec, Attachment) and rec.name == DBC_ATTACHMENT:
                    dbc = bytes(rec.data)
                elif isinstance(rec, DataEnd):
                    saw_data_end = True
                elif isinstance(rec, Footer):
                    saw_footer = True
        except RecordingError:
            raise
        except InvalidMagic as err:
            truncation = (f"trailing MCAP magic missing or damaged ({err})" if saw_footer
                          else f"damaged record ({err})")
        except Exception as err:  # noqa: BLE001 - any damage ends the readable part
            where = f"at byte {f.tell()} of {size}"
            kind = ("file ends in the middle of a record" if f.tell() >= size
                    else f"damaged record ({type(err).__name__}: {err})")
            truncation = (f"{kind} {where}; no MCAP footer: the writer did not close the file "
                          "(killed or crashed?). Data up to the last complete chunk was read.")
        if truncation is None and not saw_footer:
            truncation = f"no MCAP footer ({size} bytes): the writer did not close the file"
        if truncation is None and not saw_data_end:
            truncation = "no DataEnd record"

    topics = {ch.topic: ch for ch in by_id.values()}
    if not topics and truncation is not None:
        truncation += " (no channels or messages in the file)"

    metadata: dict = {}
    if topics.get(TOPIC_METADATA) and topics[TOPIC_METADATA].data:
        metadata = json.loads(topics[TOPIC_METADATA].data[0])
    elif meta_record is not None:
        for k, v in meta_record.items():
            try:
                metadata[k] = json.loads(v)
            except ValueError:
                metadata[k] = v
    truth_names = metadata.get("truth_names")
    if truth_names is None and "truth_names" in chan_meta.get(TOPIC_TRUTH, {}):
        truth_names = json.loads(chan_meta[TOPIC_TRUTH]["truth_names"])
    truth_names = tuple(truth_names or ())

    summary_ch = topics.get(TOPIC_SUMMARY)
    summary_msg = json.loads(summary_ch.data[-1]) if summary_ch is not None and summary_ch.data else None
    ev = topics.get(TOPIC_EVENTS)
    events = [json.loads(d) for d in ev.data] if ev is not None else []
    return Recording(
        path=p,
        metadata=metadata,
        truth_names=truth_names,
        frames=_frame_table(topics.get(TOPIC_FRAMES), dbc),
        truth=_step_table(topics.get(TOPIC_TRUTH), truth_names),
        sensors=_step_table(topics.get(TOPIC_SENSORS), STEP_NAMES[TOPIC_SENSORS]),
        setpoint=_step_table(topics.get(TOPIC_SETPOINT), STEP_NAMES[TOPIC_SETPOINT]),
        command=_step_table(topics.get(TOPIC_COMMAND), STEP_NAMES[TOPIC_COMMAND], int_cols=("answered_step",)),
        ticks=_tick_table(topics.get(TOPIC_TICK)),
        events=events,
        summary=summary_msg.get("summary") if summary_msg else None,
        truncated=truncation is not None,
        truncation=truncation,
        message_counts={t: len(topics[t].data) if t in topics else 0 for t in TOPICS},
        recorder_stats=summary_msg.get("recorder") if summary_msg else None,
        decoded=_decoded_tables(topics),
    )


def _decoded_tables(topics: dict[str, _Channel]) -> dict[str, Table]:
    """The DBC-decoded channels as tables, by message name."""
    from hil_shared.recording.dbc_topics import TOPIC_PREFIX

    out = {}
    for topic, ch in topics.items():
        if topic.startswith(TOPIC_PREFIX) and topic != TOPIC_FRAMES and ch.encoding == "ros1":
            rows = _fixed_rows(ch)
            if rows is None:
                continue
            cols = {n: rows[n].astype(np.int64 if n == "step" else np.float64) for n in rows.dtype.names}
            cols["log_ns"] = np.asarray(ch.log_ns, dtype=np.int64)
            out[topic[len(TOPIC_PREFIX):]] = Table(cols)
    return out


class RecordingTail:
    """Follow a ``recording.mcap`` while its writer is still writing it (a live view).

    Each :meth:`poll` reads the records that were completed since the last one (the
    writer flushes whole chunks) and returns them as a :class:`Recording` of the new
    rows only, with the metadata and truth names of the whole file, or None when
    nothing new arrived.  A record cut off at the end of the file is read at the next
    poll; a file that does not exist yet reads as nothing new.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.pos = 0
        self.schemas: dict = {}
        self.by_id: dict[int, _Channel] = {}
        self.metadata: dict = {}
        self.truth_names: tuple[str, ...] = ()
        self.dbc: bytes | None = None
        self.finished = False  # the footer was read: the writer is done

    def poll(self) -> Recording | None:
        from mcap.records import Attachment, Channel, Footer, Message, Schema
        from mcap.stream_reader import StreamReader

        try:
            f = open(self.path, "rb")
        except FileNotFoundError:
            return None
        except OSError as err:
            raise RecordingError(f"RecordingTail: cannot open {str(self.path)!r}: {err}") from err
        new = False
        with f:
            if self.pos == 0:
                if f.read(8) != MAGIC:
                    return None  # not even the magic yet (or not MCAP: a later poll says the same)
                self.pos = 8
            f.seek(self.pos)
            try:
                for rec in StreamReader(f, skip_magic=True, validate_crcs=True).records:
                    if isinstance(rec, Message):
                        ch = self.by_id.get(rec.channel_id)
                        if ch is not None:
                            ch.data.append(rec.data)
                            ch.log_ns.append(rec.log_time)
                            new = True
                    elif isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Channel) and rec.id not in self.by_id:
                        schema = self.schemas.get(rec.schema_id)
                        dtype = _channel_dtype(rec.message_encoding, schema)
                        self.by_id[rec.id] = _Channel(rec.topic, rec.message_encoding, dtype)
                        if rec.topic == TOPIC_TRUTH and "truth_names" in rec.metadata:
                            self.truth_names = tuple(json.loads(rec.metadata["truth_names"]))
                    elif isinstance(rec, Attachment) and rec.name == DBC_ATTACHMENT:
                        self.dbc = bytes(rec.data)
                    elif isinstance(rec, Footer):
                        self.finished = True
                        break
                    self.pos = f.tell()  # after a whole record (a chunk's messages come after the chunk was read)
            except Exception:  # noqa: BLE001 - the record being written: read it at the next poll
                pass
        if not new:
            return None
        topics = {ch.topic: ch for ch in self.by_id.values()}
        meta_ch = topics.get(TOPIC_METADATA)
        if meta_ch is not None and meta_ch.data and not self.metadata:
            self.metadata = json.loads(meta_ch.data[0])
            self.truth_names = tuple(self.metadata.get("truth_names") or self.truth_names)
        rec = self._recording(topics)
        for ch in self.by_id.values():  # hand each row out once
            ch.data, ch.log_ns = [], []
        return rec

    def _recording(self, topics: dict[str, _Channel]) -> Recording:
        summary_ch = topics.get(TOPIC_SUMMARY)
        summary_msg = json.loads(summary_ch.data[-1]) if summary_ch is not None and summary_ch.data else None
        ev = topics.get(TOPIC_EVENTS)
        return Recording(
            path=self.path, metadata=self.metadata, truth_names=self.truth_names,
            frames=_frame_table(topics.get(TOPIC_FRAMES), self.dbc),
            truth=_step_table(topics.get(TOPIC_TRUTH), self.truth_names),
            sensors=_step_table(topics.get(TOPIC_SENSORS), STEP_NAMES[TOPIC_SENSORS]),
            setpoint=_step_table(topics.get(TOPIC_SETPOINT), STEP_NAMES[TOPIC_SETPOINT]),
            command=_step_table(topics.get(TOPIC_COMMAND), STEP_NAMES[TOPIC_COMMAND], int_cols=("answered_step",)),
            ticks=_tick_table(topics.get(TOPIC_TICK)),
            events=[json.loads(d) for d in ev.data] if ev is not None else [],
            summary=summary_msg.get("summary") if summary_msg else None,
            truncated=False, truncation=None,  # a piece of a file being written is not a damaged file
            message_counts={t: len(topics[t].data) if t in topics else 0 for t in TOPICS},
            recorder_stats=summary_msg.get("recorder") if summary_msg else None,
            decoded=_decoded_tables(topics),
        )
