"""Campaigns: many runs, one table, one verdict.

Your own campaign (``hil campaign FILE.toml``, docs/campaigns.md):

* :mod:`.file` -- the campaign file: firmware, conditions, seeds, plants, fault schedules, limits, [baseline];
* :mod:`.matrix` -- the file expanded into cells, and the plan (``--plan``) with its wall-time estimate;
* :mod:`.baseline` -- golden comparisons against the same cell of a baseline (``--baseline DIR``);
* :mod:`.runner` -- running a campaign file: rows, verdict, ``campaign.json``, table, report, JUnit, history;
* :mod:`.examples` -- the shipped example (``nightly.toml``).

The paper campaign (``hil campaign paper``):

* :mod:`.data` -- its data: the campaign file ``paper_campaign.toml`` (its cells, ``[paper]``) and the
  figures file ``paper.toml`` it names (paper figures, bands, the rule for unreported cells);
* :mod:`.engine` -- cells and running them several at a time;
* :mod:`.table` -- rows, the campaign's verdict, the printed table, ``paper_table.json``;
* :mod:`.paper` -- the paper campaign (``hil campaign paper``).
"""

from hil.campaign.data import CampaignData, FuzzLimits, Threshold, load_campaign_data
from hil.campaign.engine import CellRun, CellSpec, cell_from_result, default_jobs, run_cells
from hil.campaign.paper import CampaignResult, CampaignSettings, make_cells, run_paper_campaign
from hil.campaign.table import CampaignVerdict, build_rows, format_table, table_document, write_paper_table

__all__ = ["CampaignData", "FuzzLimits", "Threshold", "load_campaign_data", "CellRun", "CellSpec",
           "cell_from_result", "default_jobs", "run_cells", "CampaignResult", "CampaignSettings", "make_cells",
           "run_paper_campaign", "CampaignVerdict", "build_rows", "format_table", "table_document",
           "write_paper_table"]
