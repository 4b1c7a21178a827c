"""Every setting is declared once; flags, environment, documents and docs all derive from the declarations."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from dut_adapters.launch.doubles import DoubleOptions
from dut_adapters.reference.options import ReferenceOptions
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared import settings
from hil_shared.bus import BusConfig
from hil_shared.errors import ConfigError
from hil.live_view import ViewSettings
from hil.campaign.executors import ExecutorSettings
from hil.campaign.paper_options import CampaignSettings
from hil.campaign.runner import FileCampaignSettings
from hil.cli.diff import DiffSettings
from hil.cli.report import ReportSettings
from hil.history import TrendsSettings
from hil.settings_doc import BEGIN, END, tables
from hil.spec import DutChoice
from hil_shared.run_settings import RunSettings

ROOT = Path(__file__).resolve().parents[1]
TABLES = (RunSettings, BusConfig, DutChoice, ReferenceOptions, RuntimeOptions, CampaignSettings, DoubleOptions,
          ExecutorSettings, TrendsSettings, DiffSettings, ReportSettings, FileCampaignSettings)
#: CLI flags that are presentation, not settings (they change what is printed, not what runs)
PRESENTATION = {"-h", "--help", "--quiet", "-q", "--json", "--version", "--progress", "--spec", "--run-dir",
                "--summary-stdout",
                "-o"}


def _declarations():
    for cls in TABLES:
        for s in settings.settings_of(cls):
            yield cls, s


def test_every_name_is_declared_once_or_borrowed_from_its_one_declaration():
    owners: dict[str, list] = {}
    for cls, s in _declarations():
        owners.setdefault(s.name, []).append((cls, s))
    for name, decls in owners.items():
        own = [(c, s) for c, s in decls if s.borrowed_from is None]
        assert len(own) <= 1, f"{name} is declared in {[c.__name__ for c, _ in own]}"
        for cls, s in decls:
            if s.borrowed_from is not None:
                module, owner, field = s.borrowed_from.rsplit(".", 2)
                assert field == name and own and own[0][0].__name__ == owner, (cls, name, s.borrowed_from)
                original = own[0][1]
                assert (s.key.unit, s.key.min, s.key.max, s.env, s.kind, s.key.description) == (
                    original.key.unit, original.key.min, original.key.max, original.env, original.kind,
                    original.key.description), name


def test_every_environment_variable_is_declared_once():
    envs: dict[str, str] = {}
    for cls, s in _declarations():
        if s.env and s.borrowed_from is None:
            assert s.env not in envs, f"{s.env}: {envs.get(s.env)} and {cls.__name__}.{s.name}"
            envs[s.env] = f"{cls.__name__}.{s.name}"
    assert {"HIL_PERIOD_S", "HIL_CAN_INTERFACE", "HIL_CAN_CHANNEL", "HIL_CAN_PORT", "HIL_DBC",
            "HIL_DUT_REPORT"} <= set(envs)


def _flags(parser: argparse.ArgumentParser) -> set[str]:
    out = set()
    for action in parser._actions:  # argparse keeps them here; there is no public accessor
        if isinstance(action, argparse._SubParsersAction):
            continue
        out.update(action.option_strings)
    return out


def _declared_flags(*classes) -> set[str]:
    out = set()
    for cls in classes:
        for name in settings.declared_names(cls):
            out |= {"--" + name.replace("_", "-"), "--no-" + name.replace("_", "-")}
    return out


@pytest.mark.parametrize("command, classes", [
    ("run", (RunSettings, DutChoice, ReferenceOptions, FileCampaignSettings, ViewSettings)),
    ("campaign", (CampaignSettings, FileCampaignSettings)),
    ("diff", (DiffSettings,)),
    ("trends", (TrendsSettings,)),
    ("report", (ReportSettings,)),
])
def test_every_flag_of_a_command_comes_from_a_declaration(command, classes):
    from hil.cli import build_parser

    parser = build_parser(only=command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    stray = _flags(sub) - _declared_flags(*classes) - PRESENTATION
    assert stray == set()


def test_the_emulator_and_the_reference_dut_take_only_declared_flags():
    from plant_emulator.session import build_parser

    assert _flags(build_parser()) - _declared_flags(RunSettings) - PRESENTATION == set()
    p = argparse.ArgumentParser()
    settings.add_arguments(p, ReferenceOptions)
    settings.add_arguments(p, RuntimeOptions)
    assert _flags(p) - _declared_flags(ReferenceOptions, RuntimeOptions) - PRESENTATION == set()


def test_spec_json_settings_are_exactly_the_emulator_scoped_run_settings():
    s = RunSettings(condition="table1-1")
    keys = set(s.emulator_part())
    declared = {x.name for x in settings.settings_of(RunSettings) if "emulator" in x.scopes}
    assert keys == declared and "out" not in keys and "limit" not in keys


def test_values_round_trip_through_argv_and_json():
    s = RunSettings(condition="table2-1", mode="realtime", duration_s=2.5, plant_set={"pump.D_p": 6e-7},
                    record=False, limit=("safe_stop off",), bus=BusConfig(interface="socketcan", channel="vcan0"))
    p = argparse.ArgumentParser()
    settings.add_arguments(p, RunSettings)
    back = settings.load(RunSettings, args=p.parse_args(settings.to_argv(s)), use_env=False)
    assert back == s
    assert settings.load(RunSettings, file_values=settings.to_mapping(s), use_env=False) == s


def test_bad_values_name_the_setting_and_the_allowed_range():
    with pytest.raises(ConfigError, match=r"period_s.*\[1e-05, 0.1\]"):
        RunSettings(period_s=1.0)
    with pytest.raises(ConfigError, match="unknown setting 'modee'"):
        settings.load(RunSettings, file_values={"modee": "lockstep"})
    with pytest.raises(ConfigError, match="HIL_CAN_PORT"):
        settings.load(BusConfig, environ={"HIL_CAN_PORT": "not-a-port"})


def test_the_settings_page_equals_the_declarations():
    text = (ROOT / "docs" / "settings.md").read_text()
    block = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert block == tables().strip(), "docs/settings.md is stale: regenerate it with hil.settings_doc"


def test_no_module_but_the_run_directory_module_spells_its_file_names():
    names = ("result.json", "emulator.json", "dut_report.json", "spec.json", "run_spec.json", "recording.mcap",
             "recording.rrd", "dut.stdout", "dut.stderr", "emulator.stdout", "emulator.stderr")
    pattern = re.compile("|".join(re.escape(f'"{n}"') + "|" + re.escape(f"'{n}'") for n in names))
    offenders = []
    for pkg in ("hil", "hil_shared", "plant_emulator", "dut_adapters", "reports"):
        for f in (ROOT / pkg).rglob("*.py"):
            if f.name == "rundir.py" and f.parent.name == "hil_shared":
                continue
            for i, line in enumerate(f.read_text().splitlines(), 1):
                if pattern.search(line):
                    offenders.append(f"{f.relative_to(ROOT)}:{i}: {line.strip()}")
    assert offenders == []
