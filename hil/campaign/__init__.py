"""Campaigns: many runs, one table, one verdict.

* :mod:`.data` -- the campaign file (``paper.toml``: matrix, paper figures, thresholds);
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
