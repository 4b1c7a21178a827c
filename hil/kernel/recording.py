"""Run recordings: MCAP writer (:class:`RunRecorder`) and reader (:func:`read_recording`).

One run directory holds one ``recording.mcap``.  It carries, on separate topics,
the raw CAN frames seen by the plant (both directions), the plant's true states,
the emulated sensor values, the force/position set-points, the commands as the
plant applied them, the timing of every tick, events, and the run metadata.
``docs/recording.md`` describes every topic; the JSON schema of every topic is
stored in the file itself, so Foxglove Studio, the ``mcap`` CLI or any other
MCAP tool can open it without this package.

Layout decisions
----------------
* Message encoding ``json``, schema encoding ``jsonschema`` (MCAP well-known
  values).
* **Batched, column-oriented messages.**  High-rate topics carry one message per
  batch of samples (at most ``batch_seconds`` = 50 ms of data by default) whose
  fields are arrays of equal length, one entry per sample: e.g. a
  ``/plant/truth`` message is ``{"step": [...], "t_s": [...], "force_N": [...],
  ...}``.  Every sample keeps its own step number and timestamp.  The message's
  MCAP ``log_time`` is the time of its first sample, ``publish_time`` that of
  its last.
* **Off the caller's thread.**  Every recording call only puts one small tuple
  on a :class:`queue.SimpleQueue` (no JSON, no I/O, no locks held); a daemon
  thread drains the queue, builds the column batches, encodes JSON, and writes
  through :class:`mcap.writer.Writer`.  Recording calls never raise; a call
  whose arguments cannot be captured is counted in ``dropped`` (see the
  summary) instead.
* **Crash safety.**  The writer closes an MCAP chunk and flushes the file to the
  operating system whenever ``chunk_seconds`` (default 0.25 s) of data or
  ``chunk_seconds`` of wall-clock time have passed since the last flush.  A
  process killed with SIGKILL therefore leaves a file that
  :func:`read_recording` reads up to the last flushed chunk: the loss is at
  most ``chunk_seconds`` of data plus whatever was still queued (the queue is
  near empty when the writer keeps up; the summary records the largest
  backlog seen).  With the defaults: well under a second of data.  An
  operating-system crash or power loss can lose more (no ``fsync`` per chunk).

Times: ``t_ns`` of frames and events, and ``planned_ns`` / ``actual_ns`` of ticks
are nanoseconds on the run's clock (the emulator's choice, documented in
``docs/recording.md``); ``t_s`` of the per-step topics is the simulated time of
the step in seconds.

This module belongs to the harness kernel: it imports nothing from
``plant_emulator``, ``dut_adapters``, ``reports`` or ``hil.orchestration``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from hil.kernel.errors import RecordingError

__all__ = [
    "RunRecorder",
    "Recording",
    "Table",
    "read_recording",
    "TOPICS",
    "SCHEMA_VERSION",
]

SCHEMA_VERSION = 1

TOPIC_METADATA = "/run/metadata"
TOPIC_SUMMARY = "/run/summary"
TOPIC_FRAMES = "/can/frames"
TOPIC_TRUTH = "/plant/truth"
TOPIC_SENSORS = "/plant/sensors"
TOPIC_SETPOINT = "/plant/setpoint"
TOPIC_COMMAND = "/plant/command"
TOPIC_TICK = "/timing/tick"
TOPIC_EVENTS = "/events"

#: every topic the recorder writes, in the order it registers them
TOPICS = (
    TOPIC_METADATA,
    TOPIC_FRAMES,
    TOPIC_TRUTH,
    TOPIC_SENSORS,
    TOPIC_SETPOINT,
    TOPIC_COMMAND,
    TOPIC_TICK,
    TOPIC_EVENTS,
    TOPIC_SUMMARY,
)

# Item kinds put on the queue (small ints: cheap to build and to dispatch).
_K_FRAME, _K_TICK, _K_TRUTH, _K_SENSORS, _K_SETPOINT, _K_COMMAND, _K_EVENT, _K_STOP = range(8)

_METADATA_RECORD_NAME = "hil.run"
_POLL_S = 0.01  # writer thread's polling period when the queue is empty, s


# ---------------------------------------------------------------------------
# JSON schemas (one per topic).  Column topics: every property is an array with
# one entry per sample of the batch.


def _arr(item_type: str | list, description: str) -> dict:
    return {"type": "array", "items": {"type": item_type}, "description": description}


_STEP_COLS = {
    "step": _arr("integer", "emulator step number of each sample (0 = first control period)"),
    "t_s": _arr("number", "simulated time of each sample, s"),
}


def _column_schema(title: str, description: str, columns: dict) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description
        + " Column batch: every property is an array with one entry per sample;"
        " all arrays of one message have the same length.",
        "type": "object",
        "properties": columns,
        "required": list(columns),
    }


def _unit_of(name: str) -> str:
    """Unit from the project's suffix convention (``force_N``, ``p1_Pa``, ``x_p_m_s``)."""
    suffixes = [
        ("_m_s2", "m/s^2"), ("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_m3_s", "m^3/s"),
        ("_mV", "mV"), ("_rpm", "rpm"), ("_bar", "bar"), ("_Pa", "Pa"), ("_N", "N"),
        ("_Nm", "N m"), ("_A", "A"), ("_V", "V"), ("_m3", "m^3"), ("_mm", "mm"),
        ("_m", "m"), ("_rad", "rad"), ("_s", "s"), ("_us", "us"), ("_ns", "ns"),
    ]
    for suffix, unit in suffixes:
        if name.endswith(suffix):
            return unit
    return "SI (see the emulator's documentation)"


def _schemas(truth_names: Sequence[str]) -> dict[str, tuple[str, dict]]:
    truth_cols = dict(_STEP_COLS)
    for n in truth_names:
        truth_cols[n] = _arr(["number", "null"], f"true plant value {n!r}, unit {_unit_of(n)}; null = not finite")
    return {
        TOPIC_METADATA: ("hil.RunMetadata", {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "hil.RunMetadata",
            "description": "Run metadata as given by the emulator (condition, controller, mode, "
                           "period, parameters, versions, ...), plus recorder fields "
                           "schema_version, truth_names, chunk_seconds, batch_seconds.",
            "type": "object",
        }),
        TOPIC_SUMMARY: ("hil.RunSummary", {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "hil.RunSummary",
            "description": "Written once by close(): the caller's summary (metrics, verdict) under "
                           "'summary', and the recorder's own counts under 'recorder'.",
            "type": "object",
            "properties": {"summary": {"type": ["object", "null"]}, "recorder": {"type": "object"}},
        }),
        TOPIC_FRAMES: ("hil.CanFrames", _column_schema("hil.CanFrames", "CAN frames as seen by the plant.", {
            "t_ns": _arr("integer", "receive/send time of each frame, ns on the run clock"),
            "direction": _arr("string", "'rx' = received by the plant (from the DUT), 'tx' = sent by the plant"),
            "arbitration_id": _arr("integer", "CAN arbitration id"),
            "is_extended": _arr("boolean", "29-bit id"),
            "dlc": _arr("integer", "data length code"),
            "data_hex": _arr("string", "payload bytes as lowercase hex"),
            "name": _arr(["string", "null"], "DBC message name, null if unknown"),
            "signals": _arr(["object", "null"], "decoded DBC signals (physical values), null if not decoded"),
            "status": _arr("string", "ok, bad_crc, bad_length, unknown_id, lost, repeated, stale, ..."),
        })),
        TOPIC_TRUTH: ("hil.PlantTruth", _column_schema(
            "hil.PlantTruth", "True plant states, flows and force (not visible to the DUT).", truth_cols)),
        TOPIC_SENSORS: ("hil.PlantSensors", _column_schema(
            "hil.PlantSensors", "Emulated sensor values as sent to the DUT.", {
                **_STEP_COLS,
                "p1_mV": _arr("number", "chamber 1 pressure sensor voltage, mV"),
                "p2_mV": _arr("number", "chamber 2 pressure sensor voltage, mV"),
                "ptank_mV": _arr("number", "tank pressure sensor voltage, mV"),
                "xL_mV": _arr("number", "loading-cylinder position sensor voltage, mV"),
                "motor_speed_rpm": _arr("number", "servo-motor encoder speed, rpm"),
            })),
        TOPIC_SETPOINT: ("hil.PlantSetpoint", _column_schema(
            "hil.PlantSetpoint", "Condition set-points of each step.", {
                **_STEP_COLS,
                "force_ref_N": _arr("number", "force reference F_ref, N"),
                "x_L_ref_m": _arr("number", "loading-cylinder position reference (disturbance x_L), m"),
            })),
        TOPIC_COMMAND: ("hil.PlantCommand", _column_schema(
            "hil.PlantCommand", "DUT commands as the plant applied them in each step.", {
                **_STEP_COLS,
                "drive_V": _arr("number", "servo-motor drive command, V"),
                "valve1_V": _arr("number", "bypass servo valve 1 command, V"),
                "valve2_V": _arr("number", "bypass servo valve 2 command, V"),
                "answered_step": _arr(["integer", "null"], "sensor step the applied command answers; null = none yet"),
                "latency_us": _arr(["number", "null"], "sensor frame to command latency, us; null = unknown"),
            })),
        TOPIC_TICK: ("hil.Tick", _column_schema("hil.Tick", "Timing of every emulator tick.", {
            "step": _arr("integer", "emulator step number"),
            "planned_ns": _arr("integer", "planned start of the tick, ns on the run clock"),
            "actual_ns": _arr("integer", "actual start of the tick, ns on the run clock"),
            "lateness_ns": _arr("integer", "actual - planned, ns"),
            "overrun": _arr("boolean", "the tick's work did not fit in the period"),
        })),
        TOPIC_EVENTS: ("hil.Event", {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "hil.Event",
            "description": "One discrete event: DUT state change, safe stop, injected fault, ...",
            "type": "object",
            "properties": {
                "t_ns": {"type": "integer", "description": "event time, ns on the run clock"},
                "kind": {"type": "string", "description": "event kind, e.g. dut_state, safe_stop, fault"},
                "detail": {"type": "object", "description": "free-form details"},
            },
            "required": ["t_ns", "kind", "detail"],
        }),
    }


# ---------------------------------------------------------------------------
# JSON helpers


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _sanitize(obj: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN/inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_sanitize(v) for v in obj]
    if isinstance(obj, np.generic):
        return _sanitize(obj.item())
    if isinstance(obj, np.ndarray):
        return _sanitize(obj.tolist())
    return obj


def _dumps(obj: Any) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False, default=_json_default, separators=(",", ":")).encode()
    except ValueError:  # NaN or inf somewhere: slow path
        return json.dumps(_sanitize(obj), allow_nan=False, default=_json_default,
                          separators=(",", ":")).encode()


# ---------------------------------------------------------------------------
# Writer


class _Batch:
    """Rows of one column topic waiting to be encoded as one message."""

    __slots__ = ("rows", "t0_ns", "t1_ns")

    def __init__(self) -> None:
        self.rows: list = []
        self.t0_ns = 0
        self.t1_ns = 0


class RunRecorder:
    """Write one run's ``recording.mcap`` from a background thread.

    Parameters
    ----------
    path
        File to create (parent directories are created).
    metadata
        Run metadata (JSON-serialisable values).  Written as the first message of
        ``/run/metadata`` and as the MCAP metadata record ``hil.run`` (values as
        JSON strings), and flushed to disk immediately.
    truth_names
        Names of the values passed to :meth:`truth`, in order, with unit suffixes
        (``force_N``, ``p1_Pa``, ``x_p_m``, ...).  They become the columns of
        ``/plant/truth``.
    chunk_seconds
        Largest amount of data (and of wall-clock time) between two flushes of
        the file: the bound on what a killed process loses.  At most 0.25 s is
        recommended; values above 1 s are rejected.
    batch_seconds
        Largest span of samples in one message of a column topic (at most
        ``chunk_seconds``).

    max_backlog
        Lockstep only: if set, :meth:`tick` waits while more than this many calls
        are queued, so the writer can never fall further behind and the
        crash-loss bound holds even when the writer is slower than the emulator
        (about 10 queued calls per step: ``max_backlog=2000`` keeps the backlog
        under ~0.2 s of data at 1 kHz).  Leave ``None`` (never wait) in realtime.

    All recording methods only enqueue: they are cheap, never block on I/O and
    never raise.  Arguments are captured by value for sequences (``values`` is
    copied); ``signals`` and ``detail`` dicts are captured by reference, so do
    not mutate them after the call.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: dict,
        truth_names: Sequence[str],
        *,
        chunk_seconds: float = 0.25,
        batch_seconds: float = 0.05,
        max_backlog: int | None = None,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        if not (0 < chunk_seconds <= 1.0):
            raise RecordingError(f"RunRecorder: chunk_seconds={chunk_seconds!r} must be in (0, 1] s")
        self.path = Path(path)
        self.truth_names = tuple(str(n) for n in truth_names)
        if len(set(self.truth_names)) != len(self.truth_names) or {"step", "t_s"} & set(self.truth_names):
            raise RecordingError(f"RunRecorder: truth_names {self.truth_names!r} must be unique "
                                 "and must not contain 'step' or 't_s'")
        self.chunk_seconds = float(chunk_seconds)
        self.batch_seconds = float(min(batch_seconds, chunk_seconds))
        self._chunk_ns = int(self.chunk_seconds * 1e9)
        self._batch_ns = int(self.batch_seconds * 1e9)
        self._closed = False
        self._close_lock = threading.Lock()
        self._error: BaseException | None = None
        self.dropped = 0
        self._counts = {t: 0 for t in TOPICS}
        self._max_backlog = 0
        self._flushes = 0
        self._max_backlog_wait = None if max_backlog is None else max(1, int(max_backlog))
        self.backpressure_waits = 0

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as err:
            raise RecordingError(f"RunRecorder: cannot create {str(self.path)!r}: {err}") from err
        # Chunks are closed by our own flush policy, never by size.
        self._writer = Writer(self._file, chunk_size=1 << 30, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="pcds-hil recording v%d" % SCHEMA_VERSION)
        self._channels: dict[str, int] = {}
        for topic, (name, schema) in _schemas(self.truth_names).items():
            sid = self._writer.register_schema(name=name, encoding="jsonschema",
                                               data=json.dumps(schema, indent=1).encode())
            chan_meta = {"schema_version": str(SCHEMA_VERSION)}
            if topic == TOPIC_TRUTH:
                chan_meta["truth_names"] = json.dumps(list(self.truth_names))
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid, metadata=chan_meta)

        meta = dict(metadata)
        meta.setdefault("schema_version", SCHEMA_VERSION)
        meta["truth_names"] = list(self.truth_names)
        meta["chunk_seconds"] = self.chunk_seconds
        meta["batch_seconds"] = self.batch_seconds
        self.metadata = meta
        self._writer.add_metadata(_METADATA_RECORD_NAME, {
            str(k): v if isinstance(v, str) else _dumps(v).decode() for k, v in meta.items()})
        self._add(TOPIC_METADATA, 0, 0, _dumps(meta))
        self._writer.flush()

        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._put = self._q.put
        self._batches = {t: _Batch() for t in (TOPIC_FRAMES, TOPIC_TRUTH, TOPIC_SENSORS,
                                               TOPIC_SETPOINT, TOPIC_COMMAND, TOPIC_TICK)}
        self._thread = threading.Thread(target=self._run, name=f"RunRecorder({self.path.name})", daemon=True)
        self._thread.start()

    # -- context manager ------------------------------------------------------
    def __enter__(self) -> "RunRecorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # -- hot path: enqueue only ---------------------------------------------
    def frame(self, t_ns: int, direction: str, arbitration_id: int, is_extended: bool, dlc: int,
              data: bytes, name: str | None, signals: dict | None, status: str = "ok") -> None:
        """Record one CAN frame (``direction`` 'rx'/'tx' as seen by the plant)."""
        if self._closed:
            return
        try:
            self._put((_K_FRAME, t_ns, direction, arbitration_id, is_extended, dlc, bytes(data),
                       name, signals, status))
        except Exception:  # noqa: BLE001 - never raise on the hot path
            self.dropped += 1

    def tick(self, step: int, planned_ns: int, actual_ns: int, lateness_ns: int, overrun: bool) -> None:
        """Record the timing of one emulator tick."""
        if self._closed:
            return
        self._put((_K_TICK, step, planned_ns, actual_ns, lateness_ns, overrun))
        limit = self._max_backlog_wait
        if limit is not None and self._q.qsize() > limit:
            self.backpressure_waits += 1
            while self._q.qsize() > limit // 2 and self._thread.is_alive():
                time.sleep(0.0005)

    def truth(self, step: int, t_s: float, values: Sequence[float]) -> None:
        """Record the true plant values of one step, in the order of ``truth_names``."""
        if self._closed:
            return
        try:
            try:
                vals = values.tolist()  # numpy array: one C call, plain floats
            except AttributeError:
                vals = tuple(values)
            self._put((_K_TRUTH, step, t_s, vals))
        except Exception:  # noqa: BLE001
            self.dropped += 1

    def sensors(self, step: int, t_s: float, p1_mV: float, p2_mV: float, ptank_mV: float,
                xL_mV: float, motor_speed_rpm: float) -> None:
        """Record the emulated sensor values sent in one step."""
        if self._closed:
            return
        self._put((_K_SENSORS, step, t_s, (p1_mV, p2_mV, ptank_mV, xL_mV, motor_speed_rpm)))

    def setpoint(self, step: int, t_s: float, force_ref_N: float, x_L_ref_m: float) -> None:
        """Record the condition's set-points of one step."""
        if self._closed:
            return
        self._put((_K_SETPOINT, step, t_s, (force_ref_N, x_L_ref_m)))

    def command(self, step: int, t_s: float, drive_V: float, valve1_V: float, valve2_V: float,
                answered_step: int | None, latency_us: float | None) -> None:
        """Record the commands as applied in one step."""
        if self._closed:
            return
        self._put((_K_COMMAND, step, t_s, (drive_V, valve1_V, valve2_V, answered_step, latency_us)))

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        """Record a discrete event (DUT state change, safe stop, injected fault, ...)."""
        if self._closed:
            return
        self._put((_K_EVENT, t_ns, kind, detail))

    # -- closing ----------------------------------------------------------------
    def close(self, summary: dict | None = None) -> None:
        """Write everything queued, a ``/run/summary`` message and the MCAP summary section.

        Safe to call twice (the second call does nothing).  Raises
        :class:`RecordingError` if the background writer failed.
        """
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._put((_K_STOP, summary))
        self._thread.join()
        if self._error is not None:
            raise RecordingError(f"RunRecorder: writing {str(self.path)!r} failed: "
                                 f"{self._error!r}") from self._error

    @property
    def stats(self) -> dict:
        """The recorder's own counts (messages per topic, flushes, dropped calls, largest backlog)."""
        return {"messages": dict(self._counts), "flushes": self._flushes, "dropped_calls": self.dropped,
                "max_queue_backlog": self._max_backlog, "backpressure_waits": self.backpressure_waits}

    # -- writer thread ------------------------------------------------------------
    def _add(self, topic: str, log_ns: int, pub_ns: int, data: bytes) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=max(0, int(log_ns)),
                                 publish_time=max(0, int(pub_ns)), data=data,
                                 sequence=self._counts[topic])
        self._counts[topic] += 1

    def _emit(self, topic: str) -> None:
        b = self._batches[topic]
        if not b.rows:
            return
        rows = b.rows
        b.rows = []
        if topic == TOPIC_FRAMES:
            t, d, aid, ext, dlc, data, name, sig, st = zip(*rows)
            msg = {"t_ns": list(t), "direction": list(d), "arbitration_id": list(aid),
                   "is_extended": [bool(x) for x in ext], "dlc": list(dlc),
                   "data_hex": [x.hex() for x in data], "name": list(name), "signals": list(sig),
                   "status": list(st)}
        elif topic == TOPIC_TICK:
            s, pl, ac, la, ov = zip(*rows)
            msg = {"step": list(s), "planned_ns": list(pl), "actual_ns": list(ac),
                   "lateness_ns": list(la), "overrun": [bool(x) for x in ov]}
        else:
            steps, ts, vals = zip(*rows)
            names = {TOPIC_TRUTH: self.truth_names,
                     TOPIC_SENSORS: ("p1_mV", "p2_mV", "ptank_mV", "xL_mV", "motor_speed_rpm"),
                     TOPIC_SETPOINT: ("force_ref_N", "x_L_ref_m"),
                     TOPIC_COMMAND: ("drive_V", "valve1_V", "valve2_V", "answered_step", "latency_us"),
                     }[topic]
            msg = {"step": list(steps), "t_s": list(ts)}
            n = len(names)
            cols = list(zip(*vals)) if vals and n else [()] * n
            for i, nm in enumerate(names):
                if i < len(cols) and len(cols[i]) == len(steps):
                    msg[nm] = list(cols[i])
                else:  # ragged values (wrong length from the caller): pad with null
                    msg[nm] = [v[i] if i < len(v) else None for v in vals]
        self._add(topic, b.t0_ns, b.t1_ns, _dumps(msg))

    def _flush(self) -> None:
        for topic in self._batches:
            self._emit(topic)
        self._writer.flush()  # closes the chunk and flushes the Python buffer to the OS
        self._flushes += 1

    def _run(self) -> None:  # noqa: C901 - one dispatch loop, kept flat for speed
        q = self._q
        batches = self._batches
        kind_topic = {_K_TRUTH: TOPIC_TRUTH, _K_SENSORS: TOPIC_SENSORS, _K_SETPOINT: TOPIC_SETPOINT,
                      _K_COMMAND: TOPIC_COMMAND}
        chunk_ns, batch_ns, chunk_s = self._chunk_ns, self._batch_ns, self.chunk_seconds
        last_flush_wall = time.monotonic()
        # Data time at the last flush, per clock (0: step t_s, 1: frame/event t_ns, 2: tick ns):
        # the clocks may have different epochs, so each is compared only with itself.
        flush_mark: dict[int, int] = {}
        dirty = False
        summary = None
        processed = 0
        try:
            get = q.get_nowait
            while True:
                # Poll instead of blocking on the queue: a blocked reader is woken by every
                # put(), which costs the caller a thread switch per call; polling every
                # _POLL_S keeps put() a plain append and lets the writer work in bursts.
                try:
                    item = get()
                except queue.Empty:
                    item = None
                    time.sleep(min(_POLL_S, max(0.0, chunk_s - (time.monotonic() - last_flush_wall))))
                if item is not None:
                    k = item[0]
                    if k == _K_STOP:
                        summary = item[1]
                        break
                    processed += 1
                    if processed & 15 == 0:
                        backlog = q.qsize()
                        if backlog > self._max_backlog:
                            self._max_backlog = backlog
                        time.sleep(0)  # hand the GIL back to the real-time loop often
                    try:
                        if k == _K_EVENT:
                            _, t_ns, kind, detail = item
                            now_ns, clock = int(t_ns), 1
                            self._add(TOPIC_EVENTS, now_ns, now_ns,
                                      _dumps({"t_ns": now_ns, "kind": str(kind), "detail": detail}))
                        else:
                            if k == _K_FRAME:
                                topic, now_ns, clock = TOPIC_FRAMES, int(item[1]), 1
                            elif k == _K_TICK:
                                topic, now_ns, clock = TOPIC_TICK, int(item[2]), 2
                            else:
                                topic, now_ns, clock = kind_topic[k], int(item[2] * 1e9), 0
                            b = batches[topic]
                            if not b.rows:
                                b.t0_ns = now_ns
                            elif now_ns - b.t0_ns >= batch_ns:
                                self._emit(topic)
                                b.t0_ns = now_ns
                            b.rows.append(item[1:])
                            b.t1_ns = now_ns
                    except (TypeError, ValueError, OverflowError, KeyError):
                        self.dropped += 1  # malformed call: skip it, keep recording
                        continue
                    dirty = True
                    mark = flush_mark.setdefault(clock, now_ns)
                    if now_ns - mark >= chunk_ns:
                        self._flush()
                        dirty = False
                        last_flush_wall = time.monotonic()
                        flush_mark = {clock: now_ns}
                        continue
                if time.monotonic() - last_flush_wall >= chunk_s:
                    if dirty:
                        self._flush()
                        dirty = False
                        flush_mark = {}
                    last_flush_wall = time.monotonic()
            # calls racing close() that arrived after the stop marker are not written
            while True:
                try:
                    q.get_nowait()
                except queue.Empty:
                    break
                self.dropped += 1
            for topic in batches:
                self._emit(topic)
            last = self._last_time_ns()
            self._add(TOPIC_SUMMARY, last, last, _dumps({"summary": summary, "recorder": self.stats}))
            self._writer.finish()
        except BaseException as err:  # noqa: BLE001 - reported by close()
            self._error = err
            self._closed = True
            print(f"RunRecorder: writer thread for {self.path} failed: {err!r}", file=sys.stderr)
        finally:
            try:
                self._file.close()
            except OSError:
                pass

    def _last_time_ns(self) -> int:
        return max([b.t1_ns for b in self._batches.values()] + [0])


# ---------------------------------------------------------------------------
# Reader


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

    ``truncated`` is True when the file ends without its MCAP footer or is
    damaged part-way; ``truncation`` then says where and why, and everything up to
    the last intact chunk is present.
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

    @property
    def duration_s(self) -> float:
        """Simulated time covered by the truth topic (0 when empty)."""
        t = self.truth["t_s"]
        return float(t[-1] - t[0]) if len(t) else 0.0


_NUM_COLS = {
    TOPIC_SENSORS: ("p1_mV", "p2_mV", "ptank_mV", "xL_mV", "motor_speed_rpm"),
    TOPIC_SETPOINT: ("force_ref_N", "x_L_ref_m"),
    TOPIC_COMMAND: ("drive_V", "valve1_V", "valve2_V", "latency_us"),
}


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


def _step_table(batches: list[dict], names: Sequence[str], int_cols: Sequence[str] = ()) -> Table:
    cols: dict[str, np.ndarray] = {"step": _int_array(_concat(batches, "step")),
                                   "t_s": _float_array(_concat(batches, "t_s"))}
    for n in names:
        vals = _concat(batches, n)
        cols[n] = _int_array(vals) if n in int_cols else _float_array(vals)
    return Table(cols)


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a ``recording.mcap`` (complete or cut short) into column arrays.

    Reads sequentially with MCAP's non-seeking stream reader, validating chunk
    CRCs, and stops cleanly at the first damaged or missing record: the result
    then has ``truncated=True`` and a ``truncation`` text.  Raises
    :class:`RecordingError` when the file does not exist or is not MCAP at all.

    Tables: ``frames`` (t_ns, direction, arbitration_id, is_extended, dlc, data
    [bytes objects], name, signals [dict or None], status), ``truth`` (step, t_s,
    one column per truth name), ``sensors``, ``setpoint``, ``command``
    (``answered_step`` -1 and ``latency_us`` NaN where the recorder got None),
    ``ticks`` (step, planned_ns, actual_ns, lateness_ns, overrun).  Nulls in
    float columns read as NaN.
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    p = Path(path)
    try:
        f = open(p, "rb")
    except OSError as err:
        raise RecordingError(f"read_recording: cannot open {str(p)!r}: {err}") from err
    with f:
        head = f.read(8)
        if head != b"\x89MCAP0\r\n":
            raise RecordingError(f"read_recording: {str(p)!r} is not an MCAP file "
                                 f"(starts with {head[:8]!r}, expected the MCAP magic)")
        f.seek(0)
        size = p.stat().st_size
        reader = StreamReader(f, validate_crcs=True)
        channels: dict[int, str] = {}
        chan_meta: dict[str, dict] = {}
        per_topic: dict[str, list] = {t: [] for t in TOPICS}
        meta_record: dict | None = None
        saw_footer = False
        saw_data_end = False
        truncation = None
        try:
            for rec in reader.records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    chan_meta[rec.topic] = dict(rec.metadata)
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    if topic in per_topic:
                        per_topic[topic].append(json.loads(rec.data))
                elif isinstance(rec, Metadata) and rec.name == _METADATA_RECORD_NAME:
                    meta_record = dict(rec.metadata)
                elif isinstance(rec, DataEnd):
                    saw_data_end = True
                elif isinstance(rec, Footer):
                    saw_footer = True
        except InvalidMagic as err:
            if saw_footer:  # footer read, trailing magic damaged: data intact
                truncation = f"trailing MCAP magic missing or damaged ({err})"
            else:
                truncation = f"damaged record ({err})"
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

    if not channels and truncation is not None and not any(per_topic.values()):
        # A bare header is still a (truncated) recording; say so clearly.
        truncation = truncation + " (no channels or messages in the file)"

    metadata: dict = {}
    if per_topic[TOPIC_METADATA]:
        metadata = per_topic[TOPIC_METADATA][0]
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

    fb = per_topic[TOPIC_FRAMES]
    frames = Table({
        "t_ns": _int_array(_concat(fb, "t_ns")),
        "direction": np.asarray(_concat(fb, "direction"), dtype="<U2"),
        "arbitration_id": _int_array(_concat(fb, "arbitration_id")),
        "is_extended": np.asarray(_concat(fb, "is_extended"), dtype=bool),
        "dlc": _int_array(_concat(fb, "dlc")),
        "data": np.asarray([bytes.fromhex(x) for x in _concat(fb, "data_hex")] or [], dtype=object),
        "name": np.asarray(_concat(fb, "name"), dtype=object),
        "signals": np.asarray(_concat(fb, "signals"), dtype=object) if fb else np.asarray([], dtype=object),
        "status": np.asarray(_concat(fb, "status"), dtype=str) if fb else np.asarray([], dtype="<U1"),
    })
    tb = per_topic[TOPIC_TICK]
    ticks = Table({
        "step": _int_array(_concat(tb, "step")),
        "planned_ns": _int_array(_concat(tb, "planned_ns")),
        "actual_ns": _int_array(_concat(tb, "actual_ns")),
        "lateness_ns": _int_array(_concat(tb, "lateness_ns")),
        "overrun": np.asarray(_concat(tb, "overrun"), dtype=bool),
    })
    command = _step_table(per_topic[TOPIC_COMMAND],
                          ("drive_V", "valve1_V", "valve2_V", "answered_step", "latency_us"),
                          int_cols=("answered_step",))
    summary_msg = per_topic[TOPIC_SUMMARY][-1] if per_topic[TOPIC_SUMMARY] else None
    return Recording(
        path=p,
        metadata=metadata,
        truth_names=truth_names,
        frames=frames,
        truth=_step_table(per_topic[TOPIC_TRUTH], truth_names),
        sensors=_step_table(per_topic[TOPIC_SENSORS], _NUM_COLS[TOPIC_SENSORS]),
        setpoint=_step_table(per_topic[TOPIC_SETPOINT], _NUM_COLS[TOPIC_SETPOINT]),
        command=command,
        ticks=ticks,
        events=list(per_topic[TOPIC_EVENTS]),
        summary=summary_msg.get("summary") if summary_msg else None,
        truncated=truncation is not None,
        truncation=truncation,
        message_counts={t: len(v) for t, v in per_topic.items()},
        recorder_stats=summary_msg.get("recorder") if summary_msg else None,
    )
