"""``hil campaign FILE.toml`` (your own matrix) and ``hil campaign paper`` (the paper's experiments).

A campaign file (``docs/campaigns.md``) names firmware, conditions, seeds, plant
variants, fault schedules, mode and limits; its options are
:class:`~hil.campaign.runner.FileCampaignSettings` (``--plan``, ``--baseline``,
``--junit`` ...).  ``paper`` is the shipped campaign file ``paper_campaign.toml``
(or ``--campaign-file``), whose ``[paper]`` table judges its cells against the
paper's figures (:mod:`hil.campaign.paper`); such a file runs, by the same
campaign-file runner, with the options of
:class:`~hil.campaign.paper_options.CampaignSettings` (the run options among them are
the run's own declarations), and ``--plan`` prints its cells.  Arguments after ``--``
are appended to every external firmware's command.  The last line printed states
the campaign's outcome and why.
"""

from __future__ import annotations

import argparse

from hil_shared import settings
from hil_shared.errors import ConfigError


def configure(p: argparse.ArgumentParser) -> None:
    from hil.campaign.paper_options import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings

    p.add_argument("campaign", metavar="FILE.toml|paper",
                   help="a campaign file (docs/campaigns.md), or paper: the shipped campaign file of the paper's "
                        "conditions x controllers; arguments after -- are appended to every external firmware's "
                        "command")
    p.add_argument("--quiet", "-q", action="store_true", help="no per-run progress lines")
    settings.add_arguments(p, CampaignSettings, title="paper campaign (hil campaign paper)")
    shared = {s.name for s in settings.settings_of(CampaignSettings)}
    settings.add_arguments(p, FileCampaignSettings, exclude=shared, title="campaign file (hil campaign FILE)")


def _given(args: argparse.Namespace, cls: type, besides: type) -> list[str]:
    """Flags given of ``cls`` that ``besides`` does not have (settings groups by their given members)."""
    theirs = {s.name for s in settings.settings_of(besides)}
    given = []
    for s in settings.settings_of(cls):
        names = [s.name] if s.kind != "group" else [a for a in vars(args) if a.startswith(s.name + "_")]
        for n in names:
            if hasattr(args, n) and n not in theirs and not n.startswith("bus_"):
                given.append("--" + n.replace("_", "-"))
    return given


def _judged_against_the_paper(campaign: str) -> bool:
    """``paper``, or a campaign file with a ``[paper]`` table."""
    if campaign == "paper":
        return True
    from hil.campaign.file import load_campaign_file

    return load_campaign_file(campaign).paper is not None


def run(args: argparse.Namespace) -> int:
    from hil.campaign.paper_options import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings, plan, run_campaign_file, run_paper_campaign

    if _judged_against_the_paper(args.campaign):
        file_only = [f for f in _given(args, FileCampaignSettings, CampaignSettings) if f != "--plan"]
        if file_only or args.firmware_args:
            raise ConfigError(f"hil campaign {args.campaign}: {', '.join(file_only) or '--'} belong(s) to campaign "
                              f"files judged by limits and a baseline (hil campaign FILE.toml)")
        if args.campaign != "paper" and hasattr(args, "campaign_file"):
            raise ConfigError(f"hil campaign {args.campaign}: give the campaign file once (here, or as "
                              f"hil campaign paper --campaign-file FILE)")
        over = {"campaign_file": args.campaign} if args.campaign != "paper" else None
        cs = settings.load(CampaignSettings, args=args, where="hil campaign", overrides=over)
        if getattr(args, "plan", False):
            return _paper_plan(args, cs)
        result = run_paper_campaign(cs, progress=not args.quiet)
        return result.exit_code(ignore_thresholds=cs.ignore_thresholds)
    bad = _given(args, CampaignSettings, FileCampaignSettings)
    if bad:
        raise ConfigError(f"hil campaign {args.campaign}: {', '.join(bad)} belong(s) to hil campaign paper; a "
                          f"campaign file states its own matrix, mode and limits (docs/campaigns.md)")
    cs = settings.load(FileCampaignSettings, args=args, where="hil campaign",
                       overrides={"dut_args": list(args.firmware_args)} if args.firmware_args else None)
    if cs.plan:
        print(plan(args.campaign, cs))
        return 0
    return run_campaign_file(args.campaign, cs, progress=not args.quiet).exit_code


def _paper_plan(args: argparse.Namespace, cs) -> int:
    """``hil campaign paper --plan``: the cells of the paper campaign's file, as the file states them."""
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, ENV_CAMPAIGN_FILE
    from hil.campaign.paper_options import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings, plan

    shaping = [f for f in _given(args, CampaignSettings, FileCampaignSettings) if f != "--campaign-file"]
    if shaping:
        raise ConfigError(f"hil campaign {args.campaign} --plan prints the campaign file's cells as it states them; "
                          f"it takes no {', '.join(shaping)}")
    import os

    path = cs.campaign_file or os.environ.get(ENV_CAMPAIGN_FILE) or DEFAULT_CAMPAIGN_FILE
    print(plan(path, FileCampaignSettings(out=cs.out, jobs=cs.jobs, bus=cs.bus)))
    return 0
