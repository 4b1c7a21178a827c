"""``hil replay SOURCE``: the plant re-driven open loop by a recorded DUT command stream.

SOURCE is a run directory (its request -- condition, seed, faults, parameters -- is
reused, and the commands its DUT sent are answered back step by step by a replay
DUT), or a CAN log with DutCommand frames (``.asc``, ``.blf``, ``.log``, ``.csv``,
``.trc``; then give the condition and settings as for ``hil run``).  In lockstep the
replay of a run directory gives the recorded plant response bit for bit; a
difference means the plant (model, parameters) changed, not the firmware.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from hil_shared import settings
from hil_shared.errors import ConfigError


def configure(p: argparse.ArgumentParser) -> None:
    from hil_shared.run_settings import RunSettings

    p.add_argument("source", metavar="SOURCE", help="a run directory, or a CAN log with DutCommand frames")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.add_argument("--json", action="store_true", help="print result.json instead of the summary")
    settings.add_arguments(p, RunSettings, scope="harness", title="run (for a CAN log; a run directory brings "
                           "its own, these override it)")


def request_for(args: argparse.Namespace):
    from hil.spec import DutChoice, RunRequest
    from hil_shared.recording.canlog import LOG_SUFFIXES, replay_commands
    from hil_shared.run_settings import RunSettings

    src = Path(args.source)
    replay_argv = (sys.executable, "-m", "dut_adapters.launch.doubles", "--replay", str(src.resolve()))
    given = settings.values_from_args(RunSettings, args)
    if src.is_dir() or src.suffix in LOG_SUFFIXES:
        replay_commands(src)  # a source that cannot be replayed is refused before anything starts
    if src.is_dir():
        req = RunRequest.of_run(src)
        s = req.settings.replace(**{k: v for k, v in given.items() if k != "bus"})
        s = s.replace(out=given.get("out") or str(src.resolve().parent))
        return dataclasses.replace(req, settings=s, dut=DutChoice(dut_cmd=replay_argv))
    if src.suffix not in LOG_SUFFIXES:
        raise ConfigError(f"hil replay: {src} is neither a run directory nor a CAN log ({', '.join(LOG_SUFFIXES)})")
    s = settings.load(RunSettings, args=args, where="hil replay")
    if not s.condition:
        raise ConfigError("hil replay: a CAN log carries no condition: give --condition (and the run's settings)")
    return RunRequest(settings=s, dut=DutChoice(dut_cmd=replay_argv))


def run(args: argparse.Namespace) -> int:
    from hil.result import summary_table, verdict_line
    from hil.runner import run as run_one

    res = run_one(request_for(args), progress=not args.quiet)
    print(json.dumps(res.to_json(), indent=2) if args.json else summary_table(res))
    print(f"run directory: {res.run_dir}")
    print(verdict_line(res), file=sys.stdout if res.outcome == "pass" else sys.stderr)
    return res.exit_code
