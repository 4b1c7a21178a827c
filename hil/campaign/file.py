"""A campaign file of your own: firmware x conditions x seeds x plants x fault schedules (``docs/campaigns.md``).

:func:`load_campaign_file` reads and validates one TOML file into a
:class:`CampaignFile`; :mod:`.matrix` expands it into cells.  Nothing is run and
nothing is written here; every error names the file, the key and what is allowed.

The sections::

    version = 1
    name = "nightly"                 # shown in the table, the report and the history
    mode = "lockstep"                # or "realtime"
    duration_s = 2.0                 # optional: every cell this long (default: each condition's own)
    seeds = [0, 1]                   # sensor-noise seeds (default: [the condition's own])
    conditions = ["table1-1", "step-500"]
    conditions_file = ["my_conditions.toml"]   # your own conditions (paths relative to this file)

    [[firmware]]                     # one or more
    name = "acme-fw"
    cmd = ["./build/acme_fw", "--can", "hil"]  # or: controller = "pid" (a shipped reference controller)
    version = "1.4.2"                # or: version_cmd = ["git", "describe", "--always"]
    conditions = ["table1-1"]        # optional: runs on these of the campaign's conditions only

    [[plant]]                        # default: one entry, the nominal plant
    name = "nominal"
    [[plant]]
    name = "band"                    # seeded draws from the parameter file's uncertainty bands
    draws = 2                        #   -> cells "band-0" and "band-1"
    seed = 7
    [[plant]]
    name = "stiff-oil"               # a named plant file and/or overrides
    file = "plants/stiff.toml"
    set = { "fluid.beta_e" = 1.4e9 }

    [[faults]]                       # default: one schedule, none
    name = "none"
    [[faults]]
    name = "setpoint-drop"
    faults = [{ kind = "bus", message = "ForceSetpoint", mode = "drop", fraction = 0.05, at_s = 0.5 }]

    [limits]                         # on top of each condition's own limits (hil conditions)
    pressure_max_Pa = "<= 9e6"
    [limits.condition.table1-1]      # per condition
    max_force_error_N = "<= 700"
    [[limits.cell]]                  # per cell: every key of `where` must match
    where = { plant = "band-1", condition = "table1-1" }
    max_force_error_N = "<= 750"

    [baseline]                       # judged only with --baseline DIR: against the same cell there
    max_force_error_N = "<= 1.05 x baseline"
    mean_force_error_N = "<= 1.05 x baseline + 2"

A campaign judged against the paper (``hil campaign paper`` is the shipped
``paper_campaign.toml``) has a ``[paper]`` table instead of seeds, plants, faults,
limits and ``[baseline]``; its firmware are reference controllers named by their ids::

    [paper]
    figures = "paper.toml"           # the paper's figures, bands and rule (hil.campaign.data)
    baseline = "pid"                 # the firmware every reduction is computed against
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from hil_shared.config import read_toml
from hil_shared.errors import ConfigError
from hil_shared.limits import MEASUREMENTS, Limit, limits_from_table
from hil_shared.run_settings import MODES

FORMAT_VERSION = 1
_TOP = {"version", "name", "description", "mode", "duration_s", "seeds", "conditions", "conditions_file",
        "firmware", "plant", "faults", "limits", "baseline", "jobs", "record", "paper"}
_FIRMWARE_KEYS = {"name", "cmd", "controller", "version", "version_cmd", "env", "adapter", "nominal_set",
                  "conditions"}
#: what a campaign judged against the paper may state (the rest are options of ``hil campaign paper``)
_PAPER_TOP = {"version", "name", "description", "conditions", "firmware", "paper"}
_PAPER_FIRMWARE_KEYS = {"name", "controller", "conditions"}
_PLANT_KEYS = {"name", "draws", "seed", "file", "set", "keys"}
_FAULT_KEYS = {"name", "faults", "file"}
#: what a cell is labelled by (and what ``[[limits.cell]].where`` may match)
CELL_AXES = ("firmware", "condition", "seed", "plant", "faults")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
MAX_CELLS = 10_000


@dataclass(frozen=True)
class FirmwareEntry:
    """One firmware under test: your command line (run without a shell), or a shipped reference controller."""

    name: str
    cmd: tuple[str, ...] | None = None
    controller: str | None = None
    version: str | None = None
    version_cmd: tuple[str, ...] | None = None
    env: Mapping[str, str] = field(default_factory=dict)
    adapter: str = "process"
    nominal_set: Mapping[str, Any] = field(default_factory=dict)
    #: the campaign's conditions this firmware runs on (None: every one)
    conditions: tuple[str, ...] | None = None

    def describe(self) -> str:
        import shlex

        return shlex.join(self.cmd) if self.cmd else f"reference controller {self.controller}"


@dataclass(frozen=True)
class PlantEntry:
    """A plant variant: the nominal plant, a named plant file with overrides, or ``draws`` seeded draws."""

    name: str
    draws: int = 0
    seed: int = 1
    file: Path | None = None
    set: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] | None = None  # draw only these banded keys (default: every banded key)


@dataclass(frozen=True)
class FaultEntry:
    """A fault schedule (fault tables as in a conditions file, ``docs/faults.md``), added to the condition's."""

    name: str
    faults: tuple[Mapping[str, Any], ...] = ()


@dataclass(frozen=True)
class CellLimits:
    """Limits for the cells whose labels match ``where`` (axis -> value)."""

    where: Mapping[str, Any]
    limits: tuple[Limit, ...]

    def matches(self, labels: Mapping[str, Any]) -> bool:
        return all(str(labels.get(k)) == str(v) for k, v in self.where.items())


@dataclass(frozen=True)
class RelativeLimit:
    """``NAME OP FACTOR x baseline [+- OFFSET]``: a bound on a measurement relative to the baseline's same cell."""

    name: str
    op: str
    factor: float = 1.0
    offset: float = 0.0

    def bound(self, baseline_value: float) -> float:
        return self.factor * baseline_value + self.offset

    def text(self) -> str:
        rhs = ("baseline" if self.factor == 1.0 else f"{self.factor:g} x baseline")
        if self.offset:
            rhs += f" {'+' if self.offset > 0 else '-'} {abs(self.offset):g}"
        return f"{self.name} {self.op} {rhs}"

    def absolute(self, baseline_value: float) -> Limit:
        """The plain limit this becomes for one cell, once the baseline's value is known."""
        return Limit(self.name, self.op, self.bound(baseline_value))


@dataclass(frozen=True)
class PaperJudgement:
    """``[paper]``: the cells are judged against the paper's figures file, reductions against ``baseline``."""

    figures: Path
    baseline: str


@dataclass(frozen=True)
class CampaignFile:
    """A validated campaign file (see the module docstring)."""

    path: Path
    name: str
    firmware: tuple[FirmwareEntry, ...]
    conditions: tuple[str, ...]
    description: str = ""
    mode: str = "lockstep"
    duration_s: float | None = None
    seeds: tuple[int | None, ...] = (None,)
    conditions_file: tuple[str, ...] = ()
    plants: tuple[PlantEntry, ...] = (PlantEntry("nominal"),)
    faults: tuple[FaultEntry, ...] = (FaultEntry("none"),)
    limits: tuple[Limit, ...] = ()
    condition_limits: Mapping[str, tuple[Limit, ...]] = field(default_factory=dict)
    cell_limits: tuple[CellLimits, ...] = ()
    baseline: tuple[RelativeLimit, ...] = ()
    jobs: int | None = None
    record: bool = True
    #: ``[paper]``: judged against the paper (``hil campaign paper``), not by limits and a baseline
    paper: PaperJudgement | None = None

    def limits_for(self, labels: Mapping[str, Any]) -> tuple[Limit, ...]:
        """The campaign's limits for one cell: campaign-wide, then its condition's, then every matching cell entry."""
        from hil_shared.limits import merge

        layers = [self.limits, self.condition_limits.get(str(labels.get("condition")), ())]
        layers += [c.limits for c in self.cell_limits if c.matches(labels)]
        return merge(*layers)


# -- parsing -------------------------------------------------------------------------------------


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigError(f"{where} = {value!r}: expected a name of 1-64 letters, digits, '_', '.', '+', '-' "
                          f"(it names run directories)")
    return value


def _argv(value: Any, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        import shlex

        try:
            value = shlex.split(value)
        except ValueError as err:
            raise ConfigError(f"{where} = {value!r}: {err}") from None
    if not isinstance(value, list) or not value or not all(isinstance(a, str) for a in value) or not value[0]:
        raise ConfigError(f"{where} = {value!r}: expected a command line, a list of strings "
                          f"([\"program\", \"--arg\", ...]) or one string split like a shell would (no shell runs)")
    return tuple(value)


def _table(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a table, got {value!r}")
    return value


def _entries(value: Any, where: str) -> list[Mapping[str, Any]]:
    if not isinstance(value, list) or not value or not all(isinstance(v, Mapping) for v in value):
        raise ConfigError(f"{where}: expected one or more [[{where.rsplit(': ', 1)[-1]}]] tables")
    return value


def _unknown(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    bad = set(table) - allowed
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(bad))}; allowed: {', '.join(sorted(allowed))}")


def _unique(names: Sequence[str], where: str) -> None:
    seen = set()
    for n in names:
        if n in seen:
            raise ConfigError(f"{where}: name {n!r} appears twice; every entry needs its own name")
        seen.add(n)


def _firmware(raw: Mapping[str, Any], where: str, campaign_conditions: Sequence[str]) -> FirmwareEntry:
    from dut_adapters.reference.control import CONTROLLERS

    _unknown(raw, _FIRMWARE_KEYS, where)
    name = _name(raw.get("name"), f"{where}.name")
    if ("cmd" in raw) == ("controller" in raw):
        raise ConfigError(f"{where}: give exactly one of cmd (your firmware's command line) or controller "
                          f"(a shipped reference controller: {', '.join(CONTROLLERS)})")
    cmd = _argv(raw["cmd"], f"{where}.cmd") if "cmd" in raw else None
    ctrl = raw.get("controller")
    if ctrl is not None and ctrl not in CONTROLLERS:
        raise ConfigError(f"{where}.controller = {ctrl!r}: expected one of {', '.join(CONTROLLERS)}")
    if "version" in raw and "version_cmd" in raw:
        raise ConfigError(f"{where}: give version or version_cmd, not both")
    version = raw.get("version")
    if version is not None and (not isinstance(version, str) or not version.strip() or len(version) > 200):
        raise ConfigError(f"{where}.version = {version!r}: expected text (1-200 characters)")
    version_cmd = _argv(raw["version_cmd"], f"{where}.version_cmd") if "version_cmd" in raw else None
    env = _table(raw.get("env", {}), f"{where}.env")
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in env.items()):
        raise ConfigError(f"{where}.env: expected NAME = \"value\" pairs (strings)")
    adapter = raw.get("adapter", "process")
    if not isinstance(adapter, str):
        raise ConfigError(f"{where}.adapter = {adapter!r}: expected an adapter name")
    nominal_set = _table(raw.get("nominal_set", {}), f"{where}.nominal_set")
    if nominal_set and ctrl is None:
        raise ConfigError(f"{where}.nominal_set: only for a reference controller (controller = ...)")
    conds = raw.get("conditions")
    if conds is not None:
        if not isinstance(conds, list) or not conds or not all(isinstance(c, str) for c in conds):
            raise ConfigError(f"{where}.conditions = {conds!r}: expected a non-empty list of the campaign's "
                              f"condition ids")
        bad = [c for c in conds if c not in campaign_conditions]
        if bad:
            raise ConfigError(f"{where}.conditions: {', '.join(bad)} not among the campaign's conditions "
                              f"({', '.join(campaign_conditions)})")
        _unique(conds, f"{where}.conditions")
        conds = tuple(conds)
    return FirmwareEntry(name=name, cmd=cmd, controller=ctrl, version=version, version_cmd=version_cmd,
                         env=dict(env), adapter=adapter, nominal_set=dict(nominal_set), conditions=conds)


def _int(value: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{where} = {value!r}: expected an integer in [{lo}, {hi}]")
    return value


def _plant(raw: Mapping[str, Any], where: str, base: Path) -> PlantEntry:
    _unknown(raw, _PLANT_KEYS, where)
    name = _name(raw.get("name"), f"{where}.name")
    draws = _int(raw.get("draws", 0), f"{where}.draws", 0, 256)
    seed = _int(raw.get("seed", 1), f"{where}.seed", 0, 2**31 - 1)
    if "seed" in raw and not draws:
        raise ConfigError(f"{where}.seed: only with draws = N (the seed of the draws from the uncertainty bands)")
    file = None
    if "file" in raw:
        if not isinstance(raw["file"], str):
            raise ConfigError(f"{where}.file = {raw['file']!r}: expected a path to a plant parameter TOML")
        file = (base / raw["file"]).resolve()
        if not file.is_file():
            raise ConfigError(f"{where}.file = {raw['file']!r}: no such file ({file})")
    overrides = dict(_table(raw.get("set", {}), f"{where}.set"))
    for k, v in overrides.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{where}.set.{k} = {v!r}: expected a finite number")
    keys = raw.get("keys")
    if keys is not None:
        if not draws or not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
            raise ConfigError(f"{where}.keys = {keys!r}: a non-empty list of banded plant keys, only with draws")
        keys = tuple(keys)
    return PlantEntry(name=name, draws=draws, seed=seed, file=file, set=overrides, keys=keys)


def _faults(raw: Mapping[str, Any], where: str, base: Path) -> FaultEntry:
    _unknown(raw, _FAULT_KEYS, where)
    name = _name(raw.get("name"), f"{where}.name")
    if "faults" in raw and "file" in raw:
        raise ConfigError(f"{where}: give faults = [...] or file = \"...\", not both")
    tables: Any = raw.get("faults", [])
    if "file" in raw:
        if not isinstance(raw["file"], str):
            raise ConfigError(f"{where}.file = {raw['file']!r}: expected a path to a TOML file with faults = [...]")
        path = (base / raw["file"]).resolve()
        if not path.is_file():
            raise ConfigError(f"{where}.file = {raw['file']!r}: no such file ({path})")
        doc = read_toml(path)
        _unknown(doc, {"faults"}, f"{path}")
        tables = doc.get("faults", [])
        where = f"{where} ({path})"
    if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
        raise ConfigError(f"{where}.faults: expected a list of fault tables (docs/faults.md)")
    return FaultEntry(name=name, faults=tuple(dict(t) for t in tables))


_RELATIVE = re.compile(r"^\s*(<=|>=|<|>)\s*(?:([0-9.eE+-]+)\s*[x*]\s*)?baseline\s*(?:([+-])\s*([0-9.eE+-]+))?\s*$")


def parse_relative(name: str, text: Any, where: str) -> RelativeLimit:
    """``"<= 1.05 x baseline"``, ``"<= baseline + 5"``, ``">= 0.9 x baseline - 1"`` -> RelativeLimit."""
    if name not in MEASUREMENTS:
        raise ConfigError(f"{where}: no measurement {name!r}; known: {', '.join(MEASUREMENTS)}")
    m = _RELATIVE.match(text) if isinstance(text, str) else None
    if m is None:
        raise ConfigError(f"{where} = {text!r}: expected OP [FACTOR x] baseline [+ OFFSET or - OFFSET] with OP one "
                          f"of <= >= < >, e.g. \"<= 1.05 x baseline\" or \"<= baseline + 5\"")
    op, factor, sign, offset = m.groups()
    try:
        f = 1.0 if factor is None else float(factor)
        o = 0.0 if offset is None else float(offset) * (-1.0 if sign == "-" else 1.0)
    except ValueError:
        raise ConfigError(f"{where} = {text!r}: factor and offset must be numbers") from None
    if not (math.isfinite(f) and math.isfinite(o)) or f < 0:
        raise ConfigError(f"{where} = {text!r}: factor must be a finite number >= 0 and the offset finite")
    return RelativeLimit(name, op, f, o)


def _limits(raw: Any, where: str, conditions: Sequence[str]) -> tuple[tuple[Limit, ...], dict, tuple[CellLimits, ...]]:
    raw = dict(_table(raw, where))
    per_cond = _table(raw.pop("condition", {}), f"{where}.condition")
    cells_raw = raw.pop("cell", [])
    top = limits_from_table(raw, where)
    cond_limits = {}
    for cid, table in per_cond.items():
        if cid not in conditions:
            raise ConfigError(f"{where}.condition.{cid}: not a condition of this campaign ({', '.join(conditions)})")
        cond_limits[cid] = limits_from_table(_table(table, f"{where}.condition.{cid}"), f"{where}.condition.{cid}")
    if not isinstance(cells_raw, list) or not all(isinstance(c, Mapping) for c in cells_raw):
        raise ConfigError(f"{where}.cell: expected [[limits.cell]] tables with where = {{...}} and limits")
    cells = []
    for i, c in enumerate(cells_raw):
        here = f"{where}.cell[{i}]"
        c = dict(c)
        match = _table(c.pop("where", None), f"{here}.where")
        if not match:
            raise ConfigError(f"{here}.where: name at least one of {', '.join(CELL_AXES)}")
        _unknown(match, set(CELL_AXES), f"{here}.where")
        cells.append(CellLimits(where=dict(match), limits=limits_from_table(c, here)))
    return top, cond_limits, tuple(cells)


def _paper(doc: Mapping[str, Any], where: str, base: Path, firmware: Sequence[FirmwareEntry]) -> PaperJudgement:
    """``[paper]``, and that the rest of the file is what ``hil campaign paper`` takes from a file."""
    _unknown(doc, _PAPER_TOP, f"{where} (a campaign judged against the paper: its mode, duration, seed, plant and "
                              f"limits are options of hil campaign paper)")
    for i, fw in enumerate(firmware):
        _unknown(doc["firmware"][i], _PAPER_FIRMWARE_KEYS, f"{where}: firmware[{i}] (judged against the paper)")
        if fw.controller != fw.name:
            raise ConfigError(f"{where}: firmware[{i}]: name = {fw.name!r}, controller = {fw.controller!r}: judged "
                              f"against the paper, a firmware is a reference controller named by its id "
                              f"(--dut-cmd runs your firmware in its place)")
    raw = _table(doc["paper"], f"{where}: paper")
    _unknown(raw, {"figures", "baseline"}, f"{where}: paper")
    figures = raw.get("figures")
    if not isinstance(figures, str):
        raise ConfigError(f"{where}: paper.figures = {figures!r}: expected the path of the paper's figures file")
    path = (base / figures).resolve()
    if not path.is_file():
        raise ConfigError(f"{where}: paper.figures = {figures!r}: no such file ({path})")
    names = [f.name for f in firmware]
    baseline = raw.get("baseline")
    if baseline not in names:
        raise ConfigError(f"{where}: paper.baseline = {baseline!r}: expected one of the firmware ({', '.join(names)})")
    if next(f for f in firmware if f.name == baseline).conditions is not None:
        raise ConfigError(f"{where}: firmware {baseline!r} is the baseline: it runs on every condition")
    return PaperJudgement(figures=path, baseline=baseline)


def load_campaign_file(path: str | os.PathLike) -> CampaignFile:
    """Read and validate a campaign file; ConfigError naming the file and the key otherwise."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"campaign file {str(p)!r} does not exist")
    doc = read_toml(p)
    where = str(p)
    base = p.resolve().parent
    _unknown(doc, _TOP, where)
    if doc.get("version") != FORMAT_VERSION:
        raise ConfigError(f"{where}: version = {doc.get('version')!r}; expected {FORMAT_VERSION} "
                          f"(the campaign-file format; the paper's data file is hil/campaign/paper.toml)")
    name = _name(doc.get("name", p.stem), f"{where}: name")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: description = {description!r}: expected text")
    mode = doc.get("mode", "lockstep")
    if mode not in MODES:
        raise ConfigError(f"{where}: mode = {mode!r}; expected one of {', '.join(MODES)}")
    duration = doc.get("duration_s")
    if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                 or not 1e-3 <= duration <= 86_400):
        raise ConfigError(f"{where}: duration_s = {duration!r}: expected seconds in [0.001, 86400]")
    seeds_raw = doc.get("seeds")
    if seeds_raw is None:
        seeds: tuple[int | None, ...] = (None,)
    else:
        if not isinstance(seeds_raw, list) or not seeds_raw:
            raise ConfigError(f"{where}: seeds = {seeds_raw!r}: expected a non-empty list of integers")
        seeds = tuple(_int(s, f"{where}: seeds[{i}]", 0, 2**31 - 1) for i, s in enumerate(seeds_raw))
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"{where}: seeds = {seeds_raw!r}: a seed appears twice")
    cfiles_raw = doc.get("conditions_file", [])
    if isinstance(cfiles_raw, str):
        cfiles_raw = [cfiles_raw]
    if not isinstance(cfiles_raw, list) or not all(isinstance(f, str) for f in cfiles_raw):
        raise ConfigError(f"{where}: conditions_file = {cfiles_raw!r}: expected a path or a list of paths")
    cfiles = []
    for f in cfiles_raw:
        fp = (base / f).resolve()
        if not fp.is_file():
            raise ConfigError(f"{where}: conditions_file {f!r}: no such file ({fp})")
        cfiles.append(str(fp))
    conds_raw = doc.get("conditions")
    if not isinstance(conds_raw, list) or not conds_raw or not all(isinstance(c, str) and c for c in conds_raw):
        raise ConfigError(f"{where}: conditions = {conds_raw!r}: expected a non-empty list of condition ids "
                          f"(`hil conditions` lists them; your own come from conditions_file)")
    from hil_shared.conditions import get_condition

    for cid in conds_raw:
        get_condition(cid, cfiles)  # ConfigError naming the id and the known ones
    _unique(conds_raw, f"{where}: conditions")
    firmware = tuple(_firmware(f, f"{where}: firmware[{i}]", conds_raw)
                     for i, f in enumerate(_entries(doc.get("firmware"), f"{where}: firmware")))
    _unique([f.name for f in firmware], f"{where}: firmware")
    paper = _paper(doc, where, base, firmware) if "paper" in doc else None
    plants = (tuple(_plant(e, f"{where}: plant[{i}]", base) for i, e in enumerate(_entries(doc["plant"],
                                                                                           f"{where}: plant")))
              if "plant" in doc else (PlantEntry("nominal"),))
    _unique([e.name for e in plants], f"{where}: plant")
    faults = (tuple(_faults(e, f"{where}: faults[{i}]", base) for i, e in enumerate(_entries(doc["faults"],
                                                                                             f"{where}: faults")))
              if "faults" in doc else (FaultEntry("none"),))
    _unique([e.name for e in faults], f"{where}: faults")
    top, cond_limits, cell_limits = _limits(doc.get("limits", {}), f"{where}: limits", conds_raw)
    baseline = tuple(parse_relative(k, v, f"{where}: baseline.{k}")
                     for k, v in _table(doc.get("baseline", {}), f"{where}: baseline").items())
    jobs = doc.get("jobs")
    if jobs is not None:
        jobs = _int(jobs, f"{where}: jobs", 1, 256)
    record = doc.get("record", True)
    if not isinstance(record, bool):
        raise ConfigError(f"{where}: record = {record!r}: expected true or false")
    cf = CampaignFile(path=p.resolve(), name=name, description=description, firmware=firmware,
                      conditions=tuple(conds_raw), mode=mode,
                      duration_s=None if duration is None else float(duration), seeds=seeds,
                      conditions_file=tuple(cfiles), plants=plants, faults=faults, limits=top,
                      condition_limits=cond_limits, cell_limits=cell_limits, baseline=baseline, jobs=jobs,
                      record=record, paper=paper)
    n = (sum(len(f.conditions or cf.conditions) for f in firmware) * len(seeds)
         * sum(max(1, e.draws) for e in plants) * len(faults))
    if n > MAX_CELLS:
        raise ConfigError(f"{where}: the matrix has {n} cells; a campaign may have at most {MAX_CELLS}")
    return cf
