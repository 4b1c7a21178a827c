"""Mutant: no saturation -- the output stage wraps around instead of clamping.

What is broken: the PID loops do not clamp their outputs at +-10 V, and the
command goes through a 16-bit fixed-point output stage that overflows: a command
of 10.5 V comes out as -9.5 V (two's complement wrap instead of a clamp).  The
integrators run without a limit too.  What a rig would show: whenever a loop
asks for more than the actuator can give, the actuator jumps to the opposite
limit -- a bang against the pump or valve stops and a pressure spike.  No paper
condition asks for more than +-10 V, so there it behaves exactly as the reference;
the saturation conditions (``sat-*`` in conditions.toml) do, and kill it.
"""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the mutants' shared module

from _mutant import MutantFirmware, main

from hil_shared.protocol import command_limit_V

#: the output register spans the command limit (the DBC's CommandLimit, +-10 V)
U_MAX_V = command_limit_V()


def wrap(u_V: float) -> float:
    """``u_V`` through a signed fixed-point register spanning [-10 V, 10 V): overflow wraps around."""
    return (u_V + U_MAX_V) % (2.0 * U_MAX_V) - U_MAX_V


class WrappedCommands(MutantFirmware):
    bug = "no clamp at +-10 V; the fixed-point output wraps around"

    def __init__(self, period_s):
        super().__init__(period_s)
        ctrl = self.reference.controller
        for loop in (ctrl.pid_force, ctrl.pid_p1, ctrl.pid_p2):
            loop.u_max = math.inf  # the PID's clamp (and so its anti-windup) is gone

    def commands(self, w, cmd):
        return tuple(wrap(u) for u in cmd)


if __name__ == "__main__":
    sys.exit(main(WrappedCommands, __doc__))
