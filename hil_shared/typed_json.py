"""Typed JSON documents: dataclasses read from and written to JSON with every known field type-checked.

The machinery behind :mod:`hil_shared.documents`: :func:`from_json` builds a dataclass from
parsed JSON, converting and checking each field against its annotation (numbers,
strings, booleans, optional values, lists, dicts, nested dataclasses) and naming the
field that is wrong; :func:`to_json` is the way back; :class:`Document` adds the
``format`` tag, bounded reading and atomic writing.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, ClassVar, Mapping

from hil_shared.errors import ConfigError
from hil_shared.rundir import read_json_bounded, write_json


class DocumentError(ConfigError):
    """A document in a run directory is missing, malformed or of an unknown format (names file and field)."""


# ---------------------------------------------------------------------------
# type checking of JSON values against annotations


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if origin in (list, tuple):
        return "a list"
    if origin in (dict, Mapping):
        return "an object"
    if dataclasses.is_dataclass(tp):
        return f"an object ({tp.__name__})"
    return {int: "an integer", float: "a number", str: "a string", bool: "true/false"}.get(tp, str(tp))


def _convert(tp: Any, value: Any, where: str) -> Any:
    """``value`` (parsed JSON) as annotation ``tp`` says, or DocumentError naming ``where``."""
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, where)
            except DocumentError as err:
                errors.append(err)
        raise DocumentError(f"{where}: {value!r:.80} is not {_type_name(tp)}")
    if tp is type(None):
        if value is None:
            return None
        raise DocumentError(f"{where}: expected null, got {value!r:.80}")
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif origin in (list, tuple):
        if isinstance(value, list):
            (item,) = typing.get_args(tp)[:1] or (Any,)
            return [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    elif origin in (dict, Mapping) or tp in (dict, Mapping):
        if isinstance(value, dict):
            args = typing.get_args(tp)
            vt = args[1] if len(args) == 2 else Any
            return {str(k): _convert(vt, v, f"{where}.{k}") for k, v in value.items()}
    elif dataclasses.is_dataclass(tp):
        if isinstance(value, dict):
            return from_json(tp, value, where)
    else:  # pragma: no cover - an annotation this module does not know
        return value
    raise DocumentError(f"{where}: {value!r:.80} is not {_type_name(tp)}")


def from_json(cls: type, data: Mapping[str, Any], where: str, *, strict: bool = True) -> Any:
    """A dataclass instance from parsed JSON, every known field type-checked.

    Unknown keys are ignored (newer writers may add fields; the ``format`` tag says
    when the meaning of known ones changed).  ``strict=False`` drops a field with a
    wrong type (it becomes its default) and records the problem in ``problems``
    instead of raising: for untrusted documents.
    """
    if not isinstance(data, Mapping):
        raise DocumentError(f"{where}: expected a JSON object, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    problems: list[str] = []
    for f in dataclasses.fields(cls):
        if f.name not in data or not f.init:
            continue
        try:
            kwargs[f.name] = _convert(hints[f.name], data[f.name], f"{where}: {f.name}")
        except DocumentError as err:
            if strict:
                raise
            problems.append(str(err))
    missing = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in kwargs
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise DocumentError(f"{where}: missing field {missing[0]!r}")
    obj = cls(**kwargs)
    if problems and hasattr(obj, "problems"):
        obj.problems.extend(problems)
    return obj


def to_json(obj: Any) -> Any:
    """A document (or any nested dataclass) as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_json(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_json(v) for k, v in obj.items()}
    return obj


class Document:
    """Base of the run-directory documents: ``FORMAT`` tag, reading (checked) and writing (atomic)."""

    FORMAT: ClassVar[str]
    #: older tags this reader understands (same meaning of every field it reads)
    ACCEPTS: ClassVar[tuple[str, ...]] = ()

    def to_json(self) -> dict:
        return to_json(self)

    def write(self, path: str | Path) -> Path:
        return write_json(path, self.to_json())

    @classmethod
    def parse(cls, data: Any, where: str) -> "Document":
        """Check the tag, then every field; DocumentError otherwise."""
        if not isinstance(data, Mapping):
            raise DocumentError(f"{where}: expected a JSON object, got {type(data).__name__}")
        tag = data.get("format")
        if tag != cls.FORMAT and tag not in cls.ACCEPTS:
            understood = ", ".join(repr(t) for t in (cls.FORMAT, *cls.ACCEPTS))
            raise DocumentError(f"{where}: format {tag!r} is not understood (this harness reads {understood})")
        return from_json(cls, {**data, "format": cls.FORMAT}, where)

    @classmethod
    def load(cls, path: str | Path) -> "Document":
        """Read and check a document file; DocumentError (a ConfigError) naming the file otherwise."""
        data, problem = read_json_bounded(path)
        if problem is not None:
            raise DocumentError(f"{path}: {problem.split(': ', 1)[-1]}")
        return cls.parse(data, str(path))
