"""Acceptance limits: which measurements a run is judged on, and the bound each must meet.

A limit is text a person writes (in a conditions file, on the command line with
``--limit``, in Python): ``NAME OP NUMBER`` (:data:`~hil_shared.measurements.EXAMPLE_LIMIT`),
or ``NAME off`` to judge nothing on that measurement.  Every condition carries its default limits
as data (``limits`` in ``conditions.toml``) on top of :data:`DEFAULT_LIMITS`; a user's
limit replaces the one of the same measurement.  The measurements themselves are
declared in :mod:`hil_shared.measurements` (name, unit, meaning, computation, default
limit); the harness computes them for every run and records each with its limit and
verdict (OpenHTF's measurements).
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from hil_shared.errors import ConfigError
from hil_shared.measurements import DECLARED, EXAMPLE_LIMIT

#: name -> (unit, what it is), in result.json's order: a view of :data:`hil_shared.measurements.DECLARED`
MEASUREMENTS: dict[str, tuple[str, str]] = {d.name: (d.unit, d.description) for d in DECLARED}

#: judged on every run unless a condition or the user says otherwise: each declaration's default limit
DEFAULT_LIMITS = tuple(f"{d.name} {d.limit}" for d in DECLARED if d.limit is not None)

_OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt, "==": operator.eq}
_PATTERN = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|<|>)\s*(\S+)\s*$")
_OFF = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s+off\s*$")


@dataclass(frozen=True)
class Limit:
    """``name op value`` (``op`` one of ``<= >= < > ==``); ``op`` None means "not judged"."""

    name: str
    op: str | None
    value: float | None = None

    def text(self) -> str:
        return f"{self.name} off" if self.op is None else f"{self.name} {self.op} {self.value:g}"

    def bound(self) -> str | None:
        """The right-hand side as shown beside a measurement (``"<= 300"``)."""
        return None if self.op is None else f"{self.op} {self.value:g}"

    def holds(self, value: Any) -> bool | None:
        """True/False for a finite value; None when there is no finite value to check (or the limit is off).

        The verdict (:func:`hil.verdict.judge`) fails a limited measurement whose value is None here.
        """
        if self.op is None:
            return None
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return None
        return bool(_OPS[self.op](value, self.value))


def parse_limit(text: str, where: str = "limit") -> Limit:
    """Limit text (``NAME OP NUMBER``, ``NAME off``) -> Limit; ConfigError naming the text and what is allowed."""
    if not isinstance(text, str):
        raise ConfigError(f"{where}: {text!r} is not a limit; expected text like '{EXAMPLE_LIMIT}'")
    m = _OFF.match(text)
    if m:
        return Limit(_known(m.group(1), where), None)
    m = _PATTERN.match(text)
    if not m:
        raise ConfigError(f"{where}: {text!r} is not a limit; expected NAME OP NUMBER (OP one of "
                          f"{', '.join(_OPS)}) or 'NAME off', e.g. '{EXAMPLE_LIMIT}'")
    name, op, raw = m.groups()
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"{where}: {text!r}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {text!r}: the bound must be finite")
    return Limit(_known(name, where), op, value)


def _known(name: str, where: str) -> str:
    if name not in MEASUREMENTS:
        raise ConfigError(f"{where}: no measurement {name!r}; known: {', '.join(MEASUREMENTS)}")
    return name


def parse_limits(texts: Iterable[str], where: str) -> tuple[Limit, ...]:
    return tuple(parse_limit(t, f"{where}[{i}]") for i, t in enumerate(texts))


def limits_from_table(table: Any, where: str) -> tuple[Limit, ...]:
    """A conditions file's ``limits`` entry: ``{NAME = "<= 300", ...}`` or a list of limit texts."""
    if isinstance(table, Mapping):
        out = []
        for name, rhs in table.items():
            if not isinstance(rhs, str):
                raise ConfigError(f"{where}.{name} = {rhs!r}: expected text like \"<= 300\" or \"off\"")
            out.append(parse_limit(f"{name} {rhs}", f"{where}.{name}"))
        return tuple(out)
    if isinstance(table, list):
        return parse_limits(table, where)
    raise ConfigError(f"{where}: expected a table {{name = \"<= value\"}} or a list of limits, got {table!r}")


def merge(*layers: Iterable[Limit]) -> tuple[Limit, ...]:
    """Later layers replace earlier limits of the same measurement (order of first appearance kept)."""
    merged: dict[str, Limit] = {}
    for layer in layers:
        for lim in layer:
            merged[lim.name] = lim
    return tuple(merged.values())


def defaults() -> tuple[Limit, ...]:
    return parse_limits(DEFAULT_LIMITS, "default limits")


def run_limits(condition_limits: Iterable[Limit], user: Iterable[str] = (), where: str = "--limit") -> tuple[Limit, ...]:
    """The limits a run is judged on: the defaults, then the condition's, then the user's texts."""
    return merge(defaults(), condition_limits, parse_limits(user, where))
