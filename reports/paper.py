"""The paper's reported results (``paper_results.json``), for reports and campaigns.

``entries``: one per condition x controller with the paper's max / mean force
error (N) and reductions against PID (%) where the paper gives them (``null``
where it does not).  ``claims``: the paper's statements over groups of conditions
(e.g. "max-error reduction > 49 % over all Table 1 conditions").
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

PAPER_RESULTS_PATH = Path(__file__).with_name("paper_results.json")

#: the paper's controller labels
CONTROLLER_LABELS = {"pid": "PID", "pt": "PT.", "vl": "VL.", "pl": "PL.", "vlpl": "VL+PL", "fl": "F+L"}

INDEXES = ("max_force_error_N", "mean_force_error_N", "max_reduction_pct", "mean_reduction_pct")


@lru_cache(maxsize=1)
def load_paper_results() -> dict:
    """The whole ``paper_results.json`` document."""
    return json.loads(PAPER_RESULTS_PATH.read_text())


def paper_entry(condition: str, controller: str) -> dict | None:
    """The paper's numbers for one condition and controller, or None if it reports none."""
    for e in load_paper_results()["entries"]:
        if e["condition"] == condition and e["controller"] == controller:
            return e
    return None


def label(controller: str) -> str:
    """The paper's label of a controller id (``vlpl`` -> ``VL+PL``)."""
    return CONTROLLER_LABELS.get(controller, controller)
