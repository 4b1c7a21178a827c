"""DUT adapters by name, python-can style: a lazily imported table plus entry points.

Built in: ``process``, ``external`` and ``sharedlib`` (a firmware ``.so`` in the
shared-library host).  A package adds its own adapter by declaring an entry
point in the group ``hil.dut_adapters``::

    [project.entry-points."hil.dut_adapters"]
    jlink = "my_pkg.jlink:JLinkAdapter"

The class must subclass :class:`dut_adapters.launch.base.DutAdapter`.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from hil_shared.errors import ConfigError

from .base import DutAdapter

ENTRY_POINT_GROUP = "hil.dut_adapters"

#: name -> "module:Class", imported only when used
BUILTIN_ADAPTERS: dict[str, str] = {
    "process": "dut_adapters.launch.process:ProcessAdapter",
    "external": "dut_adapters.launch.external:ExternalAdapter",
    "sharedlib": "dut_adapters.launch.sharedlib:SharedLibraryAdapter",
}


def _plugin_adapters() -> dict[str, object]:
    try:
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # a broken plugin must not hide the built-in adapters
        return {}


def adapter_names() -> tuple[str, ...]:
    """Every adapter name known: built-in ones first, then entry points."""
    names = list(BUILTIN_ADAPTERS)
    names += [n for n in sorted(_plugin_adapters()) if n not in BUILTIN_ADAPTERS]
    return tuple(names)


def get_adapter_class(name: str) -> type[DutAdapter]:
    """The adapter class registered as ``name``; ConfigError naming the known ones otherwise."""
    if name in BUILTIN_ADAPTERS:
        module, _, attr = BUILTIN_ADAPTERS[name].partition(":")
        cls = getattr(importlib.import_module(module), attr)
    else:
        ep = _plugin_adapters().get(name)
        if ep is None:
            raise ConfigError(f"unknown DUT adapter {name!r}; known: {', '.join(adapter_names())}")
        try:
            cls = ep.load()
        except Exception as err:
            raise ConfigError(f"DUT adapter {name!r} (entry point {ep.value}) cannot be loaded: {err}") from err
    if not (isinstance(cls, type) and issubclass(cls, DutAdapter)):
        raise ConfigError(f"DUT adapter {name!r} is {cls!r}, not a DutAdapter subclass")
    return cls


def make_adapter(name: str, *args, **kwargs) -> DutAdapter:
    """An instance of adapter ``name``."""
    return get_adapter_class(name)(*args, **kwargs)
