"""``hil conditions``: the known conditions (built-in and from files) and their acceptance limits."""

from __future__ import annotations

import argparse
import json


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--conditions-file", action="append", default=[], metavar="FILE",
                   help="extra conditions TOML (repeatable)")
    p.add_argument("--json", action="store_true", help="print every condition as JSON")


def run(args: argparse.Namespace) -> int:
    from hil_shared.conditions import builtin_conditions, load_conditions
    from hil_shared.limits import defaults, merge

    known = builtin_conditions()
    for path in args.conditions_file:
        known.update(load_conditions(path))
    if args.json:
        print(json.dumps({cid: c.as_dict() for cid, c in known.items()}, indent=2))
        return 0
    width = max((len(c) for c in known), default=2)
    print(f"{'id':<{width}}  table  duration  description")
    for cid, c in known.items():
        table = "-" if c.table is None else str(c.table)
        print(f"{cid:<{width}}  {table:>5}  {c.duration_s:6.1f} s  {c.description}")
        lims = [lim.text() for lim in merge(defaults(), c.limits)]
        print(f"{'':<{width}}  {'':>5}  {'':>8}  limits: {', '.join(lims)}")
    return 0
