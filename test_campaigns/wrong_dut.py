"""A deliberately wrong reference DUT, for showing that the campaign's thresholds can fail.

    python test_campaigns/wrong_dut.py --sign-error G_xc3 --controller pl [reference DUT options]

It is the reference DUT process (``python -m dut_adapters.reference``) whose
controller is built with ``make_controller(..., sign_error=[...], comp_gain={...})``
(the control laws' own hook for deliberate errors: it flips the sign of, or
scales, the named compensators).  It runs as a user's firmware would, through
``--dut-cmd`` / ``RunSpec.dut_cmd``, and speaks the same protocol.

If the reference DUT's own command line ever grows ``--sign-error`` /
``--comp-gain``, this wrapper passes them through instead of wrapping.
"""

from __future__ import annotations

import argparse
import sys


def _parse(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--sign-error", action="append", default=[], metavar="COMPENSATOR")
    p.add_argument("--comp-gain", action="append", default=[], metavar="COMPENSATOR=GAIN")
    return p.parse_known_args(argv)


def main(argv: list[str] | None = None) -> int:
    known, rest = _parse(argv)
    from dut_adapters.reference import __main__ as reference
    from dut_adapters.reference import control

    if "--sign-error" in reference._parser().format_help():  # native support: just pass through
        extra = [a for s in known.sign_error for a in ("--sign-error", s)]
        extra += [a for g in known.comp_gain for a in ("--comp-gain", g)]
        return reference.main(rest + extra)
    gains = {}
    for item in known.comp_gain:
        name, _, value = item.partition("=")
        gains[name] = float(value)
    original = control.make_controller

    def wrong_controller(name, nominal, period_s, **kwargs):
        kwargs.setdefault("sign_error", known.sign_error or None)
        kwargs.setdefault("comp_gain", gains or None)
        return original(name, nominal, period_s, **kwargs)

    control.make_controller = wrong_controller  # reference.build() imports it from the module at call time
    return reference.main(rest)


if __name__ == "__main__":
    sys.exit(main())
