"""The paper campaign's data: its cells (``paper_campaign.toml``) and the paper's figures (``paper.toml``).

The paper campaign is a campaign file (:mod:`.file`) whose ``[paper]`` table names
the paper's figures file and the baseline firmware: the file says which cells run
(its conditions, and each firmware's reference controller and conditions), the
figures file what the paper measured and the band each cell's reductions must lie in.
:func:`load_campaign_data` reads and validates both into one :class:`CampaignData`
(or a user's replacement: ``--campaign-file FILE`` / ``$HIL_CAMPAIGN_FILE``, a campaign
file of that form or an older figures file with its own ``[matrix]`` and ``baseline``).
Every error names the file, the key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from hil_shared.config import read_toml
from hil_shared.errors import ConfigError

#: the paper campaign's file (``hil campaign paper``); its ``[paper] figures`` is ``paper.toml``
DEFAULT_CAMPAIGN_FILE = Path(str(resources.files("hil.campaign") / "paper_campaign.toml"))
ENV_CAMPAIGN_FILE = "HIL_CAMPAIGN_FILE"
BASES = ("claim", "reported", "headline", "project")
_TOP = {"version", "baseline", "matrix", "paper", "cells", "unreported", "fuzz"}
_CELL_KEYS = {"max_reduction_pct", "mean_reduction_pct", "max_reduction_pct_min", "mean_reduction_pct_min",
              "basis", "source", "tolerance"}
_MATRIX_KEYS = {"conditions", "controllers", "conditions_of"}
_FUZZ_KEYS = {"worse_rel": (0.0, 10.0), "worse_abs_N": (0.0, 1e4), "force_error_bound_N": (1.0, 1e6),
              "floor_margin_Pa": (0.0, 1e7), "relief_margin_Pa": (0.0, 1e8)}
#: the figures a ``[[paper.entries]]`` table may give (the paper's own; campaign rows carry them as ``published_*``)
PAPER_FIGURES = ("max_force_error_N", "mean_force_error_N", "max_reduction_pct", "mean_reduction_pct")


@dataclass(frozen=True)
class Threshold:
    """The band (%) the reductions of one condition x controller cell against the baseline must lie in.

    ``max_band`` / ``mean_band`` are ``(lo, hi)``; ``hi`` is None for a one-sided bound
    (a claim "> 49 %" with no figure of the paper's own for the condition).
    ``tolerance`` says where the band's width comes from.  A cell outside its band
    fails the campaign, whatever the reason (``docs/calibration.md`` says why some do).
    """

    condition: str
    controller: str
    max_band: tuple[float, float | None] | None = None
    mean_band: tuple[float, float | None] | None = None
    basis: str = ""
    source: str = ""
    tolerance: str = ""

    @property
    def max_reduction_pct_min(self) -> float | None:
        return None if self.max_band is None else self.max_band[0]

    @property
    def mean_reduction_pct_min(self) -> float | None:
        return None if self.mean_band is None else self.mean_band[0]

    def bands(self) -> tuple[tuple[str, tuple[float, float | None] | None], ...]:
        return (("max", self.max_band), ("mean", self.mean_band))

    def as_dict(self) -> dict[str, Any]:
        """The compact form carried in the table rows (``threshold`` column)."""
        out: dict[str, Any] = {}
        for ix, band in self.bands():
            if band is not None:
                out[f"{ix}_reduction_pct_min"] = band[0]
                out[f"{ix}_reduction_pct_band"] = list(band)
        out["basis"] = self.basis
        if self.tolerance:
            out["tolerance"] = self.tolerance
        return out

    def describe(self) -> str:
        parts = [f"{ix} {band_text(band)} %" for ix, band in self.bands() if band is not None]
        return ", ".join(parts) + (f" ({self.basis})" if self.basis else "")


def band_text(band: Sequence[float | None]) -> str:
    """``[47.3, 67.3]`` or ``>= 49`` for a one-sided band."""
    lo, hi = band
    return f">= {lo:g}" if hi is None else f"[{lo:g}, {hi:g}]"


@dataclass(frozen=True)
class UnreportedRule:
    """How a cell the paper reports nothing for is judged (``[unreported]``): against the same campaign's baseline.

    A compensated controller may be worse than the baseline on the same condition by at
    most ``worse_pct`` percent, for the max and for the mean force error:
    ``E_ctrl <= E_baseline * (1 + worse_pct / 100)``.  Compensation (paper sec. IV) adds
    feedforward to the PID loops; where it does not help it must at least not hurt.
    """

    worse_pct: float = 10.0

    def allowed_N(self, baseline_N: float) -> float:
        return baseline_N * (1.0 + self.worse_pct / 100.0)

    def describe(self, baseline: str) -> str:
        return f"at most {self.worse_pct:g} % worse than {baseline} on the same condition"


@dataclass(frozen=True)
class FuzzLimits:
    """Property limits of the fuzz campaign (``[fuzz]``)."""

    worse_rel: float = 0.10
    worse_abs_N: float = 5.0
    force_error_bound_N: float = 3000.0
    floor_margin_Pa: float = 1.0e4
    relief_margin_Pa: float = 1.5e6

    def worst_allowed_N(self, pid_error_N: float) -> float:
        """Largest error a compensated controller may have where PID has ``pid_error_N``."""
        return pid_error_N * (1.0 + self.worse_rel) + self.worse_abs_N


@dataclass(frozen=True)
class CampaignData:
    """The validated paper campaign: its matrix and the paper's figures."""

    #: the paper's figures file (``paper.toml``)
    path: Path
    baseline: str
    conditions: tuple[str, ...]
    controllers: tuple[str, ...]
    cells: Mapping[tuple[str, str], Threshold]
    paper: Mapping[tuple[str, str], dict]
    paper_source: str
    claims: tuple[dict, ...]
    fuzz: FuzzLimits = field(default_factory=FuzzLimits)
    #: the rule for the matrix cells without a paper band
    unreported: UnreportedRule = field(default_factory=UnreportedRule)
    #: controller -> the conditions it runs on (default: every matrix condition)
    conditions_of: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    #: the campaign file that says which cells run (None: an older figures file with its own [matrix])
    campaign_path: Path | None = None

    def matrix_cells(self, conditions: Sequence[str] | None = None,
                     controllers: Sequence[str] | None = None) -> list[tuple[str, str]]:
        """The (condition, controller) pairs a campaign runs: the matrix, less the pairs ``conditions_of`` excludes."""
        out = []
        for cond in conditions or self.conditions:
            for ctrl in controllers or self.controllers:
                only = self.conditions_of.get(ctrl)
                if only is None or cond in only:
                    out.append((cond, ctrl))
        return out

    def threshold(self, condition: str, controller: str) -> Threshold | None:
        return self.cells.get((condition, controller))

    def paper_figures(self, condition: str, controller: str) -> dict:
        """The paper's figures for a cell (``{}`` where it reports none)."""
        return dict(self.paper.get((condition, controller), {}))


def _num(value: Any, where: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: expected a finite number")
    if lo is not None and value < lo or hi is not None and value > hi:
        raise ConfigError(f"{where} = {value!r}: must be within [{lo}, {hi}]")
    return float(value)


def _ids(value: Any, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise ConfigError(f"{where} = {value!r}: expected a non-empty list of ids")
    return tuple(value)


def load_campaign_data(path: str | os.PathLike | None = None) -> CampaignData:
    """Read and validate the paper campaign (default: ``$HIL_CAMPAIGN_FILE`` or the packaged
    ``paper_campaign.toml`` with the ``paper.toml`` it names)."""
    from hil.campaign.file import FORMAT_VERSION, load_campaign_file

    p = Path(path or os.environ.get(ENV_CAMPAIGN_FILE) or DEFAULT_CAMPAIGN_FILE)
    if not p.is_file():
        raise ConfigError(f"campaign file {str(p)!r} does not exist (--campaign-file or ${ENV_CAMPAIGN_FILE})")
    doc = read_toml(p)
    if doc.get("version") != FORMAT_VERSION:
        return _load_figures(p, doc, None)
    cf = load_campaign_file(p)
    if cf.paper is None:
        raise ConfigError(f"{p}: a campaign file without [paper] (figures = ..., baseline = ...): it is not judged "
                          f"against the paper; run it with hil campaign {p}")
    fw = {f.name: f for f in cf.firmware}
    matrix = {"conditions": list(cf.conditions), "controllers": [f.controller for f in cf.firmware],
              "conditions_of": {f.controller: list(f.conditions) for f in cf.firmware if f.conditions}}
    fp = cf.paper.figures
    data = _load_figures(fp, read_toml(fp), (fw[cf.paper.baseline].controller, matrix))
    return dataclasses.replace(data, campaign_path=cf.path)


def _load_figures(p: Path, doc: Mapping[str, Any], given: tuple[str, Mapping[str, Any]] | None) -> CampaignData:
    """The figures file ``p``; the baseline and matrix ``given`` by the campaign file that names it, or its own."""
    from dut_adapters.reference.control import CONTROLLERS

    where = str(p)
    unknown = set(doc) - _TOP
    if unknown:
        raise ConfigError(f"{where}: unknown top-level key(s) {', '.join(sorted(unknown))}; "
                          f"allowed: {', '.join(sorted(_TOP))}")
    if doc.get("version") != 2:
        raise ConfigError(f"{where}: version = {doc.get('version')!r}; expected 2 (the paper's figures file), or "
                          f"1: a campaign file with [paper] figures = ...")
    if given is not None:
        for k in ("baseline", "matrix"):
            if k in doc:
                raise ConfigError(f"{where}: {k}: the campaign file that names this figures file says which "
                                  f"cells run and the baseline; remove {k} here")
        baseline, matrix = given
    else:
        if "matrix" not in doc:
            raise ConfigError(f"{where}: no [matrix]: a figures file without one is read through the campaign file "
                              f"that names it ([paper] figures = ...; the shipped one is {DEFAULT_CAMPAIGN_FILE})")
        baseline, matrix = doc.get("baseline", "pid"), doc["matrix"]
    if baseline not in CONTROLLERS:
        raise ConfigError(f"{where}: baseline = {baseline!r}; expected one of {', '.join(CONTROLLERS)}")
    if not isinstance(matrix, Mapping):
        raise ConfigError(f"{where}: [matrix] must be a table")
    bad_keys = set(matrix) - _MATRIX_KEYS
    if bad_keys:
        raise ConfigError(f"{where}: matrix has unknown key(s) {', '.join(sorted(bad_keys))}; allowed: "
                          f"{', '.join(sorted(_MATRIX_KEYS))}")
    conditions = _ids(matrix.get("conditions"), f"{where}: matrix.conditions")
    controllers = _ids(matrix.get("controllers"), f"{where}: matrix.controllers")
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad:
        raise ConfigError(f"{where}: matrix.controllers: unknown {', '.join(bad)}; known: {', '.join(CONTROLLERS)}")
    conditions_of = {}
    raw_of = matrix.get("conditions_of", {})
    if not isinstance(raw_of, Mapping):
        raise ConfigError(f"{where}: matrix.conditions_of must be a table of controller = [condition ids]")
    for ctrl, conds in raw_of.items():
        if ctrl not in controllers:
            raise ConfigError(f"{where}: matrix.conditions_of.{ctrl}: not a matrix controller")
        conditions_of[ctrl] = _ids(conds, f"{where}: matrix.conditions_of.{ctrl}")
    cells = _cells(doc.get("cells", {}), where, baseline, CONTROLLERS)
    paper, source, claims = _paper(doc.get("paper", {}), where)
    fuzz = _fuzz(doc.get("fuzz", {}), where)
    unreported = _unreported(doc.get("unreported", {}), where)
    return CampaignData(path=p, baseline=baseline, conditions=conditions, controllers=controllers, cells=cells,
                        paper=paper, paper_source=source, claims=claims, fuzz=fuzz, unreported=unreported,
                        conditions_of=conditions_of)


def _cells(raw: Any, where: str, baseline: str, known: tuple[str, ...]) -> dict[tuple[str, str], Threshold]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: [cells] must be a table of condition tables")
    cells: dict[tuple[str, str], Threshold] = {}
    for cond, per_ctrl in raw.items():
        if not isinstance(per_ctrl, Mapping):
            raise ConfigError(f"{where}: cells.{cond} must be a table of controller tables")
        for ctrl, t in per_ctrl.items():
            here = f"{where}: cells.{cond}.{ctrl}"
            if ctrl not in known or ctrl == baseline:
                raise ConfigError(f"{here}: controller {ctrl!r} unknown or the baseline; expected one of "
                                  f"{', '.join(c for c in known if c != baseline)}")
            if not isinstance(t, Mapping):
                raise ConfigError(f"{here} must be a table")
            bad = set(t) - _CELL_KEYS
            if bad:
                raise ConfigError(f"{here}: unknown key(s) {', '.join(sorted(bad))}; allowed: "
                                  f"{', '.join(sorted(_CELL_KEYS))}")
            bands = {ix: _band(t, ix, here) for ix in ("max", "mean")}
            if bands["max"] is None and bands["mean"] is None:
                raise ConfigError(f"{here}: needs max_reduction_pct_min and/or mean_reduction_pct_min "
                                  f"(or a band max_reduction_pct / mean_reduction_pct = [lo, hi])")
            basis = t.get("basis")
            if basis not in BASES:
                raise ConfigError(f"{here}.basis = {basis!r}; expected one of {', '.join(BASES)}")
            texts = {}
            for k in ("source", "tolerance"):
                v = t.get(k, "" if k != "source" else None)
                if not isinstance(v, str) or (k == "source" and not v.strip()):
                    raise ConfigError(f"{here}.{k} = {v!r}: " + ("say where the number comes from" if k == "source"
                                                                  else "expected text"))
                texts[k] = v
            if not texts["tolerance"] and any(b is not None and b[1] is not None for b in bands.values()):
                raise ConfigError(f"{here}: a two-sided band needs its basis in 'tolerance'")
            cells[(cond, ctrl)] = Threshold(condition=cond, controller=ctrl, max_band=bands["max"],
                                            mean_band=bands["mean"], basis=basis, **texts)
    return cells


def _band(t: Mapping[str, Any], ix: str, here: str) -> tuple[float, float | None] | None:
    """A cell's band for one index: ``{ix}_reduction_pct = [lo, hi]`` or the one-sided ``{ix}_reduction_pct_min``."""
    two, one = t.get(f"{ix}_reduction_pct"), t.get(f"{ix}_reduction_pct_min")
    if isinstance(two, Mapping):
        raise ConfigError(f"{here}.{ix}_reduction_pct = {two!r}: expected a band [lo, hi] in %")
    if two is not None and one is not None:
        raise ConfigError(f"{here}: give {ix}_reduction_pct = [lo, hi] or {ix}_reduction_pct_min, not both")
    if one is not None:
        return _num(one, f"{here}.{ix}_reduction_pct_min", -100, 100), None
    if two is None:
        return None
    if not isinstance(two, list) or len(two) != 2:
        raise ConfigError(f"{here}.{ix}_reduction_pct = {two!r}: expected a band [lo, hi] in %")
    lo, hi = (_num(v, f"{here}.{ix}_reduction_pct", -100, 100) for v in two)
    if not lo < hi:
        raise ConfigError(f"{here}.{ix}_reduction_pct = {two!r}: need lo < hi")
    return lo, hi


def _paper(raw: Any, where: str) -> tuple[dict, str, tuple[dict, ...]]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: [paper] must be a table")
    entries: dict[tuple[str, str], dict] = {}
    for i, e in enumerate(raw.get("entries", [])):
        here = f"{where}: paper.entries[{i}]"
        if not isinstance(e, Mapping) or not isinstance(e.get("condition"), str) or not isinstance(
                e.get("controller"), str):
            raise ConfigError(f"{here}: needs condition and controller")
        fig = {k: _num(e[k], f"{here}.{k}") for k in PAPER_FIGURES if e.get(k) is not None}
        fig.update({k: str(e[k]) for k in ("table", "note") if e.get(k) is not None})
        entries[(e["condition"], e["controller"])] = fig
    claims = tuple(dict(c) for c in raw.get("claims", []) if isinstance(c, Mapping))
    return entries, str(raw.get("source", "")), claims


def _fuzz(raw: Any, where: str) -> FuzzLimits:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: [fuzz] must be a table")
    bad = set(raw) - set(_FUZZ_KEYS)
    if bad:
        raise ConfigError(f"{where}: fuzz has unknown key(s) {', '.join(sorted(bad))}; allowed: "
                          f"{', '.join(sorted(_FUZZ_KEYS))}")
    return FuzzLimits(**{k: _num(v, f"{where}: fuzz.{k}", *_FUZZ_KEYS[k]) for k, v in raw.items()})


def _unreported(raw: Any, where: str) -> UnreportedRule:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: [unreported] must be a table")
    bad = set(raw) - {"worse_pct"}
    if bad:
        raise ConfigError(f"{where}: unreported has unknown key(s) {', '.join(sorted(bad))}; allowed: worse_pct")
    if "worse_pct" not in raw:
        return UnreportedRule()
    return UnreportedRule(worse_pct=_num(raw["worse_pct"], f"{where}: unreported.worse_pct", 0.0, 100.0))
