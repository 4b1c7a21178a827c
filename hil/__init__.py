"""PCDS hardware-in-the-loop harness.

The public API (``docs/api.md``)::

    import hil

    res = hil.run("table1-1", dut="pid", duration_s=3.0)        # a reference controller
    res = hil.run("table1-1", dut=["./build/fw", "--flag"])      # your firmware's argv
    res.outcome, res.reason, res.measurements, res.run_dir
    res = hil.load_run("runs/table1-1-pid-20261216-120000-1")    # read a run back

This package is the top floor: run supervision, verdicts, campaigns, the CLI and
the pytest plugin, the only one that imports ``plant_emulator``, ``dut_adapters`` and
``reports``.  They all stand on :mod:`hil_shared` (protocol, bus, settings,
conditions, limits, run-directory documents, recording format).  The names below are
loaded lazily, so ``import hil`` (and the ``hil`` command's start) stays cheap.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.2.0"

__all__ = ["run", "load_run", "RunResult", "Measurement", "Condition", "RunSettings", "BusConfig", "HilError",
           "ConfigError", "get_condition", "__version__"]

_LAZY = {
    "RunResult": ("hil_shared.documents", "RunResult"),
    "Measurement": ("hil_shared.documents", "Measurement"),
    "Condition": ("hil_shared.conditions", "Condition"),
    "get_condition": ("hil_shared.conditions", "get_condition"),
    "RunSettings": ("hil_shared.run_settings", "RunSettings"),
    "BusConfig": ("hil_shared.bus", "BusConfig"),
    "HilError": ("hil_shared.errors", "HilError"),
    "ConfigError": ("hil_shared.errors", "ConfigError"),
}


def run(condition: Any, dut: Any = "pid", *, progress: bool = False, watch: Any = None,  # noqa: F821
        **settings: Any) -> "RunResult":  # noqa: F821
    """Run one condition against a DUT and judge it; returns the :class:`RunResult` (also in ``result.json``).

    ``condition``: an id (``"table1-1"``, see ``hil conditions``) or a :class:`Condition`.
    ``dut``: a reference controller name, or your DUT's argv (a list, run without a
    shell).  ``settings``: any run setting by its declared name (``duration_s``,
    ``mode``, ``seed``, ``plant_set``, ``limit``, ``out``, ``bus=BusConfig(...)``,
    ``nominal_set``, ...; ``docs/settings.md``).  ``watch``: called with the run
    directory before the run starts, its return value ``close()``d at the end (e.g.
    ``lambda d: hil.live_view.LiveView(d, "rerun+http://127.0.0.1:9876/proxy")``).
    Raises :class:`ConfigError` before anything starts for anything invalid.
    """
    from hil.runner import run as run_request
    from hil.spec import request_from_kwargs

    return run_request(request_from_kwargs(condition, dut, **settings), progress=progress, watch=watch)


def load_run(path: Any) -> "RunResult":  # noqa: F821
    """The :class:`RunResult` of a run directory (or of a ``result.json`` path); ConfigError if unreadable."""
    from pathlib import Path

    from hil_shared.documents import RunResult
    from hil_shared.rundir import RunDir

    p = Path(path)
    return RunResult.load(RunDir(p).result if p.is_dir() else p)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'hil' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
