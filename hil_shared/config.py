"""Declared configuration keys, validated TOML loading.

Every configurable value in the harness is declared once as a :class:`Key` with
its default, SI unit, allowed range and a one-line description.  A
:class:`Schema` groups keys and validates a mapping or a TOML file against
them: unknown keys, wrong units, wrong types and out-of-range values raise
:class:`~hil_shared.errors.ConfigError` naming the file, the key and what is
allowed.  Nothing is ever evaluated as code.

Precedence, highest first: explicit overrides (function arguments, CLI
options, the run's declared ``plant_set`` / ``nominal_set`` settings), then the
file, then the declared defaults.  The environment is no layer: a value that
changes a run must be a declared setting, recorded in ``run_spec.json``.

A value in a file may be written plainly (``beta_e = 1.2e9``) or as a table
that carries its unit and where it comes from::

    beta_e = { value = 1.2e9, unit = "Pa", source = "mineral oil with some air" }

When a unit is written it must equal the declared unit exactly (no silent
conversion), so a value in bar where Pa is expected is an error, not a
factor-of-1e5 bug.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from hil_shared.errors import ConfigError

_TYPES = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}


@dataclass(frozen=True)
class Key:
    """One declared configuration key.

    ``name`` may be dotted (``"pump.D_p"``) to address a TOML sub-table.
    ``unit`` is the SI unit string (``""`` for dimensionless); values in files
    that state a unit must state exactly this one.
    """

    name: str
    default: Any
    unit: str = ""
    description: str = ""
    min: float | None = None
    max: float | None = None
    type: type = float
    choices: tuple | None = None

    def allowed(self) -> str:
        """Human-readable description of what this key accepts."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        text = _TYPES.get(self.type, self.type.__name__)
        fmt = (lambda v: str(int(v))) if self.type is int else (lambda v: f"{v:g}")
        if self.min is not None and self.max is not None:
            text += f" in [{fmt(self.min)}, {fmt(self.max)}]"
        elif self.min is not None:
            text += f" >= {fmt(self.min)}"
        elif self.max is not None:
            text += f" <= {fmt(self.max)}"
        if self.unit:
            text += f" {self.unit}"
        return text

    def check(self, value: Any, where: str) -> Any:
        """Return ``value`` coerced to this key's type, or raise ConfigError."""
        bad = ConfigError(f"{where}: key {self.name!r} = {value!r} is not allowed; expected {self.allowed()}")
        if self.type is bool:
            if not isinstance(value, bool):
                raise bad
        elif self.type is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad
        elif self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            value = float(value)
            if not math.isfinite(value):
                raise bad
        elif self.type is str:
            if not isinstance(value, str):
                raise bad
        if self.choices is not None and value not in self.choices:
            raise bad
        if self.min is not None and value < self.min:
            raise bad
        if self.max is not None and value > self.max:
            raise bad
        return value


@dataclass
class Schema:
    """A named set of keys; validates mappings and TOML files against them."""

    name: str
    keys: Iterable[Key]
    _by_name: dict[str, Key] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.keys = tuple(self.keys)
        self._by_name = {k.name: k for k in self.keys}
        if len(self._by_name) != len(self.keys):
            raise ValueError(f"schema {self.name!r} declares a key twice")

    def __getitem__(self, name: str) -> Key:
        return self._by_name[name]

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def defaults(self) -> dict[str, Any]:
        return {k.name: k.default for k in self.keys}

    def validate(self, values: Mapping[str, Any], where: str = "<mapping>", *, partial: bool = False) -> dict[str, Any]:
        """Check a flat ``{dotted_name: value}`` mapping.

        Returns the full set of values (defaults filled in) unless ``partial``,
        in which case only the given keys are returned.  Entries may be plain
        values or ``{"value": ..., "unit": ..., "source": ...}`` tables.
        """
        out = {} if partial else self.defaults()
        for name, raw in values.items():
            key = self._by_name.get(name)
            if key is None:
                raise ConfigError(
                    f"{where}: unknown key {name!r} in {self.name}; known keys: {', '.join(sorted(self._by_name))}"
                )
            value = raw
            if isinstance(raw, Mapping):
                extra = set(raw) - {"value", "unit", "source"}
                if "value" not in raw or extra:
                    raise ConfigError(
                        f"{where}: key {name!r} must be a value or a table with 'value' and optional 'unit', 'source'"
                    )
                unit = raw.get("unit")
                if unit is not None and unit != key.unit:
                    raise ConfigError(
                        f"{where}: key {name!r} is given in {unit!r} but must be in {key.unit or 'dimensionless'!r}"
                    )
                value = raw["value"]
            out[name] = key.check(value, where)
        return out

    def load(
        self,
        path: str | os.PathLike | None = None,
        overrides: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Defaults, then the file, then ``overrides``."""
        values = self.defaults()
        if path is not None:
            values.update(self.validate(read_toml_flat(path), str(path), partial=True))
        if overrides:
            values.update(self.validate(overrides, "overrides", partial=True))
        return values


def parse_scalar(text: str, typ: type) -> Any:
    """Parse a string (CLI option, environment variable) as ``typ`` without evaluating it."""
    if typ is bool:
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(text)
    if typ is int:
        return int(text)
    if typ is float:
        return float(text)
    return text


#: the largest TOML file read (parameter and condition files are a few kB)
MAX_TOML_BYTES = 16 * 1024 * 1024


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file raises ConfigError naming it."""
    p = Path(path)
    try:
        st = p.stat()
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(str(p))
        if not stat.S_ISREG(st.st_mode):  # a FIFO or a device would block or never end
            raise ConfigError(f"{p}: not a regular file")
        if st.st_size > MAX_TOML_BYTES:
            raise ConfigError(f"{p}: {st.st_size} bytes; a TOML file here may have at most {MAX_TOML_BYTES}")
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as err:
        raise ConfigError(f"{p}: file not found") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: not valid TOML: {err}") from err
    except UnicodeDecodeError as err:
        line = raw_line_of(p, err.start)
        raise ConfigError(f"{p}: not UTF-8 (byte 0x{err.object[err.start]:02x} at offset {err.start}, line {line}); "
                          "TOML files must be UTF-8") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a TOML file") from None
    except OSError as err:
        raise ConfigError(f"{p}: cannot be read: {err}") from err


def raw_line_of(path: Path, offset: int) -> int:
    """The 1-based line of byte ``offset`` in ``path`` (for messages about undecodable bytes)."""
    try:
        with path.open("rb") as fh:
            return fh.read(offset).count(b"\n") + 1
    except OSError:
        return 0


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested TOML tables to dotted names; value tables stay whole."""
    flat: dict[str, Any] = {}
    for name, value in table.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, Mapping) and "value" not in value:
            flat.update(flatten(value, dotted + "."))
        else:
            flat[dotted] = value
    return flat


def read_toml_flat(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file and flatten its tables to dotted key names."""
    return flatten(read_toml(path))
