"""The bundled reference DUT: the paper's controllers behind the run protocol.

Run it as a process (``python -m dut_adapters.reference --controller pid``); the
harness starts it through :class:`dut_adapters.launch.process.ProcessAdapter` exactly as
it starts real firmware (:func:`reference_argv`).  It is the generic DUT runtime
(:mod:`dut_adapters.runtime`: protocol, heartbeat, watchdog, report) plus:

* :mod:`.firmware` -- the reference firmware (measurement path + control law);
* :mod:`.measure` -- the measurement path: :mod:`.calibration` (voltages to SI) and
  :mod:`.biquad` (the 2nd-order Butterworth pressure filter);
* :mod:`.control` -- the pure control laws; :mod:`.nominal` -- their nominal parameters;
* :mod:`.options` -- its options, declared once.
"""

from __future__ import annotations

import sys


def reference_argv(options=None, runtime_options=None) -> list[str]:
    """The argv that starts the reference DUT with these options (for a ProcessAdapter).

    ``options``: a :class:`~.options.ReferenceOptions`; ``runtime_options``: a
    :class:`dut_adapters.runtime.RuntimeOptions` (only its non-default values are passed).
    """
    from hil_shared import settings

    from .options import ReferenceOptions

    options = options if options is not None else ReferenceOptions()
    argv = [sys.executable, "-m", "dut_adapters.reference", "--controller", options.controller]
    argv += settings.to_argv(options, exclude=("controller",))
    if runtime_options is not None:
        argv += settings.to_argv(runtime_options)
    return argv
