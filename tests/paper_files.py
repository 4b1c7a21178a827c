"""Campaign files judged against the paper, small enough for a test: a few conditions, a few controllers."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence


def paper_file_text(conditions: Sequence[str], firmware: Mapping[str, Sequence[str] | None],
                    name: str = "mine") -> str:
    """A ``[paper]`` campaign file naming the shipped figures file, ``pid`` the baseline; ``firmware`` maps
    each controller id to the conditions it runs on (None: every one)."""
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE

    figures = DEFAULT_CAMPAIGN_FILE.parent / "paper.toml"
    lines = ["version = 1", f'name = "{name}"', f"conditions = {list(conditions)!r}".replace("'", '"'),
             "[paper]", f'figures = "{figures}"', 'baseline = "pid"']
    for ctrl, conds in firmware.items():
        lines += ["[[firmware]]", f'name = "{ctrl}"', f'controller = "{ctrl}"']
        if conds is not None:
            lines.append(f"conditions = {list(conds)!r}".replace("'", '"'))
    return "\n".join(lines) + "\n"


def write_paper_file(folder: Path, conditions: Sequence[str], firmware: Mapping[str, Sequence[str] | None],
                     name: str = "mine") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(paper_file_text(conditions, firmware, name))
    return path
