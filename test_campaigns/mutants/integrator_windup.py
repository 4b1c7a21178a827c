"""Mutant: no anti-windup on the PID integrators.

What is broken: the back-calculation that stops an integrator while its command
is saturated is missing (``control.aw_gain = 0``).  What a rig would show: after
any stretch at a command limit the integrator has run far past what the loop
needs, so the command stays pinned at its limit long after the error has changed
sign: overshoot, a slow swing back, and pressure peaks.  No paper condition
drives a command to its limit, so there it behaves exactly as the reference;
the saturation conditions (``sat-*`` in conditions.toml) do, and kill it.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the mutants' shared module

from _mutant import MutantFirmware, main


class IntegratorWindup(MutantFirmware):
    bug = "anti-windup back-calculation off (control.aw_gain = 0)"

    def nominal_overrides(self, nominal):
        return {"control.aw_gain": 0.0}


if __name__ == "__main__":
    sys.exit(main(IntegratorWindup, __doc__))
