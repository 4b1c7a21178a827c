"""``hil campaign paper``: the paper's conditions x the reference controllers, judged against the paper.

Options are :class:`~hil.campaign.paper.CampaignSettings` (the run options
among them are the run's own declarations, so ``--bus-interface`` etc. work as in
``hil run``).  The last line printed states the campaign's outcome and why.
"""

from __future__ import annotations

import argparse

from hil_shared import settings


def configure(p: argparse.ArgumentParser) -> None:
    from hil.campaign.paper import CampaignSettings

    p.add_argument("campaign", choices=("paper",), help="which campaign (paper: the paper's conditions)")
    p.add_argument("--quiet", "-q", action="store_true", help="no per-run progress lines")
    settings.add_arguments(p, CampaignSettings)


def run(args: argparse.Namespace) -> int:
    from hil.campaign.paper import CampaignSettings, run_paper_campaign

    cs = settings.load(CampaignSettings, args=args, where="hil campaign")
    result = run_paper_campaign(cs, progress=not args.quiet)
    return result.exit_code(ignore_thresholds=cs.ignore_thresholds)
