"""``python -m dut_adapters.reference --controller NAME``: the reference DUT process.

The DUT runtime (:mod:`dut_adapters.runtime`) with the reference firmware
(:mod:`.firmware`).  The bus comes from ``HIL_CAN_*``, the control period from
``HIL_PERIOD_S``, the DBC from ``HIL_DBC``, the report path from
``HIL_DUT_REPORT`` (``docs/dut.md``).  Exit codes: 0 plant finished / safe stop /
SIGTERM, 2 configuration error, 3 plant never heard or silent, 4 internal error.
"""

from __future__ import annotations

import sys

from dut_adapters.runtime.loop import main as runtime_main
from hil_shared import settings

from .options import ReferenceOptions


def _add_arguments(parser) -> None:
    settings.add_arguments(parser, ReferenceOptions, title="reference firmware")


def _make_firmware(args, runtime_options):
    from .firmware import ReferenceFirmware

    options = settings.load(ReferenceOptions, args=args, use_env=False, where="reference DUT options")
    return ReferenceFirmware(options, runtime_options.period_s)


def main(argv: list[str] | None = None, environ=None) -> int:
    return runtime_main("python -m dut_adapters.reference", "The reference DUT: the paper's controllers behind "
                        "the run protocol.", _add_arguments, _make_firmware, argv, environ)


if __name__ == "__main__":
    sys.exit(main())
