"""What changed between two runs, or two campaigns: :func:`diff_runs`, :func:`diff_campaigns`.

Two runs (e.g. last night's firmware and tonight's on the same condition):

* every measurement of both ``result.json`` files side by side with its delta, and
  whether B is worse than A beyond the band (:func:`is_worse`);
* the outcome and each measurement's verdict, when they changed;
* the settings and DUT command lines that differ (what was changed on purpose);
* for force, force error, both chamber pressures and all three commands: the first
  time the two runs differ by more than that signal's tolerance, the largest
  difference, and which signal parts first (a firmware change shows in the
  commands a step or more before the force follows);
* optionally a figure of both runs (:func:`diff_figure`) and one rerun file with
  both overlaid (:func:`hil_reports.rerun_view.make_overlay_rrd`).

Two campaigns: their cells matched by condition and controller; a cell *got
worse* when its run's outcome is worse (pass < fail < error), its asserted cell
passed before and does not now, or one of its figures is worse beyond the band.

The diff is *empty* when no measurement, verdict or outcome differs and the force
traces never part (lockstep runs of the same firmware on the same condition and
seed are identical to the bit).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

#: figures for which a larger value is better
HIGHER_IS_BETTER = frozenset({"max_reduction_pct", "mean_reduction_pct", "answered_fraction"})
#: figures for which a larger value is worse (force errors, saturation, losses, stops); any other figure
#: (pressures, say) has no better side: only its verdict against a limit can get worse
LOWER_IS_BETTER_SUFFIXES = ("_error_N", "_saturated_fraction")
LOWER_IS_BETTER = frozenset({"frames_lost", "missed_commands", "overruns", "safe_stop", "dut_fault"})


def better_side(name: str) -> int:
    """+1 when a larger value of figure ``name`` is better, -1 when smaller is better, 0 when neither."""
    if name in HIGHER_IS_BETTER:
        return 1
    if name in LOWER_IS_BETTER or name.endswith(LOWER_IS_BETTER_SUFFIXES):
        return -1
    return 0
OUTCOME_RANK = {"pass": 0, "fail": 1, "error": 2}
#: figures of a campaign cell compared by :func:`diff_campaigns`
CELL_FIGURES = ("paper_max_force_error_N", "paper_mean_force_error_N", "rms_force_error_N", "max_reduction_pct",
                "mean_reduction_pct")
#: settings that differ between any two runs and say nothing (fresh bus per run, output places)
_NOISE_KEYS = ("bus", "out", "run_dir", "channel", "port")


def is_worse(name: str, a: float, b: float, band_pct: float, band_abs: float) -> tuple[bool, float]:
    """Is ``b`` worse than ``a`` (the reference: a median, last night's value) by more than the band?

    The band is ``band_pct`` percent of ``|a|``, at least ``band_abs`` (the figure's own
    unit).  A figure with no better side (:func:`better_side`) is never worse by value.
    Returns the verdict and the band used.
    """
    band = max(abs(a) * band_pct / 100.0, band_abs)
    side = better_side(name)
    if side > 0:
        return b < a - band, band
    if side < 0:
        return b > a + band, band
    return False, band


def finite_number(v: Any) -> float | None:
    """A document's value as a finite float (true/false as 1/0), else None."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def _changed(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return (a is None) != (b is None)
    return abs(a - b) > 1e-12 * max(1.0, abs(a), abs(b))


@dataclass
class MetricDelta:
    name: str
    unit: str
    a: float | None
    b: float | None
    verdict_a: str | None = None
    verdict_b: str | None = None
    worse: bool = False
    band: float | None = None

    @property
    def delta(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a

    @property
    def delta_pct(self) -> float | None:
        d = self.delta
        return None if d is None or not self.a else d / abs(self.a) * 100.0

    @property
    def changed(self) -> bool:
        return _changed(self.a, self.b) or self.verdict_a != self.verdict_b


@dataclass
class SignalParting:
    """One signal of two runs compared: when (if ever) they part by more than ``tolerance``."""

    name: str
    unit: str
    tolerance: float
    parted_at_s: float | None
    max_difference: float | None

    def as_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "tolerance": self.tolerance, "parted_at_s": self.parted_at_s,
                "max_difference": self.max_difference}


@dataclass
class RunDiff:
    """Two runs compared (A the reference, B the one judged)."""

    run_a: str
    run_b: str
    condition_a: str
    condition_b: str
    outcome_a: str
    outcome_b: str
    reason_b: str | None
    metrics: list[MetricDelta]
    settings_changed: list[tuple[str, Any, Any]] = field(default_factory=list)
    tolerance_N: float = 50.0
    diverged_at_s: float | None = None
    max_force_difference_N: float | None = None
    traces_compared: bool = False
    files: dict[str, str] = field(default_factory=dict)
    #: recordings that could not be compared whole (unreadable, truncated): ``hil diff`` exits 3 on any
    recording_problems: list[str] = field(default_factory=list)
    #: every compared signal (hil_reports.run_series.SIGNALS order), whether or not it parted
    signals: list[SignalParting] = field(default_factory=list)

    @property
    def first_parted(self) -> SignalParting | None:
        """The signal that parts first (ties: the one earlier in the loop, the commands before the force)."""
        parted = [s for s in self.signals if s.parted_at_s is not None]
        return min(parted, key=lambda s: s.parted_at_s) if parted else None

    @property
    def outcome_worse(self) -> bool:
        return OUTCOME_RANK.get(self.outcome_b, 2) > OUTCOME_RANK.get(self.outcome_a, 2)

    @property
    def changed_metrics(self) -> list[MetricDelta]:
        return [m for m in self.metrics if m.changed]

    @property
    def worse(self) -> bool:
        return self.outcome_worse or any(m.worse for m in self.metrics)

    @property
    def empty(self) -> bool:
        return (self.outcome_a == self.outcome_b and not self.changed_metrics and self.diverged_at_s is None
                and self.first_parted is None and not self.recording_problems)

    def as_dict(self) -> dict:
        return {"format": "hil.run_diff/1", "run_a": self.run_a, "run_b": self.run_b,
                "condition_a": self.condition_a, "condition_b": self.condition_b,
                "outcome_a": self.outcome_a, "outcome_b": self.outcome_b, "reason_b": self.reason_b,
                "empty": self.empty, "worse": self.worse, "tolerance_N": self.tolerance_N,
                "diverged_at_s": self.diverged_at_s, "max_force_difference_N": self.max_force_difference_N,
                "settings_changed": [{"key": k, "a": a, "b": b} for k, a, b in self.settings_changed],
                "signals": [p.as_dict() for p in self.signals],
                "first_parted": self.first_parted.as_dict() if self.first_parted else None,
                "metrics": [{"name": m.name, "unit": m.unit, "a": m.a, "b": m.b, "delta": m.delta,
                             "delta_pct": m.delta_pct, "verdict_a": m.verdict_a, "verdict_b": m.verdict_b,
                             "changed": m.changed, "worse": m.worse, "band": m.band} for m in self.metrics],
                "files": self.files, "recording_problems": self.recording_problems}

    def lines(self) -> list[str]:
        """The diff as text (what ``hil diff`` prints)."""
        out = [f"A: {self.run_a}", f"B: {self.run_b}"]
        out += [f"recording not compared whole: {p}" for p in self.recording_problems]
        if self.condition_a != self.condition_b:
            out.append(f"note: different conditions ({self.condition_a} vs {self.condition_b})")
        if self.empty:
            out.append("no difference: same outcome, every measurement equal, no signal parts by more than its "
                       "tolerance (force, error, pressures, commands)")
            return out
        out.append(f"outcome: {self.outcome_a} -> {self.outcome_b}"
                   + (f" ({self.reason_b})" if self.outcome_b != "pass" and self.reason_b else "")
                   + ("  WORSE" if self.outcome_worse else ""))
        for k, a, b in self.settings_changed:
            out.append(f"setting {k}: {a!r} -> {b!r}")
        if self.traces_compared:
            out.append(f"force traces part by more than {self.tolerance_N:g} N at t = {self.diverged_at_s:.3f} s; "
                       f"largest difference {self.max_force_difference_N:.1f} N" if self.diverged_at_s is not None
                       else f"force traces stay within {self.tolerance_N:g} N (largest difference "
                            f"{self.max_force_difference_N:.3g} N)")
        first = self.first_parted
        if first is not None:
            out.append(f"first to part: {first.name} at t = {first.parted_at_s:.3f} s (by more than "
                       f"{first.tolerance:g} {first.unit})")
        for p in self.signals:
            when = f"parts at {p.parted_at_s:.3f} s" if p.parted_at_s is not None else "stays within"
            out.append(f"  {p.name:<9} {when:<18} tolerance {p.tolerance:g} {p.unit}, largest difference "
                       f"{_fmt(p.max_difference)} {p.unit}")
        w = max((len(m.name) for m in self.changed_metrics), default=10)
        for m in self.changed_metrics:
            pct = f" ({m.delta_pct:+.1f} %)" if m.delta_pct is not None else ""
            verdict = f"  [{m.verdict_a} -> {m.verdict_b}]" if m.verdict_a != m.verdict_b else ""
            out.append(f"  {m.name:<{w}}  {_fmt(m.a)} -> {_fmt(m.b)} {m.unit}  delta {_fmt(m.delta)}{pct}"
                       f"{verdict}{'  WORSE' if m.worse else ''}")
        return out


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-2) else f"{v:.2f}"


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(d, Mapping):
        for k, v in d.items():
            if k in _NOISE_KEYS:
                continue
            out.update(_flatten(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = d
    return out


def settings_diff(a: Any, b: Any) -> list[tuple[str, Any, Any]]:
    """The settings and DUT command-line entries of two results that differ (random bus and paths left out)."""
    fa, fb = _flatten(a.settings), _flatten(b.settings)
    fa["dut.controller"], fb["dut.controller"] = a.dut.controller, b.dut.controller
    for res, flat in ((a, fa), (b, fb)):
        argv = list(res.dut.argv or [])
        flat["dut.argv"] = " ".join(argv[1:]) if argv and "dut_adapters.reference" in argv else " ".join(argv)
        flat["dut.version"] = res.dut.report.version if res.dut.report is not None else None
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def diff_runs(run_a: str | os.PathLike, run_b: str | os.PathLike, *, tolerance_N: float = 50.0,
              band_pct: float = 10.0, band_abs: float = 1.0, tolerance_Pa: float = 1e5,
              tolerance_V: float = 0.05) -> RunDiff:
    """Compare two run directories (A the reference); reads their result.json and recordings.

    Each of :data:`hil_reports.run_series.SIGNALS` is compared with the tolerance of its unit
    (N, Pa, V); :attr:`RunDiff.first_parted` names the one that parts first."""
    from hil_shared.rundir import RunDir
    from hil_reports.run_report import load_result

    ra, rb = load_result(run_a), load_result(run_b)
    names = list(dict.fromkeys([m.name for m in ra.measurements] + [m.name for m in rb.measurements]))
    metrics = []
    for name in names:
        ma, mb = ra.measurement(name), rb.measurement(name)
        md = MetricDelta(name=name, unit=(ma or mb).unit, a=finite_number(ma.value) if ma else None,
                         b=finite_number(mb.value) if mb else None, verdict_a=ma.outcome if ma else None,
                         verdict_b=mb.outcome if mb else None)
        if md.a is not None and md.b is not None and md.changed:
            md.worse, md.band = is_worse(name, md.a, md.b, band_pct, band_abs)
        if md.verdict_a == "pass" and md.verdict_b == "fail":
            md.worse = True
        metrics.append(md)
    d = RunDiff(run_a=str(ra.run_dir), run_b=str(rb.run_dir), condition_a=ra.condition, condition_b=rb.condition,
                outcome_a=ra.outcome, outcome_b=rb.outcome, reason_b=rb.reason, metrics=metrics,
                settings_changed=settings_diff(ra, rb), tolerance_N=tolerance_N)
    (sa, pa), (sb, pb) = _series(RunDir(run_a)), _series(RunDir(run_b))
    d.recording_problems = [f"{side}: {p}" for side, p in (("A", pa), ("B", pb)) if p]
    if sa is not None and sb is not None:
        from hil_reports.run_series import SIGNALS, first_parting

        d.traces_compared = True
        tolerance = {"N": tolerance_N, "Pa": tolerance_Pa, "V": tolerance_V}
        for name, unit in SIGNALS.items():
            xa, xb = sa.signal(name), sb.signal(name)
            if xa is None or xb is None:
                continue
            at, largest = first_parting(*xa, *xb, tolerance[unit])
            d.signals.append(SignalParting(name, unit, tolerance[unit], at, largest))
            if name == "force_N":
                d.diverged_at_s, d.max_force_difference_N = at, largest
    return d


def _series(rd):
    from hil_shared.errors import HilError
    from hil_shared.recording import read_recording
    from hil_reports.run_series import run_series

    if not rd.recording.is_file():
        return None, None
    try:
        rec = read_recording(rd.recording)
    except HilError as err:
        return None, f"{rd.recording} cannot be read: {err}"
    problem = f"{rd.recording} is truncated: {rec.truncation}" if rec.truncated else None
    return run_series(rec), problem


#: the panels of the diff figure: (signals drawn, y label, scale from SI to the label's unit)
FIGURE_PANELS = ((("force_N",), "force (N)", 1.0), (("error_N",), "force error (N)", 1.0),
                 (("p1_Pa",), "p1 (bar)", 1e-5), (("p2_Pa",), "p2 (bar)", 1e-5),
                 (("drive_V",), "drive (V)", 1.0), (("valve1_V",), "valve 1 (V)", 1.0),
                 (("valve2_V",), "valve 2 (V)", 1.0))


def diff_figure(run_a: str | os.PathLike, run_b: str | os.PathLike, d: RunDiff, out_png: Path,
                labels: tuple[str, str] = ("A", "B")) -> Path | None:
    """Both runs overlaid: force (with F_ref), force error, p1, p2 and the three commands, each panel marked
    where that signal parts; the first signal to part is named in the title."""
    from hil_shared.rundir import RunDir
    from hil_reports.run_plots import fitted_title, pyplot, shade_window, thin

    (sa, _), (sb, _) = _series(RunDir(run_a)), _series(RunDir(run_b))
    if sa is None or sb is None:
        return None
    plt = pyplot()
    parted = {p.name: p for p in d.signals}
    first = d.first_parted
    fig, axes = plt.subplots(len(FIGURE_PANELS), 1, figsize=(11, 2.0 * len(FIGURE_PANELS) + 1.0), sharex=True)
    for ax, (names, ylabel, scale) in zip(axes, FIGURE_PANELS):
        for s, name, colour in ((sa, labels[0], "#757575"), (sb, labels[1], "#1565c0")):
            for sig in names:
                xy = s.signal(sig)
                if xy is None:
                    continue
                k = thin(len(xy[0]))
                ax.plot(xy[0][k], xy[1][k] * scale, color=colour, lw=1.0, label=f"{sig} {name}")
        if names == ("force_N",):
            k = thin(len(sa.t_s))
            ax.plot(sa.t_s[k], sa.force_ref_N[k], color="black", ls="--", lw=1.0, label="F_ref")
        if names == ("error_N",):
            shade_window(ax, sa, label=True)
        for sig in names:
            p = parted.get(sig)
            if p is None or p.parted_at_s is None:
                continue
            is_first = first is not None and p.name == first.name
            ax.axvline(p.parted_at_s, color="#c62828", lw=1.6 if is_first else 0.9, ls="-" if is_first else ":")
            ax.annotate(f"{'first to part' if is_first else 'parts'} at {p.parted_at_s:.3f} s "
                        f"(> {p.tolerance:g} {p.unit})", (p.parted_at_s, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(3, -3), textcoords="offset points", va="top", fontsize=8, color="#c62828")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False)
    axes[-1].set_xlabel("time (s, simulated)")
    title = "no difference" if d.empty else f"outcome {d.outcome_a} -> {d.outcome_b}"
    if first is not None:
        title += f"; first to part: {first.name} at {first.parted_at_s:.3f} s"
    fig.suptitle(fitted_title(fig, f"{d.condition_a}: {labels[0]} vs {labels[1]} -- {title}", 11), x=0.01,
                 ha="left", fontsize=11,
                 color="#c62828" if d.worse else "black")
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png


# -- campaigns ---------------------------------------------------------------------------


@dataclass
class CellDiff:
    condition: str
    controller: str
    outcome_a: str | None
    outcome_b: str | None
    passed_a: bool | None
    passed_b: bool | None
    figures: list[MetricDelta]
    run_a: str | None = None
    run_b: str | None = None

    @property
    def why_worse(self) -> list[str]:
        why = []
        if OUTCOME_RANK.get(self.outcome_b or "error", 2) > OUTCOME_RANK.get(self.outcome_a or "error", 2):
            why.append(f"outcome {self.outcome_a} -> {self.outcome_b}")
        if self.passed_a is True and self.passed_b is not True:
            why.append(f"asserted cell {'passed' if self.passed_a else '-'} -> "
                       f"{'failed' if self.passed_b is False else 'not judged'}")
        why += [f"{m.name} {_fmt(m.a)} -> {_fmt(m.b)} (band {_fmt(m.band)})" for m in self.figures if m.worse]
        return why

    @property
    def worse(self) -> bool:
        return bool(self.why_worse)


@dataclass
class CampaignDiff:
    campaign_a: str
    campaign_b: str
    cells: list[CellDiff]
    only_a: list[str]
    only_b: list[str]
    band_pct: float
    band_abs: float
    files: dict[str, str] = field(default_factory=dict)

    @property
    def worse(self) -> list[CellDiff]:
        return [c for c in self.cells if c.worse]

    @property
    def empty(self) -> bool:
        return not self.only_a and not self.only_b and all(
            c.outcome_a == c.outcome_b and c.passed_a == c.passed_b and not any(m.changed for m in c.figures)
            for c in self.cells)

    def as_dict(self) -> dict:
        return {"format": "hil.campaign_diff/1", "campaign_a": self.campaign_a, "campaign_b": self.campaign_b,
                "empty": self.empty, "band_pct": self.band_pct, "band_abs": self.band_abs,
                "worse": [{"condition": c.condition, "controller": c.controller, "why": c.why_worse,
                           "run_a": c.run_a, "run_b": c.run_b} for c in self.worse],
                "only_a": self.only_a, "only_b": self.only_b,
                "cells": [{"condition": c.condition, "controller": c.controller, "outcome_a": c.outcome_a,
                           "outcome_b": c.outcome_b, "passed_a": c.passed_a, "passed_b": c.passed_b,
                           "figures": {m.name: {"a": m.a, "b": m.b, "delta": m.delta, "worse": m.worse}
                                       for m in c.figures}} for c in self.cells]}

    def lines(self) -> list[str]:
        out = [f"A: {self.campaign_a}", f"B: {self.campaign_b}"]
        if self.empty:
            return out + [f"no difference in {len(self.cells)} cells"]
        worse = self.worse
        out.append(f"{len(worse)} of {len(self.cells)} cells got worse (band {self.band_pct:g} % / {self.band_abs:g})"
                   if worse else f"no cell got worse ({len(self.cells)} cells compared; band {self.band_pct:g} %)")
        for c in worse:
            out.append(f"  {c.condition}/{c.controller}: " + "; ".join(c.why_worse))
            if c.run_a and c.run_b:
                out.append(f"      hil diff {c.run_a} {c.run_b}")
        for name, cells in (("only in A", self.only_a), ("only in B", self.only_b)):
            if cells:
                out.append(f"{name}: {', '.join(cells)}")
        return out


def diff_campaigns(campaign_a: str | os.PathLike, campaign_b: str | os.PathLike, *, band_pct: float = 10.0,
                   band_abs: float = 1.0, figures: Iterable[str] = CELL_FIGURES) -> CampaignDiff:
    """Match two campaigns' cells by condition and controller; every cell compared, the worse ones flagged."""
    from hil_reports.campaign_table import load_campaign

    ca, cb = load_campaign(campaign_a), load_campaign(campaign_b)
    rows_a = {(r.condition, r.controller): r for r in ca.rows}
    rows_b = {(r.condition, r.controller): r for r in cb.rows}
    cells = []
    for key in [k for k in rows_a if k in rows_b]:
        a, b = rows_a[key], rows_b[key]
        figs = []
        for name in figures:
            md = MetricDelta(name=name, unit="%" if name.endswith("_pct") else "N", a=finite_number(a.data.get(name)),
                             b=finite_number(b.data.get(name)))
            if md.a is not None and md.b is not None:
                md.worse, md.band = is_worse(name, md.a, md.b, band_pct, band_abs)
            figs.append(md)
        cells.append(CellDiff(condition=key[0], controller=key[1], outcome_a=a.data.get("outcome"),
                              outcome_b=b.data.get("outcome"), passed_a=a.data.get("passed"),
                              passed_b=b.data.get("passed"), figures=figs,
                              run_a=str(a.run_dir) if a.run_dir else None, run_b=str(b.run_dir) if b.run_dir else None))
    label = lambda k: f"{k[0]}/{k[1]}"  # noqa: E731
    return CampaignDiff(campaign_a=str(ca.source or campaign_a), campaign_b=str(cb.source or campaign_b),
                        cells=cells, only_a=[label(k) for k in rows_a if k not in rows_b],
                        only_b=[label(k) for k in rows_b if k not in rows_a], band_pct=band_pct, band_abs=band_abs)


def markdown(d: RunDiff | CampaignDiff) -> str:
    """The diff as a Markdown page (``diff.md``)."""
    lines = d.lines()
    return "## hil diff\n\n```\n" + "\n".join(lines) + "\n```\n"


def write_outputs(d: RunDiff | CampaignDiff, out_dir: Path) -> dict[str, Path]:
    """``diff.json`` and ``diff.md`` in ``out_dir``."""
    from hil_shared.rundir import write_json

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"json": out_dir / "diff.json", "md": out_dir / "diff.md"}
    write_json(paths["json"], d.as_dict())
    paths["md"].write_text(markdown(d), encoding="utf-8")
    return paths
