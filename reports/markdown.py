"""Markdown summary of a campaign for CI job pages (``summary.md``)."""

from __future__ import annotations

import os
from typing import Any

from reports.campaign import Campaign, load_campaign
from reports.paper import label
from reports.tables import format_cell, paper_value

__all__ = ["markdown_summary"]


def markdown_summary(results: Campaign | dict | str | os.PathLike) -> str:
    """A Markdown page: verdict counts and one line per run (ours vs. paper).

    ``results`` is a campaign results dict (as in the results JSON), a path to
    that JSON, or a loaded :class:`~reports.campaign.Campaign`.
    """
    campaign = results if isinstance(results, Campaign) else load_campaign(results)
    rows = campaign.rows
    n_pass = sum(1 for r in rows if r.data.get("passed") is True)
    n_fail = sum(1 for r in rows if r.data.get("passed") is False)
    lines = [f"## HIL campaign `{campaign.name}`", "",
             f"**{len(rows)} runs: {n_pass} passed, {n_fail} failed**", "",
             "| condition | controller | max err (N) ours / paper | mean err (N) ours / paper "
             "| max red. (%) ours / paper | mean red. (%) ours / paper | verdict |",
             "|---|---|---|---|---|---|---|"]

    def pair(r, ix: str) -> str:
        return f"{format_cell(r.get(ix))} / {format_cell(paper_value(r, r.condition, r.controller, ix))}"

    for r in rows:
        passed = r.data.get("passed")
        verdict = "pass" if passed is True else "**FAIL**" if passed is False else "-"
        if r.result is not None and r.result.get("ok") is False:
            verdict += f" (run: {r.result.get('reason')})"
        cells: list[Any] = [r.condition, label(r.controller), pair(r, "max_force_error_N"),
                            pair(r, "mean_force_error_N"), pair(r, "max_reduction_pct"),
                            pair(r, "mean_reduction_pct"), verdict]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    failed = [r for r in rows if r.data.get("passed") is False]
    if failed:
        lines += ["", "Failed runs:"]
        lines += [f"- {r.condition}/{r.controller}: `{r.run_dir}`" for r in failed]
    return "\n".join(lines) + "\n"
