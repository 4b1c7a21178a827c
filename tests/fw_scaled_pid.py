"""A firmware team's build, as a test stands it in: the reference PID with every gain times ``--gain-scale``.

Run by the harness through its command line like any external firmware
(``python tests/fw_scaled_pid.py --gain-scale 0.7 --fw-version 2.0.0-rc1``), on the
public DUT runtime.  ``--print-version`` prints the version and exits (a campaign
file's ``version_cmd``).  The version goes into its ``dut_report.json``.
"""

from __future__ import annotations

import sys

from dut_adapters.runtime import loop
from dut_adapters.runtime.firmware import Firmware

#: the loops whose PID gains are scaled (the reference controller's nominal keys control.<loop>.kp/ki/kd)
GAIN_NAMES = ("kp", "ki", "kd")


class ScaledPid(Firmware):
    """The reference PID with its gains scaled; ``version`` is this build's."""

    def __init__(self, period_s: float, scale: float, version: str) -> None:
        from dut_adapters.reference.firmware import ReferenceFirmware
        from dut_adapters.reference.nominal import load_nominal_params
        from dut_adapters.reference.options import ReferenceOptions

        nominal = dict(load_nominal_params().values)
        scaled = {k: v * scale for k, v in nominal.items()
                  if k.startswith("control.") and k.rsplit(".", 1)[-1] in GAIN_NAMES}
        self.reference = ReferenceFirmware(ReferenceOptions(controller="pid", nominal_set=scaled), period_s)
        self.name = "scaled-pid"
        self.version = version
        self.scale = scale

    def start(self, period_s: float) -> None:
        self.reference.start(period_s)

    def step(self, w):
        return self.reference.step(w)

    def describe(self) -> dict:
        return {**self.reference.describe(), "name": self.name, "gain_scale": self.scale, "version": self.version}


def _arguments(parser) -> None:
    parser.add_argument("--gain-scale", type=float, default=1.0, help="every PID gain times this")
    parser.add_argument("--fw-version", default="1.0.0", help="the version this build reports")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--print-version" in argv:
        i = argv.index("--fw-version") + 1 if "--fw-version" in argv else -1
        print(argv[i] if i > 0 else "1.0.0")
        return 0
    return loop.main("fw_scaled_pid", __doc__.strip().split("\n\n")[0], _arguments,
                     lambda args, opts: ScaledPid(opts.period_s, args.gain_scale, args.fw_version), argv)


if __name__ == "__main__":
    sys.exit(main())
