"""The ``hil`` command line: one module per subcommand, found in :data:`SUBCOMMANDS`.

Each module has ``HELP`` (one line), ``configure(parser)`` (adds its arguments)
and ``run(args) -> int`` (the exit status); a module with ``TRAILING_ARGS = True``
gets the arguments after ``--`` as ``args.trailing``.  Modules are imported only when their
subcommand runs, so ``hil run`` never pays for the reports.  Adding a subcommand is
adding a module and a line here.  Exit statuses are the same for every subcommand
(:data:`hil.verdict.EXIT_CODES_HELP`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from hil import __version__
from hil_shared.errors import ConfigError, HilError
from hil.verdict import EXIT_CODES_HELP, EXIT_CONFIG, EXIT_ERROR, EXIT_INTERRUPTED

#: subcommand name -> module (under hil.cli) and one line of help
SUBCOMMANDS = {
    "run": ("run", "run one condition against a DUT; writes a run directory and judges it"),
    "campaign": ("campaign", "run a campaign file (firmware x conditions x seeds x plants x faults; --plan, "
                          "--baseline) or the paper campaign (hil campaign paper)"),
    "conditions": ("conditions", "list the known conditions and their limits"),
    "emulate": ("emulate", "run the plant emulator alone (the harness's own child process)"),
    "view": ("view", "open a run's recording in the rerun viewer"),
    "export": ("export", "write a run's CAN frames as a log (asc, blf, candump log, csv, trc)"),
    "replay": ("replay", "re-drive the plant open loop with a recorded DUT command stream (run or CAN log)"),
    "rerun": ("rerun", "run a new DUT against exactly a recorded run's condition, seed, faults, parameters"),
    "report": ("report", "build the HTML report of a run directory, a campaign directory or paper_table.json"),
    "diff": ("diff", "what changed between two runs (or two campaigns): metric deltas, where the force traces "
                     "part, an overlaid rerun file"),
    "trends": ("trends", "metrics over the nights of a history store; flags regressions"),
}


def _module(name: str):
    return importlib.import_module(f"hil.cli.{SUBCOMMANDS[name][0]}")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # usage errors are configuration errors: exit 2 with the message
        self.print_usage(sys.stderr)
        raise ConfigError(message)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``hil`` parser; ``only`` configures just that subcommand (imports only its module)."""
    parser = _Parser(prog="hil", description="PCDS hardware-in-the-loop harness.", epilog=EXIT_CODES_HELP)
    parser.add_argument("--version", action="version", version=f"hil (pcds-hil) {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)
    for name, (_, text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=text, description=text, epilog=EXIT_CODES_HELP)
        if only is None or only == name:
            _module(name).configure(sp)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hil`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    name = name if name in SUBCOMMANDS else None
    try:
        if name == "emulate" and argv[0] == "emulate":  # its own parser (the emulator process's)
            from plant_emulator.session import main as emulate

            return emulate(argv[1:])
        trailing: list[str] = []
        if name and getattr(_module(name), "TRAILING_ARGS", False) and "--" in argv:
            cut = argv.index("--")  # after --: the subcommand's pass-through arguments (its TRAILING_ARGS)
            argv, trailing = argv[:cut], argv[cut + 1:]
        args = build_parser(only=name or "__none__").parse_args(argv)
        args.trailing = trailing
        return int(_module(args.command).run(args) or 0)
    except ConfigError as err:
        print(f"hil {name or ''}: configuration error: {err}".replace("  ", " "), file=sys.stderr)
        return EXIT_CONFIG
    except HilError as err:
        print(f"hil {name or ''}: error: {err}".replace("  ", " "), file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
