"""Every reference controller on every paper condition for many seeds: each run must pass its default limits.

    python benchmarks/reference_seeds.py                 # seeds 0-9, every controller and paper condition
    python benchmarks/reference_seeds.py --seeds 0-1 --controllers pid,pl --jobs 2 --json out.json

Runs in-process (:mod:`hil.inprocess`: the emulator's loop and the DUT runtime
on python-can's virtual bus; lockstep gives the same numbers as two-process runs),
judged by the same rules as ``hil run`` (:func:`hil.verdict.evaluate_inprocess`)
against each condition's default limits.  Prints, per controller and condition, how
many seeds passed and the spread of the judged force figures with the tightest margin
(limit / value: 2.0 means the figure is half its bound), and exits 1 if any run did not
pass.  The seed draws the sensor noise (and, once the plant's uncertainty bands are
sampled per seed, the plant variant), so this is the check that a limit sits clear of
the reference's own spread.  The wall-clock timeouts are generous: on a loaded machine
the DUT thread may wait long for the interpreter, and that must not end a run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

#: the harness's patience on a loaded machine (lockstep numbers do not depend on it)
PATIENT = dict(heartbeat_timeout_s=120.0, lockstep_timeout_s=120.0, startup_timeout_s=300.0)
#: figures whose spread and margin are printed (the force-error limits of the paper conditions)
FIGURES = ("max_force_error_N", "rms_force_error_N", "pressure_max_Pa")


def judge_reference(controller: str, condition: str, seed: int) -> dict:
    """One in-process run of a reference controller, judged: outcome, reason, every measurement."""
    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from hil_shared.conditions import get_condition
    from hil.inprocess import run_inprocess
    from hil.verdict import evaluate_inprocess
    from hil_shared.limits import run_limits

    period_s = 1e-3
    t0 = time.monotonic()
    run = run_inprocess(condition, ReferenceFirmware(ReferenceOptions(controller=controller), period_s),
                        seed=seed, period_s=period_s, record=False, **PATIENT)
    v = evaluate_inprocess(run, run_limits(get_condition(condition).limits))
    return {"controller": controller, "condition": condition, "seed": seed, "outcome": v.outcome,
            "reason": v.reason, "wall_s": time.monotonic() - t0,
            "measurements": {m.name: {"value": m.value, "limit": m.limit, "outcome": m.outcome}
                             for m in v.measurements}}


def _margin(m: dict) -> float | None:
    """limit / value for an upper bound (``<= L``), None otherwise."""
    lim, value = m.get("limit"), m.get("value")
    if not lim or not lim.startswith("<=") or not isinstance(value, (int, float)) or value <= 0:
        return None
    return float(lim.split()[1]) / value


def summarize(rows: list[dict]) -> str:
    out = [f"{'controller':<10} {'condition':<10} {'passed':>7}  " + "  ".join(
        f"{f + ' (min-max, margin)':>40}" for f in FIGURES)]
    keys = sorted({(r["controller"], r["condition"]) for r in rows})
    for ctrl, cond in keys:
        group = [r for r in rows if (r["controller"], r["condition"]) == (ctrl, cond)]
        passed = sum(r["outcome"] == "pass" for r in group)
        cells = []
        for f in FIGURES:
            values = [r["measurements"][f]["value"] for r in group if r["measurements"][f]["value"] is not None]
            margins = [m for r in group if (m := _margin(r["measurements"][f])) is not None]
            if not values:
                cells.append(f"{'-':>40}")
                continue
            margin = f"{min(margins):.2f}x" if margins else "no limit"
            cells.append(f"{f'{min(values):.4g}-{max(values):.4g}, {margin}':>40}")
        out.append(f"{ctrl:<10} {cond:<10} {passed:>3}/{len(group):<3}  " + "  ".join(cells))
    bad = [r for r in rows if r["outcome"] != "pass"]
    out.append(f"{len(rows) - len(bad)}/{len(rows)} runs passed")
    for r in bad:
        out.append(f"  {r['outcome'].upper()}: {r['controller']} {r['condition']} seed {r['seed']}: {r['reason']}")
    return "\n".join(out)


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def main(argv: list[str] | None = None) -> int:
    from dut_adapters.reference.control import CONTROLLERS
    from hil_shared.conditions import PAPER_CONDITION_IDS

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5-7 (default 0-9)")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--conditions", default=",".join(PAPER_CONDITION_IDS))
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--json", help="write every run's verdict here (rewritten after each run, so a stopped sweep "
                                  "keeps what it did)")
    p.add_argument("--summarize", metavar="JSON", help="print the table of a (possibly partial) --json file and exit")
    args = p.parse_args(argv)
    if args.summarize:
        with open(args.summarize) as fh:
            rows = json.load(fh)
        print(summarize(rows))
        return 0 if all(r["outcome"] == "pass" for r in rows) else 1
    jobs = [(c, k, s) for s in _seeds(args.seeds) for k in args.conditions.split(",")
            for c in args.controllers.split(",")]
    print(f"{len(jobs)} runs, {args.jobs} at a time, load average {os.getloadavg()[0]:.1f}", flush=True)
    t0 = time.monotonic()
    rows = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for i, row in enumerate(pool.map(judge_reference, *zip(*jobs)), 1):
            rows.append(row)
            mark = "" if row["outcome"] == "pass" else f"  {row['outcome'].upper()}: {row['reason']}"
            print(f"[{i}/{len(jobs)}] {row['controller']} {row['condition']} seed {row['seed']}: "
                  f"{row['outcome']} ({row['wall_s']:.1f} s){mark}", flush=True)
            if args.json:
                with open(args.json, "w") as fh:
                    json.dump(rows, fh, indent=1)
    print(summarize(rows))
    print(f"wall {time.monotonic() - t0:.0f} s, load average at the end {os.getloadavg()[0]:.1f}")
    return 0 if all(r["outcome"] == "pass" for r in rows) else 1


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
