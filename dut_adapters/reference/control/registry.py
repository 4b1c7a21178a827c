"""The control laws of the reference firmware, by name: each law is one module that registers itself.

A module in :mod:`dut_adapters.reference.control.laws` calls :func:`register` with a
:class:`ControlLaw` (name, description, whether it is a paper form, and what it adds to
the PID baseline: the paper's compensators in ``features``, ours in ``additions``, or a
``factory`` of its own).  Every module of that package is imported on first use, so a
new law is a new file there; ``make_controller``, the firmware's ``--controller``
choices, the campaigns' strategies and ``docs/controllers.md`` all read this table.

Order: the paper's forms in the order they registered, then ours.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Callable

from hil_shared.errors import ConfigError


@dataclass(frozen=True)
class ControlLaw:
    """One named controller of the reference firmware.

    ``features``: the paper's compensators it adds to the PID baseline (names of
    :data:`.compensators.COMPENSATORS`); ``additions``: ours beyond the paper
    (:data:`.controllers.ADDITION_NAMES`); ``paper_form``: True when it is a controller
    as the paper prints it (only those are held to the paper's numbers); ``extends``: the
    paper form an addition builds on.  ``factory(nominal, period_s, law, **kw)`` builds the
    controller; None builds :class:`.controllers.PcdsController` from ``features`` and
    ``additions``.
    """

    name: str
    description: str
    paper_form: bool
    features: tuple[str, ...] = ()
    additions: tuple[str, ...] = ()
    extends: str | None = None
    factory: Callable | None = None


_LAWS: dict[str, ControlLaw] = {}
_LOADED = False


def register(law: ControlLaw) -> ControlLaw:
    """Add ``law`` to the table; ConfigError if its name is taken or its base is unknown."""
    if law.name in _LAWS and _LAWS[law.name] != law:
        raise ConfigError(f"control law {law.name!r} is registered twice")
    if law.extends is not None and law.extends not in _LAWS:
        raise ConfigError(f"control law {law.name!r} extends {law.extends!r}, which is not registered (yet)")
    _LAWS[law.name] = law
    return law


def _load() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from . import laws

    try:
        for info in sorted(pkgutil.iter_modules(laws.__path__), key=lambda m: m.name):
            importlib.import_module(f"{laws.__name__}.{info.name}")
    except BaseException:
        _LOADED = False
        raise


def control_laws() -> tuple[ControlLaw, ...]:
    """Every registered law: the paper's forms first, then ours, each in registration order."""
    _load()
    laws = tuple(_LAWS.values())
    return tuple(law for law in laws if law.paper_form) + tuple(law for law in laws if not law.paper_form)


def controller_names(paper_form: bool | None = None) -> tuple[str, ...]:
    """The names of the registered laws (only the paper's forms, or only ours, when asked)."""
    return tuple(law.name for law in control_laws() if paper_form is None or law.paper_form == paper_form)


def get_law(name: str) -> ControlLaw:
    """The law registered as ``name``; ConfigError naming the known ones otherwise."""
    _load()
    if name not in _LAWS:
        raise ConfigError(f"unknown controller {name!r}; expected one of {', '.join(controller_names())}")
    return _LAWS[name]
