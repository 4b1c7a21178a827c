"""Golden comparisons: a cell's measurements judged against the same cell of a baseline (``--baseline DIR``).

A baseline is what "the last release" left behind:

* a campaign directory (its ``campaign.json``: one row per cell, keyed by
  ``firmware/condition/seed/plant/faults``);
* one run directory (its ``result.json``; ``hil run --baseline RUN_DIR``, or a
  campaign of one cell);
* a history entry, ``history:FILE`` (the newest session) or ``history:FILE#ID``
  (session ID, or the newest session with that label, e.g. a release version),
  of a history store that a campaign-file campaign appended to.

A relative limit (``max_force_error_N <= 1.05 x baseline``, declared in the
campaign file's ``[baseline]`` or given with ``--baseline-limit``) becomes, for
one cell, a plain bound on the baseline's value of that cell, judged like any
limit: a cell whose baseline has no such cell or no value fails (a limited
measurement without a value fails), with the reason saying which.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from hil.campaign.file import RelativeLimit, parse_relative
from hil_shared.documents import Measurement
from hil_shared.errors import ConfigError
from hil_shared.limits import MEASUREMENTS, Limit
from hil_shared.rundir import RESULT, read_json_bounded

#: the campaign directory's document (rows with every cell's measurements)
CAMPAIGN_DOCUMENT = "campaign.json"
CAMPAIGN_FORMAT = "hil.campaign/1"
#: judged with --baseline when neither the campaign file nor --baseline-limit declares any
DEFAULT_RELATIVE = ("max_force_error_N <= 1.05 x baseline", "mean_force_error_N <= 1.05 x baseline",
                    "rms_force_error_N <= 1.05 x baseline")


@dataclass(frozen=True)
class BaselineCell:
    """What the baseline holds for one cell: its outcome and measurement values."""

    key: str
    outcome: str | None
    values: Mapping[str, Any]
    firmware_version: str | None = None
    run_dir: str | None = None


@dataclass(frozen=True)
class Baseline:
    """The cells of a baseline by key; ``single`` when it is one run (it stands for every cell)."""

    source: str
    cells: Mapping[str, BaselineCell]
    single: BaselineCell | None = None
    firmware: tuple[str, ...] = ()

    def cell(self, key: str) -> BaselineCell | None:
        """The baseline's same cell: by key; for another firmware name, by the rest of the key when the baseline
        has one firmware only (last release's build under this campaign's name)."""
        if self.single is not None:
            return self.single
        got = self.cells.get(key)
        if got is None and len(self.firmware) == 1:
            rest = key.split("/", 1)[1] if "/" in key else key
            got = self.cells.get(f"{self.firmware[0]}/{rest}")
        return got

    def version(self) -> str | None:
        versions = {c.firmware_version for c in ([self.single] if self.single else self.cells.values()) if c}
        versions.discard(None)
        return ", ".join(sorted(versions)) if versions else None


def relative_limits(texts: Sequence[str], where: str = "--baseline-limit") -> tuple[RelativeLimit, ...]:
    """``"max_force_error_N <= 1.05 x baseline"`` texts -> RelativeLimit."""
    out = []
    for i, t in enumerate(texts):
        name, _, rhs = str(t).strip().partition(" ")
        for op in ("<=", ">=", "<", ">"):  # "name<=1.05 x baseline" without a space
            if op in name:
                name, rest = name.split(op, 1)
                rhs = f"{op}{rest} {rhs}"
                break
        out.append(parse_relative(name.strip(), rhs.strip(), f"{where}[{i}]"))
    return tuple(out)


def _values(measurements: Any) -> dict[str, Any]:
    out = {}
    for m in measurements or []:
        if isinstance(m, Mapping) and isinstance(m.get("name"), str):
            out[m["name"]] = m.get("value")
    return out


def load_baseline(source: str | os.PathLike) -> Baseline:
    """A baseline from a campaign directory, a run directory or ``history:FILE[#ID|LABEL]``; ConfigError otherwise."""
    text = os.fspath(source)
    if text.startswith("history:"):
        return _from_history(text[len("history:"):])
    p = Path(text)
    if p.is_file() and p.name in (CAMPAIGN_DOCUMENT, RESULT):
        p = p.parent
    if not p.is_dir():
        raise ConfigError(f"--baseline {text}: no such directory (a campaign directory, a run directory, or "
                          f"history:FILE[#SESSION])")
    if (p / CAMPAIGN_DOCUMENT).is_file():
        data, problem = read_json_bounded(p / CAMPAIGN_DOCUMENT)
        if problem is not None or not isinstance(data, Mapping) or data.get("format") != CAMPAIGN_FORMAT:
            raise ConfigError(f"--baseline {text}: {CAMPAIGN_DOCUMENT} is not a campaign document "
                              f"({problem or 'format ' + repr(data.get('format') if isinstance(data, Mapping) else data)}"
                              f"; expected {CAMPAIGN_FORMAT!r})")
        cells = {}
        for r in data.get("rows") or []:
            if isinstance(r, Mapping) and isinstance(r.get("key"), str):
                cells[r["key"]] = BaselineCell(key=r["key"], outcome=r.get("outcome"),
                                               values=dict(r.get("measurements") or {}),
                                               firmware_version=r.get("firmware_version"), run_dir=r.get("run_dir"))
        firmware = tuple(dict.fromkeys(k.split("/", 1)[0] for k in cells))
        return Baseline(source=str(p), cells=cells, firmware=firmware)
    if (p / RESULT).is_file():
        data, problem = read_json_bounded(p / RESULT)
        if problem is not None or not isinstance(data, Mapping):
            raise ConfigError(f"--baseline {text}: {RESULT} cannot be read: {problem}")
        dut = data.get("dut") if isinstance(data.get("dut"), Mapping) else {}
        cell = BaselineCell(key="", outcome=data.get("outcome"), values=_values(data.get("measurements")),
                            firmware_version=dut.get("firmware_version"), run_dir=str(p))
        return Baseline(source=str(p), cells={}, single=cell)
    raise ConfigError(f"--baseline {text}: neither a campaign directory ({CAMPAIGN_DOCUMENT}) nor a run directory "
                      f"({RESULT})")


def _from_history(spec: str) -> Baseline:
    from hil.history import History

    path, _, which = spec.partition("#")
    if not Path(path).is_file():
        raise ConfigError(f"--baseline history:{spec}: no history store {path!r}")
    with History(path) as h:
        sessions = h.sessions()
        if not sessions:
            raise ConfigError(f"--baseline history:{spec}: the history has no sessions")
        if not which:
            chosen = sessions[-1]
        else:
            by_id = [s for s in sessions if str(s.get("id")) == which]
            by_label = [s for s in sessions if s.get("label") == which]
            if not by_id and not by_label:
                labels = sorted({str(s.get("label")) for s in sessions if s.get("label")})
                raise ConfigError(f"--baseline history:{spec}: no session with id or label {which!r}"
                                  + (f"; labels: {', '.join(labels)}" if labels else ""))
            chosen = (by_id or by_label)[-1]
        cells = {}
        for pt in h.points():
            if pt.session_id != chosen["id"] or not pt.cell_key:
                continue
            cells[pt.cell_key] = BaselineCell(key=pt.cell_key, outcome=pt.outcome, values=dict(pt.metrics),
                                              firmware_version=pt.firmware_version, run_dir=pt.run_dir)
    if not cells:
        raise ConfigError(f"--baseline history:{spec}: session {chosen['id']} has no campaign-file cells "
                          f"(only campaigns run from a campaign file record their cell keys)")
    firmware = tuple(dict.fromkeys(k.split("/", 1)[0] for k in cells))
    return Baseline(source=f"history:{path}#{chosen['id']}", cells=cells, firmware=firmware)


@dataclass
class Comparison:
    """One relative limit judged on one cell."""

    limit: RelativeLimit
    value: float | None
    baseline_value: float | None
    bound: float | None
    outcome: str  # pass | fail
    why: str = ""

    def measurement(self, source: str) -> Measurement:
        unit = MEASUREMENTS.get(self.limit.name, ("", ""))[0]
        bound = "" if self.bound is None else f" (= {self.limit.op} {self.bound:.6g})"
        desc = f"against the baseline {source}: {_num(self.baseline_value)}" + (f"; {self.why}" if self.why else "")
        return Measurement(self.limit.name, self.value, unit, f"{self.limit.text().split(' ', 1)[1]}{bound}",
                           self.outcome, desc)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.limit.name, "limit": self.limit.text(), "value": self.value,
                "baseline_value": self.baseline_value, "bound": self.bound, "outcome": self.outcome, "why": self.why}


def _num(v: Any) -> str:
    return "-" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))


def _finite(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def compare(values: Mapping[str, Any], base: BaselineCell | None,
            limits: Sequence[RelativeLimit]) -> list[Comparison]:
    """Every relative limit judged for one cell: its value against the bound the baseline's value sets."""
    out = []
    for lim in limits:
        value = _finite(values.get(lim.name))
        if base is None:
            out.append(Comparison(lim, value, None, None, "fail", "the baseline has no such cell"))
            continue
        bv = _finite(base.values.get(lim.name))
        if bv is None:
            why = (f"the baseline's cell {base.outcome}ed and has no value" if base.outcome == "error"
                   else "the baseline's cell has no value")
            out.append(Comparison(lim, value, None, None, "fail", why))
            continue
        absolute: Limit = lim.absolute(bv)
        held = absolute.holds(value)
        if held is None:
            out.append(Comparison(lim, value, bv, absolute.value, "fail", "this cell has no value"))
        else:
            out.append(Comparison(lim, value, bv, absolute.value, "pass" if held else "fail"))
    return out


def failed_text(comparisons: Sequence[Comparison]) -> str:
    """``max_force_error_N = 612 N (limit <= 1.05 x baseline = 540; baseline 514)`` for every failed comparison."""
    parts = []
    for c in comparisons:
        if c.outcome != "fail":
            continue
        unit = MEASUREMENTS.get(c.limit.name, ("", ""))[0]
        if c.bound is None or c.value is None:
            parts.append(f"{c.limit.text()}: {c.why}")
        else:
            parts.append(f"{c.limit.name} = {c.value:.4g} {unit} (limit {c.limit.text().split(' ', 1)[1]} = "
                         f"{c.bound:.4g}; baseline {c.baseline_value:.4g})".replace("  ", " "))
    return "; ".join(parts)


@dataclass
class RunBaselineResult:
    """What ``hil run --baseline`` adds to one run."""

    source: str
    comparisons: list[Comparison] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return any(c.outcome == "fail" for c in self.comparisons)


def judge_run(result: Any, baseline: Baseline, limits: Sequence[RelativeLimit]) -> Any:
    """A run's result with the baseline comparisons added as judged measurements; a failed one fails the run.

    ``result`` is a :class:`~hil_shared.documents.RunResult`; an ``error`` run stays an error (nothing was
    judged).  The updated result is written back to the run's ``result.json``.
    """
    import dataclasses

    from hil.verdict import exit_code
    from hil_shared.rundir import RunDir

    values = {m.name: m.value for m in result.measurements}
    comps = compare(values, baseline.single if baseline.single is not None else baseline.cell(""), limits)
    extra = [c.measurement(baseline.source) for c in comps]
    for m in extra:
        m.name = f"{m.name}_vs_baseline"
    changes: dict[str, Any] = {"measurements": list(result.measurements) + extra}
    changes["notes"] = list(result.notes) + [f"judged against the baseline {baseline.source}"
                                             + (f" (firmware {baseline.version()})" if baseline.version() else "")]
    failed = [c for c in comps if c.outcome == "fail"]
    if failed and result.outcome != "error":
        text = failed_text(comps)
        reason = f"{result.reason}; baseline: {text}" if result.outcome == "fail" else f"baseline: {text}"
        changes.update(outcome="fail", reason_code=result.reason_code or "baseline", reason=reason,
                       exit_code=exit_code("fail", "baseline"))
    new = dataclasses.replace(result, **changes)
    new.write(RunDir(result.run_dir).result)
    return new
