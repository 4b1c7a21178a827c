"""``hil trends --history FILE``: each cell's metrics over the sessions (nights) of a history store, and its regressions.

Writes ``OUT/summary.md`` (regressions first, for the CI job page), ``OUT/trends.json``
and one figure per condition (``OUT/trends_<condition>.png``); prints the
regressions.  The judgement (:func:`hil.history.find_regressions`): the
newest session of each series against the median of up to ``--window`` sessions
before it, worse by more than ``--band-pct`` percent (and ``--band-abs``).  Exit
status 0, or 1 with ``--fail-on-regression`` when anything regressed.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil.history import TrendsSettings


def configure(p: argparse.ArgumentParser) -> None:
    settings.add_arguments(p, TrendsSettings)


def run(args: argparse.Namespace) -> int:
    from hil.history import History, as_json, find_regressions, trends_markdown
    from hil_shared.rundir import write_json
    from hil_reports.trends_plots import trend_figure

    ts = settings.load(TrendsSettings, args=args, where="hil trends")
    if not ts.history:
        raise ConfigError("hil trends: give the history store with --history FILE (or HIL_HISTORY)")
    path = Path(ts.history)
    if not path.is_file():
        raise ConfigError(f"hil trends: history {path}: no such file")
    with History(path) as h:
        points = h.points()
        n_sessions = len(h.sessions())
    trends = find_regressions(points, ts)
    out = Path(ts.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"trends output {out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    for cond in dict.fromkeys(t.series[1] for t in trends):
        png = trend_figure(cond, trends, ts.metrics, out / f"trends_{re.sub(r'[^A-Za-z0-9_.-]+', '_', cond)}.png",
                           window=ts.window, band_pct=ts.band_pct, band_abs=ts.band_abs)
        if png is not None:
            figures[cond] = png.name
    (out / "summary.md").write_text(trends_markdown(trends, ts, path, figures), encoding="utf-8")
    write_json(out / "trends.json", as_json(trends))
    regs = [r for t in trends for r in t.regressions]
    print(f"history {path}: {n_sessions} sessions, {len(trends)} series, {sum(t.judged for t in trends)} judged")
    for r in regs:
        print(f"REGRESSION {r.text}")
    print(f"{len(regs)} regression(s)" if regs else "no regressions")
    print(f"summary: {out / 'summary.md'}")
    return 1 if regs and ts.fail_on_regression else 0
