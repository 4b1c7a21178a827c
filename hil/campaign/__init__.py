"""Campaigns: many runs, one table, one verdict.

Your own campaign (``hil campaign FILE.toml``, docs/campaigns.md):

* :mod:`.file` -- the campaign file: firmware, conditions, seeds, plants, fault schedules, limits, [baseline];
* :mod:`.matrix` -- the file expanded into cells, and the plan (``--plan``) with its wall-time estimate;
* :mod:`.baseline` -- golden comparisons against the same cell of a baseline (``--baseline DIR``);
* :mod:`.runner` -- running a campaign file (every one, the paper's included): rows, verdict, ``campaign.json``,
  table, report, JUnit, history;
* :mod:`.examples` -- the shipped example (``nightly.toml``).

* :mod:`.engine` -- cells and running them several at a time (every campaign).

The paper campaign (``hil campaign paper``, the shipped campaign file ``paper_campaign.toml``) is run
by :mod:`.runner` like any other; its ``[paper]`` table switches on the paper's judgement:

* :mod:`.data` -- the campaign file's ``[paper]`` and the figures file ``paper.toml`` it names (paper
  figures, bands, the rule for unreported cells);
* :mod:`.paper_options` -- the options of ``hil campaign paper`` (the run options the file leaves open);
* :mod:`.paper_matrix` -- the cells those options select, expanded by :mod:`.matrix`;
* :mod:`.table` -- rows, the campaign's verdict, the printed table, ``paper_table.json``;
* :mod:`.paper` -- the judgement hook: table, report and history of the cells that ran.
"""

from hil.campaign.data import CampaignData, FuzzLimits, Threshold, load_campaign_data
from hil.campaign.engine import CellRun, CellSpec, cell_from_result, default_jobs, run_cells
from hil.campaign.paper import CampaignResult
from hil.campaign.paper_matrix import make_cells
from hil.campaign.paper_options import CampaignSettings
from hil.campaign.runner import run_paper_campaign
from hil.campaign.table import CampaignVerdict, build_rows, format_table, table_document, write_paper_table

__all__ = ["CampaignData", "FuzzLimits", "Threshold", "load_campaign_data", "CellRun", "CellSpec",
           "cell_from_result", "default_jobs", "run_cells", "CampaignResult", "CampaignSettings", "make_cells",
           "run_paper_campaign", "CampaignVerdict", "build_rows", "format_table", "table_document",
           "write_paper_table"]
