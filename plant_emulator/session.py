"""The plant emulator process: one run from a spec to ``emulator.json``.

The names the harness, ``hil emulate`` and a warm emulator worker import, kept here:
:func:`prepare` and :func:`run` (:mod:`plant_emulator.assembly`), :func:`main` and its
parser (:mod:`plant_emulator.cli`), :func:`summarize` (:mod:`plant_emulator.summary`).
"""

from __future__ import annotations

from plant_emulator.assembly import (EXIT_CONFIG, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, Prepared,
                                     prepare, run, spec_from_settings)
from plant_emulator.cli import PROG, build_parser, main, parse
from plant_emulator.summary import COMMAND_LIMIT_V, COMMAND_RESOLUTION_V, summarize

__all__ = ["main", "prepare", "run", "spec_from_settings", "Prepared", "summarize", "build_parser", "parse", "PROG",
           "COMMAND_LIMIT_V", "COMMAND_RESOLUTION_V", "EXIT_OK", "EXIT_CONFIG", "EXIT_FAILED", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED"]
