"""The emulator process: ``python -m plant_emulator`` / ``hil emulate`` (:func:`main`).

The harness starts it with ``--spec RUN_DIR/spec.json`` (or ``--spec -`` on its pipe; an
:class:`~hil_shared.documents.EmulatorSpec`); run by hand it takes the same settings as
flags (``hil emulate --help``).  :func:`main` parses, prepares and runs
(:mod:`plant_emulator.assembly`) with SIGTERM/SIGINT turned into a safe stop, and
publishes the summary: on stdout as one marked line for the harness, else to
``RUN_DIR/emulator.json``.  A configuration error or a crash still leaves a summary.

Exit codes: 0 finished; 2 configuration error (nothing run, no recording);
3 safe stop (the run ended early; the summary says why); 4 internal error;
130 interrupted before the run started.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Sequence

from hil_shared import rundir, settings
from hil_shared.documents import EmulatorSpec, EmulatorSummary
from hil_shared.errors import ConfigError
from hil_shared.run_settings import RunSettings
from plant_emulator.assembly import (EXIT_CONFIG, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, prepare, run,
                                     spec_from_settings)

__all__ = ["main", "build_parser", "parse", "PROG"]

PROG = "hil emulate"


class _stop_on_signals:
    """SIGTERM and SIGINT (Reason operator_stop) and the harness's DUT-exited signal (Reason dut_exited) during
    the run request a safe stop; the summary is written (:mod:`plant_emulator.stop_request`)."""

    def __init__(self, request) -> None:
        self.request = request
        self._old: dict = {}

    def __enter__(self):
        from plant_emulator.stop_request import arm

        self._old = arm(self.request)
        return self

    def __exit__(self, *exc):
        from plant_emulator.stop_request import disarm

        disarm(self._old)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # configuration errors go through our own path (exit 2, summary written)
        raise ConfigError(f"command line: {message}")


def build_parser() -> argparse.ArgumentParser:
    """``hil emulate`` options: the emulator-scoped run settings, plus where the spec and the run directory are."""
    ap = _Parser(prog=PROG, description="PCDS plant emulator: plays one condition against a DUT over CAN "
                 "(docs/emulator.md). Every option is a run setting (docs/settings.md).")
    ap.add_argument("--spec", default=argparse.SUPPRESS, metavar="FILE",
                    help="spec.json written by the harness (options given here override it)")
    ap.add_argument("--run-dir", default=argparse.SUPPRESS, metavar="DIR",
                    help="write emulator.json and recording.mcap here")
    ap.add_argument("--progress", action="store_true", default=False, help="JSON progress lines on stdout (~10 Hz)")
    ap.add_argument("--summary-stdout", action="store_true", default=False,
                    help="also print the summary as one marked line on stdout (the harness's private channel; "
                         "--spec - reads the spec from stdin)")
    settings.add_arguments(ap, RunSettings, scope="emulator")
    return ap


def parse(argv: Sequence[str] | None) -> tuple[EmulatorSpec, RunSettings, str | None]:
    """Command line (and an optional spec file) -> (spec, settings, run_dir); ConfigError on anything wrong."""
    ns = build_parser().parse_args(list(argv) if argv is not None else None)
    given = vars(ns)
    run_dir = given.pop("run_dir", None)
    progress = given.pop("progress", False)
    given.pop("summary_stdout", None)
    spec_path = given.pop("spec", None)
    if spec_path is not None:
        spec = _load_spec(spec_path)
        run_dir = run_dir or spec.run_dir or None
        s = settings.load(RunSettings, file_values=spec.settings, args=ns, use_env=False, where=str(spec_path))
        if any(k in given for k in ("condition", "conditions_file", "duration_s", "seed")) or ns_has_faults(given):
            spec = spec_from_settings(s, run_dir, progress or spec.progress)
        else:
            spec.run_dir, spec.progress = run_dir or "", progress or spec.progress
        return spec, s, run_dir
    s = settings.load(RunSettings, args=ns, where="hil emulate")
    return spec_from_settings(s, run_dir, progress), s, run_dir


def _load_spec(spec_path: str) -> EmulatorSpec:
    """The spec from its file, or from stdin (``-``: the harness's pipe, which no DUT can reach)."""
    from hil_shared.channel import SPEC_FROM_STDIN, read_spec

    if spec_path != SPEC_FROM_STDIN:
        return EmulatorSpec.load(spec_path)
    data, problem = read_spec()
    if problem is not None:
        raise ConfigError(problem)
    return EmulatorSpec.parse(data, "spec (stdin)")


def _publish(run_dir, summary: EmulatorSummary, to_stdout: bool) -> None:
    """The summary as the marked line on stdout for the harness (which publishes ``emulator.json`` itself, from
    that copy, once the DUT is gone), else to ``RUN_DIR/emulator.json``."""
    if to_stdout:
        from hil_shared.channel import summary_line

        try:
            sys.stdout.flush()
            sys.stdout.buffer.write(summary_line(summary.to_json()))
            sys.stdout.buffer.flush()
        except (OSError, ValueError) as err:
            print(f"plant_emulator: cannot print the summary: {err}", file=sys.stderr)
    elif run_dir:
        try:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
            summary.write(rundir.RunDir(run_dir).emulator_summary)
        except OSError as err:
            print(f"plant_emulator: cannot write {rundir.EMULATOR_SUMMARY} in {run_dir}: {err}", file=sys.stderr)


def ns_has_faults(given: dict) -> bool:
    return "faults" in given


def _failure_summary(run_dir, code: str, text: str, t_start: float, tb: str | None = None,
                     to_stdout: bool = False) -> None:
    _publish(run_dir, EmulatorSummary(ok=False, error={"code": code, "text": text, "traceback": tb},
                                      wall_s=time.time() - t_start, pid=os.getpid()), to_stdout)


def _run_dir_from_argv(argv: Sequence[str]) -> str | None:
    """Best effort: the run dir of a command line that failed to parse (option, else the spec file's)."""
    argv = list(argv)
    for i, a in enumerate(argv):
        if a == "--run-dir" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--run-dir="):
            return a.split("=", 1)[1]
    for i, a in enumerate(argv):
        if a == "--spec" and i + 1 < len(argv) and argv[i + 1] != "-":
            data, _ = rundir.read_json_bounded(argv[i + 1])
            value = data.get("run_dir") if isinstance(data, dict) else None
            return str(value) if value else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m plant_emulator`` / ``hil emulate``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    run_dir = None
    t_start = time.time()
    out = "--summary-stdout" in argv  # the harness's channel: every summary goes there too
    try:
        spec, s, run_dir = parse(argv)
        prep = prepare(spec, s)
    except ConfigError as err:
        print(f"plant_emulator: configuration error: {err}", file=sys.stderr)
        _failure_summary(run_dir or _run_dir_from_argv(argv), "config_error", str(err), t_start, to_stdout=out)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        _failure_summary(run_dir, "operator_stop", "interrupted before the run started", t_start, to_stdout=out)
        return EXIT_INTERRUPTED
    from plant_emulator.stop_request import PROCESS_REQUEST, StopRequest, armed_early

    # ``python -m plant_emulator`` armed the signals before its imports: keep what arrived since
    stop_request = PROCESS_REQUEST if armed_early() else StopRequest()
    try:
        with _stop_on_signals(stop_request):
            code, summary = run(prep, stop_request)
    except ConfigError as err:  # e.g. a fault value the plant rejects
        print(f"plant_emulator: configuration error: {err}", file=sys.stderr)
        _failure_summary(run_dir, "config_error", str(err), t_start, to_stdout=out)
        return EXIT_CONFIG
    except BaseException as err:  # noqa: BLE001 - always leave an emulator.json behind
        tb = traceback.format_exc()
        print(f"plant_emulator: internal error: {err!r}\n{tb}", file=sys.stderr)
        _failure_summary(run_dir, "internal_error", f"{type(err).__name__}: {err}", t_start, tb, to_stdout=out)
        return EXIT_INTERRUPTED if isinstance(err, KeyboardInterrupt) else EXIT_INTERNAL
    _publish(run_dir, summary, out)
    if code != EXIT_OK:
        print(f"plant_emulator: run ended early: {summary.stop_code}: {summary.stop_text}", file=sys.stderr)
    return code
