"""``hil campaign FILE.toml`` (your own matrix) and ``hil campaign paper`` (the paper's experiments).

A campaign file (``docs/campaigns.md``) names firmware, conditions, seeds, plant
variants, fault schedules, mode and limits; its options are
:class:`~hil.campaign.runner.FileCampaignSettings` (``--plan``, ``--baseline``,
``--junit`` ...).  ``paper`` is the paper campaign, whose options are
:class:`~hil.campaign.paper.CampaignSettings` (the run options among them are the
run's own declarations).  Arguments after ``--`` are appended to every external
firmware's command.  The last line printed states the campaign's outcome and why.
"""

from __future__ import annotations

import argparse

from hil_shared import settings
from hil_shared.errors import ConfigError


def configure(p: argparse.ArgumentParser) -> None:
    from hil.campaign.paper import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings

    p.add_argument("campaign", metavar="FILE.toml|paper",
                   help="a campaign file (docs/campaigns.md), or paper: the paper's conditions x controllers; "
                        "arguments after -- are appended to every external firmware's command")
    p.add_argument("--quiet", "-q", action="store_true", help="no per-run progress lines")
    settings.add_arguments(p, CampaignSettings, title="paper campaign (hil campaign paper)")
    shared = {s.name for s in settings.settings_of(CampaignSettings)}
    settings.add_arguments(p, FileCampaignSettings, exclude=shared, title="campaign file (hil campaign FILE)")


def _paper_only(args: argparse.Namespace) -> list[str]:
    """Flags of ``hil campaign paper`` that a campaign file states itself (given with a file: an error)."""
    from hil.campaign.paper import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings

    mine = {s.name for s in settings.settings_of(FileCampaignSettings)}
    given = []
    for s in settings.settings_of(CampaignSettings):
        names = [s.name] if s.kind != "group" else [a for a in vars(args) if a.startswith(s.name + "_")]
        for n in names:
            if hasattr(args, n) and n not in mine and not n.startswith("bus_"):
                given.append("--" + n.replace("_", "-"))
    return given


def run(args: argparse.Namespace) -> int:
    if args.campaign == "paper":
        from hil.campaign.paper import CampaignSettings, run_paper_campaign
        from hil.campaign.runner import FileCampaignSettings

        file_only = [s.name for s in settings.settings_of(FileCampaignSettings)
                     if hasattr(args, s.name) and s.name not in {x.name for x in settings.settings_of(CampaignSettings)}]
        if file_only or args.firmware_args:
            raise ConfigError(f"hil campaign paper: {', '.join('--' + n.replace('_', '-') for n in file_only) or '--'}"
                              f" belong(s) to campaign files (hil campaign FILE.toml)")
        cs = settings.load(CampaignSettings, args=args, where="hil campaign")
        result = run_paper_campaign(cs, progress=not args.quiet)
        return result.exit_code(ignore_thresholds=cs.ignore_thresholds)
    from hil.campaign.runner import FileCampaignSettings, plan, run_campaign_file

    bad = _paper_only(args)
    if bad:
        raise ConfigError(f"hil campaign {args.campaign}: {', '.join(bad)} belong(s) to hil campaign paper; a "
                          f"campaign file states its own matrix, mode and limits (docs/campaigns.md)")
    cs = settings.load(FileCampaignSettings, args=args, where="hil campaign",
                       overrides={"dut_args": list(args.firmware_args)} if args.firmware_args else None)
    if cs.plan:
        print(plan(args.campaign, cs))
        return 0
    return run_campaign_file(args.campaign, cs, progress=not args.quiet).exit_code
