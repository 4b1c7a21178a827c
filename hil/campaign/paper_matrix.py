"""The cells of a ``[paper]`` campaign file under the options of ``hil campaign paper``.

The file (``paper_campaign.toml``, or a user's file of that form, or an older figures
file with its own ``[matrix]``) says which firmware runs on which condition; the
options (:class:`~hil.campaign.paper_options.CampaignSettings`) pick conditions and
controllers, swap in the user's firmware (``--dut-cmd``, ``{controller}`` replaced by
each cell's controller id) and set every cell's run options.  The cells are expanded
by the campaign-file expansion itself (:func:`hil.campaign.matrix.expand`, with those
run options as its overlay); this module only states which firmware entries the
options select, orders the cells condition by condition with the baseline first (the
reductions of a condition need its baseline), and adds the ``--variants`` cells.
"""

from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path
from typing import Sequence

from hil.campaign.data import CampaignData
from hil.campaign.engine import CellSpec
from hil.campaign.file import CampaignFile, FirmwareEntry, PaperJudgement
from hil.campaign.matrix import MatrixCell, expand
from hil.campaign.paper_options import CampaignSettings
from hil_shared.errors import ConfigError


def dut_cmd_for(dut_cmd: Sequence[str] | None, controller: str) -> list[str] | None:
    """The DUT command of one cell: ``{controller}`` in any argument is replaced by the controller id."""
    if dut_cmd is None:
        return None
    return [a.replace("{controller}", controller) for a in dut_cmd]


def _uses_placeholder(dut_cmd: Sequence[str] | None) -> bool:
    return dut_cmd is not None and any("{controller}" in a for a in dut_cmd)


def selected_file(cs: CampaignSettings, data: CampaignData) -> tuple[CampaignFile, list[str]]:
    """The campaign file the options select (its firmware and conditions), and its condition order.

    Firmware entries are named by their controller id; the baseline always runs, first, on
    every selected condition; any other runs on the selected conditions its entry allows.
    With ``dut_cmd`` every entry is that command (``{controller}`` replaced).
    """
    from dut_adapters.reference.control import CONTROLLERS

    bad = [c for c in cs.controllers if c not in CONTROLLERS]
    if bad:
        raise ConfigError(f"campaign controllers: unknown {', '.join(bad)}; expected from {', '.join(CONTROLLERS)}")
    ctrls = list(dict.fromkeys(cs.controllers or data.controllers))
    if data.baseline in ctrls:
        ctrls.remove(data.baseline)
    ctrls.insert(0, data.baseline)  # the baseline always runs: reductions need it
    conds = list(cs.conditions or data.conditions)
    firmware = []
    for ctrl in ctrls:
        only = data.conditions_of.get(ctrl) if ctrl != data.baseline else None
        mine = tuple(c for c in conds if only is None or c in only)
        if not mine:
            continue  # the campaign file runs this controller on other conditions only
        cmd = dut_cmd_for(cs.dut_cmd, ctrl)
        firmware.append(FirmwareEntry(name=ctrl, cmd=tuple(cmd) if cmd is not None else None,
                                      controller=None if cmd is not None else ctrl,
                                      nominal_set={} if cmd is not None else dict(cs.nominal_set), conditions=mine))
    cf = CampaignFile(path=Path(data.campaign_path or data.path), name="paper", firmware=tuple(firmware),
                      conditions=tuple(conds), mode=cs.mode,
                      paper=PaperJudgement(figures=Path(data.path), baseline=data.baseline))
    return cf, conds


def paper_cells(cs: CampaignSettings, data: CampaignData, out: Path) -> list[MatrixCell]:
    """Every cell of the paper campaign in ``out`` (runs in ``out/runs``), baseline first within each condition.

    With ``dut_cmd`` the named firmware runs in every cell, the baseline's included; without
    ``{controller}`` in it the firmware is one law, so a campaign of more than the baseline
    is refused before anything starts (:func:`check_firmware_runs_everywhere`).
    """
    cf, conds = selected_file(cs, data)
    overlay = dict(conditions_file=cs.conditions_file, mode=cs.mode, duration_s=cs.duration_s, seed=cs.seed,
                   plant_set=cs.plant_set, limit=cs.limit, record=cs.record, bus=cs.bus, out=str(out / "runs"),
                   recording_profile=cs.recording_profile or ("lean" if cs.mode == "lockstep" else "full"))
    cells = expand(cf, out, versions={}, overlay=overlay)
    order = [f.name for f in cf.firmware]
    cells.sort(key=lambda c: (conds.index(c.labels["condition"]), order.index(c.firmware.name)))
    check_firmware_runs_everywhere(cs.dut_cmd, [c.spec() for c in cells], data.baseline)
    return cells + variant_cells(cs, data, cells)


def make_cells(cs: CampaignSettings, data: CampaignData, out: Path) -> list[CellSpec]:
    """The engine's cells of the paper campaign (:func:`paper_cells`)."""
    return [c.spec() for c in paper_cells(cs, data, out)]


def check_firmware_runs_everywhere(dut_cmd: Sequence[str] | None, cells: Sequence[CellSpec], baseline: str) -> None:
    """ConfigError unless every cell runs the firmware named (a one-law command runs one controller only)."""
    if dut_cmd is None or _uses_placeholder(dut_cmd):
        return
    others = [f"{c.condition}/{c.controller}" for c in cells if c.controller != baseline]
    if others:
        raise ConfigError(
            f"--dut-cmd {shlex.join(dut_cmd)} has no {{controller}} placeholder, so it is one control law and "
            f"would not run as {len(others)} cell(s): {', '.join(others[:8])}{' ...' if len(others) > 8 else ''}; "
            f"give --controllers {baseline} to run it as the baseline on every condition, or put {{controller}} "
            f"in the command (e.g. --dut-cmd ./my_fw --law {{controller}}) for firmware that implements every law")


def variant_cells(cs: CampaignSettings, data: CampaignData, cells: Sequence[MatrixCell]) -> list[MatrixCell]:
    """The asserted cells and their baselines again on ``cs.variants`` plant variants from the uncertainty bands.

    Variant ``i`` is :func:`plant_emulator.model.uncertainty.draw_variants` with ``cs.variant_seed``: the
    same plants for every cell and every campaign with that seed; the campaign's own ``plant_set`` is
    applied on top.
    """
    if not cs.variants:
        return []
    from plant_emulator.model.uncertainty import draw_variants

    def cond_ctrl(c: MatrixCell) -> tuple[str, str]:
        return str(c.labels["condition"]), c.firmware.name

    plants = draw_variants(cs.variants, seed=cs.variant_seed)
    asserted = {cond_ctrl(c)[0] for c in cells if data.threshold(*cond_ctrl(c)) is not None}
    out = []
    for c in cells:
        cond, ctrl = cond_ctrl(c)
        if cond not in asserted or (ctrl != data.baseline and data.threshold(cond, ctrl) is None):
            continue
        for i, plant in enumerate(plants):
            s = c.request.settings
            req = dataclasses.replace(c.request, settings=dataclasses.replace(s, plant_set={**plant, **s.plant_set}))
            out.append(dataclasses.replace(c, request=req, variant=i, paper_file=None, paper_baseline=None))
    return out
