"""Experiment conditions: force reference and position disturbance as data.

A condition says what the emulator plays during a run: the force reference
``F_ref(t)`` it sends the DUT (``ForceSetpoint``) and the position reference
``x_L(t)`` of the loading rig's own position controller, plus the run length,
the window the metrics are taken over, a seed and scheduled faults.

The paper's six conditions ship in ``conditions.toml`` beside this module;
users add their own in TOML files of the same shape (``--conditions FILE``).
Profiles (amplitudes in SI: N for force, m for disturbance):

* ``{kind = "none"}``
* ``{kind = "constant", value = ...}``
* ``{kind = "sine", amplitude = ..., frequency_Hz = ..., phase_rad = 0, offset = 0}``
* ``{kind = "step", value = ..., at_s = ...}``
* ``{kind = "points", t_s = [...], values = [...]}`` (linear interpolation, held at the ends)
* ``{kind = "chirp", amplitude = ..., f0_Hz = ..., f1_Hz = ..., sweep_s = ..., start_s = 0, offset = 0}``
  (an exponential sine sweep, zero outside ``[start_s, start_s + sweep_s]``: the frequency-response conditions)

Every amplitude fades in linearly over ``ramp_s`` so a run starts at rest.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from hil_shared.config import read_toml
from hil_shared.errors import ConfigError

BUILTIN_CONDITIONS = Path(str(resources.files("hil_shared") / "conditions.toml"))

_PROFILE_KEYS = {
    "none": set(),
    "constant": {"value"},
    "sine": {"amplitude", "frequency_Hz", "phase_rad", "offset"},
    "step": {"value", "at_s"},
    "points": {"t_s", "values"},
    "chirp": {"amplitude", "f0_Hz", "f1_Hz", "start_s", "sweep_s", "offset"},
}
_REQUIRED = {"constant": {"value"}, "sine": {"amplitude", "frequency_Hz"}, "step": {"value", "at_s"},
             "points": {"t_s", "values"}, "chirp": {"amplitude", "f0_Hz", "f1_Hz", "sweep_s"}}
_CONDITION_KEYS = {"table", "description", "duration_s", "settle_s", "ramp_s", "seed", "force", "disturbance", "faults",
                   "limits", "rig"}
_RIG_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")
#: the largest values a condition may ask for (beyond them a file is wrong, not ambitious)
MAX_DURATION_S = 86_400.0
MAX_FORCE_N = 1.0e6
MAX_DISTURBANCE_M = 1.0
MAX_FREQUENCY_HZ = 1000.0


def chirp_unit(t_s: np.ndarray, f0_Hz: float, f1_Hz: float, sweep_s: float) -> np.ndarray:
    """A unit-amplitude exponential sine sweep from ``f0_Hz`` to ``f1_Hz`` over ``sweep_s`` (zero outside it).

    The instantaneous frequency is f(t) = f0 k^(t/T) with k = f1 / f0, so each octave gets the same time
    (the phase is 2 pi f0 T (k^(t/T) - 1) / ln k); a closed loop's frequency response is estimated from it
    by :func:`hil_shared.response.frequency_response`.
    """
    t = np.asarray(t_s, dtype=float)
    if f1_Hz == f0_Hz:
        phase = 2.0 * math.pi * f0_Hz * t
    else:
        k = f1_Hz / f0_Hz
        phase = 2.0 * math.pi * f0_Hz * sweep_s * (np.power(k, t / sweep_s) - 1.0) / math.log(k)
    return np.where((t >= 0.0) & (t <= sweep_s), np.sin(phase), 0.0)


@dataclass(frozen=True)
class Profile:
    """A reference signal over time, in SI units."""

    kind: str = "none"
    params: Mapping[str, Any] = field(default_factory=dict)

    def sample(self, t_s: np.ndarray, ramp_s: float = 0.0) -> np.ndarray:
        """The profile at times ``t_s`` (array), faded in over ``ramp_s``."""
        t = np.asarray(t_s, dtype=float)
        p = self.params
        if self.kind == "none":
            y = np.zeros_like(t)
        elif self.kind == "constant":
            y = np.full_like(t, float(p["value"]))
        elif self.kind == "sine":
            y = float(p.get("offset", 0.0)) + float(p["amplitude"]) * np.sin(
                2.0 * math.pi * float(p["frequency_Hz"]) * t + float(p.get("phase_rad", 0.0))
            )
        elif self.kind == "step":
            y = np.where(t >= float(p["at_s"]), float(p["value"]), 0.0)
        elif self.kind == "points":
            y = np.interp(t, np.asarray(p["t_s"], float), np.asarray(p["values"], float))
        elif self.kind == "chirp":
            y = float(p.get("offset", 0.0)) + float(p["amplitude"]) * chirp_unit(
                t - float(p.get("start_s", 0.0)), float(p["f0_Hz"]), float(p["f1_Hz"]), float(p["sweep_s"]))
        else:  # pragma: no cover - validated on construction
            raise ConfigError(f"unknown profile kind {self.kind!r}")
        if ramp_s > 0.0:
            y = y * np.clip(t / ramp_s, 0.0, 1.0)
        return y

    def peak(self) -> float:
        """Largest magnitude the profile reaches."""
        p = self.params
        if self.kind == "none":
            return 0.0
        if self.kind in ("sine", "chirp"):
            return abs(float(p.get("offset", 0.0))) + abs(float(p["amplitude"]))
        if self.kind in ("constant", "step"):
            return abs(float(p["value"]))
        return float(np.max(np.abs(np.asarray(p["values"], float))))

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **dict(self.params)}


@dataclass(frozen=True)
class Condition:
    """One experiment condition."""

    id: str
    force: Profile = Profile()
    disturbance: Profile = Profile()
    duration_s: float = 6.0
    settle_s: float = 1.0
    ramp_s: float = 0.5
    seed: int = 0
    table: int | None = None
    description: str = ""
    faults: tuple[Mapping[str, Any], ...] = ()
    #: acceptance limits of this condition (on top of :data:`hil_shared.limits.DEFAULT_LIMITS`)
    limits: tuple = ()
    #: the rig the plant emulates for it: a rig name the emulator knows (plant_emulator/model/rigs.toml);
    #: "default" is the plant file alone, "paper" the paper's rig (drain-only valves, tank held at 5 bar)
    rig: str = "default"
    #: the file it was read from (for error messages; not part of its identity)
    source: str = field(default="", compare=False)

    def times(self, period_s: float) -> np.ndarray:
        """Step start times 0, T, 2T, ... covering ``duration_s``."""
        n = int(round(self.duration_s / period_s))
        return np.arange(n) * period_s

    def force_ref_N(self, t_s: np.ndarray) -> np.ndarray:
        return self.force.sample(t_s, self.ramp_s)

    def x_L_ref_m(self, t_s: np.ndarray) -> np.ndarray:
        return self.disturbance.sample(t_s, self.ramp_s)

    def with_overrides(self, **changes: Any) -> "Condition":
        """A copy with some fields changed (``duration_s=2.0``, ``seed=3``...)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "table": self.table,
            "description": self.description,
            "duration_s": self.duration_s,
            "settle_s": self.settle_s,
            "ramp_s": self.ramp_s,
            "seed": self.seed,
            "force": self.force.as_dict(),
            "disturbance": self.disturbance.as_dict(),
            "faults": [dict(f) for f in self.faults],
            "limits": [lim.text() for lim in self.limits],
            "rig": self.rig,
        }

    def force_demand_N(self) -> float:
        """The largest |F_ref| the condition asks for (0 for a disturbance-only condition)."""
        return float(self.force.peak())


def _number(value: Any, where: str, *, positive: bool = False, minimum: float | None = None,
            maximum: float | None = None, unit: str = "") -> float:
    """``value`` as a float, or ConfigError naming ``where``, the value and the allowed range."""
    lo = "0 (exclusive)" if positive else (f"{minimum:g}" if minimum is not None else "-inf")
    hi = f"{maximum:g}" if maximum is not None else "inf"
    allowed = f"a finite number in [{lo}, {hi}]{' ' + unit if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: expected {allowed}")
    if (positive and value <= 0) or (minimum is not None and value < minimum) or (
            maximum is not None and value > maximum):
        raise ConfigError(f"{where} = {value!r}: outside the allowed range; expected {allowed}")
    return float(value)


def profile_from_dict(table: Mapping[str, Any], where: str, magnitude_max: float = math.inf,
                      unit: str = "") -> Profile:
    """Validate a profile table (see module docstring); values (in ``unit``) may not exceed ``magnitude_max``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: expected a table like {{kind = \"sine\", ...}}, got {table!r}")
    kind = table.get("kind", "none")
    if kind not in _PROFILE_KEYS:
        raise ConfigError(f"{where}.kind = {kind!r}: expected one of {', '.join(_PROFILE_KEYS)}")
    params = {k: v for k, v in table.items() if k != "kind"}
    unknown = set(params) - _PROFILE_KEYS[kind]
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} for kind {kind!r}; "
                          f"allowed: {', '.join(sorted(_PROFILE_KEYS[kind])) or 'none'}")
    missing = _REQUIRED.get(kind, set()) - set(params)
    if missing:
        raise ConfigError(f"{where}: kind {kind!r} needs {', '.join(sorted(missing))}")
    if kind == "points":
        t, v = params["t_s"], params["values"]
        if not isinstance(t, list) or not isinstance(v, list) or len(t) != len(v) or len(t) < 1:
            raise ConfigError(f"{where}: t_s and values must be lists of the same non-zero length")
        ts = [_number(x, f"{where}.t_s[{i}]", minimum=0.0, maximum=MAX_DURATION_S, unit="s") for i, x in enumerate(t)]
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise ConfigError(f"{where}.t_s must increase strictly")
        params = {"t_s": ts, "values": [_number(x, f"{where}.values[{i}]", minimum=-magnitude_max,
                                                maximum=magnitude_max, unit=unit) for i, x in enumerate(v)]}
    else:
        for key, value in params.items():
            if key in ("frequency_Hz", "f0_Hz", "f1_Hz"):
                params[key] = _number(value, f"{where}.{key}", positive=True, maximum=MAX_FREQUENCY_HZ, unit="Hz")
            elif key in ("at_s", "start_s"):
                params[key] = _number(value, f"{where}.{key}", minimum=0.0, maximum=MAX_DURATION_S, unit="s")
            elif key == "sweep_s":
                params[key] = _number(value, f"{where}.{key}", positive=True, maximum=MAX_DURATION_S, unit="s")
            elif key == "at_s":
                params[key] = _number(value, f"{where}.{key}", minimum=0.0, maximum=MAX_DURATION_S, unit="s")
            elif key == "phase_rad":
                params[key] = _number(value, f"{where}.{key}", minimum=-1e3, maximum=1e3, unit="rad")
            else:
                params[key] = _number(value, f"{where}.{key}", minimum=-magnitude_max, maximum=magnitude_max, unit=unit)
    return Profile(kind, params)


def condition_from_dict(cid: str, table: Mapping[str, Any], where: str, *, check_window: bool = True) -> Condition:
    """Validate one condition table (``check_window``: settle_s must be shorter than duration_s)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: condition {cid!r} must be a table")
    unknown = set(table) - _CONDITION_KEYS
    if unknown:
        raise ConfigError(f"{where}: condition {cid!r} has unknown key(s) {', '.join(sorted(unknown))}; "
                          f"allowed: {', '.join(sorted(_CONDITION_KEYS))}")
    here = f"{where}: {cid}"
    duration = _number(table.get("duration_s", 6.0), f"{here}.duration_s", positive=True, maximum=MAX_DURATION_S,
                       unit="s")
    settle = _number(table.get("settle_s", 1.0), f"{here}.settle_s", minimum=0.0, maximum=MAX_DURATION_S, unit="s")
    if check_window and settle >= duration:
        raise ConfigError(f"{here}.settle_s = {settle} must be shorter than duration_s = {duration}")
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise ConfigError(f"{here}.seed = {seed!r}: expected an integer in [0, 2**31)")
    faults = table.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(f, Mapping) for f in faults):
        raise ConfigError(f"{here}.faults must be a list of tables")
    tab = table.get("table")
    if tab is not None and (isinstance(tab, bool) or not isinstance(tab, int)):
        raise ConfigError(f"{here}.table = {tab!r}: expected an integer")
    rig = table.get("rig", "default")
    if not isinstance(rig, str) or not _RIG_NAME.match(rig):
        raise ConfigError(f"{here}.rig = {rig!r}: expected a rig name (letters, digits, '-', '_'), e.g. \"paper\"")
    from hil_shared.limits import limits_from_table

    return Condition(
        id=cid,
        force=profile_from_dict(table.get("force", {"kind": "none"}), f"{here}.force", MAX_FORCE_N, "N"),
        disturbance=profile_from_dict(table.get("disturbance", {"kind": "none"}), f"{here}.disturbance",
                                      MAX_DISTURBANCE_M, "m"),
        duration_s=duration,
        settle_s=settle,
        ramp_s=_number(table.get("ramp_s", 0.5), f"{here}.ramp_s", minimum=0.0, maximum=MAX_DURATION_S, unit="s"),
        seed=seed,
        table=tab,
        description=str(table.get("description", "")),
        faults=tuple(dict(f) for f in faults),
        limits=limits_from_table(table.get("limits", {}), f"{here}.limits"),
        rig=rig,
    )


def condition_from_document(table: Mapping[str, Any], where: str = "condition") -> Condition:
    """A condition from its :meth:`Condition.as_dict` form (the ``condition`` of ``spec.json``)."""
    if not isinstance(table, Mapping) or not isinstance(table.get("id"), str):
        raise ConfigError(f"{where}: expected a condition table with an 'id'")
    rest = {k: v for k, v in table.items() if k not in ("id", "source") and v is not None}
    return condition_from_dict(table["id"], rest, where, check_window=False)


def resolve_condition(condition: "str | Condition", conditions_file: Iterable[str | os.PathLike] = (), *,
                      duration_s: float | None = None, seed: int | None = None) -> Condition:
    """The condition a run plays: looked up by id (or given), with the run's duration and seed applied."""
    cond = condition if isinstance(condition, Condition) else get_condition(condition, conditions_file)
    if duration_s is not None:
        cond = cond.with_overrides(duration_s=float(duration_s))
    if seed is not None:
        cond = cond.with_overrides(seed=int(seed))
    return cond


def _toml_value(v: Any) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise ConfigError(f"cannot write {v!r} to a conditions TOML file")


def condition_toml(condition: Condition) -> str:
    """``condition`` as the text of a one-entry conditions file (:func:`load_conditions` reads it back)."""
    import json

    d = condition.as_dict()
    cid = d.pop("id")
    if d.get("table") is None:
        d.pop("table")
    if not d.get("limits"):
        d.pop("limits")
    lines = [f"[{json.dumps(cid)}]"] + [f"{k} = {_toml_value(v)}" for k, v in d.items()]
    return "\n".join(lines) + "\n"


def load_conditions(path: str | os.PathLike) -> dict[str, Condition]:
    """Every condition in a TOML file, validated."""
    data = read_toml(path)
    return {cid: replace(condition_from_dict(cid, table, str(path)), source=str(path)) for cid, table in data.items()}


def builtin_conditions() -> dict[str, Condition]:
    """The paper's six conditions."""
    return load_conditions(BUILTIN_CONDITIONS)


def redefinition_note(cond: Condition) -> str | None:
    """What a run must say when its condition is a built-in id that a user's conditions file redefined
    (limits included) into something else; None when it is the built-in one (duration and seed aside)."""
    if not cond.source or Path(cond.source) == BUILTIN_CONDITIONS:
        return None
    builtin = builtin_conditions().get(cond.id)
    if builtin is None or replace(builtin, duration_s=cond.duration_s, seed=cond.seed) == cond:
        return None
    return (f"condition {cond.id!r} is the built-in one redefined by {cond.source} (its profiles, window or "
            f"limits differ from the paper's): results are not comparable with the built-in {cond.id}")


PAPER_CONDITION_IDS = ("table1-1", "table1-2", "table2-1", "table2-2", "table3-1", "table3-2")


def get_condition(cid: str, extra_files: Iterable[str | os.PathLike] = ()) -> Condition:
    """Look a condition up by id among the built-in ones and ``extra_files`` (later files win)."""
    known = builtin_conditions()
    for path in extra_files:
        known.update(load_conditions(path))
    try:
        return known[cid]
    except KeyError:
        raise ConfigError(f"no condition {cid!r}; known conditions: {', '.join(sorted(known))}") from None
