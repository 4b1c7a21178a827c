"""The ``hil`` command line: one module per subcommand, found in :data:`SUBCOMMANDS`.

Each module has ``HELP`` (one line), ``configure(parser)`` (adds its arguments)
and ``run(args) -> int`` (the exit status).  Modules are imported only when their
subcommand runs, so ``hil run`` never pays for the reports.  Adding a subcommand is
adding a module and a line here.  Exit statuses are the same for every subcommand
(:data:`hil.verdict.EXIT_CODES_HELP`).

``--`` ends the harness's options: the rest of the line is passed to the firmware,
appended to ``--dut-cmd`` (``hil run``, ``hil campaign``), handed to a ``--dut-lib``
firmware as its ``fw_config.argv[1:]`` (``hil run``, ``hil rerun``), to every external
firmware of a campaign file (``hil campaign FILE``) or, on ``hil rerun``, to the new or
the recorded firmware (:func:`split_firmware_args`; docs/dut.md, docs/c_dut_kit.md).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from hil import __version__
from hil_shared.errors import ConfigError, HilError
from hil.verdict import EXIT_CODES_HELP, EXIT_CONFIG, EXIT_ERROR, EXIT_INTERRUPTED

#: subcommands whose firmware takes the arguments after ``--``
FIRMWARE_ARGS_COMMANDS = ("run", "campaign", "rerun")
FIRMWARE_ARGS_HELP = ("-- ARG ...: everything after -- is passed to the firmware, appended to --dut-cmd or "
                      "given to a --dut-lib firmware as fw_config.argv[1:] (hil rerun: to the new or the "
                      "recorded firmware)")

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
        description = text if name not in FIRMWARE_ARGS_COMMANDS else f"{text}. {FIRMWARE_ARGS_HELP}"
        sp = sub.add_parser(name, help=text, description=description, epilog=EXIT_CODES_HELP)
        if only is None or only == name:
            _module(name).configure(sp)
    return parser


def split_firmware_args(argv: Sequence[str]) -> tuple[list[str], list[str] | None]:
    """``(harness argv, firmware args)``: the line split at its first ``--`` (None: there was none)."""
    argv = list(argv)
    if "--" not in argv:
        return argv, None
    i = argv.index("--")
    return argv[:i], argv[i + 1:]


def apply_firmware_args(args: argparse.Namespace, firmware_args: list[str] | None) -> None:
    """Append the arguments after ``--`` to ``--dut-cmd``; ConfigError where there is no firmware to take them."""
    args.firmware_args = firmware_args
    if firmware_args is None:
        return
    if args.command not in FIRMWARE_ARGS_COMMANDS:
        raise ConfigError(f"hil {args.command} runs no firmware: nothing takes the arguments after -- "
                          f"({' '.join(firmware_args) or 'none'})")
    if getattr(args, "dut_cmd", None):
        args.dut_cmd = [*args.dut_cmd, *firmware_args]
        args.firmware_args = None  # taken
    elif getattr(args, "dut_lib", None):
        args.dut_lib_args = list(firmware_args)  # DutChoice.dut_lib_args: the library's fw_config.argv[1:]
        args.firmware_args = None  # taken
    elif args.command == "campaign" and getattr(args, "campaign", "paper") != "paper":
        return  # a campaign file appends them to each of its external firmware's commands itself
    elif args.command != "rerun":  # rerun appends them to the recorded firmware's command itself
        raise ConfigError(f"the arguments after -- ({' '.join(firmware_args) or 'none'}) are for your firmware: "
                          f"name it with --dut-cmd or --dut-lib, e.g. hil {args.command} ... --dut-cmd ./my_fw -- "
                          f"{' '.join(firmware_args)}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hil`` console script; returns the exit status."""
    if argv is None:
        from hil.signals import interrupt_on_signals

        interrupt_on_signals()
    argv = list(sys.argv[1:] if argv is None else argv)
    name = next((a for a in argv if not a.startswith("-")), None)
    name = name if name in SUBCOMMANDS else None
    try:
        if name == "emulate" and argv[0] == "emulate":  # its own parser (the emulator process's)
            from plant_emulator.session import main as emulate

            return emulate(argv[1:])
        argv, firmware_args = split_firmware_args(argv)
        args = build_parser(only=name or "__none__").parse_args(argv)
        apply_firmware_args(args, firmware_args)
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
