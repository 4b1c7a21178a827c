"""``hil run --view``: the run streamed to a rerun viewer while it goes.

A thread of the harness follows the run's ``recording.mcap`` as the recording's
writer process flushes it (every 0.25 s of data,
:class:`hil_shared.recording.reader.RecordingTail`) and logs each new piece into
one rerun stream with the entities and the default blueprint of the recorded
``.rrd`` (:func:`hil_reports.rerun_view.log_recording`, :func:`hil_reports.rerun_view.blueprint`).
It reads only what the emulator has already recorded, so the emulator's loop
does no extra work for it.

Where it streams to: ``--connect URL`` (a rerun viewer or server already running,
``rerun+http://127.0.0.1:9876/proxy``); else, with a display, a viewer it spawns;
without a display it spawns nothing, says so and streams nowhere.
"""

from __future__ import annotations

import sys
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from hil_shared import settings
from hil_shared.rundir import RunDir
from hil_shared.settings import setting

H = ("harness",)
POLL_S = 0.25  # the writer's flush period: nothing new arrives faster


@dataclass(frozen=True)
class ViewSettings:
    """``hil run``'s live-view options."""

    view: bool = setting(False, "stream the run to a rerun viewer as it goes (spawned when there is a display; "
                                "see --connect)", type=bool, scopes=H)
    connect: str | None = setting(None, "with --view: stream to this running rerun viewer or server instead of "
                                        "spawning one (e.g. rerun+http://127.0.0.1:9876/proxy)", type=str,
                                  scopes=H, metavar="URL")

    def __post_init__(self) -> None:
        settings.check(self, "live view settings")


class LiveView:
    """Follows one run directory's recording into a rerun stream until :meth:`close`."""

    def __init__(self, run_dir: str | Path, connect: str | None = None, *, spawn: bool | None = None,
                 save: str | Path | None = None, out: TextIO = sys.stderr) -> None:
        import rerun as rr

        from hil_reports.rerun_view import APPLICATION_ID, has_display

        from hil_shared.recording.reader import RecordingTail

        self.run_dir = Path(run_dir)
        self.tail = RecordingTail(RunDir(self.run_dir).recording)
        self.stream = rr.RecordingStream(application_id=APPLICATION_ID,
                                         recording_id=uuid.uuid5(uuid.NAMESPACE_URL, str(self.run_dir.resolve())))
        self.where: str | None = None
        sinks = []
        if connect:
            sinks.append(rr.GrpcSink(connect))
            self.where = connect
        elif spawn if spawn is not None else has_display():
            self.stream.spawn(connect=True)
            self.where = "a spawned rerun viewer"
        if save is not None:
            sinks.append(rr.FileSink(str(save)))
        if sinks:
            self.stream.set_sinks(*sinks)
        if self.where is None and save is None:
            print("hil run --view: no display here (DISPLAY / WAYLAND_DISPLAY unset): no viewer spawned; "
                  "give --connect URL to stream to a viewer elsewhere, or open the run's recording.rrd later",
                  file=out)
        elif self.where is not None:
            print(f"hil run --view: streaming the run to {self.where}", file=out)
        self.active = bool(sinks) or self.where is not None
        self.rows = 0
        self.error: str | None = None
        self._blueprint_sent = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._follow, name="hil-live-view", daemon=True)
        if self.active:
            self._thread.start()

    def _follow(self) -> None:
        while True:
            stopping = self._stop.is_set()
            try:
                self.poll()
            except Exception as err:  # noqa: BLE001 - a broken view never breaks the run
                self.error = f"{type(err).__name__}: {err}"
                return
            if stopping or self.tail.finished:
                return
            self._stop.wait(POLL_S)

    def poll(self) -> int:
        """Send what the recording gained since the last poll; returns the truth rows sent."""
        from hil_reports.rerun_view import blueprint, log_recording

        piece = self.tail.poll()
        if piece is None:
            return 0
        if not self._blueprint_sent and piece.metadata:
            self.stream.send_blueprint(blueprint(piece.metadata))
            self._blueprint_sent = True
        log_recording(self.stream, piece)
        self.rows += piece.truth.n_rows
        return piece.truth.n_rows

    def close(self, timeout_s: float = 30.0) -> None:
        """Send the rest of the recording (it is complete once the run ended) and let go of the viewer."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        if self.active:
            self.stream.flush()
            self.stream.disconnect()
