"""A deliberately wrong reference DUT, for showing that the campaign's thresholds can fail.

    python test_campaigns/wrong_dut.py --sign-error G_xc3 --controller pl [reference DUT options]

It is the reference DUT process (``python -m dut_adapters.reference``) with its
``--sign-error COMPENSATOR`` / ``--comp-gain COMPENSATOR=GAIN`` options, which
build the controller with ``make_controller(..., sign_error=[...],
comp_gain={...})`` (the control laws' own hook for deliberate errors).  It
runs as a user's firmware would, through ``--dut-cmd`` / ``RunSpec.dut_cmd``,
and speaks the same protocol.  This file is a plain pass-through, kept so the
campaign's ``--dut-cmd`` lines stay short and name what they run.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from dut_adapters.reference import __main__ as reference

    return reference.main(sys.argv[1:] if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
