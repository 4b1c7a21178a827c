"""Wall time of the paper campaign on the local executor and on a Dask LocalCluster (a measurement, not a test).

    python benchmarks/campaign_executors.py [--duration S] [--conditions ID,...] [--controllers NAME,...]
                                            [--jobs N] [--workers N] [--out DIR] [--scheduler tcp://...]

Runs the same campaign twice through :func:`hil.campaign.run_paper_campaign`
(no HTML report, no history: neither is what is timed): once on the local process
pool (``--jobs``, default the campaign's own), once on Dask (a LocalCluster of
``--workers`` worker processes on this machine, or ``--scheduler``).  Prints each
wall time with the load average around it, and whether the two tables agree
figure for figure (lockstep runs are deterministic, so they must)::

    local_wall_s: X   (load before/after ...)
    dask_wall_s: Y    (...)
    tables_equal: True
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from hil.campaign import CampaignSettings, run_paper_campaign

FIGURES = ("condition", "controller", "outcome", "paper_max_force_error_N", "paper_mean_force_error_N",
           "rms_force_error_N", "max_reduction_pct", "mean_reduction_pct", "passed")


def _csv(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def measure(name: str, out: Path, args: argparse.Namespace, **executor) -> tuple[float, list[dict]]:
    cs = CampaignSettings(out=str(out), conditions=args.conditions, controllers=args.controllers,
                          duration_s=args.duration, jobs=args.jobs, report=False, history="off", **executor)
    before = _load()
    t0 = time.monotonic()
    result = run_paper_campaign(cs, progress=True)
    wall = time.monotonic() - t0
    print(f"{name}_wall_s: {wall:.1f}   (load average before {before}, after {_load()}; "
          f"{len(result.cells)} runs, {result.simulated_s:.1f} s simulated, outcome {result.verdict.outcome})",
          flush=True)
    return wall, [{k: r.get(k) for k in FIGURES} for r in result.rows]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=None, help="run length, s (default: each condition's)")
    p.add_argument("--conditions", type=_csv, default=())
    p.add_argument("--controllers", type=_csv, default=())
    p.add_argument("--jobs", type=int, default=None, help="local runs at a time (default: the campaign's)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default 2)")
    p.add_argument("--scheduler", default=None, help="a running dask scheduler instead of a LocalCluster")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="hil-executors-"))
    print(f"cores {os.cpu_count()}, output {root}", flush=True)
    t_local, rows_local = measure("local", root / "local", args)
    t_dask, rows_dask = measure("dask", root / "dask", args, executor="dask", scheduler=args.scheduler,
                                dask_workers=args.workers)
    equal = rows_local == rows_dask
    print(f"local_wall_s: {t_local:.1f}\ndask_wall_s: {t_dask:.1f}\ndask_over_local: {t_dask / t_local:.2f}\n"
          f"tables_equal: {equal}")
    if not equal:
        for a, b in zip(rows_local, rows_dask):
            if a != b:
                print("differs:", json.dumps(a), json.dumps(b))


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
