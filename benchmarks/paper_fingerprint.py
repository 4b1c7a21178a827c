"""Fingerprint of the paper conditions: every measurement of a lockstep run of each, to compare two trees bit for bit.

    python benchmarks/paper_fingerprint.py OUT_DIR [--controller pid] [--compare OLD/fingerprint.json]

Runs each of the six paper conditions once with the reference controller through
``hil.run`` (two processes, lockstep, no recording) and writes
``OUT_DIR/fingerprint.json``: per condition the outcome, the steps and every
measurement's value by name.  ``--compare`` prints every value that differs from an
earlier fingerprint (exact comparison: lockstep runs are deterministic) and exits 1 if
any does.  Refactorings that must not change a figure are checked with it: run it on
the old tree, then on the new one with ``--compare``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def fingerprint(out: Path, controller: str = "pid") -> dict:
    import hil
    from hil_shared.conditions import PAPER_CONDITION_IDS

    res = {}
    for cid in PAPER_CONDITION_IDS:
        r = hil.run(cid, dut=controller, mode="lockstep", out=str(out / "runs"), record=False)
        res[cid] = {"outcome": r.outcome, "steps": [r.steps.planned, r.steps.done, r.steps.answered],
                    "measurements": {m.name: m.value for m in r.measurements}}
        print(f"{cid}: {r.outcome}, max_force_error_N = {r.max_force_error_N!r}", flush=True)
    return res


def _steps(v):
    """``[planned, done, answered]`` also from an emulator.json ``steps`` object."""
    return [v.get("planned"), v.get("done"), v.get("answered")] if isinstance(v, dict) else v


def differences(old: dict, new: dict) -> list[str]:
    """Every value of ``old`` that ``new`` does not have exactly (NaN equals NaN)."""
    out = []
    for cid, a in old.items():
        b = new.get(cid)
        if b is None:
            out.append(f"{cid}: missing")
            continue
        for key in ("outcome", "steps"):
            va, vb = _steps(a.get(key)), _steps(b.get(key))
            if va is not None and va != vb:
                out.append(f"{cid}: {key} {va!r} -> {vb!r}")
        for name, va in a["measurements"].items():
            vb = b["measurements"].get(name, "missing")
            same = va == vb or (isinstance(va, float) and isinstance(vb, float) and math.isnan(va) and math.isnan(vb))
            if not same:
                out.append(f"{cid}: {name} {va!r} -> {vb!r}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--controller", default="pid")
    p.add_argument("--compare", type=Path, default=None, metavar="FINGERPRINT")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    res = fingerprint(a.out, a.controller)
    (a.out / "fingerprint.json").write_text(json.dumps(res, indent=1, sort_keys=True))
    if a.compare is None:
        return 0
    diff = differences(json.loads(a.compare.read_text()), res)
    n = sum(len(v["measurements"]) for v in res.values())
    print("\n".join(diff) if diff else f"{n} measurement values over {len(res)} conditions: identical")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
