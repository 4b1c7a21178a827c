"""``hil run``: one condition against one DUT, judged against the condition's limits.

Every flag is a declared setting (``docs/settings.md``): the run's
(:class:`~hil_shared.run_settings.RunSettings`), the DUT choice
(:class:`~hil.spec.DutChoice`) and the reference DUT's nominal parameters
(:class:`~dut_adapters.reference.options.ReferenceOptions`).  Prints the summary
with every measurement and its limit, then one line with the outcome.
"""

from __future__ import annotations

import argparse
import json
import sys

from hil_shared import settings
from hil_shared.errors import ConfigError
from hil_shared.run_settings import RunSettings

REFERENCE_FLAGS = ("nominal", "nominal_set")
#: options of a campaign file that a single run takes too (declared once, in FileCampaignSettings)
JUDGING_FLAGS = ("baseline", "baseline_limit", "junit")


def configure(p: argparse.ArgumentParser) -> None:
    from dut_adapters.reference.options import ReferenceOptions
    from hil.spec import DutChoice

    settings.add_arguments(p, RunSettings, scope="harness", title="run")
    settings.add_arguments(p, ReferenceOptions, only=REFERENCE_FLAGS, title="reference DUT")
    from hil.campaign.runner import FileCampaignSettings

    settings.add_arguments(p, FileCampaignSettings, only=JUDGING_FLAGS, title="judging")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.add_argument("--json", action="store_true", help="print result.json instead of the summary")
    settings.add_arguments(p, DutChoice, title="DUT (give one of --controller, --dut-cmd, --dut-lib, --external; "
                           "default: the reference PID)")
    from hil.live_view import ViewSettings

    settings.add_arguments(p, ViewSettings, title="live view (rerun)")


def request_from_args(args: argparse.Namespace):
    """The :class:`~hil.spec.RunRequest` a parsed ``hil run`` asks for."""
    from dut_adapters.reference.options import ReferenceOptions
    from hil.spec import DutChoice, RunRequest

    s = settings.load(RunSettings, args=args, where="hil run")
    dut = settings.load(DutChoice, args=args, use_env=False, where="hil run")
    ref_values = settings.values_from_args(ReferenceOptions, args)
    if dut.controller:
        ref_values["controller"] = dut.controller
    return RunRequest(settings=s, dut=dut, reference=ReferenceOptions(**ref_values))


def run(args: argparse.Namespace) -> int:
    from hil.result import summary_table, verdict_line
    from hil.runner import run as run_one

    from hil.campaign.runner import FileCampaignSettings
    from hil.live_view import LiveView, ViewSettings

    view = settings.load(ViewSettings, args=args, use_env=False, where="hil run")
    if view.connect and not view.view:
        raise ConfigError("hil run: --connect streams the live view: give --view with it")
    watch = (lambda run_dir: LiveView(run_dir, view.connect)) if view.view else None
    judging = settings.load(FileCampaignSettings, args=args, use_env=False, where="hil run")
    baseline = limits = None
    if judging.baseline:  # refused before the run starts when it cannot be read
        from hil.campaign.baseline import DEFAULT_RELATIVE, load_baseline, relative_limits

        baseline = load_baseline(judging.baseline)
        limits = relative_limits(judging.baseline_limit or DEFAULT_RELATIVE)
    elif judging.baseline_limit:
        raise ConfigError("hil run: --baseline-limit needs --baseline RUN_DIR")
    res = run_one(request_from_args(args), progress=not args.quiet, watch=watch)
    if baseline is not None:
        from hil.campaign.baseline import judge_run

        res = judge_run(res, baseline, limits)
    if judging.junit:
        from hil.junit import run_case, write_junit

        write_junit(judging.junit, f"hil run {res.condition}", [run_case(res)])
    if args.json:
        print(json.dumps(res.to_json(), indent=2))
    else:
        print(summary_table(res))
        print(f"run directory: {res.run_dir}")
    print(verdict_line(res), file=sys.stdout if res.outcome == "pass" else sys.stderr)
    return res.exit_code
