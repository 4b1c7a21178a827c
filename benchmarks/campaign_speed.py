"""Wall time of the whole paper campaign on this machine, and how it scales (a measurement, not a test).

    python benchmarks/campaign_speed.py [--jobs N] [--mode lockstep|realtime] [--duration S]
                                        [--conditions ID,...] [--controllers NAME,...] [--no-report]
                                        [--scaling] [--quick] [--out DIR]

Runs the campaign through :func:`hil.campaign.run_paper_campaign`
(every run a real emulator + reference DUT pair on udp_multicast), by default
with its HTML report (``.rrd`` files for failed runs only, the campaign's
default), and prints, last::

    paper_campaign_wall_s: X     (runs + table + report, what a user waits for)
    runs_wall_s: X               (the runs alone)
    report_wall_s: X
    simulated_s: Y
    runs: N
    failed_runs: F               (runs that errored: no figures)
    jobs: J
    wall_per_simulated_s: X/Y

``--compare-jobs 1,2`` runs the same campaign once per jobs value and prints
each figure with a ``_jJ`` suffix.

``--scaling`` prints instead a table of the runs' wall time for 1, 6 and the whole
campaign's cells (table1-1 x pid; table1-1 x the six controllers; the whole campaign)
against ``--jobs`` 1 and 2 (no report: the runs are what scales), with the
wall seconds per cell, so one can read what one machine carries.

``--compare-warm`` (with ``--scaling``) measures every row twice, back to back: emulators
started fresh per cell and forked by warm workers (``warm_emulators``; cold first in every
other row, warm first in the rest; ``--warm-first`` swaps them), and prints the cells per second of each and their
ratio.

``--quick`` bounds the time: 2 s simulated per run, table1-1 only (6 cells),
and with ``--scaling`` the sizes 1 and 6 only.  The load average is printed
before every measurement: on a shared machine the figures say under what load
they were taken.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from hil.campaign import CampaignSettings, default_jobs, load_campaign_data, run_paper_campaign

DATA = load_campaign_data()


def _csv(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _cpu_s() -> float:
    """CPU seconds of this process and of every descendant that ended and was waited for (the runs' emulators,
    DUTs and recording writers, the pool and warm workers): what a loaded host stretches least."""
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


def measure(out: Path, jobs: int, args: argparse.Namespace, conditions, controllers, report: bool,
            warm: bool | None = None) -> dict:
    """One campaign run; wall times split into the runs and the rest (table, report)."""
    load = _load()
    cpu0 = _cpu_s()
    t0 = time.monotonic()
    warm = args.warm != "off" if warm is None else warm
    cs = CampaignSettings(out=str(out), conditions=tuple(conditions), controllers=tuple(controllers),
                          mode=args.mode, duration_s=args.duration, jobs=jobs, report=report, warm_emulators=warm)
    res = run_paper_campaign(cs, progress=not args.quiet, stream=sys.stderr)
    wall = time.monotonic() - t0
    cpu = _cpu_s() - cpu0
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    recordings = sum(f.stat().st_size for f in out.rglob("*.mcap"))
    return {"wall": wall, "cpu": cpu, "output_MB": size / 1e6, "recordings_MB": recordings / 1e6, "runs_wall": res.wall_s, "report_wall": wall - res.wall_s, "sim": res.simulated_s,
            "n": len(res.cells), "failed": sum(1 for c in res.cells if not c.ok), "load": load,
            "report_error": res.report_error}


def scaling(base: Path, args: argparse.Namespace) -> None:
    sizes = [(1, ["table1-1"], ["pid"]), (6, ["table1-1"], list(DATA.controllers)),
             (len(DATA.conditions) * len(DATA.controllers), list(DATA.conditions), list(DATA.controllers))]
    if args.quick:
        sizes = sizes[:2]
    jobs_list = [int(j) for j in args.compare_jobs] if args.compare_jobs else [1, 2]
    rows, pairs = [], []
    for n, conds, ctrls in sizes:
        for jobs in jobs_list:
            # cold first in even rows, warm first in odd ones: what the order gives (a warmer file cache) cancels
            cold_first = (len(pairs) % 2 == 0) != args.warm_first
            order = ((False, True) if cold_first else (True, False)) if args.compare_warm else (None,)
            got = {}
            for warm in order:
                tag = {None: "", False: "-cold", True: "-warm"}[warm]
                m = got[warm] = measure(base / f"n{n}-j{jobs}{tag}", jobs, args, conds, ctrls, report=False, warm=warm)
                rows.append((n, jobs, m))
                print(f"scaling cells {m['n']} jobs {jobs}{tag}: runs {m['runs_wall']:.1f} s wall, {m['sim']:.1f} s "
                      f"simulated (load {m['load']})", flush=True)
            if args.compare_warm:
                pairs.append((n, jobs, got[False], got[True]))
    if pairs:
        print(f"\nwarm emulator workers against fresh emulators ({args.mode}, cells per second of the runs)")
        print(f"{'cells':>6}{'jobs':>6}{'cold_cells_per_s':>18}{'warm_cells_per_s':>18}{'warm/cold':>11}"
              f"{'cold_cpu_s/cell':>17}{'warm_cpu_s/cell':>17}{'failed':>8}  load average (cold; warm)")
        for n, jobs, cold, hot in pairs:
            c, w = cold["n"] / cold["runs_wall"], hot["n"] / hot["runs_wall"]
            print(f"{cold['n']:>6}{jobs:>6}{c:>18.3f}{w:>18.3f}{w / c:>11.2f}{cold['cpu'] / cold['n']:>17.2f}"
                  f"{hot['cpu'] / hot['n']:>17.2f}{cold['failed'] + hot['failed']:>8}  {cold['load']}; {hot['load']}")
    print(f"\nscaling ({args.mode}, {args.duration or 'condition'} s per run, no report, {os.cpu_count()} CPUs)")
    print(f"{'cells':>6}{'jobs':>6}{'runs_wall_s':>13}{'s/cell':>9}{'simulated_s':>13}{'x real time':>13}"
          f"{'failed':>8}  load average")
    for n, jobs, m in rows:
        print(f"{m['n']:>6}{jobs:>6}{m['runs_wall']:>13.1f}{m['runs_wall'] / max(m['n'], 1):>9.2f}{m['sim']:>13.1f}"
              f"{m['sim'] / m['runs_wall'] if m['runs_wall'] else float('nan'):>13.2f}{m['failed']:>8}  {m['load']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=None, help="runs at a time (default: the campaign's own default)")
    p.add_argument("--compare-jobs", type=_csv, default=None, metavar="J,J,...")
    p.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default: each "
                   "condition's own)")
    p.add_argument("--conditions", type=_csv, default=None)
    p.add_argument("--controllers", type=_csv, default=None)
    p.add_argument("--no-report", dest="report", action="store_false", help="runs and table only")
    p.add_argument("--scaling", action="store_true", help="the 1/6/36 cells x jobs 1/2 table")
    p.add_argument("--warm", choices=("on", "off"), default="on", help="warm emulator workers (default on)")
    p.add_argument("--compare-warm", action="store_true", help="--scaling: every row cold and warm, back to back")
    p.add_argument("--warm-first", action="store_true", help="--compare-warm: warm first in the even rows")
    p.add_argument("--quick", action="store_true", help="2 s runs, table1-1 only (6 cells); scaling 1 and 6")
    p.add_argument("--out", default=None, help="keep the runs here (default: a temporary directory)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.quick and args.duration is None:
        args.duration = 2.0
    conditions = args.conditions or (["table1-1"] if args.quick else list(DATA.conditions))
    controllers = args.controllers or list(DATA.controllers)
    with tempfile.TemporaryDirectory(prefix="hil-campaign-speed-") as tmp:
        base = Path(args.out) if args.out else Path(tmp)
        if args.scaling:
            scaling(base, args)
            return 0
        jobs_list = [int(j) for j in args.compare_jobs] if args.compare_jobs else [args.jobs or default_jobs(args.mode)]
        for jobs in jobs_list:
            m = measure(base / f"jobs{jobs}", jobs, args, conditions, controllers, args.report)
            sfx = f"_j{jobs}" if len(jobs_list) > 1 else ""
            print(f"load average before{sfx}: {m['load']}   after: {_load()}")
            if m["report_error"]:
                print(f"report error{sfx}: {m['report_error']}")
            print(f"paper_campaign_wall_s{sfx}: {m['wall']:.1f}   (runs + table{' + report' if args.report else ''})")
            print(f"runs_wall_s{sfx}: {m['runs_wall']:.1f}")
            print(f"campaign_output_MB{sfx}: {m['output_MB']:.1f}   (recordings {m['recordings_MB']:.1f} MB; "
                  f"recording profile {'lean' if args.mode == 'lockstep' else 'full'})")
            print(f"report_wall_s{sfx}: {m['report_wall']:.1f}")
            print(f"simulated_s{sfx}: {m['sim']:.1f}")
            print(f"runs{sfx}: {m['n']}")
            print(f"failed_runs{sfx}: {m['failed']}")
            print(f"jobs{sfx}: {jobs}")
            print(f"wall_per_simulated_s{sfx}: {m['wall'] / m['sim'] if m['sim'] else float('nan'):.3f}")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
