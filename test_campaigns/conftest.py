"""Campaign configuration: options, hypothesis profiles, the session's paper-campaign state.

Options (group ``hil campaigns``; see docs/campaigns.md)
    ``--campaign-duration S``   run length of every paper-campaign run (default:
                                each condition's own, 4-6 s; env ``HIL_CAMPAIGN_DURATION_S``)
    ``--campaign-cells=all|asserted``
                                run every condition x controller cell (default) or
                                only the baselines and the cells with a threshold
    ``--campaign-table FILE``   where the session's ours-beside-paper JSON goes
                                (default ``<hil-out>/paper_table.json``)
    ``--campaign-jobs N``       run the selected cells up front, N at a time (default
                                2 in lockstep on 2+ cores, 1 in realtime = one by one)
    ``--fuzz-duration S``       run length of each fuzz run (default by profile:
                                ci 2.5 s, nightly 4 s; env ``HIL_FUZZ_DURATION_S``)

Hypothesis profiles ``ci`` (few examples, derandomized, no shrinking, deadline
off) and ``nightly`` (many examples, random, shrinking); chosen by
hypothesis' own ``--hypothesis-profile NAME`` or env ``HIL_HYPOTHESIS_PROFILE``
(default ``ci``).

Shared example database (``HIL_HYPOTHESIS_DB``, docs/nightly.md): a directory (on
storage every worker and night sees) or ``redis://host:port/db`` (hypothesis' own
``RedisExampleDatabase``; needs the ``redis`` package).  The ``nightly`` profile
reads and writes it, so a failing example one worker found is replayed first by
every other worker and on the next night; the ``ci`` profile only reads it
(replays what the nightly found, never adds to it).  Unset: no database (``ci``)
and hypothesis' default local one (``nightly``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, settings

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:  # strategies.py beside this file, importable from the tests
    sys.path.insert(0, str(_HERE))

# -- hypothesis profiles ------------------------------------------------------------

#: each fuzz example starts two processes and runs a few simulated seconds
_SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]
DB_ENV = "HIL_HYPOTHESIS_DB"


def example_database(spec: str | None):
    """The shared example database ``HIL_HYPOTHESIS_DB`` names (None when unset)."""
    if not spec:
        return None
    if spec.startswith(("redis://", "rediss://", "unix://")):
        try:
            import redis
            from hypothesis.extra.redis import RedisExampleDatabase
        except ImportError as err:
            raise pytest.UsageError(f"{DB_ENV}={spec}: a Redis example database needs the redis package "
                                    f"(pip install redis): {err}") from None
        return RedisExampleDatabase(redis.Redis.from_url(spec), key_prefix=b"pcds-hil:")
    from hypothesis.database import DirectoryBasedExampleDatabase

    path = Path(spec).expanduser()
    if path.exists() and not path.is_dir():
        raise pytest.UsageError(f"{DB_ENV}={spec}: exists and is not a directory")
    return DirectoryBasedExampleDatabase(str(path))


_SHARED_DB = example_database(os.environ.get(DB_ENV))
_nightly_db = {} if _SHARED_DB is None else {"database": _SHARED_DB}


def _read_only(db):
    from hypothesis.database import ReadOnlyDatabase

    return None if db is None else ReadOnlyDatabase(db)


settings.register_profile(
    "ci", max_examples=3, deadline=None, derandomize=True, database=_read_only(_SHARED_DB),
    phases=(Phase.explicit, Phase.reuse, Phase.generate), suppress_health_check=_SLOW_OK,
    print_blob=True)
settings.register_profile(
    "nightly", max_examples=60, deadline=None, suppress_health_check=_SLOW_OK, print_blob=True, **_nightly_db)
PROFILE_ENV = "HIL_HYPOTHESIS_PROFILE"
FUZZ_DURATION_S = {"ci": 2.5, "nightly": 4.0}
settings.load_profile(os.environ.get(PROFILE_ENV, "ci"))


def active_profile() -> str:
    """Name of the loaded hypothesis profile (``ci`` if it cannot be told)."""
    return getattr(settings, "_current_profile", None) or os.environ.get(PROFILE_ENV, "ci")


# -- options --------------------------------------------------------------------------

def _positive(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from err
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0 s")
    return v


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hil campaigns", "PCDS HIL campaigns (test_campaigns/)")
    group.addoption("--campaign-duration", type=_positive, default=None, metavar="S",
                    help="run length of every paper-campaign run, s (default: the condition's own)")
    group.addoption("--campaign-cells", choices=("all", "asserted"), default="all",
                    help="paper campaign: every cell (default) or only baselines and asserted cells")
    group.addoption("--campaign-table", default=None, metavar="FILE",
                    help="write the session's ours-beside-paper table JSON here "
                         "(default <hil-out>/paper_table.json)")
    group.addoption("--campaign-jobs", type=int, default=None, metavar="N",
                    help="paper campaign: cells run up front N at a time (default 2 in lockstep on 2+ cores, "
                         "1 = each test runs its own cells)")
    group.addoption("--fuzz-duration", type=_positive, default=None, metavar="S",
                    help="run length of each fuzz run, s (default by hypothesis profile)")


# -- the session's paper campaign -------------------------------------------------------

_STATE = pytest.StashKey["CampaignSession"]()


class CampaignSession:
    """Runs of the paper campaign in this session: every cell runs once and is cached.

    Rows for the final table are built from every cell run (any test), in the
    order of the campaign file's matrix (conditions, then controllers).
    """

    def __init__(self, config: pytest.Config, out: Path) -> None:
        from hil.campaign import load_campaign_data

        self.config = config
        self.out = out
        self.mode = config.getoption("--hil-mode", "lockstep")
        env = os.environ.get("HIL_CAMPAIGN_DURATION_S")
        self.duration_s = config.getoption("--campaign-duration", None) or (float(env) if env else None)
        self.data = load_campaign_data()
        self.cells: dict[tuple[str, str], object] = {}
        self._prefetched = False

    def _specs(self, keys):
        from hil.campaign import CampaignSettings, make_cells

        out = []
        for cond, ctrl in keys:
            cs = CampaignSettings(conditions=(cond,), controllers=(ctrl,), mode=self.mode,
                                  duration_s=self.duration_s, out=str(self.out))
            out += [c for c in make_cells(cs, self.data, self.out) if c.controller == ctrl]
        return out

    def run(self, condition: str, controller: str):
        """Run (once per session) one cell of the paper campaign; returns its CellRun."""
        from hil.campaign.engine import run_cell

        key = (condition, controller)
        if key not in self.cells:
            [spec] = self._specs([key])
            self.cells[key] = run_cell(spec)
        return self.cells[key]

    def prefetch(self, items, cells_option: str = "all") -> None:
        """Run every paper cell the session's collected tests will ask for, ``jobs`` at a time, once.

        Lockstep results do not depend on timing, so running the cells up front
        in parallel (``--campaign-jobs``, default 2 in lockstep on 2+ cores) changes
        no number; each test then only judges its cell.
        """
        if self._prefetched:
            return
        self._prefetched = True
        from hil.campaign import default_jobs, run_cells

        base = self.data.baseline
        wanted: list[tuple[str, str]] = []
        for item in items:
            params = getattr(getattr(item, "callspec", None), "params", {})
            if getattr(item, "originalname", None) != "test_paper_cell" or "condition" not in params:
                continue
            cond, ctrl = params["condition"], params["controller"]
            if cells_option == "asserted" and ctrl != base and self.data.threshold(cond, ctrl) is None:
                ctrl = base
            for key in ((cond, base), (cond, ctrl)):
                if key not in wanted and key not in self.cells:
                    wanted.append(key)
        jobs = self.config.getoption("--campaign-jobs", None) or default_jobs(self.mode)
        if len(wanted) < 2 or jobs < 2:
            return  # nothing to gain: the tests run their cells one by one
        specs = self._specs(wanted)
        for spec, cell in zip(specs, run_cells(specs, jobs=jobs)):
            self.cells[(spec.condition, spec.controller)] = cell

    def rows(self) -> list[dict]:
        from hil.campaign import build_rows

        order_c = {c: i for i, c in enumerate(self.data.conditions)}
        order_k = {c: i for i, c in enumerate(self.data.controllers)}
        cells = sorted(self.cells.values(), key=lambda c: (order_c.get(c.condition, 99), c.condition,
                                                            order_k.get(c.controller, 99)))
        return build_rows(cells, self.data, base_dir=self.out)


@pytest.fixture(scope="session")
def campaign(request: pytest.FixtureRequest, hil_out: Path) -> CampaignSession:
    """The session's :class:`CampaignSession` (runs under ``<hil-out>/paper``)."""
    state = request.config.stash.get(_STATE, None)
    if state is None:
        state = CampaignSession(request.config, hil_out / "paper")
        request.config.stash[_STATE] = state
    return state


@pytest.fixture(scope="session")
def fuzz_duration_s(request: pytest.FixtureRequest) -> float:
    """Run length of each fuzz run (option, env, else by hypothesis profile)."""
    opt = request.config.getoption("--fuzz-duration", None)
    env = os.environ.get("HIL_FUZZ_DURATION_S")
    return float(opt or env or FUZZ_DURATION_S.get(active_profile(), 2.5))


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    """Print the campaign's ours-beside-paper table and write it as JSON."""
    state = config.stash.get(_STATE, None)
    if state is None or not state.cells:
        return
    from hil.campaign import CampaignVerdict, format_table, write_paper_table

    rows = state.rows()
    opt = config.getoption("--campaign-table", None)
    path = Path(opt) if opt else state.out / "paper_table.json"
    write_paper_table(path, rows, state.data, mode=state.mode, duration_s=state.duration_s,
                      source="pytest test_campaigns")
    terminalreporter.section("paper campaign: ours beside the paper")
    for line in format_table(rows).splitlines():
        terminalreporter.write_line(line)
    verdict = CampaignVerdict.of(rows)
    terminalreporter.write_line(verdict.conformance_line())
    terminalreporter.write_line(verdict.line())
    terminalreporter.write_line(f"table written to {path}")
