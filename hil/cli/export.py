"""``hil export RUN_DIR [--out FILE | --format F]``: the run's CAN frames as a log every CAN tool reads.

Formats through python-can's own writers: Vector ``asc`` and ``blf``, candump
``log``, ``csv``, PEAK ``trc``.  Timestamps are on the recording's time base
(simulated time in lockstep); ``Rx``/``Tx`` are seen from the plant.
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
    format: str | None = setting(None, "log format (default: from --out's suffix, else asc)", type=str,
                                 choices=("asc", "blf", "log", "csv", "trc"), scopes=H)
    log_file: str | None = setting(None, "the log to write (default: RUN_DIR/frames.<format>)", kind="path",
                                   scopes=H, metavar="FILE")
    direction: str = setting("both", "which frames: both, the plant's (tx) or the DUT's (rx)", type=str,
                             choices=("both", "tx", "rx"), scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "hil export")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (with recording.mcap)")
    settings.add_arguments(p, ExportSettings)


def run(args: argparse.Namespace) -> int:
    from hil_shared.recording.canlog import FORMATS, export_frames

    es = settings.load(ExportSettings, args=args, use_env=False, where="hil export")
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"hil export: {run_dir} is not a run directory")
    fmt = es.format or (None if es.log_file else "asc")
    out = Path(es.log_file) if es.log_file else run_dir / f"frames{FORMATS[fmt][0]}"
    path, n = export_frames(run_dir, out, fmt, es.direction)
    print(f"{n} frames written to {path}")
    return 0
