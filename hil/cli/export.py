"""``hil export RUN_DIR [--log-file FILE | --format F]``: the run's CAN frames as a log every CAN tool reads.

Formats through python-can's own writers: Vector ``asc`` and ``blf``, candump
``log``, ``csv``, PEAK ``trc``.  Timestamps are the run's start date plus the
recording's time base (simulated time in lockstep); ``Rx``/``Tx`` are seen from
the plant.  ``--start-date`` (or ``SOURCE_DATE_EPOCH``) pins the date, and
``--frames stepped`` keeps the frames simulated time governs: two identical
lockstep runs then export the same bytes.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil_shared.settings import setting

H = ("harness",)


@dataclass(frozen=True)
class ExportSettings:
    format: str | None = setting(None, "log format (default: from --log-file's suffix, else asc)", type=str,
                                 choices=("asc", "blf", "log", "csv", "trc"), scopes=H)
    log_file: str | None = setting(None, "the log to write (default: RUN_DIR/frames.<format>)", kind="path",
                                   scopes=H, metavar="FILE")
    direction: str = setting("both", "which frames: both, the plant's (tx) or the DUT's (rx)", type=str,
                             choices=("both", "tx", "rx"), scopes=H)
    frames: str = setting("all", "all frames, or 'stepped': only the messages sent once per control step "
                          "(DBC's shortest GenMsgCycleTime), from step 0 on; in lockstep these follow from "
                          "simulated time alone, the heartbeats, status frames and start-up handshake from "
                          "wall clocks", type=str, choices=("all", "stepped"), scopes=H)
    start_date: str | None = setting(None, "the log's start date: seconds since 1970 or ISO 8601 (UTC unless "
                                     "a zone is given); default: when the run began", type=str,
                                     env="SOURCE_DATE_EPOCH", scopes=H, metavar="DATE")

    def __post_init__(self) -> None:
        settings.check(self, "hil export")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (with recording.mcap)")
    settings.add_arguments(p, ExportSettings)


def run(args: argparse.Namespace) -> int:
    from hil_shared.recording.canlog import FORMATS, export_frames, parse_start_date

    es = settings.load(ExportSettings, args=args, where="hil export")
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"hil export: {run_dir} is not a run directory")
    fmt = es.format or (None if es.log_file else "asc")
    out = Path(es.log_file) if es.log_file else run_dir / f"frames{FORMATS[fmt][0]}"
    start = parse_start_date(es.start_date) if es.start_date else None
    path, n = export_frames(run_dir, out, fmt, es.direction, start_s=start, frames=es.frames)
    print(f"{n} frames written to {path}")
    return 0
