"""``hil diff A B``: what changed between two runs, or between two campaigns.

* two run directories: metric deltas, changed verdicts and settings, when force, force
  error, p1, p2 and each command part by more than their tolerance (``--tolerance-N``,
  ``--tolerance-Pa``, ``--tolerance-V``) and which signal parts first, a figure of both
  runs with all seven overlaid, and one
  rerun file with both overlaid (``OUT/overlay.rrd``: ``/a/...`` and ``/b/...``, a
  blueprint that plots each signal of both runs together);
* two campaign directories (or their ``paper_table.json``): every cell that got worse.

Writes ``OUT/diff.json`` and ``OUT/diff.md``; prints the diff.  Exit status: 0 when
B is not worse than A (an empty diff included), 1 when something got worse, 2 for
paths that are not runs or campaigns of the same kind.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil.history import TrendsSettings
from hil.verdict import EXIT_ERROR
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting

H = ("harness",)


@dataclass(frozen=True)
class DiffSettings:
    """``hil diff``'s options (the band is the regression band of ``hil trends``)."""

    out: str = borrow(RunSettings, "out", scopes=H, default="hil-diff")
    tolerance_N: float = setting(50.0, "two runs' force traces part where they differ by more than this",
                                 unit="N", min=0.0, max=1e6, scopes=H)
    tolerance_Pa: float = setting(1e5, "two runs' chamber pressures part where they differ by more than this",
                                  unit="Pa", min=0.0, max=1e9, scopes=H)
    tolerance_V: float = setting(0.05, "two runs' commands part where they differ by more than this",
                                 unit="V", min=0.0, max=100.0, scopes=H)
    band_pct: float = borrow(TrendsSettings, "band_pct", scopes=H)
    band_abs: float = borrow(TrendsSettings, "band_abs", scopes=H)
    overlay: bool = setting(True, "two runs: write the overlaid rerun file (overlay.rrd)", type=bool, scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "diff settings")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", metavar="A", help="the reference: a run directory, or a campaign directory / paper_table.json")
    p.add_argument("b", metavar="B", help="the one compared with A (same kind as A)")
    settings.add_arguments(p, DiffSettings)


def run(args: argparse.Namespace) -> int:
    from hil.cli.report import classify
    from hil_reports import diff as rd

    ds = settings.load(DiffSettings, args=args, where="hil diff")
    (kind_a, a), (kind_b, b) = classify(Path(args.a)), classify(Path(args.b))
    if kind_a != kind_b:
        raise ConfigError(f"hil diff: A is a {kind_a} ({args.a}) and B a {kind_b} ({args.b}); compare runs with "
                          "runs, campaigns with campaigns")
    out = Path(ds.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"diff output {out}: exists and is not a directory")
    if kind_a == "run":
        d = rd.diff_runs(a, b, tolerance_N=ds.tolerance_N, band_pct=ds.band_pct, band_abs=ds.band_abs,
                         tolerance_Pa=ds.tolerance_Pa, tolerance_V=ds.tolerance_V)
        out.mkdir(parents=True, exist_ok=True)
        png = rd.diff_figure(a, b, d, out / "diff.png")
        if png is not None:
            d.files["figure"] = str(png)
        if ds.overlay:
            from hil_reports.rerun_view import make_overlay_rrd

            try:
                d.files["overlay"] = str(make_overlay_rrd([("a", a), ("b", b)], out / "overlay.rrd"))
            except Exception as err:  # noqa: BLE001 - the diff stands without its overlay
                d.files["overlay_error"] = f"{type(err).__name__}: {err}"
    else:
        d = rd.diff_campaigns(a, b, band_pct=ds.band_pct, band_abs=ds.band_abs)
    paths = rd.write_outputs(d, out)
    for line in d.lines():
        print(line)
    for name, path in d.files.items():
        print(f"{name}: {path}")
    print(f"diff: {paths['md']}")
    worse = d.worse if isinstance(d, rd.RunDiff) else bool(d.worse)
    if isinstance(d, rd.RunDiff) and d.recording_problems:
        print("hil diff: a recording could not be compared whole (see above)", file=sys.stderr)
        return EXIT_ERROR
    return 1 if worse else 0
