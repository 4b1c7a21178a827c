"""pytest plugin of the harness (entry point ``pytest11: hil``).

Loaded by every pytest run in an environment where the harness is installed, so
importing it is cheap and cannot fail: the runner and the rerun conversion are
imported lazily, inside the fixtures and hooks that need them.

Options (group ``hil``)
    ``--hil-out DIR``       where run directories go (default: env ``HIL_OUT``, else
                            ``hil-runs/`` in pytest's rootdir: a fixed place a CI job
                            archives, unlike pytest's basetemp; docs/nightly.md)
    ``--hil-rrd=failed|always|never``
                            when to make a rerun ``.rrd`` of a test's runs
                            (default ``failed``)
    ``--hil-mode=lockstep|realtime``
                            clock mode of runs made by ``hil_run`` (default
                            ``lockstep``; a test may pass ``mode=`` itself)

    ``--hil-history FILE``  append this session's runs to a history store (SQLite;
                            ``hil trends`` reads it); default none
    ``--hil-executor=local|dask``, ``--hil-scheduler ADDRESS``
                            where the ``hil_executor`` fixture runs cells (the fuzz
                            campaign's runs; hil/campaign/executors.py)

Markers: ``hil`` (the test is one run: ``@pytest.mark.hil(condition=..., limits=[...])`` with the
``hil_result`` fixture), ``hil_campaign``, ``hil_realtime``, ``hil_socketcan`` (see
``pytest --markers``).  ``hil.testing.campaign_cells(FILE)`` turns a campaign file into test
parameters, one per cell, run by the ``hil_run_cell`` fixture.  docs/pytest.md has them all.

Fixtures
    ``hil_run(condition, dut="pid", **settings)`` runs one condition against
    a DUT through :func:`hil.run` and returns its :class:`hil.RunResult`; the run
    directory is remembered for the test.
    ``hil_record_run(run_dir)`` remembers a run directory made by other means.
    ``hil_out`` is the session's run-directory root.
    ``hil_executor`` is the session's :class:`~hil.campaign.executors.Executor`.

Reporting: for a failing test that made runs (every such test with
``--hil-rrd=always``), the ``.rrd`` of each run is made next to its
``recording.mcap`` and the run's report (``hil report RUN_DIR``: ``report/index.html``
in the run directory) beside it; the paths are added to the test's report, as a
``hil runs`` section and at the end of the failure text.

JUnit XML (``--junitxml``): every run directory is a property ``hil_run_dir``,
every ``.rrd`` made ``hil_rrd``, every run report ``hil_report`` -- paths relative
to the output directory (``--hil-out``) when they are inside it, so a CI system
that archives that directory can turn them into artifact links -- and each run's
outcome and numeric measurements are properties ``hil_outcome``, ``hil_<measurement>``
(``hil_<k>_...`` for the k-th run of a test that made several).
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path
from typing import Any, Callable

import pytest

RRD_CHOICES = ("failed", "always", "never")
MODE_CHOICES = ("lockstep", "realtime")

_MARKERS = {
    "hil_campaign": "a campaign test that runs the plant emulator against a DUT "
                    "(one of the paper's conditions or a fuzz/fault campaign)",
    "hil_realtime": "needs realtime mode (wall-clock 1 kHz ticks; sensitive to machine load)",
    "hil_socketcan": "needs a SocketCAN interface (vcan0 or a real bus)",
    "hil": "hil(condition=ID, dut='pid', limits=[...], **settings): the test is one run of the harness; "
           "the hil_result fixture runs it and fails the test unless the run passes (docs/pytest.md)",
}

_RUNS = pytest.StashKey[list]()      # item -> [Path, ...] run directories
_RRDS = pytest.StashKey[dict]()      # item -> {run_dir: rrd Path or error text}
_ALL = pytest.StashKey[list]()       # config -> [(nodeid, run_dir, rrd or None)]
_OUT = pytest.StashKey[Path]()       # config -> the session's output root
_DONE = pytest.StashKey[set]()       # item -> run dirs whose measurements are properties already
_SEEN = pytest.StashKey[dict]()      # config -> {run_dir: nodeid} of every run of the session (history)
#: the executor names the plugin offers; tests/test_pytest_plugin.py keeps them equal to
#: hil.campaign.executors.ExecutorSettings (not imported here: the plugin must load fast)
EXECUTOR_CHOICES = ("local", "dask")
OUT_ENV = "HIL_OUT"


def _choice(option: str, choices: tuple[str, ...]) -> Callable[[str], str]:
    import argparse

    def parse(value: str) -> str:
        if value not in choices:
            raise argparse.ArgumentTypeError(
                f"{option}={value!r} is not one of {', '.join(choices)}")
        return value

    parse.__name__ = option  # shown by argparse in the usage error
    return parse


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hil", "PCDS hardware-in-the-loop harness")
    group.addoption("--hil-out", metavar="DIR", default=None,
                    help="directory for run directories (default: hil-runs under pytest's basetemp)")
    group.addoption("--hil-rrd", default="failed", type=_choice("--hil-rrd", RRD_CHOICES),
                    metavar="{failed,always,never}",
                    help="make rerun .rrd files of a test's runs: for failed tests (default), "
                         "always, or never")
    group.addoption("--hil-mode", default="lockstep", type=_choice("--hil-mode", MODE_CHOICES),
                    metavar="{lockstep,realtime}",
                    help="clock mode for runs made by the hil_run fixture (default lockstep)")
    group.addoption("--hil-history", default=None, metavar="FILE",
                    help="append this session's runs to a history store (SQLite; read by hil trends)")
    group.addoption("--hil-executor", default="local", type=_choice("--hil-executor", EXECUTOR_CHOICES),
                    metavar="{local,dask}",
                    help="where the hil_executor fixture runs cells: local (default) or dask")
    group.addoption("--hil-scheduler", default=None, metavar="ADDRESS",
                    help="dask scheduler, e.g. tcp://host:8786 (default: a LocalCluster on this machine)")
    group.addoption("--hil-baseline", default=None, metavar="DIR",
                    help="judge the runs of hil_result and hil_run_cell against this baseline too (a campaign "
                         "or run directory, or history:FILE[#SESSION]; docs/campaigns.md)")
    group.addoption("--hil-dut-cmd", default=None, metavar="CMD",
                    help="your DUT's command line for campaigns that accept one (split like a shell "
                         "would, run without a shell; arguments after -- are appended to it, as on hil run); "
                         "default: the reference controllers")


def firmware_args_into_dut_cmd(args: list[str]) -> list[str]:
    """``... --hil-dut-cmd CMD ... -- ARG ...`` -> ``... --hil-dut-cmd 'CMD ARG ...' ...``: ``--`` passes the rest
    of the line to the firmware, as on ``hil run`` (docs/dut.md).  Without ``--hil-dut-cmd`` before it, ``--``
    keeps pytest's own meaning (the end of options) and nothing changes."""
    if "--" not in args:
        return args
    cut = args.index("--")
    head, tail = list(args[:cut]), list(args[cut + 1:])
    for i, a in enumerate(head):
        if a == "--hil-dut-cmd" and i + 1 < len(head):
            head[i + 1] = shlex.join([*shlex.split(head[i + 1]), *tail])
            return head
        if a.startswith("--hil-dut-cmd="):
            head[i] = "--hil-dut-cmd=" + shlex.join([*shlex.split(a.split("=", 1)[1]), *tail])
            return head
    return args


def pytest_load_initial_conftests(early_config: pytest.Config, parser: pytest.Parser, args: list[str]) -> None:
    args[:] = firmware_args_into_dut_cmd(args)


def pytest_configure(config: pytest.Config) -> None:
    for name, text in _MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")
    config.stash[_ALL] = []
    config.stash[_SEEN] = {}
    opt = config.getoption("--hil-out", None) or os.environ.get(OUT_ENV)
    config.stash[_OUT] = Path(opt).resolve() if opt else Path(config.rootpath) / "hil-runs"


# -- fixtures -------------------------------------------------------------------

def out_root(config: pytest.Config) -> Path:
    """The session's output root (``--hil-out``, env ``HIL_OUT``, else ``<rootdir>/hil-runs``)."""
    return config.stash[_OUT]


@pytest.fixture(scope="session")
def hil_out(request: pytest.FixtureRequest) -> Path:
    """Root directory of this session's run directories."""
    out = out_root(request.config)
    out.mkdir(parents=True, exist_ok=True)
    return out


@pytest.fixture(scope="session")
def hil_executor(request: pytest.FixtureRequest):
    """The session's executor for cells (``--hil-executor``, ``--hil-scheduler``); closed at the session's end."""
    from hil.campaign.executors import ExecutorSettings, make_executor

    es = ExecutorSettings(executor=request.config.getoption("--hil-executor"),
                          scheduler=request.config.getoption("--hil-scheduler"))
    with make_executor(es, jobs=1) as executor:
        yield executor


def artifact_path(config: pytest.Config, path: Any) -> str:
    """``path`` relative to the output root when inside it (POSIX), else absolute."""
    p = Path(path).resolve()
    try:
        return p.relative_to(out_root(config)).as_posix()
    except ValueError:
        return str(p)


@pytest.fixture(scope="session")
def hil_dut_cmd(request: pytest.FixtureRequest) -> list[str] | None:
    """The argv given by ``--hil-dut-cmd`` (or env ``HIL_DUT_CMD``), or None for the reference DUT."""
    text = request.config.getoption("--hil-dut-cmd") or os.environ.get("HIL_DUT_CMD")
    if not text:
        return None
    argv = shlex.split(text)
    if not argv:
        raise pytest.UsageError("--hil-dut-cmd is empty")
    return argv


def _remember(item: pytest.Item, run_dir: Any) -> Path:
    run_dir = Path(run_dir).resolve()
    runs = item.stash.setdefault(_RUNS, [])
    if run_dir not in runs:
        runs.append(run_dir)
        item.user_properties.append(("hil_run_dir", artifact_path(item.config, run_dir)))
        item.config.stash[_SEEN].setdefault(run_dir, item.nodeid)
    return run_dir


@pytest.fixture
def hil_record_run(request: pytest.FixtureRequest) -> Callable[[Any], Path]:
    """``hil_record_run(run_dir)``: attach a run directory made by other means to this test."""
    return lambda run_dir: _remember(request.node, run_dir)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[-100:] or "test"


@pytest.fixture
def hil_run(request: pytest.FixtureRequest, hil_out: Path) -> Callable[..., Any]:
    """Factory: ``hil_run(condition, dut="pid", **settings) -> hil.RunResult``.

    Runs one condition through :func:`hil.run` (mode from ``--hil-mode`` unless
    given), in a fresh directory under ``hil_out``, and remembers the run
    directory for the report.
    """
    item = request.node

    def run(condition: Any, dut: Any = "pid", **kwargs: Any) -> Any:
        try:
            import hil
            import hil.runner  # noqa: F401 - the runner itself, so a broken one is named here
        except Exception as err:  # noqa: BLE001 - the harness may be missing or broken
            pytest.fail(f"hil_run: cannot import the harness's runner ({type(err).__name__}: {err})",
                        pytrace=False)
        kwargs.setdefault("mode", request.config.getoption("--hil-mode"))
        kwargs.setdefault("out", str(hil_out / _slug(item.nodeid)))  # a fresh run dir is made in it
        result = hil.run(condition, dut=dut, **kwargs)
        _remember(item, result.run_dir)
        return result

    return run


def _judge(item: pytest.Item, result: Any, relative: Any = None) -> Any:
    """``result`` judged against ``--hil-baseline`` too, when one is given (the comparisons join result.json)."""
    source = item.config.getoption("--hil-baseline", None)
    if not source:
        return result
    from hil.campaign.baseline import DEFAULT_RELATIVE, load_baseline, relative_limits

    base = load_baseline(source)
    lims = relative if relative else relative_limits(DEFAULT_RELATIVE)
    if base.single is None:
        key = getattr(item, "_hil_cell_key", None)
        from dataclasses import replace

        base = replace(base, single=base.cell(key) if key else None)
        if base.single is None:
            pytest.fail(f"--hil-baseline {source}: no cell {key!r} there to compare with", pytrace=False)
    from hil.campaign.baseline import judge_run

    return judge_run(result, base, lims)


def _must_pass(result: Any, what: str) -> Any:
    if result.outcome != "pass":
        pytest.fail(f"{what}: {result.outcome.upper()}: {result.reason}", pytrace=False)
    return result


@pytest.fixture
def hil_result(request: pytest.FixtureRequest, hil_run: Callable[..., Any]) -> Any:
    """The run the test's ``@pytest.mark.hil(condition=..., dut=..., limits=[...], **settings)`` asks for.

    Runs it once for the test and returns its :class:`hil.RunResult`; the test fails (with the run's
    reason) unless the run passes its limits, and, with ``--hil-baseline``, its baseline comparisons.
    ``@pytest.mark.hil(..., check=False)`` returns a result that did not pass instead of failing.
    """
    marker = request.node.get_closest_marker("hil")
    if marker is None:
        raise pytest.UsageError(f"{request.node.nodeid}: the hil_result fixture needs @pytest.mark.hil(condition=...)")
    kwargs = dict(marker.kwargs)
    condition = kwargs.pop("condition", marker.args[0] if marker.args else None)
    if condition is None:
        raise pytest.UsageError(f"{request.node.nodeid}: @pytest.mark.hil needs condition=ID")
    check = kwargs.pop("check", True)
    limits = kwargs.pop("limits", ())
    if isinstance(limits, str):
        limits = (limits,)
    if limits:
        kwargs["limit"] = tuple(limits)
    result = _judge(request.node, hil_run(condition, **kwargs))
    return _must_pass(result, f"{condition}") if check else result


@pytest.fixture
def hil_run_cell(request: pytest.FixtureRequest, hil_out: Path) -> Callable[..., Any]:
    """Factory: ``hil_run_cell(cell) -> hil.RunResult`` for a cell of ``hil.testing.campaign_cells(FILE)``.

    Runs the cell (its firmware, condition, seed, plant, faults and limits, as ``hil campaign FILE`` would)
    under ``hil_out``; fails the test unless the run passes and, with ``--hil-baseline``, the campaign file's
    ``[baseline]`` limits against the same cell of the baseline.  ``check=False`` returns it instead.
    """
    item = request.node

    def run(cell: Any, check: bool = True) -> Any:
        import dataclasses

        from hil.runner import run as run_one

        req = cell.request
        req = dataclasses.replace(req, settings=req.settings.replace(
            out=str(hil_out / _slug(item.nodeid) / cell.cell_id)))
        item._hil_cell_key = cell.key
        result = run_one(req, progress=False)
        _remember(item, result.run_dir)
        result = _judge(item, result, getattr(cell, "baseline_limits", None))
        return _must_pass(result, cell.key) if check else result

    return run


# -- reporting ------------------------------------------------------------------

_REPORTS = pytest.StashKey[dict]()   # item -> {run_dir: report index Path or error text}


def _rrd_of(run_dir: Path) -> Path:
    from reports.rerun_view import make_rrd

    return Path(make_rrd(run_dir))


def _report_of(run_dir: Path) -> Path:
    from hil_shared.rundir import RunDir
    from reports.run_report import build_run_report

    if not RunDir(run_dir).result.is_file():
        raise FileNotFoundError("the run has no result document")
    return Path(build_run_report(run_dir))


#: what a failing test gets for each run: (stash key, JUnit property, maker, what to call it in an error)
_MADE_FOR_FAILURES = ((_RRDS, "hil_rrd", _rrd_of, ".rrd"), (_REPORTS, "hil_report", _report_of, "run report"))


def _make_rrds(item: pytest.Item) -> dict:
    """The .rrd and the run report of each of the test's runs (once each); returns the .rrd entries."""
    for key, prop, make, what in _MADE_FOR_FAILURES:
        done = item.stash.setdefault(key, {})
        for run_dir in item.stash.get(_RUNS, []):
            if run_dir in done:
                continue
            try:
                done[run_dir] = made = make(run_dir)
                item.user_properties.append((prop, artifact_path(item.config, made)))
            except Exception as err:  # noqa: BLE001 - a report must not break the test run
                done[run_dir] = f"could not make the {what}: {type(err).__name__}: {err}"
    return item.stash[_RRDS]


def _add_measurements(item: pytest.Item) -> None:
    """Each run's outcome and numeric measurements as JUnit properties (once per run)."""
    runs = item.stash.get(_RUNS, [])
    done = item.stash.setdefault(_DONE, set())
    for k, run_dir in enumerate(runs, 1):
        if run_dir in done:
            continue
        done.add(run_dir)
        try:
            import hil

            res = hil.load_run(run_dir)
        except Exception:  # noqa: BLE001 - a run without a readable result has no figures to give
            continue
        prefix = "hil_" if len(runs) == 1 else f"hil_{k}_"
        item.user_properties.append((prefix + "outcome", res.outcome))
        for m in res.measurements:
            v = m.value
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v == v:
                item.user_properties.append((prefix + m.name, repr(float(v)) if isinstance(v, float) else str(v)))


def _section_text(item: pytest.Item, rrds: dict | None) -> str:
    reports_made = item.stash.get(_REPORTS, {})
    lines = []
    for run_dir in item.stash.get(_RUNS, []):
        lines.append(f"run dir: {run_dir}")
        entry = (rrds or {}).get(run_dir)
        if isinstance(entry, Path):
            lines.append(f"  rrd:     {entry}")
            lines.append(f"  open it: rerun {entry}")
        elif entry is not None:
            lines.append(f"  {entry}")
        page = reports_made.get(run_dir)
        if isinstance(page, Path):
            lines.append(f"  report:  {page}")
        elif page is not None:
            lines.append(f"  {page}")
    return "\n".join(lines)


def _short_line(run_dir: Path, rrd: Any, page: Any = None) -> str:
    return (f"{run_dir}" + (f"  ->  rerun {rrd}" if isinstance(rrd, Path) else "")
            + (f"  report {page}" if isinstance(page, Path) else ""))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    runs = item.stash.get(_RUNS, None)
    if not runs:
        return
    if report.when == "call" or report.failed:
        _add_measurements(item)
    policy = item.config.getoption("--hil-rrd")
    failed = report.failed
    if not failed and not (report.when == "call" and policy == "always"):
        return
    rrds = _make_rrds(item) if policy == "always" or (policy == "failed" and failed) else None
    text = _section_text(item, rrds)
    report.sections.append(("hil runs", text))
    if failed:
        # The failure text (terminal, JUnit <failure>) gets one line per run; the
        # section above has the details.
        pages = item.stash.get(_REPORTS, {})
        short = "\n".join(_short_line(run_dir, (rrds or {}).get(run_dir), pages.get(run_dir)) for run_dir in runs)
        longrepr = report.longrepr
        if hasattr(longrepr, "addsection"):
            longrepr.addsection("hil run files", short)
        elif isinstance(longrepr, str):
            report.longrepr = f"{longrepr}\n\nhil run files:\n{short}"
        elif isinstance(longrepr, tuple) and len(longrepr) == 3:  # skip-style (path, lineno, msg)
            report.longrepr = (longrepr[0], longrepr[1], f"{longrepr[2]}\nhil run files:\n{short}")
    if report.when == "call" or failed:
        store = item.config.stash.get(_ALL, None)
        if store is not None:
            for run_dir in runs:
                rrd = (rrds or {}).get(run_dir)
                entry = (item.nodeid, run_dir, rrd if isinstance(rrd, Path) else None)
                if entry not in store:
                    store.append(entry)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """``--hil-history FILE``: append every run of the session to the history store."""
    path = session.config.getoption("--hil-history", None)
    seen = session.config.stash.get(_SEEN, {})
    if not path or not seen:
        return
    try:
        import hil
        from hil.history import History, record_from_result

        records = []
        for run_dir in seen:
            try:
                records.append(record_from_result(hil.load_run(run_dir)))
            except Exception:  # noqa: BLE001 - a run without a readable result is not history
                continue
        with History(path) as h:
            h.append(records, kind="pytest", label=None, out_dir=str(out_root(session.config)),
                     outcome="pass" if exitstatus == 0 else "fail")
        session.config.stash[_HISTORY_NOTE] = f"{len(records)} runs appended to the history {path}"
    except Exception as err:  # noqa: BLE001 - history must not change the session's result
        session.config.stash[_HISTORY_NOTE] = f"history not written: {type(err).__name__}: {err}"


_HISTORY_NOTE = pytest.StashKey[str]()


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    store = config.stash.get(_ALL, None)
    note = config.stash.get(_HISTORY_NOTE, None)
    if note:
        terminalreporter.write_line(f"hil: {note}")
    if not store:
        return
    terminalreporter.section("hil runs")
    for nodeid, run_dir, rrd in store:
        terminalreporter.write_line(f"{nodeid}: {run_dir}")
        if rrd is not None:
            terminalreporter.write_line(f"    rerun {rrd}")
