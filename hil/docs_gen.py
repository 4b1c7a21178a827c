"""Figures the docs quote from the code, made at docs-build time: ``python -m hil.docs_gen [--check]``.

A doc marks each generated figure ``<!-- gen:NAME -->TEXT<!-- /gen -->``; this
module knows how to make ``TEXT`` for every ``NAME`` (from a run, a declaration or a
help text) and writes it in (or, with ``--check``, lists every block whose text
differs and exits 1; ``tests/test_docs_generated.py`` runs the check).  A figure
that comes from a run (the reference PID's force errors) therefore moves with the
plant's calibration instead of going stale.
"""

from __future__ import annotations

import re
import sys
from functools import lru_cache
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"
BLOCK = re.compile(r"<!-- gen:(?P<name>[a-z0-9_-]+) -->(?P<text>.*?)<!-- /gen -->", re.S)


#: the seed of the quoted reference figures (table1-1's own), and the seeds of their spread (each a 7 s lockstep run)
SEED = 0
SPREAD_SEEDS = (SEED, 1, 2)


@lru_cache(maxsize=None)
def _reference_pid(condition: str, seed: int):
    """The reference PID's run summary on ``condition`` (lockstep, in-process: the same bits as two processes)."""
    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from hil.inprocess import run_inprocess

    r = run_inprocess(condition, ReferenceFirmware(ReferenceOptions(controller="pid"), 1e-3), record=False, seed=seed)
    return r.summary


def _pid_figures_2dp() -> str:
    fe = _reference_pid("table1-1", SEED).force_error
    return f"{fe.max_N:.2f} / {fe.mean_N:.2f} / {fe.rms_N:.2f} N"


def _pid_table1_1_summary() -> str:
    """The force errors and every plant figure (:mod:`hil_shared.measurements`, pressures in MPa)."""
    s = _reference_pid("table1-1", SEED)
    figures = ", ".join(f"{name} {value / 1e6:.2f} MPa" for name, value in s.figures.items())
    return f"max {s.force_error.max_N:.0f} N, rms {s.force_error.rms_N:.0f} N, {figures} (seed {s.seed})"


def _measurements_table() -> str:
    from hil_shared.measurements import table_markdown

    return "\n" + table_markdown() + "\n"


def _pid_seed_spread() -> str:
    maxima = [_reference_pid("table1-1", seed).force_error.max_N for seed in SPREAD_SEEDS]
    return (f"pid table1-1, seeds {SPREAD_SEEDS[0]}-{SPREAD_SEEDS[-1]}: max {min(maxima):.1f}-{max(maxima):.1f} N")


def _hil_out_help() -> str:
    from hil.pytest_plugin import OUT_HELP

    return OUT_HELP


#: block name -> how its text is made
GENERATORS = {
    "table1-1-pid-force-errors": _pid_figures_2dp,
    "table1-1-pid-summary": _pid_table1_1_summary,
    "table1-1-pid-seed-spread": _pid_seed_spread,
    "hil-out-help": _hil_out_help,
    "measurements-table": _measurements_table,
}


def blocks(text: str) -> list[tuple[str, str]]:
    return [(m["name"], m["text"]) for m in BLOCK.finditer(text)]


def render(text: str, where: str = "doc") -> str:
    def one(m: re.Match) -> str:
        gen = GENERATORS.get(m["name"])
        if gen is None:
            raise KeyError(f"{where}: no generator for block {m['name']!r}; known: {', '.join(GENERATORS)}")
        return f"<!-- gen:{m['name']} -->{gen()}<!-- /gen -->"
    return BLOCK.sub(one, text)


def stale(docs: Path = DOCS) -> list[str]:
    """``doc: block: 'doc text' != 'code text'`` for every generated block that no longer matches."""
    out = []
    for path in sorted(docs.glob("*.md")):
        text = path.read_text()
        for name, have in blocks(text):
            want = GENERATORS[name]()
            if have != want:
                out.append(f"{path.name}: {name}: docs say {have!r}, the code gives {want!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--check" in argv:
        bad = stale()
        for line in bad:
            print(line)
        return 1 if bad else 0
    for path in sorted(DOCS.glob("*.md")):
        text = path.read_text()
        if blocks(text):
            new = render(text, path.name)
            if new != text:
                path.write_text(new)
                print(f"regenerated {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
