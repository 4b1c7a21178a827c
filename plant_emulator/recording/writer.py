"""The writer process of a recording: tails the spool, builds the messages, writes ``recording.mcap``.

Started by :class:`hil_shared.recording.RunRecorder` as ``python -c "from
plant_emulator.recording.writer import main; main()" SPOOL NICE``.  Per shipped block it

1. feeds the ticks to the :class:`~plant_emulator.recording.timebase.TimeBase` and writes one
   ``/timing/tick`` message per tick;
2. writes one message per step on ``/plant/truth``, ``/plant/sensors``,
   ``/plant/setpoint``, ``/plant/command`` (fixed ROS 1 layouts, built for the
   whole block with numpy, :mod:`hil_shared.recording.mcap_file`);
3. places the block's frames and events on the time base (in lockstep each frame
   at its step's time plus its message's fixed offset,
   :class:`~plant_emulator.recording.timebase.FrameSlots`), writes the raw frames
   in column batches of at most ``batch_seconds`` (binary, :mod:`hil_shared.recording.frame_batch`, when
   the writer decodes the frames itself; JSON when the caller gives their signals), every intact frame once
   more, decoded with the DBC, on its message's own channel (``/can/DutCommand``,
   ..., :mod:`hil_shared.recording.dbc_topics`), and events one message each;
4. closes the chunk (zstd) and flushes the file when ``chunk_seconds`` of data or
   of wall time have passed since the last flush.

Priority: the process lowers itself to the nice value it is given for the
run; as soon as its stdin (a pipe used only as a lifetime signal) reaches end
of file - ``close()`` began, or the caller died - it asks for the caller's
priority back, so the end of the file is written promptly.  (Leaving a raised
nice value needs CAP_SYS_NICE or RLIMIT_NICE; where that is refused the
summary says so.)  It never uses SCHED_IDLE, from which no unprivileged
process can return.
"""

from __future__ import annotations

import json
import os
import pickle
import resource
import select
import signal
import sys
import time

import numpy as np

from hil_shared import rundir
from hil_shared.recording import frame_batch
from hil_shared.recording.mcap_file import McapFile
from plant_emulator.recording.recorder import FRAME_INTS, TICK_INTS
from plant_emulator.recording.spool import read_records
from plant_emulator.recording.timebase import FrameSlots, TimeBase
from hil_shared.recording.dbc_topics import decoded_messages, load_dbc, step_order
from hil_shared.recording.topics import (DBC_ATTACHMENT, METADATA_RECORD_NAME, default_dbc_path, SCHEMA_VERSION, STEP_NAMES, STEP_TOPICS, TOPIC_COMMAND,
                                  TOPIC_ERROR, TOPIC_EVENTS, TOPIC_FRAMES, TOPIC_SETPOINT, TOPIC_METADATA, TOPIC_SUMMARY, TOPIC_TICK,
                                  TOPIC_TRUTH, TOPICS, dumps, json_schemas, step_layouts)

_POLL_S = 0.005  # poll period on the spool when caught up


class RecordingWriter:
    """The writer's state: the MCAP file, the time base, frames waiting for their batch, the flush policy."""

    def __init__(self, init: dict) -> None:
        self.path = init["path"]
        self.truth_names = tuple(init["truth_names"])
        self.chunk_ns = int(init["chunk_seconds"] * 1e9)
        self.chunk_s = float(init["chunk_seconds"])
        self.batch_ns = max(1, int(init["batch_seconds"] * 1e9))
        period_ns = int(round(init["period_s"] * 1e9))
        self.timebase = TimeBase(init["time_base"], period_ns)
        # "dbc": the frames' signals are not stored; the DBC goes into the file as an attachment and
        # the reader decodes the raw bytes with it (cheaper here, and the file stays self-contained)
        self.given_signals = init["frame_signals"] == "given"
        self.file = _DigestingFile(os.fdopen(rundir.create_new(self.path), "wb"))
        self.mcap = McapFile(self.file, indexed=init.get("indexed", True))
        self.mcap.start(profile="", library=f"pcds-hil recording v{SCHEMA_VERSION}")
        self.truth_type = init.get("truth_type", "float64")
        self.layouts = step_layouts(self.truth_names, self.truth_type)
        self.i_force = 2 + self.truth_names.index("force_N") if "force_N" in self.truth_names else None
        self.channels: dict[str, int] = {}
        json_topics = json_schemas()
        for topic in TOPICS:
            meta = {"schema_version": str(SCHEMA_VERSION), "time_base": init["time_base"]}
            if topic in self.layouts:
                lay = self.layouts[topic]
                sid = self.mcap.register_schema(lay.schema_name, "ros1msg", lay.schema_text().encode())
                encoding = "ros1"
            elif topic == TOPIC_FRAMES and not self.given_signals:  # binary column batches (format 3)
                sid = self.mcap.register_schema(frame_batch.SCHEMA_NAME, "ros1msg", frame_batch.schema_text().encode())
                encoding = "ros1"
            else:
                name, schema = json_topics[topic]
                sid = self.mcap.register_schema(name, "jsonschema", json.dumps(schema, indent=1).encode())
                encoding = "json"
            if topic == TOPIC_TRUTH:
                meta["truth_names"] = json.dumps(list(self.truth_names))
                meta["truth_type"] = self.truth_type
            self.channels[topic] = self.mcap.register_channel(topic, encoding, sid, meta)
        if not self.given_signals:
            self.mcap.add_attachment(DBC_ATTACHMENT, "text/x-dbc", default_dbc_path().read_bytes())
        meta = json.loads(init["metadata_json"])
        self.mcap.add_metadata(METADATA_RECORD_NAME, {
            str(k): v if isinstance(v, str) else dumps(v).decode() for k, v in meta.items()})
        self.ncols = {TOPIC_TRUTH: 2 + len(self.truth_names), **{t: 2 + len(n) for t, n in STEP_NAMES.items()}}
        # frames waiting for their batch to be complete, as columns (the /can/frames fields)
        self.frames: dict[str, list] = {k: [] for k in json_schemas()[TOPIC_FRAMES][1]["properties"]
                                        if k != "signals" or self.given_signals}
        self.last_ns = 0
        self.flushes = 0
        self.dropped = 0
        self.blocks = 0
        self.last_flush_wall = time.monotonic()
        self.mcap.add_message(self.channels[TOPIC_METADATA], 0, 0, init["metadata_json"])
        self._flush()  # the file is readable from here on; the DBC's channels follow (cantools takes a moment)
        self._register_decoded(period_ns, init["time_base"])

    def _register_decoded(self, period_ns: int, time_base: str) -> None:
        """One channel per DBC message for its intact frames, decoded; the step slots of the messages."""
        db = load_dbc(default_dbc_path())
        self.slots = FrameSlots(step_order(db), period_ns)
        self.decoded = decoded_messages(db)
        self.decoded_channels: dict[int, int] = {}
        for fid, dm in self.decoded.items():
            sid = self.mcap.register_schema(dm.layout.schema_name, "ros1msg", dm.layout.schema_text().encode())
            self.decoded_channels[fid] = self.mcap.register_channel(
                dm.layout.topic, "ros1", sid, {"schema_version": str(SCHEMA_VERSION), "time_base": time_base,
                                               "frame_id": str(fid)})

    # -- one shipped block ------------------------------------------------------
    def block(self, b: dict) -> None:
        """Everything in one block goes into the current chunk, then the flush rule is checked once."""
        self.blocks += 1
        if b["tick"]:
            self._ticks(np.frombuffer(b["tick"], dtype=np.int64).reshape(-1, TICK_INTS))
        rows = {}
        for topic in STEP_TOPICS:
            raw = b["step"].get(topic)
            if raw:
                rows[topic] = np.frombuffer(raw, dtype=np.float64).reshape(-1, self.ncols[topic])
                self._steps(topic, rows[topic])
        self._force_error(rows.get(TOPIC_TRUTH), rows.get(TOPIC_SETPOINT))
        if b["frame"]:
            self._frames(np.frombuffer(b["frame"], dtype=np.int64).reshape(-1, FRAME_INTS), b["frame_data"],
                         b["frame_signals"], b["strings"])
        for ev in b["events"]:
            self._event(*pickle.loads(ev))
        if self.mcap.chunk_span_ns >= self.chunk_ns or self._wall_due():
            self._flush()

    def _ticks(self, t: np.ndarray) -> None:
        self.timebase.add_ticks(t[:, 0], t[:, 1], t[:, 2])
        lay = self.layouts[TOPIC_TICK]
        p = np.empty(len(t), dtype=lay.dtype)
        p["step"] = t[:, 0]
        p["planned_ns"] = t[:, 1]
        p["actual_ns"] = t[:, 2]
        p["lateness_ns"] = t[:, 3]
        p["overrun"] = t[:, 4] != 0
        self._add(TOPIC_TICK, np.maximum(t[:, 1], 0), p)

    def _steps(self, topic: str, rows: np.ndarray) -> None:
        lay = self.layouts[topic]
        p = np.empty(len(rows), dtype=lay.dtype)
        p["step"] = rows[:, 0]
        if topic == TOPIC_COMMAND:
            for i, name in enumerate(lay.names[1:]):
                col = rows[:, 1 + i]
                p[name] = np.where(np.isfinite(col), col, -1) if name == "answered_step" else col
        elif topic == TOPIC_TRUTH and self.truth_type == "float32":  # step, t_s, then float32 values
            p["t_s"] = rows[:, 1]
            p.view(np.dtype([("step", "<u4"), ("t_s", "<f8"), ("v", "<f4", (rows.shape[1] - 2,))]))["v"] = rows[:, 2:]
        else:  # step, then float64 fields only: fill them as one block
            p.view(np.dtype([("step", "<u4"), ("v", "<f8", (rows.shape[1] - 1,))]))["v"] = rows[:, 1:]
        self._add(topic, self.timebase.step_log_ns(rows[:, 0], rows[:, 1]), p)

    def _force_error(self, truth: np.ndarray | None, setpoint: np.ndarray | None) -> None:
        """``/plant/error``: F_ref - F for the steps whose truth and set-point rows came in the same block."""
        if truth is None or setpoint is None or self.i_force is None or len(truth) != len(setpoint) \
                or not np.array_equal(truth[:, 0], setpoint[:, 0]):
            return
        p = np.empty(len(truth), dtype=self.layouts[TOPIC_ERROR].dtype)
        p["step"] = truth[:, 0]
        p["t_s"] = truth[:, 1]
        p["force_error_N"] = setpoint[:, 2] - truth[:, self.i_force]
        self._add(TOPIC_ERROR, self.timebase.step_log_ns(truth[:, 0], truth[:, 1]), p)

    def _add(self, topic: str, log_ns: np.ndarray, payload: np.ndarray) -> None:
        self.mcap.add_fixed(self.channels[topic], log_ns, payload)
        self.last_ns = max(self.last_ns, int(log_ns.max()))

    def _frames(self, ints: np.ndarray, data: bytes, sigs, strings: list) -> None:
        codes = np.asarray(strings + [None], dtype=object)  # code -1 (no name) -> None
        names = codes[ints[:, 5]].tolist()
        log, step = self.timebase.frame_log_ns(ints[:, 0], self.slots.slot(names), self.slots.slot_ns)
        ends = np.cumsum(ints[:, 7]).tolist()
        payloads = [data[a:b] for a, b in zip([0] + ends[:-1], ends)]
        aid, ext = ints[:, 2], ints[:, 3] != 0
        self._decoded(aid, ext, codes[ints[:, 6]] == "ok", ints[:, 7], payloads, log, step)
        f = self.frames
        f["t_ns"] += log.tolist()
        f["wall_ns"] += ints[:, 0].tolist()
        f["step"] += step.tolist()
        f["direction"] += codes[ints[:, 1]].tolist()
        f["arbitration_id"] += aid.tolist()
        f["is_extended"] += ext.tolist()
        f["dlc"] += ints[:, 4].tolist()
        f["data_hex"] += [b.hex() for b in payloads]
        f["name"] += names
        if self.given_signals:
            signals = list(sigs) if sigs is not None else []
            f["signals"] += (signals + [None] * len(payloads))[:len(payloads)]
        f["status"] += codes[ints[:, 6]].tolist()
        self._emit_frames(final=False)

    def _decoded(self, aid, ext, ok, length, payloads: list[bytes], log: np.ndarray, step: np.ndarray) -> None:
        """Each intact frame of a DBC message on that message's channel, its signals decoded column-wise."""
        usable = ok & ~ext
        for fid in np.unique(aid[usable]).tolist():
            dm = self.decoded.get(fid)
            if dm is None:
                continue
            rows = np.flatnonzero(usable & (aid == fid) & (length == dm.length))
            if not len(rows):
                continue
            p = dm.decode([payloads[i] for i in rows.tolist()])
            p["step"] = step[rows]
            self.mcap.add_fixed(self.decoded_channels[fid], log[rows], p)
            self.last_ns = max(self.last_ns, int(log[rows].max()))

    def _emit_frames(self, final: bool) -> None:
        """Write every complete batch (<= batch_seconds of log time) of waiting frames; all if ``final``."""
        f = self.frames
        if not f["t_ns"]:
            return
        t = np.asarray(f["t_ns"], dtype=np.int64)
        if np.any(t[1:] < t[:-1]):  # slots order a step's frames by message, not by arrival
            order = np.argsort(t, kind="stable")
            t = t[order]
            idx = order.tolist()
            for k, v in f.items():
                f[k] = [v[i] for i in idx]
        group = (t - t[0]) // self.batch_ns
        bounds = [0] + (np.flatnonzero(np.diff(group)) + 1).tolist() + [len(t)]
        last = len(bounds) - 1 if final else len(bounds) - 2
        for i in range(last):
            a, b = bounds[i], bounds[i + 1]
            msg = {k: v[a:b] for k, v in f.items()}
            data = dumps(msg) if self.given_signals else frame_batch.encode(msg)
            self.mcap.add_message(self.channels[TOPIC_FRAMES], int(t[a]), int(t[b - 1]), data)
            self.last_ns = max(self.last_ns, int(t[b - 1]))
        cut = bounds[last]
        if cut:
            for v in f.values():
                del v[:cut]

    def _event(self, wall_ns: int, kind: str, detail) -> None:
        log, _ = self.timebase.wall_log_ns(np.array([wall_ns], dtype=np.int64))
        lt = int(log[0])
        self.mcap.add_message(self.channels[TOPIC_EVENTS], lt, lt,
                              dumps({"t_ns": lt, "wall_ns": wall_ns, "kind": kind, "detail": detail}))
        self.last_ns = max(self.last_ns, lt)

    # -- flushing -----------------------------------------------------------
    def _wall_due(self) -> bool:
        return time.monotonic() - self.last_flush_wall >= self.chunk_s

    def _flush(self) -> None:
        self._emit_frames(final=True)
        self.mcap.flush_chunk()  # closes the chunk and flushes to the OS (no fsync)
        self.flushes += 1
        self.last_flush_wall = time.monotonic()

    def idle(self) -> None:
        """Called when caught up with the spool: flush if wall time says so."""
        if (self.mcap.chunk_bytes or self.frames["t_ns"]) and self._wall_due():
            self._flush()

    def finish(self, summary, caller: dict | None, note: str | None, extra: dict) -> dict:
        self._emit_frames(final=True)
        caller = caller or {}
        counts = {t: self.mcap.channel_counts.get(cid, 0) for t, cid in self.channels.items()}
        counts.update({self.decoded[fid].layout.topic: self.mcap.channel_counts.get(cid, 0)
                       for fid, cid in self.decoded_channels.items()})
        counts[TOPIC_SUMMARY] += 1
        ru = resource.getrusage(resource.RUSAGE_SELF)
        stats = {"messages": counts, "flushes": self.flushes + 1, "blocks": self.blocks,
                 "dropped_calls": int(caller.get("dropped_calls", 0)) + self.dropped,
                 "max_queue_backlog": int(caller.get("max_queue_backlog", 0)),
                 "blocks_dropped": int(caller.get("blocks_dropped", 0)), "writer": "process",
                 "writer_cpu_s": round(ru.ru_utime + ru.ru_stime, 4), **extra}
        if note:
            stats["note"] = note
        self.mcap.add_message(self.channels[TOPIC_SUMMARY], self.last_ns, self.last_ns,
                              dumps({"summary": summary, "recorder": stats}))
        self.mcap.finish()
        self.file.close()
        # not in the file's own summary (it cannot hold its own digest): for the harness, which checks the file
        stats.update(bytes=self.file.bytes, sha256=self.file.sha256.hexdigest())
        return stats


class _DigestingFile:
    """The recording file as the writer writes it (sequentially), with the SHA-256 and count of every byte written:
    the harness checks the file on disk against them, so a recording changed by anyone else is found."""

    def __init__(self, fh) -> None:
        import hashlib

        self.fh = fh
        self.sha256 = hashlib.sha256()
        self.bytes = 0

    def write(self, data) -> int:
        n = self.fh.write(data)
        self.sha256.update(data)
        self.bytes += len(data)
        return n

    def tell(self) -> int:
        return self.fh.tell()

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


class _Lifeline:
    """The caller's end of the stdin pipe: end of file means close() began or the caller is gone."""

    def __init__(self, on_end) -> None:
        self.pipe = sys.stdin.buffer.raw
        self.open = True
        self.on_end = on_end

    def check(self, timeout: float) -> bool:
        """True while the caller is there and has not begun to close (waits up to ``timeout`` for news)."""
        if self.open:
            ready, _, _ = select.select([self.pipe], [], [], timeout)
            if ready and not self.pipe.read(4096):
                self.open = False
                self.on_end()
        return self.open


class _Priority:
    """Lower the process to ``nice`` for the run; :meth:`restore` asks for the starting value back."""

    def __init__(self, nice: int) -> None:
        self.base = os.getpriority(os.PRIO_PROCESS, 0)
        self.info = {"writer_nice_run": self.base, "writer_priority_at_close": "unchanged"}
        if nice > self.base:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, nice)
                self.info["writer_nice_run"] = nice
            except OSError:
                pass

    def restore(self) -> None:
        if self.info["writer_nice_run"] == self.base or self.info["writer_priority_at_close"] != "unchanged":
            return
        try:
            os.setpriority(os.PRIO_PROCESS, 0, self.base)
            self.info["writer_priority_at_close"] = f"restored to nice {self.base}"
        except OSError as err:  # unprivileged and RLIMIT_NICE too low
            self.info["writer_priority_at_close"] = f"kept nice {self.info['writer_nice_run']} ({err.strerror})"


def _avoid_callers_cpu() -> None:
    """If the caller is pinned to one CPU and there are others, run on the others (never on the loop's CPU)."""
    try:
        wanted = os.environ.get("HIL_RECORDING_WRITER_CPUS")
        if wanted:
            os.sched_setaffinity(0, {int(c) for c in wanted.split(",")})
            return
        mine = os.sched_getaffinity(0)
        if len(mine) == 1 and (os.cpu_count() or 1) > 1:
            os.sched_setaffinity(0, set(range(os.cpu_count())) - mine)
    except (OSError, AttributeError, ValueError):  # cpuset limits, non-Linux: stay where we are
        pass


def main() -> None:
    """Entry point of the writer process: records from the spool until a stop record or the caller's end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the caller closes us
    spool_path = sys.argv[1]
    priority = _Priority(int(sys.argv[2]) if len(sys.argv) > 2 else 0)
    _avoid_callers_cpu()
    life = _Lifeline(priority.restore)
    w = None
    t_stop = None
    with open(spool_path, "rb") as spool:
        for rec in read_records(spool, lambda: life.check(_POLL_S)):
            if rec is None:
                if w is not None:
                    w.idle()
                continue
            life.check(0.0)  # close() began while we are behind: take the priority back now
            kind = rec["kind"]
            if kind == "init":
                w = RecordingWriter(rec)
            elif kind == "block":
                w.block(rec)
            elif kind == "stop":
                t_stop = time.perf_counter()
                stats = w.finish(rec["summary"], rec["caller"], None, dict(priority.info))
                stats["writer_finish_s"] = round(time.perf_counter() - t_stop, 6)
                sys.stdout.write(json.dumps(stats))
                sys.stdout.flush()
                break
        else:  # the caller died (or closed without a stop record): keep everything it shipped
            if w is not None:
                w.finish(None, None, "caller ended without close(); everything it shipped is here",
                         dict(priority.info))
    try:
        os.unlink(spool_path)
    except OSError:
        pass
