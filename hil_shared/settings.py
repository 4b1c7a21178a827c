"""Settings declared once: every option of a run, a process or a tool is one dataclass field.

A settings class is a frozen dataclass whose fields are made with :func:`setting`.
The field *is* the declaration: its name (the one name used in code, in JSON and
TOML files, and, with ``_`` written ``-``, as the command-line flag), type, unit,
default, range and help.  Everything else is derived from it here:

* command-line flags (:func:`add_arguments`, :func:`values_from_args`),
* environment variables (a field declares ``env="HIL_..."``; :func:`values_from_env`),
* JSON/TOML documents (:func:`values_from_mapping`, :func:`to_mapping`),
* a child process's argv and environment (:func:`to_argv`, :func:`to_env`),
* the documentation table (:func:`markdown_table`).

Precedence, highest first, as python-can and OpenHTF have it: explicit values
(command line, function arguments), then the environment, then a file, then the
declared default (:func:`load`).  Unknown keys are refused by name; values are
checked against the declared type and range when the object is built; nothing is
ever evaluated as code.

``scopes`` say which process a setting concerns (``harness``, ``emulator``,
``dut``): the harness writes the emulator's settings into the run's spec file and
gives the DUT its settings through the environment, each derived from the same
field.  A field may also nest another settings class (:func:`group`), e.g. the bus:
its flags are ``--bus-interface`` etc., its JSON an object under ``bus``.

This module is longer than most on purpose: declaring, checking and deriving are
one mechanism (every derivation reads the same ``Setting``), and splitting it
would only spread that one contract over several files.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from dataclasses import MISSING, dataclass, field, fields
from functools import lru_cache
from typing import Any, Iterable, Mapping, Sequence

from hil_shared.config import Key, parse_scalar
from hil_shared.errors import ConfigError

__all__ = [
    "Setting", "setting", "group", "settings_of", "check", "load", "add_arguments", "values_from_args",
    "values_from_env", "values_from_mapping", "to_mapping", "to_argv", "to_env", "markdown_table",
    "parse_assignment", "borrow", "SCOPES",
]

SCOPES = ("harness", "emulator", "dut")
#: kinds of setting: a scalar (``Key.type``), a file path, a repeatable string, KEY=VALUE assignments,
#: a JSON value (lists of tables), an argv (the rest of the command line) or a nested settings class
KINDS = ("scalar", "path", "list", "assign", "json", "argv", "group")
_META = "hil.setting"


@dataclass(frozen=True)
class Setting:
    """One declared setting (the field's name is ``key.name``)."""

    key: Key
    kind: str = "scalar"
    scopes: frozenset = frozenset({"harness"})
    env: str | None = None
    cli: bool = True
    nullable: bool = False
    metavar: str | None = None
    group: type | None = None
    #: ``module.Class.name`` of the declaration this field re-uses (:func:`borrow`), else None
    borrowed_from: str | None = None

    @property
    def name(self) -> str:
        return self.key.name

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def allowed(self) -> str:
        if self.kind == "path":
            text = "a file path"
        elif self.kind == "list":
            text = "a list of strings"
        elif self.kind == "assign":
            text = "an object of {key: number} (KEY=VALUE on the command line)"
        elif self.kind == "argv":
            text = "a non-empty list of strings (argv, no shell)"
        elif self.kind == "json":
            text = "a JSON value"
        elif self.kind == "group":
            text = f"an object of {self.group.__name__} settings"
        else:
            text = self.key.allowed()
        return text + (" or null" if self.nullable else "")

    def help_text(self) -> str:
        text = self.key.description
        if self.key.unit:
            text += f" [{self.key.unit}]"
        default = self.key.default
        if default not in (None, (), {}, "") and self.kind != "group":
            text += f" (default {_show(default)})"
        if self.env:
            text += f"; env {self.env}"
        return text

    def check(self, value: Any, where: str) -> Any:
        """``value`` validated and normalised (tuples for lists, dicts for assignments)."""
        if value is None:
            if self.nullable:
                return None
            raise ConfigError(f"{where}: setting {self.name!r} = None is not allowed; expected {self.allowed()}")
        if self.kind == "scalar":
            return self.key.check(value, where)
        if self.kind == "path":
            if isinstance(value, os.PathLike):
                value = os.fspath(value)
            if not isinstance(value, str) or not value:
                raise _bad(self, value, where)
            return value
        if self.kind in ("list", "argv"):
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
                raise _bad(self, value, where)
            items = tuple(os.fspath(v) if isinstance(v, os.PathLike) else v for v in value)
            if not all(isinstance(v, str) for v in items) or (self.kind == "argv" and not items):
                raise _bad(self, value, where)
            return items
        if self.kind == "assign":
            if not isinstance(value, Mapping):
                raise _bad(self, value, where)
            out = {}
            for k, v in value.items():
                if not isinstance(k, str) or not k:
                    raise ConfigError(f"{where}: setting {self.name!r}: key {k!r} must be a non-empty string")
                if isinstance(v, str):
                    v = _scalar_from_text(v, f"{where}: {self.name} {k}")
                if isinstance(v, float) and not math.isfinite(v) or not isinstance(v, (int, float, bool)):
                    raise ConfigError(f"{where}: setting {self.name!r}: {k} = {v!r} is not a finite number")
                out[k] = v
            return out
        if self.kind == "json":
            if self.key.type is dict and not isinstance(value, Mapping):
                raise ConfigError(f"{where}: setting {self.name!r} = {value!r:.80} must be a JSON object")
            if self.key.type is list and not isinstance(value, (list, tuple)):
                raise ConfigError(f"{where}: setting {self.name!r} = {value!r:.80} must be a JSON list")
            try:
                json.dumps(value, allow_nan=False)
            except (TypeError, ValueError) as err:
                raise ConfigError(f"{where}: setting {self.name!r} is not a JSON value: {err}") from None
            return _freeze(value)
        if self.kind == "group":
            if isinstance(value, self.group):
                return value
            if isinstance(value, Mapping):
                return build(self.group, values_from_mapping(self.group, value, f"{where}: {self.name}"), where)
            raise _bad(self, value, where)
        raise AssertionError(self.kind)  # pragma: no cover


def _bad(s: Setting, value: Any, where: str) -> ConfigError:
    return ConfigError(f"{where}: setting {s.name!r} = {value!r} is not allowed; expected {s.allowed()}")


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _freeze(value: Any) -> Any:
    """JSON lists become tuples (settings objects are frozen and hashable enough to compare)."""
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, tuple):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, Mapping):
        return {k: _freeze(v) for k, v in value.items()}
    return value


def _thaw(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    return value


# ---------------------------------------------------------------------------
# declaring


def setting(default: Any, help: str, *, type: type = float, unit: str = "", min: float | None = None,
            max: float | None = None, choices: Sequence | None = None, kind: str = "scalar",
            scopes: Iterable[str] = ("harness",), env: str | None = None, cli: bool = True,
            nullable: bool | None = None, metavar: str | None = None) -> Any:
    """A dataclass field that declares one setting (see the module docstring).

    ``nullable`` defaults to True when the default is None.  Mutable defaults
    (lists, dicts) are copied per instance.
    """
    if kind not in KINDS or kind == "group":
        raise ValueError(f"setting kind {kind!r}")
    bad = set(scopes) - set(SCOPES)
    if bad:
        raise ValueError(f"unknown scopes {bad}")
    spec = dict(default=default, description=help, type=type, unit=unit, min=min, max=max,
                choices=tuple(choices) if choices is not None else None, kind=kind, scopes=frozenset(scopes),
                env=env, cli=cli, nullable=(default is None) if nullable is None else nullable, metavar=metavar)
    if isinstance(default, (list, dict, tuple)) and default:
        raise ValueError("mutable/non-empty container defaults are not supported; use an empty one")
    if isinstance(default, (list, tuple)):
        return field(default=(), metadata={_META: spec})
    if isinstance(default, dict):
        return field(default_factory=dict, metadata={_META: spec})
    return field(default=default, metadata={_META: spec})


def group(cls: type, help: str, *, scopes: Iterable[str] = ("harness",)) -> Any:
    """A field holding a nested settings object (flags ``--<field>-<name>``, JSON object ``<field>``)."""
    spec = dict(default=None, description=help, type=cls, unit="", min=None, max=None, choices=None,
                kind="group", scopes=frozenset(scopes), env=None, cli=True, nullable=False, metavar=None,
                group=cls)
    return field(default_factory=cls, metadata={_META: spec})


def borrow(cls: type, name: str, *, scopes: Iterable[str] | None = None, default: Any = MISSING) -> Any:
    """A field that re-uses the declaration of ``cls.name`` (same name, type, unit, range, env: one declaration).

    For a process that takes a setting another table declares, e.g. a DUT's control
    period, which the run settings declare with its ``HIL_PERIOD_S`` variable.
    ``default`` gives the borrowing command its own default (a campaign's output
    directory is not a run's).
    """
    f = next((f for f in fields(cls) if f.name == name and _META in f.metadata), None)
    if f is None:
        raise ValueError(f"{cls.__name__} declares no setting {name!r}")
    spec = dict(f.metadata[_META])
    spec["borrowed_from"] = f"{cls.__module__}.{cls.__name__}.{name}"
    if scopes is not None:
        spec["scopes"] = frozenset(scopes)
    if default is not MISSING:
        spec["default"] = default
        spec["nullable"] = spec["nullable"] or default is None
        return field(default=default, metadata={_META: spec})
    if f.default_factory is not MISSING:
        return field(default_factory=f.default_factory, metadata={_META: spec})
    return field(default=f.default, metadata={_META: spec})


@lru_cache(maxsize=None)
def settings_of(cls: type) -> tuple[Setting, ...]:
    """The declared settings of a settings class, in field order."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a settings dataclass")
    out = []
    for f in fields(cls):
        spec = f.metadata.get(_META)
        if spec is None:
            continue
        spec = dict(spec)
        grp = spec.pop("group", None)
        borrowed = spec.pop("borrowed_from", None)
        kind, scopes, env, cli, nullable, metavar = (spec.pop(k) for k in
                                                       ("kind", "scopes", "env", "cli", "nullable", "metavar"))
        default = spec.pop("default")
        key = Key(name=f.name, default=default, **spec)
        out.append(Setting(key=key, kind=kind, scopes=scopes, env=env, cli=cli, nullable=nullable,
                           metavar=metavar, group=grp, borrowed_from=borrowed))
    return tuple(out)


def _by_name(cls: type) -> dict[str, Setting]:
    return {s.name: s for s in settings_of(cls)}


def check(obj: Any, where: str | None = None) -> None:
    """Validate and normalise every setting of a settings object in place (call from ``__post_init__``)."""
    where = where or type(obj).__name__
    for s in settings_of(type(obj)):
        value = s.check(getattr(obj, s.name), where)
        object.__setattr__(obj, s.name, value)


def build(cls: type, values: Mapping[str, Any], where: str = "settings") -> Any:
    """``cls(**values)`` with a clear error for unknown names."""
    known = _by_name(cls)
    unknown = [k for k in values if k not in known]
    if unknown:
        raise ConfigError(f"{where}: unknown setting {unknown[0]!r}; known settings: {', '.join(sorted(known))}")
    return cls(**values)


# ---------------------------------------------------------------------------
# sources


def parse_assignment(text: str, where: str) -> tuple[str, Any]:
    """``"pump.D_p=3.2e-7"`` -> ``("pump.D_p", 3.2e-07)``; numbers and true/false only, never evaluated."""
    key, sep, value = str(text).partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"{where} {text!r}: expected KEY=VALUE, e.g. pump.D_p=3.2e-7")
    return key, _scalar_from_text(value, f"{where} {key}")


def _scalar_from_text(text: str, where: str) -> Any:
    s = text.strip()
    for typ in (int, float, bool):
        try:
            value = parse_scalar(s, typ)
        except ValueError:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{where}: {text!r} is not a finite number")
        return value
    raise ConfigError(f"{where}: {text!r} is not a number (or true/false)")


def _from_text(s: Setting, text: str, where: str) -> Any:
    """One setting's value from command-line or environment text."""
    if s.kind == "scalar":
        if s.nullable and text.strip().lower() in ("", "none", "null"):
            return None
        try:
            return parse_scalar(text, s.key.type)
        except ValueError:
            raise ConfigError(f"{where}: {text!r} is not allowed; expected {s.allowed()}") from None
    if s.kind == "path":
        return text
    if s.kind == "list":
        return tuple(x for x in text.split(os.pathsep) if x)
    if s.kind == "json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as err:
            raise ConfigError(f"{where}: not valid JSON: {err}") from None
    if s.kind == "assign":
        return dict(parse_assignment(item, where) for item in text.split(",") if item.strip())
    raise ConfigError(f"{where}: setting {s.name!r} cannot be given as text")


def values_from_mapping(cls: type, data: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Checked values of the keys present in a JSON/TOML mapping (unknown keys are errors)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected an object of {cls.__name__} settings, got {type(data).__name__}")
    known = _by_name(cls)
    out: dict[str, Any] = {}
    for k, v in data.items():
        s = known.get(k)
        if s is None:
            raise ConfigError(f"{where}: unknown setting {k!r}; known settings: {', '.join(sorted(known))}")
        out[k] = s.check(v, where)
    return out


def values_from_env(cls: type, environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Values of the settings whose declared environment variable is set (nested groups included)."""
    environ = os.environ if environ is None else environ
    out: dict[str, Any] = {}
    for s in settings_of(cls):
        if s.kind == "group":
            sub = values_from_env(s.group, environ)
            if sub:
                out[s.name] = build(s.group, sub, "environment")
        elif s.env and environ.get(s.env, "") != "":
            where = f"environment {s.env}"
            out[s.name] = s.check(_from_text(s, environ[s.env], where), where)
    return out


def add_arguments(parser: argparse.ArgumentParser, cls: type, *, scope: str | None = None,
                  only: Iterable[str] | None = None, exclude: Iterable[str] = (), prefix: str = "",
                  title: str | None = None) -> argparse.ArgumentParser:
    """Add a flag per declared setting (of ``scope``, or ``only`` these names) to ``parser``.

    Defaults are suppressed: an option the user did not give is absent from the
    namespace, so :func:`values_from_args` returns only what was given (the
    precedence chain fills the rest).  Help shows unit, default and environment
    variable, from the declaration.
    """
    only = None if only is None else set(only)
    exclude = set(exclude)
    target = parser.add_argument_group(title) if title else parser
    for s in settings_of(cls):
        if not s.cli or s.name in exclude or (only is not None and s.name not in only):
            continue
        if scope is not None and scope not in s.scopes:
            continue
        if s.kind == "group":
            add_arguments(parser, s.group, prefix=prefix + s.name + "_", title=title)
            continue
        dest = prefix + s.name
        flag = "--" + dest.replace("_", "-")
        kw: dict[str, Any] = dict(dest=dest, default=argparse.SUPPRESS, help=s.help_text())
        if s.kind == "scalar" and s.key.type is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif s.kind == "list":
            kw.update(action="append", metavar=s.metavar or "VALUE")
        elif s.kind == "assign":
            kw.update(action="append", metavar=s.metavar or "KEY=VALUE")
        elif s.kind == "argv":
            kw.update(nargs=argparse.REMAINDER, metavar=s.metavar or "ARG")
        elif s.kind == "json":
            kw.update(metavar=s.metavar or "JSON")
        else:
            if s.key.choices is not None:
                kw["choices"] = s.key.choices
                if s.metavar:  # argparse shows no choices behind a metavar: the help lists them
                    kw["metavar"] = s.metavar
                    kw["help"] = f"{kw['help']} (one of: {', '.join(map(str, s.key.choices))})"
            else:
                kw["metavar"] = s.metavar or ("FILE" if s.kind == "path" else _metavar(s))
        target.add_argument(flag, **kw)
    return parser


def _metavar(s: Setting) -> str:
    return {float: "X", int: "N", str: "TEXT"}.get(s.key.type, "VALUE") if not s.key.unit else s.key.unit.upper()


def values_from_args(cls: type, ns: argparse.Namespace | Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Checked values of the options present in a parsed namespace (see :func:`add_arguments`)."""
    given = vars(ns) if isinstance(ns, argparse.Namespace) else dict(ns)
    out: dict[str, Any] = {}
    for s in settings_of(cls):
        dest = prefix + s.name
        where = f"option {'--' + dest.replace('_', '-')}"
        if s.kind == "group":
            sub = values_from_args(s.group, given, prefix=dest + "_")
            if sub:
                out[s.name] = sub  # merged into the group by load()
            continue
        if dest not in given:
            continue
        raw = given[dest]
        if s.kind == "scalar" and isinstance(raw, str) and s.key.type is not str:
            raw = _from_text(s, raw, where)
        elif s.kind == "assign":
            raw = dict(parse_assignment(item, where) for item in raw)
        elif s.kind == "json" and isinstance(raw, str):
            raw = _from_text(s, raw, where)
        elif s.kind == "argv" and not raw:
            raise ConfigError(f"{where} needs the command to run, e.g. {where.split()[-1]} ./my_firmware --flag")
        out[s.name] = s.check(raw, where)
    return out


def load(cls: type, *, file_values: Mapping[str, Any] | None = None, environ: Mapping[str, str] | None = None,
         args: argparse.Namespace | Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None,
         use_env: bool = True, where: str = "settings") -> Any:
    """Defaults, then ``file_values``, then the environment, then ``args``, then ``overrides``.

    Nested groups merge level by level (``--bus-port`` keeps the environment's
    interface).
    """
    layers: list[dict[str, Any]] = []
    if file_values:
        layers.append(values_from_mapping(cls, file_values, where))
    if use_env:
        layers.append(values_from_env(cls, environ))
    if args is not None:
        layers.append(values_from_args(cls, args))
    if overrides:
        layers.append(values_from_mapping(cls, overrides, "arguments"))
    merged: dict[str, Any] = {}
    groups = {s.name: s for s in settings_of(cls) if s.kind == "group"}
    for layer in layers:
        for k, v in layer.items():
            if k in groups:
                base = merged.get(k)
                base_values = to_values(base) if base is not None else {}
                extra = v if isinstance(v, Mapping) else to_values(v, given_only=True)
                merged[k] = build(groups[k].group, {**base_values, **extra}, where)
            else:
                merged[k] = v
    return build(cls, merged, where)


# ---------------------------------------------------------------------------
# derived outputs


def to_values(obj: Any, *, given_only: bool = False) -> dict[str, Any]:
    """The settings object as ``{name: value}`` (only non-default values with ``given_only``)."""
    out = {}
    for s in settings_of(type(obj)):
        v = getattr(obj, s.name)
        if given_only and _is_default(s, v):
            continue
        out[s.name] = v
    return out


def _is_default(s: Setting, value: Any) -> bool:
    if s.kind == "group":
        return not to_values(value, given_only=True)
    default = s.key.default
    if s.kind in ("list", "argv", "json") and default in ((), [], None) and value in ((), [], None):
        return True
    if s.kind == "assign" and not value:
        return True
    return value == default


def to_mapping(obj: Any, scope: str | None = None) -> dict[str, Any]:
    """JSON-able ``{name: value}`` of the settings of ``scope`` (all when None); groups nest."""
    out: dict[str, Any] = {}
    for s in settings_of(type(obj)):
        if scope is not None and scope not in s.scopes:
            continue
        v = getattr(obj, s.name)
        out[s.name] = to_mapping(v) if s.kind == "group" else _thaw(v)
    return out


def to_argv(obj: Any, scope: str | None = None, prefix: str = "", exclude: Iterable[str] = ()) -> list[str]:
    """Command-line flags that reproduce the non-default settings of ``scope`` (for a child process)."""
    argv: list[str] = []
    tail: list[str] = []
    exclude = set(exclude)
    for s in settings_of(type(obj)):
        if not s.cli or s.name in exclude or (scope is not None and scope not in s.scopes):
            continue
        v = getattr(obj, s.name)
        if s.kind == "group":
            argv += to_argv(v, prefix=prefix + s.name + "_")
            continue
        if _is_default(s, v):
            continue
        flag = "--" + (prefix + s.name).replace("_", "-")
        if s.kind == "scalar" and s.key.type is bool:
            argv.append(flag if v else "--no-" + flag[2:])
        elif v is None:
            argv += [flag, "none"]
        elif s.kind == "list":
            for item in v:
                argv += [flag, item]
        elif s.kind == "assign":
            for k, x in v.items():
                argv += [flag, f"{k}={x!r}" if isinstance(x, float) else f"{k}={x}"]
        elif s.kind == "argv":
            tail = [flag, *v]  # REMAINDER: must come last
        elif s.kind == "json":
            argv += [flag, json.dumps(_thaw(v))]
        else:
            argv += [flag, repr(v) if isinstance(v, float) else str(v)]
    return argv + tail


def to_env(obj: Any, scope: str | None = None) -> dict[str, str]:
    """Environment variables of the settings that declare one (groups included)."""
    env: dict[str, str] = {}
    for s in settings_of(type(obj)):
        if scope is not None and scope not in s.scopes and s.kind != "group":
            continue
        v = getattr(obj, s.name)
        if s.kind == "group":
            if scope is None or scope in s.scopes:
                env.update(to_env(v))
            continue
        if not s.env or v is None:
            continue
        if s.kind == "json" or s.kind == "assign":
            if v:
                env[s.env] = json.dumps(_thaw(v))
        elif s.kind == "list":
            env[s.env] = os.pathsep.join(v)
        elif isinstance(v, bool):
            env[s.env] = "1" if v else "0"
        else:
            env[s.env] = repr(v) if isinstance(v, float) else str(v)
    return env


def markdown_table(cls: type, scope: str | None = None, prefix: str = "") -> str:
    """A Markdown table of the declared settings (for docs; a test keeps the docs equal to it)."""
    rows = ["| setting | flag | type | unit | default | env | meaning |", "|---|---|---|---|---|---|---|"]
    rows += _rows(cls, scope, prefix)
    return "\n".join(rows)


def _rows(cls: type, scope: str | None, prefix: str) -> list[str]:
    rows = []
    for s in settings_of(cls):
        if scope is not None and scope not in s.scopes:
            continue
        if s.kind == "group":
            rows += _rows(s.group, None, prefix + s.name + "_")
            continue
        name = prefix + s.name
        flag = f"`--{name.replace('_', '-')}`" if s.cli else "-"
        if s.cli and s.kind == "scalar" and s.key.type is bool:
            flag = f"`--{name.replace('_', '-')}` / `--no-{name.replace('_', '-')}`"
        typ = s.key.allowed() if s.kind == "scalar" else s.allowed()
        default = "-" if s.key.default in (None, (), {}, "") else f"`{_show(s.key.default)}`"
        env = f"`{s.env}`" if s.env else "-"
        rows.append(f"| `{name}` | {flag} | {typ} | {s.key.unit or '-'} | {default} | {env} | {s.key.description} |")
    return rows


def declared_names(cls: type, prefix: str = "") -> list[str]:
    """Every setting name of ``cls``, nested ones as ``group_name`` (for the one-declaration test)."""
    out = []
    for s in settings_of(cls):
        if s.kind == "group":
            out += declared_names(s.group, prefix + s.name + "_")
        else:
            out.append(prefix + s.name)
    return out


def required(cls: type) -> tuple[str, ...]:
    """Names of settings without a default (none, by design: every setting has one)."""
    return tuple(f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING)
