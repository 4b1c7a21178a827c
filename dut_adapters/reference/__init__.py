"""The bundled reference DUT: the paper's controllers behind the run protocol.

Run it as a process (``python -m dut_adapters.reference --controller pid``);
the harness starts it through :class:`dut_adapters.process.ProcessAdapter`
exactly as it would start real firmware (:func:`reference_argv`).

* :mod:`.dut` -- the protocol shell (receive loop, heartbeat, step answers, frame counts, report);
* :mod:`.calibration` -- the DUT's own sensor calibration (voltages to SI);
* :mod:`.filters` -- the 2nd-order Butterworth pressure filter;
* :mod:`.control` -- the pure control laws; :mod:`.nominal` -- their nominal parameters.
"""

from __future__ import annotations

import sys
from typing import Mapping


def reference_argv(controller: str, nominal_file: str | None = None,
                   nominal_overrides: Mapping[str, float] | None = None,
                   extra_args: tuple[str, ...] = ()) -> list[str]:
    """The argv that starts the reference DUT with ``controller`` (for a ProcessAdapter)."""
    argv = [sys.executable, "-m", "dut_adapters.reference", "--controller", controller]
    if nominal_file is not None:
        argv += ["--nominal", str(nominal_file)]
    for key, value in (nominal_overrides or {}).items():
        argv += ["--nominal-set", f"{key}={value!r}" if isinstance(value, float) else f"{key}={value}"]
    argv += list(extra_args)
    return argv
