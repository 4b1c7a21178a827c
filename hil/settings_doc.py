"""``docs/settings.md``'s tables, generated from the declarations (a test keeps the page equal to them)."""

from __future__ import annotations

BEGIN = "<!-- generated from the settings declarations: begin -->"
END = "<!-- generated from the settings declarations: end -->"


def tables() -> str:
    """Every settings class as a Markdown table, in the order a user meets them."""
    from dut_adapters.reference.options import ReferenceOptions
    from dut_adapters.runtime.options import RuntimeOptions
    from hil_shared import settings
    from hil.campaign.executors import ExecutorSettings
    from hil.campaign.paper_options import CampaignSettings
    from hil.campaign.runner import FileCampaignSettings
    from hil.cli.diff import DiffSettings
    from hil.cli.export import ExportSettings
    from hil.live_view import ViewSettings
    from hil.cli.report import ReportSettings
    from hil.history import TrendsSettings
    from hil.spec import DutChoice
    from hil_shared.run_settings import RunSettings

    parts = []
    for title, cls, note in (
        ("Run settings (`hil run`, `hil.run(...)`, the emulator's spec.json)", RunSettings,
         "Scopes: flags of `hil run` are the harness-scoped ones; `hil emulate` takes the emulator-scoped ones."),
        ("The DUT choice (`hil run`)", DutChoice, ""),
        ("Live view (`hil run --view`; docs/recording.md)", ViewSettings, ""),
        ("Reference DUT firmware (`python -m dut_adapters.reference`; `--nominal`, `--nominal-set` also on "
         "`hil run`)", ReferenceOptions, ""),
        ("DUT runtime (every runtime-based DUT: the reference DUT, the shared-library host, the test doubles)",
         RuntimeOptions, "`period_s` is the run's own setting, borrowed: the harness sets `HIL_PERIOD_S`."),
        ("Campaign (`hil campaign paper`)", CampaignSettings,
         "Run options here are the run settings' own declarations, borrowed."),
        ("Campaign file (`hil campaign FILE.toml`; `--baseline`, `--baseline-limit`, `--junit` also on `hil run`)",
         FileCampaignSettings, "The matrix, mode and limits are the file's own (docs/campaigns.md)."),
        ("Campaign executors (`hil campaign --executor`, the pytest plugin's `--hil-executor`; docs/nightly.md)",
         ExecutorSettings, ""),
        ("History and trends (`hil trends`; `--history` also on `hil campaign`)", TrendsSettings, ""),
        ("Run and campaign diffs (`hil diff`)", DiffSettings, ""),
        ("Reports (`hil report`)", ReportSettings, ""),
        ("CAN log export (`hil export RUN_DIR`; docs/recording.md)", ExportSettings, ""),
    ):
        parts.append(f"### {title}\n")
        if note:
            parts.append(note + "\n")
        parts.append(settings.markdown_table(cls) + "\n")
    return "\n".join(parts)


def replace_block(text: str) -> str:
    """``text`` with the generated block between the markers replaced by :func:`tables`."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{tables()}\n{END}{tail}"
