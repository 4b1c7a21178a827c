"""Environment variables that look like settings but are none: warned about and recorded, never applied.

Every knob of a run is a declared setting (``docs/settings.md``) and lands in
``run_spec.json``, so ``hil rerun`` repeats it.  The plant and nominal parameters
are changed through the settings ``plant_set`` (``--plant-set KEY=VALUE``) and
``nominal_set`` (``--nominal-set KEY=VALUE``); the ``PCDS_PLANT_*`` / ``PCDS_DUT_*``
environment overrides of earlier versions are gone.  A variable with a prefix of
:data:`UNDECLARED_PREFIXES` in the harness's environment changes nothing, but a
nightly job that sets one believes it does: each run warns on stderr and keeps
them in ``result.json`` (``undeclared_environment`` and a note).
"""

from __future__ import annotations

import os
import sys
from typing import Mapping, TextIO

#: prefixes no declared setting uses: any variable with one is a stray knob
UNDECLARED_PREFIXES = ("PCDS_",)


def undeclared_environment(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The variables of ``environ`` (default: this process's) that look like settings and are none, sorted."""
    environ = os.environ if environ is None else environ
    return {k: environ[k] for k in sorted(environ) if k.startswith(UNDECLARED_PREFIXES)}


def undeclared_note(found: Mapping[str, str]) -> str:
    """One line naming the stray variables and what to use instead."""
    names = ", ".join(f"{k}={v}" for k, v in found.items())
    return (f"undeclared environment variable(s) {names}: not settings of this harness, they change nothing "
            f"(plant and nominal parameters: --plant-set / --nominal-set, recorded in run_spec.json)")


def warn_undeclared(found: Mapping[str, str], stream: TextIO | None = None) -> None:
    if found:
        print(f"hil: warning: {undeclared_note(found)}", file=stream if stream is not None else sys.stderr)
