"""The options of ``hil campaign paper``: the run options a ``[paper]`` campaign file leaves to the command line.

A campaign file judged against the paper (``paper_campaign.toml``) states its
conditions and firmware only; the mode, duration, seed, plant, limits and the
rest come from these options, set on every cell (:func:`hil.campaign.paper_matrix.paper_cells`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from dut_adapters.reference.options import ReferenceOptions
from hil.campaign.executors import ExecutorSettings
from hil.history import TrendsSettings
from hil.spec import DutChoice
from hil_shared import settings
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting

H = ("harness",)


@dataclass(frozen=True)
class CampaignSettings:
    """Every option of ``hil campaign paper`` (run options borrowed from the run's own declarations)."""

    out: str = borrow(RunSettings, "out", scopes=H, default="hil-campaign")
    conditions: tuple = setting((), "condition ids (comma-separated or repeated; default: the campaign file's)",
                                kind="list", metavar="ID,ID", scopes=H)
    controllers: tuple = setting((), "controllers (comma-separated or repeated; default: the campaign file's); "
                                 "the baseline always runs", kind="list", metavar="NAME,NAME", scopes=H)
    conditions_file: tuple = borrow(RunSettings, "conditions_file", scopes=H)
    mode: str = borrow(RunSettings, "mode", scopes=H)
    duration_s: float | None = borrow(RunSettings, "duration_s", scopes=H)
    seed: int | None = borrow(RunSettings, "seed", scopes=H)
    plant_set: Mapping[str, Any] = borrow(RunSettings, "plant_set", scopes=H)
    limit: tuple = borrow(RunSettings, "limit", scopes=H)
    record: bool = borrow(RunSettings, "record", scopes=H)
    #: None: lean in lockstep (every cell is regenerated bit for bit by ``hil rerun``), full in realtime
    recording_profile: str | None = borrow(RunSettings, "recording_profile", scopes=H, default=None)
    bus: Any = borrow(RunSettings, "bus", scopes=H)
    nominal_set: Mapping[str, Any] = borrow(ReferenceOptions, "nominal_set", scopes=H)
    jobs: int | None = setting(None, "runs at a time (default: 2 in lockstep on 2+ cores, 1 in realtime)",
                               type=int, min=1, max=256, scopes=H)
    campaign_file: str | None = setting(None, "the paper campaign's file: a campaign file with [paper] (default: "
                                        "$HIL_CAMPAIGN_FILE or the packaged paper_campaign.toml), or an older "
                                        "figures file with its own [matrix]", kind="path", scopes=H)
    report: bool = setting(True, "build the HTML report", type=bool, scopes=H)
    rrd: str = setting("failed", "rerun .rrd files in the report: for runs that did not pass, for all, or none",
                       type=str, choices=("failed", "always", "never"), scopes=H)
    ignore_thresholds: bool = setting(False, "exit 0 even when cells miss their bands or the unreported-cell rule "
                                      "(the verdict printed and written stays FAIL; runs that error or miss "
                                      "their limits still count)", type=bool, scopes=H)
    executor: str = borrow(ExecutorSettings, "executor", scopes=H)
    scheduler: str | None = borrow(ExecutorSettings, "scheduler", scopes=H)
    dask_workers: int | None = borrow(ExecutorSettings, "dask_workers", scopes=H)
    dask_transfer: str = borrow(ExecutorSettings, "dask_transfer", scopes=H)
    warm_emulators: bool = borrow(ExecutorSettings, "warm_emulators", scopes=H)
    history: str | None = borrow(TrendsSettings, "history", scopes=H)
    firmware_version: str | None = borrow(DutChoice, "firmware_version", scopes=H)
    dut_cmd: tuple | None = borrow(DutChoice, "dut_cmd", scopes=H)
    variants: int = setting(0, "also run every asserted cell and its baseline on N plant variants drawn from the "
                            "plant file's uncertainty bands (fixed seeds) and table the worst case beside the "
                            "nominal; 0: the nominal plant only", type=int, min=0, max=32, scopes=H)
    variant_seed: int = setting(1, "seed of the plant variants (variant i uses [seed, i])", type=int, min=0,
                                scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "campaign settings")
        ExecutorSettings(executor=self.executor, scheduler=self.scheduler, dask_workers=self.dask_workers,
                         dask_transfer=self.dask_transfer)  # checks the combination
        for name in ("conditions", "controllers"):
            items = tuple(x.strip() for v in getattr(self, name) for x in v.split(",") if x.strip())
            object.__setattr__(self, name, items)
