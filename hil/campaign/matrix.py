"""A campaign file expanded into cells, and the plan printed before anything runs (``hil campaign FILE --plan``).

Cell order: firmware, then condition, seed, plant variant, fault schedule (the
last axis varies fastest).  Each :class:`MatrixCell` carries its labels (the
key a baseline is matched by) and the :class:`~hil.spec.RunRequest` it runs.
Each cell writes its run directory under ``OUT/cells/<cell id>/``.
"""

from __future__ import annotations

import dataclasses
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from dut_adapters.reference.options import ReferenceOptions
from hil.campaign.engine import CellSpec
from hil.campaign.file import CELL_AXES, CampaignFile, FirmwareEntry
from hil.spec import DutChoice, RunRequest
from hil_shared.errors import ConfigError
from hil_shared.run_settings import RunSettings

#: how long a firmware's version_cmd may take, and how much of its output is read
VERSION_CMD_TIMEOUT_S = 30.0
VERSION_MAX_CHARS = 200


@dataclass(frozen=True)
class MatrixCell:
    """One cell of a campaign file's matrix: its labels and the run it asks for."""

    labels: Mapping[str, Any]  # firmware, condition, seed, plant, faults
    request: RunRequest
    firmware: FirmwareEntry
    version: str | None
    #: the campaign file's [baseline] relative limits (judged when a baseline is given)
    baseline_limits: tuple = ()
    #: the engine's label of the cell (default: the key less the condition; a ``[paper]`` cell: the firmware)
    label: str | None = None
    #: index of the plant variant a ``[paper]`` cell reruns on (``--variants``; None: the nominal plant)
    variant: int | None = None
    #: a ``[paper]`` cell other than the baseline: the campaign file, and the baseline's cell of its condition
    #: (its reductions are judged against that run: :func:`hil.campaign.paper.judge_cell`)
    paper_file: Path | None = None
    paper_baseline: "MatrixCell | None" = None

    @property
    def key(self) -> str:
        """``firmware/condition/seed/plant/faults``: what a baseline's same cell is found by."""
        return cell_key(self.labels)

    @property
    def cell_id(self) -> str:
        """The cell's directory name (``acme__table1-1__s0__band-1__none``)."""
        return "__".join(_seed_text(v) if k == "seed" else str(v) for k, v in self.labels.items())

    def spec(self) -> CellSpec:
        """The engine's cell: the condition, and the rest of the key as its label (progress lines)."""
        rest = "/".join(_seed_text(v) if k == "seed" else str(v) for k, v in self.labels.items() if k != "condition")
        return CellSpec(condition=str(self.labels["condition"]), controller=self.label or rest, request=self.request,
                        variant=self.variant)


def _seed_text(seed: Any) -> str:
    return "sdefault" if seed is None else f"s{seed}"


def cell_key(labels: Mapping[str, Any]) -> str:
    return "/".join(_seed_text(labels.get("seed")) if a == "seed" else str(labels.get(a)) for a in CELL_AXES)


def placeholders(argv: Sequence[str], campaign_dir: Path) -> tuple[str, ...]:
    """``{python}`` (this interpreter) and ``{campaign_dir}`` (the campaign file's folder) in a command line."""
    import sys

    return tuple(a.replace("{python}", sys.executable).replace("{campaign_dir}", str(campaign_dir)) for a in argv)


def resolve_version(fw: FirmwareEntry, cwd: Path) -> str | None:
    """The firmware's version: the declared text, or the first line its ``version_cmd`` prints (run once, in the
    campaign file's folder)."""
    if fw.version_cmd is None:
        return fw.version
    try:
        done = subprocess.run(list(placeholders(fw.version_cmd, cwd)), cwd=cwd, stdin=subprocess.DEVNULL, capture_output=True,
                              timeout=VERSION_CMD_TIMEOUT_S, check=False)
    except FileNotFoundError:
        raise ConfigError(f"firmware {fw.name}: version_cmd {fw.version_cmd[0]!r}: no such program") from None
    except subprocess.TimeoutExpired:
        raise ConfigError(f"firmware {fw.name}: version_cmd did not finish within {VERSION_CMD_TIMEOUT_S:g} s") \
            from None
    except OSError as err:
        raise ConfigError(f"firmware {fw.name}: version_cmd cannot run: {err}") from None
    text = done.stdout[:4096].decode("utf-8", "replace").strip().splitlines()
    if done.returncode != 0 or not text or not text[0].strip():
        err = done.stderr[:400].decode("utf-8", "replace").strip()
        raise ConfigError(f"firmware {fw.name}: version_cmd exited {done.returncode} without a version line"
                          + (f"; its stderr: {err}" if err else ""))
    return text[0].strip()[:VERSION_MAX_CHARS]


def plant_variants(cf: CampaignFile) -> list[tuple[str, str | None, dict[str, Any]]]:
    """``(name, plant file or None, overrides)`` for every plant variant: a ``draws = N`` entry gives N of them.

    Draws are :func:`plant_emulator.model.uncertainty.draw_variants` with the entry's seed (from the bands of
    the entry's plant file, or the packaged one): the same plants on every night with that seed.
    """
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.uncertainty import draw_variants

    out = []
    for e in cf.plants:
        file = str(e.file) if e.file is not None else None
        if not e.draws:
            out.append((e.name, file, dict(e.set)))
            continue
        params = load_plant_params(file) if file else load_plant_params()
        for i, draw in enumerate(draw_variants(e.draws, seed=e.seed, params=params, keys=e.keys)):
            out.append((f"{e.name}-{i}", file, {**draw, **e.set}))
    return out


def expand(cf: CampaignFile, out: Path, *, bus: Any = None, versions: Mapping[str, str | None] | None = None,
           dut_args: Sequence[str] = (), overlay: Mapping[str, Any] | None = None) -> list[MatrixCell]:
    """Every cell of the file's matrix; ``versions`` (firmware name -> version) skips running ``version_cmd``.

    ``dut_args`` are appended to every external firmware's command (``hil campaign FILE -- ARGS``).
    ``overlay`` (run settings by name) is set on every cell's run last: the options of ``hil campaign
    paper`` (mode, duration, seed, plant overrides, limits, recording, output) that a ``[paper]`` file
    leaves to the command line.  A ``[paper]`` file's firmware is named by its controller id, which the
    run already calls it, so its runs get no ``dut_name``, and each cell's label is that id.
    """
    paper = cf.paper is not None
    versions = dict(versions) if versions is not None else {f.name: resolve_version(f, cf.path.parent)
                                                            for f in cf.firmware}
    plants = plant_variants(cf)
    cells = []
    for fw in cf.firmware:
        if fw.cmd is not None:
            dut = DutChoice(dut_cmd=placeholders(fw.cmd, cf.path.parent) + tuple(dut_args), dut_env=dict(fw.env),
                            dut_adapter=fw.adapter, dut_name=None if paper else fw.name,
                            firmware_version=versions.get(fw.name))
            ref = ReferenceOptions()
        else:
            dut = DutChoice(controller=fw.controller, dut_name=None if paper else fw.name,
                            firmware_version=versions.get(fw.name))
            ref = ReferenceOptions(controller=fw.controller, nominal_set=dict(fw.nominal_set))
        for cond in fw.conditions or cf.conditions:
            for seed in cf.seeds:
                for plant_name, plant_file, plant_set in plants:
                    for fe in cf.faults:
                        labels = {"firmware": fw.name, "condition": cond, "seed": seed, "plant": plant_name,
                                  "faults": fe.name}
                        lims = cf.limits_for(labels)
                        cell = MatrixCell(labels=labels, request=RunRequest(), firmware=fw,
                                          version=versions.get(fw.name), baseline_limits=tuple(cf.baseline),
                                          label=fw.name if paper else None)
                        values: dict[str, Any] = dict(
                            condition=cond, conditions_file=cf.conditions_file, mode=cf.mode,
                            duration_s=cf.duration_s, seed=seed, plant_params=plant_file, plant_set=plant_set,
                            faults=tuple(dict(f) for f in fe.faults), limit=tuple(lim.text() for lim in lims),
                            record=cf.record, out=str(out / "cells" / cell.cell_id))
                        if bus is not None:
                            values["bus"] = bus
                        values.update(overlay or {})
                        req = RunRequest(settings=RunSettings(**values), dut=dut, reference=ref)
                        cells.append(dataclasses.replace(cell, request=req))
    return _with_paper_baselines(cells, cf.path, cf.paper.baseline) if cf.paper is not None else cells


def _with_paper_baselines(cells: Sequence[MatrixCell], path: Path, baseline: str) -> list[MatrixCell]:
    """Every non-baseline cell of a ``[paper]`` file told the baseline's cell with its other labels."""
    def rest(c: MatrixCell) -> tuple:
        return tuple((k, v) for k, v in c.labels.items() if k != "firmware")

    base = {rest(c): c for c in cells if c.firmware.name == baseline}
    return [c if c.firmware.name == baseline
            else dataclasses.replace(c, paper_file=path, paper_baseline=base.get(rest(c))) for c in cells]


# -- the plan ----------------------------------------------------------------------------------

#: wall seconds one cell costs beyond its simulated time (start-up of the emulator and DUT processes,
#: the compiled model's cache load, the recording's close), and wall seconds per simulated second in
#: lockstep; both measured on this 2-core machine at a quiet moment (docs/campaigns.md, "The plan")
CELL_OVERHEAD_S = 8.0
LOCKSTEP_WALL_PER_SIM = 1.3
#: a plain Python loop of 2 million additions on the machine the figures above were measured on
REFERENCE_PROBE_S = 0.12


def cpu_probe_s() -> float:
    """Seconds this machine takes for a plain loop of 2 million additions (the speed the estimate scales with)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(2_000_000):
        x += i
    return time.perf_counter() - t0


def estimate_wall_s(cells: Sequence[MatrixCell], jobs: int, probe_s: float | None = None) -> float:
    """Wall time the cells should take at ``jobs`` at a time, scaled by this machine's speed now."""
    probe = cpu_probe_s() if probe_s is None else probe_s
    slow = max(1.0, probe / REFERENCE_PROBE_S)
    total = 0.0
    for c in cells:
        sim = c.spec().planned_s
        per_sim = 1.0 if c.request.settings.mode == "realtime" else LOCKSTEP_WALL_PER_SIM * slow
        total += CELL_OVERHEAD_S * slow + sim * per_sim
    return total / max(1, jobs if cells and cells[0].request.settings.mode != "realtime" else 1)


def plan_text(cf: CampaignFile, cells: Sequence[MatrixCell], jobs: int, probe_s: float | None = None) -> str:
    """The plan: the matrix's axes, one line per cell (labels, limits), the simulated total and the estimate."""
    probe = cpu_probe_s() if probe_s is None else probe_s
    plants = [p[0] for p in plant_variants(cf)]
    lines = [f"campaign {cf.name} ({cf.path})",
             f"  firmware:   " + ", ".join(f"{c.firmware.name} {c.version or '(no version)'} = "
                                           f"{_dut_text(c)}" for c in _first_per_firmware(cells)),
             f"  conditions: {', '.join(cf.conditions)}",
             f"  seeds:      {', '.join(_seed_text(s)[1:] for s in cf.seeds)}",
             f"  plants:     {', '.join(plants)}",
             f"  faults:     {', '.join(f.name for f in cf.faults)}",
             f"  mode:       {cf.mode}" + (f", every cell {cf.duration_s:g} s" if cf.duration_s else ""),
             f"  baseline:   " + ("; ".join(r.text() for r in cf.baseline) if cf.baseline else "(none declared)"),
             *([f"  judged:     against the paper's figures in {cf.paper.figures}: each firmware's reductions of "
                f"the paper's max and mean force error (paper_max_force_error_N, paper_mean_force_error_N) "
                f"against {cf.paper.baseline} on the same condition (hil campaign paper)"] if cf.paper else []),
             "", f"{len(cells)} cells:"]
    width = max((len(c.key) for c in cells), default=0)
    for i, c in enumerate(cells, 1):
        s = c.request.settings
        sim = c.spec().planned_s
        lines.append(f"  {i:>4}  {c.key:<{width}}  {sim:5.1f} s  limits: the condition's"
                     + (f" + {', '.join(s.limit)}" if s.limit else ""))
    sim_total = sum(c.spec().planned_s for c in cells)
    est = estimate_wall_s(cells, jobs, probe)
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines += ["", f"{sim_total:.1f} s simulated in {len(cells)} cells, {jobs} at a time: about {est / 60:.1f} min "
                  f"of wall time ({est:.0f} s; CPU probe {probe:.3f} s against {REFERENCE_PROBE_S} s quiet, "
                  f"load {load:.1f})"]
    return "\n".join(lines)


def _dut_text(c: MatrixCell) -> str:
    import shlex

    d = c.request.dut
    return shlex.join(d.dut_cmd) if d.dut_cmd else f"reference controller {d.controller}"


def _first_per_firmware(cells: Sequence[MatrixCell]) -> list[MatrixCell]:
    seen: dict[str, MatrixCell] = {}
    for c in cells:
        seen.setdefault(c.firmware.name, c)
    return list(seen.values())
