"""Modules imported at first use, so a process that never needs them starts without paying for them."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_module"]


def lazy_module(name: str) -> ModuleType:
    """``name`` as a module object whose import runs at the first attribute access.

    Already imported: the module itself.  Otherwise the standard library's
    :class:`importlib.util.LazyLoader`: the module is registered in ``sys.modules``
    and executed when first touched, so behaviour is that of a plain import, later.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)  # imports the parent package (cheap for scipy), not the module
    if spec is None or spec.loader is None:
        raise ImportError(f"no module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
