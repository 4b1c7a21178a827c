"""The caller's side of a recording: :class:`RunRecorder` buffers rows and ships them to the writer process.

The emulator calls the recording methods from its step loop, so they do as
little as possible: append raw numbers to flat ``array`` columns (a truth vector
that is a float64 numpy array goes in with one ``frombytes``; a frame is eight
integers and its payload bytes), never raise, and about every 20 ms of wall time
ship everything buffered as one block (:mod:`plant_emulator.recording.spool`).  All
encoding (DBC decoding of frames, message layouts, time base, compression) is
the writer's (:mod:`plant_emulator.recording.writer`), in its own process and interpreter.

One class, one job (the caller's half of the recording): it runs past 400
lines only because every hot-path method spells its own append out inline,
which is what keeps each call cheap.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hil_shared import rundir
from hil_shared.errors import RecordingError
from plant_emulator.recording.spool import append_record
from plant_emulator.recording.timebase import TIME_BASES
from hil_shared.recording.topics import (SCHEMA_VERSION, STEP_TOPICS, TOPIC_COMMAND, TOPIC_SENSORS, TOPIC_SETPOINT,
                                  TOPIC_TRUTH, TRUTH_TYPES, dumps)

SEND_WALL_NS = 20_000_000  # the caller ships its buffered rows at least this often (wall clock)
SEND_CALLS = 1024  # ... and whenever this many calls are buffered
SEND_LATE_NS = 80_000_000  # frame()/tick() ship only when this much later (no steps: start-up, safe stop)
FRAME_INTS = 8  # t_ns, direction code, arbitration_id, is_extended, dlc, name code, status code, n data bytes
TICK_INTS = 5  # step, planned_ns, actual_ns, lateness_ns, overrun
DEFAULT_CLOSE_TIMEOUT_S = 30.0
#: the writer's nice value during the run, per time base (realtime: keep out of the loop's way)
DEFAULT_WRITER_NICE = {"simulated": 0, "run_clock": 19}


class RunRecorder:
    """Write one run's ``recording.mcap`` through a child writer process.

    The rows go, in pickled blocks of raw column bytes, into the spool file
    ``<path>.spool``; the writer process (``writer_pid``) tails it, writes the
    MCAP and deletes the spool.  If this process dies, the writer still writes
    everything shipped so far and closes the file properly.

    Parameters
    ----------
    path
        File to create (parent directories are created).
    metadata
        Run metadata (JSON-serialisable).  First message of ``/run/metadata`` and
        the MCAP metadata record ``hil.run`` (values as JSON strings).
    truth_names
        Names of the values passed to :meth:`truth` / :meth:`sample`, in order,
        with unit suffixes (``force_N``, ``p1_Pa``, ...): the fields of ``/plant/truth``.
    time_base
        ``"simulated"`` (lockstep) or ``"run_clock"`` (realtime); see
        :mod:`plant_emulator.recording.timebase`.  Default: ``"simulated"`` when
        ``metadata["mode"] == "lockstep"``, else ``"run_clock"``.
    period_s
        Control period (default ``metadata["period_s"]``, else 1 ms).
    chunk_seconds
        Largest span of data (and of wall-clock time) between two flushes of the
        file by the writer: what a crash of both processes can lose.  At most 1 s.
    batch_seconds
        Largest span of frames in one ``/can/frames`` message (at most ``chunk_seconds``).
    max_backlog
        If set, the caller ships at least every ``max_backlog // 2`` calls (else
        every 1024 calls or 20 ms).  Nothing ever waits for the writer.
    frame_signals
        ``"given"``: :meth:`frame` records the caller's ``signals`` dict.
        ``"dbc"``: the writer decodes the raw bytes with the project DBC instead
        (signals of ``ok`` frames, incl. CRC and Counter; others null): cheapest.
    close_timeout_s
        Longest :meth:`close` waits for the writer to finish the file.
    truth_type
        ``"float64"`` or ``"float32"``: how ``/plant/truth`` stores its values (the caller
        still hands float64; the writer rounds).
    indexed
        Whether the file gets MCAP's Message Index and Chunk Index records (16 bytes a
        message, never compressed; :class:`hil_shared.recording.mcap_file.McapFile`).
        Without them readers read the file front to back, as this project's always does.
    writer_nice
        Nice value of the writer during the run (default 0 in lockstep, 19 in
        realtime).  When :meth:`close` starts, the writer goes back to the
        caller's priority where the system allows it, so it gets CPU to finish.

    The recording methods append to flat column buffers only: no JSON, no locks,
    no I/O except one spool append per ~20 ms; they never raise (a call whose
    arguments cannot be stored is counted in ``dropped``).  Arguments are copied
    at call time.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: dict,
        truth_names: Sequence[str],
        *,
        time_base: str | None = None,
        period_s: float | None = None,
        chunk_seconds: float = 0.25,
        batch_seconds: float = 0.05,
        max_backlog: int | None = None,
        frame_signals: str = "given",
        close_timeout_s: float = DEFAULT_CLOSE_TIMEOUT_S,
        writer_nice: int | None = None,
        truth_type: str = "float64",
        indexed: bool = True,
    ) -> None:
        if not (0 < chunk_seconds <= 1.0):
            raise RecordingError(f"RunRecorder: chunk_seconds={chunk_seconds!r} must be in (0, 1] s")
        if truth_type not in TRUTH_TYPES:
            raise RecordingError(f"RunRecorder: truth_type={truth_type!r} must be one of {TRUTH_TYPES}")
        if frame_signals not in ("given", "dbc"):
            raise RecordingError(f"RunRecorder: frame_signals={frame_signals!r} must be 'given' or 'dbc'")
        if time_base is None:
            time_base = "simulated" if metadata.get("mode") == "lockstep" else "run_clock"
        if time_base not in TIME_BASES:
            raise RecordingError(f"RunRecorder: time_base={time_base!r} must be one of {TIME_BASES}")
        if period_s is None:
            p = metadata.get("period_s")
            period_s = float(p) if isinstance(p, (int, float)) and not isinstance(p, bool) and p > 0 else 1e-3
        if not (0 < period_s <= 1.0):
            raise RecordingError(f"RunRecorder: period_s={period_s!r} must be in (0, 1] s")
        if not (close_timeout_s > 0):
            raise RecordingError(f"RunRecorder: close_timeout_s={close_timeout_s!r} must be > 0 s")
        nice = DEFAULT_WRITER_NICE[time_base] if writer_nice is None else int(writer_nice)
        if not (0 <= nice <= 19):
            raise RecordingError(f"RunRecorder: writer_nice={writer_nice!r} must be in 0..19")
        self.path = Path(path)
        self.truth_names = tuple(str(n) for n in truth_names)
        if len(set(self.truth_names)) != len(self.truth_names) or {"step", "t_s"} & set(self.truth_names) \
                or not all(n.isidentifier() for n in self.truth_names):
            raise RecordingError(f"RunRecorder: truth_names {self.truth_names!r} must be unique identifiers "
                                 "and must not contain 'step' or 't_s'")
        self.time_base = time_base
        self.period_s = float(period_s)
        self.chunk_seconds = float(chunk_seconds)
        self.batch_seconds = float(min(batch_seconds, chunk_seconds))
        self.close_timeout_s = float(close_timeout_s)
        self._n_truth = len(self.truth_names)
        self._closed = False
        self._close_lock = threading.Lock()
        self._close_started = False
        self.dropped = 0
        self._max_backlog = 0
        self._blocks_dropped = 0
        self._given = frame_signals == "given"
        self._send_calls = SEND_CALLS if max_backlog is None else max(1, min(SEND_CALLS, int(max_backlog) // 2))
        self._final_stats: dict | None = None
        self._close_info: dict = {}

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            os.close(rundir.create_new(self.path))  # fail here, in the caller, if the file cannot be made
        except OSError as err:
            raise RecordingError(f"RunRecorder: cannot create {str(self.path)!r}: {err}") from err

        meta = dict(metadata)
        meta.setdefault("schema_version", SCHEMA_VERSION)
        meta["truth_names"] = list(self.truth_names)
        meta["truth_type"] = truth_type
        meta["mcap_indexed"] = bool(indexed)
        meta["time_base"] = self.time_base
        meta["period_s"] = self.period_s
        meta["chunk_seconds"] = self.chunk_seconds
        meta["batch_seconds"] = self.batch_seconds
        self.metadata = meta
        try:
            meta_json = dumps(meta)
        except (TypeError, ValueError) as err:
            raise RecordingError(f"RunRecorder: metadata is not JSON-serialisable: {err}") from err

        self.spool_path = self.path.with_name(self.path.name + ".spool")
        try:
            self._fd = rundir.create_new(self.spool_path)
        except OSError as err:
            raise RecordingError(f"RunRecorder: cannot create {str(self.spool_path)!r}: {err}") from err
        self._stderr = tempfile.TemporaryFile()
        # stdin: only a lifetime signal (end of file = close() began or this process is gone)
        self._proc = subprocess.Popen(
            [sys.executable, "-c", "from plant_emulator.recording.writer import main; main()", str(self.spool_path),
             str(nice)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, close_fds=True)
        self.writer_pid = self._proc.pid
        self._reset_buffers()
        self._codes: dict = {}
        self._strings: list = []
        self._write_record({"kind": "init", "path": str(self.path), "truth_names": self.truth_names,
                            "time_base": self.time_base, "period_s": self.period_s,
                            "chunk_seconds": self.chunk_seconds, "batch_seconds": self.batch_seconds,
                            "metadata_json": meta_json, "frame_signals": frame_signals, "truth_type": truth_type,
                            "indexed": bool(indexed)})
        self._next_send_ns = time.perf_counter_ns() + SEND_WALL_NS

    # -- context manager ------------------------------------------------------
    def __enter__(self) -> "RunRecorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # -- caller's buffers -----------------------------------------------------
    def _reset_buffers(self) -> None:
        self._cols = {t: array("d") for t in STEP_TOPICS}
        self._truth_b = self._cols[TOPIC_TRUTH]
        self._sens_b = self._cols[TOPIC_SENSORS]
        self._set_b = self._cols[TOPIC_SETPOINT]
        self._cmd_b = self._cols[TOPIC_COMMAND]
        self._tick_b = array("q")
        self._frame_b = array("q")
        self._frame_data = bytearray()
        self._frame_sig: list = []
        self._events: list = []
        self._calls = 0

    def _code(self, s) -> int:
        c = self._codes.get(s)
        if c is None:
            c = len(self._strings)
            self._strings.append(str(s))
            self._codes[s] = c
        return c

    def _frame_codes(self, direction, name, status) -> tuple:
        """Codes of one (direction, name, status) combination, cached under that tuple."""
        key = (direction, name, status)
        codes = (self._code(direction), -1 if name is None else self._code(name), self._code(status))
        self._codes[key] = codes
        return codes

    def _write_record(self, obj) -> None:
        """Append one record to the spool file: page cache, never waits for the writer."""
        try:
            append_record(self._fd, obj)
        except OSError:
            self._closed = True  # disk full, ...: close() reports it

    def _send(self) -> None:
        """Ship the buffered rows as one block (raw column bytes) to the writer."""
        self._next_send_ns = time.perf_counter_ns() + SEND_WALL_NS
        if self._calls > self._max_backlog:
            self._max_backlog = self._calls
        if not self._calls:
            return
        sig = self._frame_sig if self._given else None
        block = {"kind": "block", "strings": self._strings,
                 "step": {t: self._cols[t].tobytes() for t in STEP_TOPICS if self._cols[t]},
                 "tick": self._tick_b.tobytes(), "frame": self._frame_b.tobytes(),
                 "frame_data": bytes(self._frame_data), "frame_signals": sig, "events": self._events}
        self._reset_buffers()
        try:
            self._write_record(block)
        except Exception:  # noqa: BLE001 - e.g. an unpicklable signals dict: retry without them
            block["frame_signals"] = [s if _picklable(s) else None for s in (sig or ())] or None
            try:
                self._write_record(block)
            except Exception:  # noqa: BLE001
                self._blocks_dropped += 1

    @property
    def records_signals(self) -> bool:
        """Whether :meth:`frame` keeps the caller's ``signals`` (``frame_signals="given"``); with ``"dbc"`` a
        caller may pass None and spare itself building them."""
        return self._given

    # -- hot path -------------------------------------------------------------
    def frame(self, t_ns: int, direction: str, arbitration_id: int, is_extended: bool, dlc: int,
              data: bytes, name: str | None, signals: dict | None, status: str = "ok") -> None:
        """Record one CAN frame seen at run-clock time ``t_ns`` (``direction`` 'rx'/'tx' as seen by the plant)."""
        if self._closed:
            return
        try:
            codes = self._codes.get((direction, name, status))
            if codes is None:
                codes = self._frame_codes(direction, name, status)
            raw = data if type(data) is bytearray or type(data) is bytes else bytes(data)
            self._frame_b.fromlist([t_ns, codes[0], arbitration_id, 1 if is_extended else 0, dlc, codes[1],
                                    codes[2], len(raw)])  # all or nothing
            self._frame_data += raw
            if self._given:
                self._frame_sig.append(signals)
            self._calls += 1
        except Exception:  # noqa: BLE001 - never raise on the hot path
            self.dropped += 1
        if self._calls >= self._send_calls or time.perf_counter_ns() >= self._next_send_ns + SEND_LATE_NS:
            self._send()

    def tick(self, step: int, planned_ns: int, actual_ns: int, lateness_ns: int, overrun: bool) -> None:
        """Record the timing of one emulator tick (``planned_ns``: on the time base; ``actual_ns``: wall)."""
        if self._closed:
            return
        try:
            self._tick_b.fromlist([step, planned_ns, actual_ns, lateness_ns, 1 if overrun else 0])
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1
        if self._calls >= self._send_calls or time.perf_counter_ns() >= self._next_send_ns + SEND_LATE_NS:
            self._send()

    def _truth_row(self, step, t_s, values) -> None:
        if isinstance(values, np.ndarray) and values.dtype == np.float64 and values.shape == (self._n_truth,):
            self._truth_b.fromlist([step, t_s])
            self._truth_b.frombytes(values.tobytes())
        else:
            vals = [float(v) for v in values]
            if len(vals) != self._n_truth:  # wrong length from the caller: pad with NaN / cut
                vals = (vals + [math.nan] * self._n_truth)[:self._n_truth]
            self._truth_b.fromlist([step, t_s] + vals)

    def sample(self, step: int, t_s: float, truth: Sequence[float], p1_mV: float, p2_mV: float,
               ptank_mV: float, xL_mV: float, motor_speed_rpm: float, force_ref_N: float,
               x_L_ref_m: float) -> None:
        """Record one step's true values, sensor values and set-points in one call (the emulator's hot path).

        Same rows as :meth:`truth` + :meth:`sensors` + :meth:`setpoint`; ships
        the buffered block when it is due (after the step's frames went out).
        """
        if self._closed:
            return
        try:
            self._truth_row(step, t_s, truth)
            self._calls += 1
            self._sens_b.fromlist([step, t_s, p1_mV, p2_mV, ptank_mV, xL_mV, motor_speed_rpm])
            self._calls += 1
            self._set_b.fromlist([step, t_s, force_ref_N, x_L_ref_m])
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1
        if self._calls >= self._send_calls or time.perf_counter_ns() >= self._next_send_ns:
            self._send()

    def truth(self, step: int, t_s: float, values: Sequence[float]) -> None:
        """Record the true plant values of one step, in the order of ``truth_names``."""
        if self._closed:
            return
        try:
            self._truth_row(step, t_s, values)
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1

    def sensors(self, step: int, t_s: float, p1_mV: float, p2_mV: float, ptank_mV: float,
                xL_mV: float, motor_speed_rpm: float) -> None:
        """Record the emulated sensor values sent in one step."""
        if self._closed:
            return
        try:
            self._sens_b.fromlist([step, t_s, p1_mV, p2_mV, ptank_mV, xL_mV, motor_speed_rpm])
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1

    def setpoint(self, step: int, t_s: float, force_ref_N: float, x_L_ref_m: float) -> None:
        """Record the condition's set-points of one step; ships the buffered block when it is due."""
        if self._closed:
            return
        try:
            self._set_b.fromlist([step, t_s, force_ref_N, x_L_ref_m])
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1
        if self._calls >= self._send_calls or time.perf_counter_ns() >= self._next_send_ns:
            self._send()

    def command(self, step: int, t_s: float, drive_V: float, valve1_V: float, valve2_V: float,
                answered_step: int | None, latency_us: float | None) -> None:
        """Record the commands as applied in one step (``None`` answered_step / latency_us: unknown)."""
        if self._closed:
            return
        try:
            self._cmd_b.fromlist([step, t_s, drive_V, valve1_V, valve2_V,
                                  math.nan if answered_step is None else answered_step,
                                  math.nan if latency_us is None else latency_us])
            self._calls += 1
        except Exception:  # noqa: BLE001
            self.dropped += 1

    def event(self, t_ns: int, kind: str, detail: dict) -> None:
        """Record a discrete event at run-clock time ``t_ns``; shipped at once."""
        if self._closed:
            return
        try:
            self._events.append(pickle.dumps((int(t_ns), str(kind), detail), protocol=5))
        except Exception:  # noqa: BLE001 - unpicklable detail: keep the event, detail as text
            try:
                self._events.append(pickle.dumps((int(t_ns), str(kind), {"repr": repr(detail)}), protocol=5))
            except Exception:  # noqa: BLE001
                self.dropped += 1
                return
        self._calls += 1
        self._send()

    # -- closing ----------------------------------------------------------------
    def close(self, summary: dict | None = None) -> None:
        """Ship everything buffered, let the writer finish the file, wait at most ``close_timeout_s``.

        Safe to call twice (the second call does nothing).  Raises
        :class:`RecordingError` if the writer failed, or if it is still writing
        when the bound is reached (it is then left running: it finishes the
        file on its own).  ``stats["close"]`` says how long the close took.
        """
        with self._close_lock:
            if self._close_started:
                return
            self._close_started = True
        t0 = time.perf_counter()
        died = self._closed  # the spool could not be written
        self._closed = True
        if not died:
            self._send()
            caller = {"dropped_calls": self.dropped, "max_queue_backlog": self._max_backlog,
                      "blocks_dropped": self._blocks_dropped}
            try:
                append_record(self._fd, {"kind": "stop", "summary": summary, "caller": caller})
            except OSError:
                died = True
            except Exception:  # noqa: BLE001 - unpicklable summary
                self._write_record({"kind": "stop", "summary": {"repr": repr(summary)}, "caller": caller})
        for close in (lambda: os.close(self._fd), self._proc.stdin.close):
            try:
                close()  # end of stdin tells the writer that close began: it takes its full priority back
            except OSError:
                pass
        code, waited = self._wait_writer(self.close_timeout_s)
        self._close_info = {"close_s": round(time.perf_counter() - t0, 6), "bound_s": self.close_timeout_s,
                            "timed_out": code is None, "writer_exit_code": code}
        if code is None:
            self._final_stats = {"close": self._close_info}
            raise RecordingError(
                f"RunRecorder: the writer of {str(self.path)!r} (pid {self.writer_pid}) was still writing after "
                f"close_timeout_s = {self.close_timeout_s} s; it is left running and finishes the file itself")
        out = self._proc.stdout.read()
        self._proc.stdout.close()
        self._stderr.seek(0)
        err_text = self._stderr.read().decode(errors="replace").strip()
        self._stderr.close()
        try:
            stats = json.loads(out.decode() or "null")
        except ValueError:
            stats = None
        self._final_stats = dict(stats or {})
        self._final_stats["close"] = self._close_info
        if code != 0 or died or stats is None:
            # the writer's last word (its error), not its whole traceback: this text becomes a run's reason
            last = err_text.splitlines()[-1].strip() if err_text else ""
            raise RecordingError(f"RunRecorder: writing {str(self.path)!r} failed: writer process exit code "
                                 f"{code}: {last[-500:] or 'no message'}")

    def _wait_writer(self, bound_s: float) -> tuple[int | None, float]:
        """The writer's exit code, or None if it has not exited within ``bound_s`` (and the time waited)."""
        t0 = time.monotonic()
        try:
            code = self._proc.wait(timeout=bound_s)
        except subprocess.TimeoutExpired:
            return None, time.monotonic() - t0
        return code, time.monotonic() - t0

    @property
    def stats(self) -> dict:
        """The recorder's own counts (messages per topic, flushes, dropped calls, backlog, close time)."""
        if self._final_stats:
            return dict(self._final_stats)
        return {"messages": {}, "flushes": 0, "dropped_calls": self.dropped,
                "max_queue_backlog": self._max_backlog}


def _picklable(obj) -> bool:
    try:
        pickle.dumps(obj, protocol=5)
        return True
    except Exception:  # noqa: BLE001
        return False
