"""Markdown summary of a campaign for CI job pages (``summary.md``)."""

from __future__ import annotations

import os
from typing import Any

from hil_reports.campaign_table import Campaign, load_campaign
from hil_reports.paper import label
from hil_reports.tables import cell_verdict, format_cell, ours_name, paper_value

__all__ = ["markdown_summary"]


def markdown_summary(results: Campaign | dict | str | os.PathLike) -> str:
    """A Markdown page: verdict counts and one line per run (ours vs. paper).

    ``results`` is a campaign results dict (as in the results JSON), a path to
    that JSON, or a loaded :class:`~hil_reports.campaign.Campaign`.
    """
    campaign = results if isinstance(results, Campaign) else load_campaign(results)
    rows = campaign.rows
    verdict = campaign.meta.get("verdict") or {}
    verdict_line = verdict.get("line", "no verdict in the results file")
    conformance = (verdict.get("conformance") or {}).get("line")
    lines = [f"## HIL campaign `{campaign.name}`", "", f"**{verdict_line}**", ""]
    if conformance:
        lines += [f"**{conformance}**", ""]
    lines += ["| condition | controller | DUT | fw version | run | max err (N) ours / paper "
              "| mean err (N) ours / paper | max red. (%) ours / paper | mean red. (%) ours / paper | cell |",
              "|---|---|---|---|---|---|---|---|---|---|"]

    def pair(r, ix: str) -> str:
        return f"{format_cell(r.get(ours_name(ix)))} / {format_cell(paper_value(r, r.condition, r.controller, ix))}"

    for r in rows:
        cell = cell_verdict(r.data)
        cell = f"**{cell}**" if cell.startswith("FAIL") else cell
        outcome = str(r.data.get("outcome", "-"))
        run = outcome if outcome == "pass" else f"**{outcome}**: {r.data.get('reason')}"
        dut = f"`{r.data['dut']}`" if r.data.get("dut") else "-"
        cells: list[Any] = [r.condition, label(r.controller), dut, r.data.get("firmware_version") or "-", run,
                            pair(r, "max_force_error_N"),
                            pair(r, "mean_force_error_N"), pair(r, "max_reduction_pct"),
                            pair(r, "mean_reduction_pct"), cell]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    bad = [r for r in rows if r.data.get("passed") is False or r.data.get("outcome") in ("fail", "error")]
    if bad:
        lines += ["", "Runs that did not pass:"]
        lines += [f"- {r.condition}/{r.controller}: {r.data.get('outcome')}, `{r.run_dir}`" for r in bad]
    return "\n".join(lines) + "\n"
