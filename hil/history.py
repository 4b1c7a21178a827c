"""The history store: every campaign's cells, night after night, and the regressions among them.

A history is one SQLite file (the path the user chooses: ``--history``, env
``HIL_HISTORY``).  Each campaign (or pytest session) that appends to it is one
*session*; each of its cells one row, keyed by

* the firmware identity: the DUT's command line (``reference`` for the bundled
  reference firmware) and its version string (the one the DUT reports in
  ``dut_report.json``'s ``version``, or the one the user passes with
  ``--firmware-version``; the reference firmware's is the harness version),
* condition, controller, seed and clock mode,
* the harness version,

with the run's outcome and every numeric measurement of its ``result.json``, plus
the campaign's reductions against PID.

:func:`find_regressions` compares, for every *series* (same firmware command,
condition, controller, seed, mode), the newest session's value of each metric
with the median of the ``window`` sessions before it: a metric is a regression
when it is worse than that median by more than ``band_pct`` percent of it (and
by at least ``band_abs`` in its own unit, so near-zero medians do not flag
noise).  A cell that passed in most of the window and now fails or errors is a
regression whatever its numbers.
"""

from __future__ import annotations

import os
import shlex
import socket
import sqlite3
import statistics
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting
from hil_reports.diff import better_side, finite_number, is_worse

H = ("harness",)
SCHEMA_VERSION = 1
#: metrics judged for regressions unless the user names others
DEFAULT_METRICS = ("max_force_error_N", "mean_force_error_N", "rms_force_error_N", "max_reduction_pct",
                   "mean_reduction_pct")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at TEXT NOT NULL,
    kind TEXT NOT NULL,
    label TEXT,
    harness_version TEXT,
    host TEXT,
    out_dir TEXT,
    outcome TEXT
);
CREATE TABLE IF NOT EXISTS cells (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    firmware TEXT NOT NULL,
    firmware_version TEXT,
    condition TEXT NOT NULL,
    controller TEXT NOT NULL,
    seed INTEGER,
    mode TEXT,
    harness_version TEXT,
    outcome TEXT NOT NULL,
    reason TEXT,
    run_dir TEXT,
    dut_name TEXT,
    cell_key TEXT
);
CREATE TABLE IF NOT EXISTS metrics (
    cell_id INTEGER NOT NULL REFERENCES cells(id),
    name TEXT NOT NULL,
    value REAL NOT NULL,
    PRIMARY KEY (cell_id, name)
);
CREATE INDEX IF NOT EXISTS cells_series ON cells (firmware, condition, controller, seed, mode);
"""
#: columns added to ``cells`` after schema 1 was first written (added to older files when opened)
_ADDED_COLUMNS = (("dut_name", "TEXT"), ("cell_key", "TEXT"))


@dataclass(frozen=True)
class TrendsSettings:
    """``hil trends``: which history, how regressions are judged, where the plots and summary go."""

    history: str | None = setting(None, "history store, an SQLite file: campaigns append their cells to it "
                                  "(campaign default: OUT/history.sqlite; off: none), hil trends reads it",
                                  kind="path", scopes=H, env="HIL_HISTORY")
    out: str = borrow(RunSettings, "out", scopes=H, default="hil-trends")
    window: int = setting(7, "sessions before the newest whose median the newest is compared with", type=int,
                          min=1, max=1000, scopes=H)
    min_history: int = setting(3, "sessions a series needs before the newest before it is judged", type=int,
                               min=1, max=1000, scopes=H)
    band_pct: float = setting(10.0, "a metric regressed when worse than the recent median by more than this "
                              "many per cent of it", min=0.0, max=1000.0, scopes=H)
    band_abs: float = setting(1.0, "... and by at least this much in the metric's own unit (N, per cent)",
                              min=0.0, max=1e9, scopes=H)
    metric: tuple = setting((), "metrics judged (repeatable; default: max/mean/rms force error and the "
                            "reductions)", kind="list", metavar="NAME", scopes=H)
    fail_on_regression: bool = setting(False, "exit 1 when any regression is found", type=bool, scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "trends settings")

    @property
    def metrics(self) -> tuple[str, ...]:
        items = tuple(x.strip() for v in self.metric for x in v.split(",") if x.strip())
        return items or DEFAULT_METRICS


# -- writing -------------------------------------------------------------------------------


@dataclass
class CellRecord:
    """One cell as the history keeps it."""

    firmware: str
    firmware_version: str | None
    condition: str
    controller: str
    seed: int | None
    mode: str | None
    outcome: str
    reason: str | None = None
    run_dir: str | None = None
    harness_version: str | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    #: the DUT's name as people know it (``--dut-name``, a campaign file's firmware name)
    dut_name: str | None = None
    #: a campaign-file cell's key (firmware/condition/seed/plant/faults): what ``--baseline history:`` matches
    cell_key: str | None = None


def firmware_identity(result: Any, firmware_version: str | None = None) -> tuple[str, str | None]:
    """``(command line, version)`` of a run's DUT (a :class:`~hil_shared.documents.RunResult`).

    The bundled reference firmware is ``reference`` (its interpreter path is not its
    identity); any other DUT is its argv.  The version is the one given, else the one
    the DUT reported, else (reference firmware) the harness version.
    """
    from hil import __version__

    dut = getattr(result, "dut", None)
    argv = list(getattr(dut, "argv", None) or [])
    report = getattr(dut, "report", None)
    reported = getattr(dut, "firmware_version", None) or (getattr(report, "version", None)
                                                           if report is not None else None)
    if not argv or "dut_adapters.reference" in argv:
        return "reference", firmware_version or reported or __version__
    return shlex.join(argv), firmware_version or reported


def record_from_result(result: Any, *, controller: str | None = None, firmware_version: str | None = None,
                       extra_metrics: Mapping[str, Any] | None = None) -> CellRecord:
    """A :class:`CellRecord` from a :class:`~hil_shared.documents.RunResult` (numeric measurements as metrics)."""
    from hil import __version__

    fw, version = firmware_identity(result, firmware_version)
    metrics = {}
    for m in getattr(result, "measurements", []) or []:
        v = finite_number(m.value)
        if v is not None:
            metrics[m.name] = v
    for k, v in (extra_metrics or {}).items():
        v = finite_number(v)
        if v is not None:
            metrics[k] = v
    ctrl = controller or getattr(getattr(result, "dut", None), "controller", None) or \
        getattr(getattr(result, "dut", None), "label", None) or "?"
    return CellRecord(firmware=fw, firmware_version=version, condition=result.condition, controller=ctrl,
                      dut_name=getattr(getattr(result, "dut", None), "name", None),
                      seed=result.seed, mode=result.mode, outcome=result.outcome, reason=result.reason,
                      run_dir=result.run_dir, harness_version=(result.versions or {}).get("pcds-hil") or __version__,
                      metrics=metrics)


class History:
    """One SQLite history file (made on first use); ``with History(path) as h: h.append(...)``."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_file():
            raise ConfigError(f"history {self.path}: exists and is not a file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(self.path, timeout=30.0)
        except (OSError, sqlite3.Error) as err:
            raise ConfigError(f"history {self.path}: cannot be opened: {err}") from None
        try:
            self.db.executescript(_SCHEMA)
            row = self.db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
            if row is None:
                self.db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
                self.db.commit()
            elif row[0] != str(SCHEMA_VERSION):
                raise ConfigError(f"history {self.path}: schema {row[0]} is not understood (this harness "
                                  f"writes schema {SCHEMA_VERSION})")
            have = {r[1] for r in self.db.execute("PRAGMA table_info(cells)")}
            with self.db:
                for name, typ in _ADDED_COLUMNS:
                    if name not in have:
                        self.db.execute(f"ALTER TABLE cells ADD COLUMN {name} {typ}")
        except sqlite3.DatabaseError as err:
            self.db.close()
            raise ConfigError(f"history {self.path}: not a history store: {err}") from None

    def close(self) -> None:
        if self.db is not None:
            self.db.close()
            self.db = None  # type: ignore[assignment]

    def __enter__(self) -> "History":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def append(self, records: Iterable[CellRecord], *, kind: str = "campaign", label: str | None = None,
               out_dir: str | None = None, outcome: str | None = None, started_at: str | None = None) -> int:
        """Append one session of cells; returns the session id."""
        from hil import __version__

        started_at = started_at or datetime.now(timezone.utc).isoformat(timespec="seconds")
        with self.db:
            cur = self.db.execute(
                "INSERT INTO sessions (started_at, kind, label, harness_version, host, out_dir, outcome) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (started_at, kind, label, __version__, socket.gethostname(), out_dir, outcome))
            sid = int(cur.lastrowid)
            for r in records:
                c = self.db.execute(
                    "INSERT INTO cells (session_id, firmware, firmware_version, condition, controller, seed, mode, "
                    "harness_version, outcome, reason, run_dir, dut_name, cell_key) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (sid, r.firmware, r.firmware_version, r.condition, r.controller, r.seed, r.mode,
                     r.harness_version or __version__, r.outcome, r.reason, r.run_dir, r.dut_name, r.cell_key))
                self.db.executemany("INSERT INTO metrics VALUES (?, ?, ?)",
                                    [(c.lastrowid, k, float(v)) for k, v in r.metrics.items()
                                     if finite_number(v) is not None])
        return sid

    # -- reading --------------------------------------------------------------------------

    def sessions(self) -> list[dict]:
        cur = self.db.execute("SELECT id, started_at, kind, label, harness_version, host, out_dir, outcome "
                              "FROM sessions ORDER BY id")
        cols = [d[0] for d in cur.description]
        return [dict(zip(cols, row)) for row in cur.fetchall()]

    def points(self) -> list["Point"]:
        """Every cell of every session, oldest session first, with its metrics; a value of the wrong type in the
        store (SQLite keeps whatever it is given) is a ConfigError naming the row and column, never a crash."""
        cols = ("id", "session_id", "started_at", "label", "firmware", "firmware_version", "condition",
                "controller", "seed", "mode", "harness_version", "outcome", "reason", "run_dir", "dut_name",
                "cell_key")
        try:
            rows = self.db.execute(
                "SELECT c.id, c.session_id, s.started_at, s.label, c.firmware, c.firmware_version, c.condition, "
                "c.controller, c.seed, c.mode, c.harness_version, c.outcome, c.reason, c.run_dir, c.dut_name, "
                "c.cell_key "
                "FROM cells c JOIN sessions s ON s.id = c.session_id ORDER BY c.session_id, c.id").fetchall()
            metric_rows = self.db.execute("SELECT cell_id, name, value FROM metrics").fetchall()
        except sqlite3.DatabaseError as err:
            raise ConfigError(f"history {self.path}: cannot be read: {err}") from None
        for r in rows:
            for col, value in zip(cols, r):
                self._check(f"cells row {r[0]}", col, value, int if col in ("id", "session_id", "seed") else str,
                            nullable=col not in ("id", "session_id"))
        metrics: dict[int, dict[str, float]] = {}
        for cell_id, name, value in metric_rows:
            self._check(f"metrics of cell {cell_id!r}", "name", name, str, nullable=False)
            self._check(f"metrics of cell {cell_id!r}", name, value, float, nullable=False)
            metrics.setdefault(cell_id, {})[name] = float(value)
        return [Point(session_id=r[1], started_at=r[2], session_label=r[3], firmware=r[4], firmware_version=r[5],
                      condition=r[6], controller=r[7], seed=r[8], mode=r[9], harness_version=r[10], outcome=r[11],
                      reason=r[12], run_dir=r[13], metrics=metrics.get(r[0], {}), dut_name=r[14],
                      cell_key=r[15]) for r in rows]

    def _check(self, where: str, column: str, value: Any, kind: type, *, nullable: bool) -> None:
        if value is None and nullable:
            return
        ok = isinstance(value, (int, float)) if kind is float else isinstance(value, kind)
        if not ok or isinstance(value, bool):
            what = {int: "an integer", float: "a number", str: "text"}[kind]
            raise ConfigError(f"history {self.path}: {where}: {column} is {value!r:.60} "
                              f"({type(value).__name__}), expected {what}")


@dataclass
class Point(CellRecord):
    """One cell of one session, read back: the record and the session it belongs to."""

    session_id: int = 0
    started_at: str = ""
    session_label: str | None = None

    @property
    def series(self) -> tuple:
        if self.cell_key:  # a campaign-file cell: plant variant and fault schedule are part of the series
            return (self.firmware, self.condition, self.controller, self.seed, self.mode, self.cell_key)
        return (self.firmware, self.condition, self.controller, self.seed, self.mode)


def series_label(key: tuple) -> str:
    firmware, condition, controller, seed, mode = key[:5]
    if len(key) > 5:  # a campaign-file cell: its key names firmware, condition, seed, plant and faults
        return f"{key[5]} {mode or ''}".rstrip()
    fw = "" if firmware == "reference" else f" [{firmware}]"
    return f"{condition}/{controller} seed {seed if seed is not None else '-'} {mode or ''}".rstrip() + fw


# -- judging ---------------------------------------------------------------------------------


@dataclass
class Regression:
    """One metric (or the outcome) of a series' newest session that is worse than its recent median."""

    series: tuple
    metric: str  # a metric name, or "outcome"
    value: Any
    median: Any
    band: float | None
    session_id: int
    firmware_version: str | None
    previous_version: str | None
    text: str


@dataclass
class Trend:
    """A series over sessions, with its verdict."""

    series: tuple
    points: list[Point]
    regressions: list[Regression] = field(default_factory=list)
    judged: bool = False


def find_regressions(points: Sequence[Point], ts: TrendsSettings) -> list[Trend]:
    """Every series with its regressions (the newest session of each series against its recent median)."""
    by_series: dict[tuple, list[Point]] = {}
    for p in points:
        by_series.setdefault(p.series, []).append(p)
    trends = []
    for key, pts in by_series.items():
        pts.sort(key=lambda p: (p.session_id, p.started_at))
        t = Trend(series=key, points=pts)
        trends.append(t)
        newest, before = pts[-1], pts[:-1][-ts.window:]
        if len(before) < ts.min_history:
            continue
        t.judged = True
        prev_version = before[-1].firmware_version
        passed_before = sum(1 for p in before if p.outcome == "pass")
        if newest.outcome != "pass" and passed_before * 2 > len(before):
            t.regressions.append(Regression(
                key, "outcome", newest.outcome, "pass", None, newest.session_id, newest.firmware_version,
                prev_version, f"{series_label(key)}: outcome {newest.outcome} ({newest.reason}); passed in "
                              f"{passed_before} of the {len(before)} sessions before"))
        for metric in ts.metrics:
            if metric not in newest.metrics:
                continue
            history = [p.metrics[metric] for p in before if metric in p.metrics]
            if len(history) < ts.min_history:
                continue
            med = statistics.median(history)
            value = newest.metrics[metric]
            bad, band = is_worse(metric, med, value, ts.band_pct, ts.band_abs)
            if bad:
                t.regressions.append(Regression(
                    key, metric, value, med, band, newest.session_id, newest.firmware_version, prev_version,
                    f"{series_label(key)}: {metric} {value:.4g} vs median {med:.4g} of the last {len(history)} "
                    f"(band {band:.3g}; {'higher' if better_side(metric) > 0 else 'lower'} is better)"))
    trends.sort(key=lambda t: (not t.regressions, t.series[1], t.series[2], str(t.series)))
    return trends


def trends_markdown(trends: Sequence[Trend], ts: TrendsSettings, history_path: str | os.PathLike,
                    figures: Mapping[str, str] | None = None) -> str:
    """``summary.md`` of ``hil trends``: the regressions first, then every series' newest values."""
    regs = [r for t in trends for r in t.regressions]
    judged = sum(1 for t in trends if t.judged)
    head = (f"**{len(regs)} regression(s)** in {sum(1 for t in trends if t.regressions)} of {len(trends)} series"
            if regs else f"**no regressions** in {len(trends)} series")
    lines = ["## HIL trends", "", head + f" ({judged} judged; newest session against the median of up to "
             f"{ts.window} before it, band {ts.band_pct:g} % / {ts.band_abs:g}; history `{history_path}`)", ""]
    if regs:
        lines += ["| series | metric | newest | recent median | band | version (was) |", "|---|---|---|---|---|---|"]
        for r in regs:
            val = r.value if isinstance(r.value, str) else f"{r.value:.4g}"
            med = r.median if isinstance(r.median, str) else f"{r.median:.4g}"
            band = "-" if r.band is None else f"{r.band:.3g}"
            lines.append(f"| {series_label(r.series)} | {r.metric} | **{val}** | {med} | {band} | "
                         f"{r.firmware_version or '-'} ({r.previous_version or '-'}) |")
        lines.append("")
    shown = [m for m in ts.metrics]
    lines += ["| series | sessions | outcome | " + " | ".join(shown) + " |",
              "|---|---|---|" + "---|" * len(shown)]
    for t in trends:
        newest = t.points[-1]
        vals = [f"{newest.metrics[m]:.4g}" if m in newest.metrics else "-" for m in shown]
        flag = " **regressed**" if t.regressions else ("" if t.judged else " (too few sessions)")
        lines.append(f"| {series_label(t.series)}{flag} | {len(t.points)} | {newest.outcome} | " + " | ".join(vals)
                     + " |")
    if figures:
        lines += ["", "Figures: " + ", ".join(f"[{k}]({v})" for k, v in figures.items())]
    return "\n".join(lines) + "\n"


def as_json(trends: Sequence[Trend]) -> dict:
    """The trends verdict as a JSON document (``trends.json``)."""
    return {"format": "hil.trends/1", "regressions": [
        {"series": series_label(r.series), "condition": r.series[1], "controller": r.series[2], "metric": r.metric,
         "value": r.value, "median": r.median, "band": r.band, "firmware_version": r.firmware_version,
         "previous_version": r.previous_version, "text": r.text} for t in trends for r in t.regressions],
        "series": [{"series": series_label(t.series), "sessions": len(t.points), "judged": t.judged,
                    "newest": t.points[-1].metrics, "outcome": t.points[-1].outcome} for t in trends]}


def history_path(value: str | None, default: str | os.PathLike | None) -> Path | None:
    """The history file a setting names (``off``/``none``: no history; None: ``default``)."""
    if value is not None and str(value).strip().lower() in ("off", "none", ""):
        return None
    if value is None:
        return Path(default) if default is not None else None
    return Path(value)
