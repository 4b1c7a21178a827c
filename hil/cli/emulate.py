"""``hil emulate``: the plant emulator alone (its options: ``hil emulate --help``)."""

from __future__ import annotations

import argparse


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("args", nargs=argparse.REMAINDER, help="the emulator's options (see `hil emulate --help`)")


def run(args: argparse.Namespace) -> int:
    from plant_emulator.session import main

    return main(list(args.args))
