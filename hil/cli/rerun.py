"""``hil rerun RUN_DIR [--controller NAME | --dut-cmd ...]``: a new DUT against exactly a recorded run's spec.

Condition (as played), seed, faults, plant parameters and overrides, timeouts and
limits all come from the run's ``run_spec.json``; only the DUT changes (and the
output directory).  For bisecting a regression: last night's run, tonight's firmware.

Only a request the harness itself recorded is run: ``run_spec.json`` must match the
SHA-256 in the run's ``result.json`` (a DUT could have rewritten it while it ran), and
the DUT's command is printed before anything starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from hil_shared import settings


def configure(p: argparse.ArgumentParser) -> None:
    from hil.spec import DutChoice
    from hil_shared.run_settings import RunSettings

    p.add_argument("run_dir", metavar="RUN_DIR", help="the run to repeat")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.add_argument("--json", action="store_true", help="print result.json instead of the summary")
    settings.add_arguments(p, RunSettings, only=("out", "recording_profile"), title="run")
    settings.add_arguments(p, DutChoice, title="the new DUT (default: the recorded run's)")


def run(args: argparse.Namespace) -> int:
    from hil.result import summary_table, verdict_line
    from hil.runner import run as run_one
    from hil.spec import DutChoice, RunRequest

    req = RunRequest.of_run(args.run_dir)
    new_dut = settings.values_from_args(DutChoice, args)
    extra = getattr(args, "firmware_args", None)  # after --, with no new --dut-cmd: for the recorded firmware
    if extra is not None:
        from hil_shared.errors import ConfigError

        if new_dut or not (req.dut.dut_cmd or req.dut.dut_lib):
            raise ConfigError(f"hil rerun: the arguments after -- ({' '.join(extra)}) are for a firmware command "
                              f"or library, and the recorded run's DUT has none (it is "
                              f"{req.dut.label() if not new_dut else 'the new DUT given'}); name it with --dut-cmd "
                              f"or --dut-lib")
        if req.dut.dut_cmd:
            new_dut = {"dut_cmd": (*req.dut.dut_cmd, *extra)}
        else:
            new_dut = {"dut_lib": req.dut.dut_lib, "dut_lib_args": (*req.dut.dut_lib_args, *extra)}
    if new_dut:
        req = dataclasses.replace(req, dut=DutChoice(**new_dut))
        if new_dut.get("controller"):
            req = dataclasses.replace(req, reference=dataclasses.replace(req.reference,
                                                                         controller=new_dut["controller"]))
    out = getattr(args, "out", None) or str(Path(args.run_dir).resolve().parent)
    changes = {"out": out}
    if getattr(args, "recording_profile", None):  # e.g. a lean campaign cell regenerated with every diagnostic
        changes["recording_profile"] = args.recording_profile
    req = dataclasses.replace(req, settings=req.settings.replace(**changes))
    print(f"hil rerun: {args.run_dir}: DUT {req.describe_dut()}", file=sys.stderr, flush=True)
    res = run_one(req, progress=not args.quiet)
    print(json.dumps(res.to_json(), indent=2) if args.json else summary_table(res))
    print(f"run directory: {res.run_dir}")
    print(verdict_line(res), file=sys.stdout if res.outcome == "pass" else sys.stderr)
    return res.exit_code
