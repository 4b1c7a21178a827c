"""``hil view RUN_DIR``: make the run's rerun file (recording.rrd) and open it in the rerun viewer."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil_shared.errors import ConfigError


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (with recording.mcap)")


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"hil view: {run_dir} is not a directory")
    from hil_reports.rerun_view import view

    view(run_dir)
    return 0
