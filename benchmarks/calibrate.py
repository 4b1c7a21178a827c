"""In-process cells: the plant and the reference DUT's measurement path and controller in one Python loop.

    python benchmarks/calibrate.py [--conditions ID,...] [--controllers NAME,...]
                                   [--set plant.key=VALUE ...] [--nominal FILE] [--nominal-set key=VALUE ...]
                                   [--duration S] [--jobs N] [--json FILE]

:func:`run_cell` is the one place that runs a cell; the calibration fit
(``benchmarks/calibration_fit.py``), the robustness and window reports call it and
nothing else, so a public in-process runner of the harness can replace it later.
It reproduces one lockstep run (actuation delay 0) without the bus:

* step n: the plant's sensor reading at ``t_n`` (noise + ADC) is rounded as the
  DBC signals round it (1 mV analog, 0.5 rpm speed, 0.01 N force reference) into
  the runtime's :class:`~dut_adapters.runtime.firmware.WireInputs`; the reference
  firmware itself (:class:`~dut_adapters.reference.firmware.ReferenceFirmware`: its
  measurement path -- calibration and Butterworth pressure filters -- and the
  controller) turns them into commands, quantised as the runtime sends them
  (:func:`dut_adapters.runtime.node.command_mV`, 2 mV); the plant integrates
  ``[t_n, t_n + T]`` with them and the rig reference ``x_L_ref(t_n)``;
* force error ``|F_ref(t_n) - F(t_n)|`` on the plant's true force over
  ``t_n >= settle_s`` (:func:`hil_shared.metrics.force_error_stats`), and the same
  with the paper's force (``paper_max_N``, ``paper_mean_N``: F from the pressure
  sensors through the paper's Butterworth, :func:`hil_shared.metrics.paper_force_N`,
  as a run's ``paper_*_force_error_N`` measurements); with ``trace`` the
  arrays come back too, including the force the DUT computes from the raw
  sensor voltages through its calibration (``force_sensed_N``, F = A1 p1 - A2 p2);
* the plant starts with ``reset(x_L0_m = x_L_ref(0))``, the references fade in over
  the condition's ``ramp_s``, the noise seed is the condition's.

The DUT's nominal parameters are its own file (``--nominal``, default the bundled
one) with ``--nominal-set`` overrides; they never follow the plant.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Mapping

import numpy as np

from dut_adapters.reference.control import PAPER_CONTROLLERS
from hil_shared.conditions import PAPER_CONDITION_IDS, Condition, get_condition
from hil_shared.metrics import force_error_stats, paper_force_N, reduction_rate_pct

def _paper_figures() -> tuple[dict, dict]:
    """The paper's figures as the campaign file states them (hil/campaign/paper.toml, [paper]): the one copy."""
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data

    errors: dict[str, dict[str, tuple]] = {}
    reductions: dict[tuple[str, str], tuple] = {}
    for (cond, ctrl), fig in load_campaign_data(DEFAULT_CAMPAIGN_FILE).paper.items():
        errors.setdefault(cond, {})[ctrl] = (fig.get("max_force_error_N"), fig.get("mean_force_error_N"))
        if "max_reduction_pct" in fig or "mean_reduction_pct" in fig:
            reductions[(cond, ctrl)] = (fig.get("max_reduction_pct"), fig.get("mean_reduction_pct"))
    return errors, reductions


#: condition -> controller -> (max N, mean N); (condition, controller) -> (max %, mean %) reductions (None: not reported)
PAPER, PAPER_REDUCTIONS = _paper_figures()
#: the paper's controller forms (the registry's), the ones the calibration runs
CONTROLLERS = PAPER_CONTROLLERS
TRACE_KEYS = ("drive_V", "valve1_V", "valve2_V", "p1_mV", "p2_mV", "ptank_mV", "xL_mV", "speed_rad_s",
              "p1_Pa", "p2_Pa", "x_L_m", "force_sensed_N")


def load_nominal(nominal_path: str | None = None, nominal_set: Mapping[str, Any] | None = None):
    """The DUT's nominal parameters: its file (bundled by default) with overrides."""
    from dut_adapters.reference.nominal import load_nominal_params

    return load_nominal_params(nominal_path, dict(nominal_set or {}))


def run_cell(condition: str | Condition, controller: str, plant_set: Mapping[str, Any] | None = None,
             nominal=None, *, duration_s: float | None = None, period_s: float = 1e-3, comp_gain=None,
             trace: bool = False, settle_s: float | None = None, seed: int | None = None,
             truth: tuple[str, ...] = ()) -> dict:
    """Run one cell in-process; returns ``{"max_N", "mean_N", "rms_N", ...}`` (and arrays if ``trace``).

    ``truth`` names plant truth channels (:attr:`Plant.TRUTH_NAMES`) to return as
    arrays under ``stats["truth"]``, one sample per step before the step is taken.

    ``nominal`` is a :class:`~dut_adapters.reference.nominal.NominalParams`, a dict of
    overrides of the bundled nominal file, or None (the bundled file).  ``plant_set``
    overrides the plant's default parameters.
    """
    from dut_adapters.reference.calibration import Calibration
    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from dut_adapters.runtime.firmware import WireInputs
    from dut_adapters.runtime.node import command_mV
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    cond = get_condition(condition) if isinstance(condition, str) else condition
    changes = {}
    if duration_s is not None:
        changes["duration_s"] = float(duration_s)
    if settle_s is not None:
        changes["settle_s"] = float(settle_s)
    if seed is not None:
        changes["seed"] = int(seed)
    if changes:
        cond = cond.with_overrides(**changes)
    params = load_plant_params(overrides=dict(plant_set or {}), rig=cond.rig)
    if nominal is None or isinstance(nominal, Mapping):
        nominal = load_nominal(None, nominal)
    cal = Calibration.from_nominal(nominal)
    # the reference firmware as the DUT runtime runs it, with this nominal set key by key
    firmware = ReferenceFirmware(ReferenceOptions(controller=controller, nominal_set=dict(nominal.values),
                                                  comp_gain=dict(comp_gain or {})), period_s)
    t = cond.times(period_s)
    n = t.size
    F_ref = cond.force_ref_N(t)
    x_ref = cond.x_L_ref_m(t)
    plant = Plant(params, period_s, cond.seed)
    plant.reset(x_L0_m=float(x_ref[0]))
    force = np.empty(n)
    p_mV = np.empty((2, n))
    log = {k: np.empty(n) for k in TRACE_KEYS} if trace else None
    to_pa = cal.pressure.to_si
    A1, A2 = nominal["cylinder.A1"], nominal["cylinder.A2"]
    names = plant.TRUTH_NAMES
    i_p1, i_p2, i_xl = names.index("p1_Pa"), names.index("p2_Pa"), names.index("load_position_m")
    truth_index = [names.index(name) for name in truth]
    truth_log = np.empty((len(truth_index), n))
    for k in range(n):
        force[k] = plant.force_N
        s = plant.sensor_voltages()
        fr = round(F_ref[k] * 100.0) / 100.0
        p1_mV, p2_mV, pt_mV, xl_mV = round(s.p1_mV), round(s.p2_mV), round(s.ptank_mV), round(s.xL_mV)
        p_mV[0, k], p_mV[1, k] = s.p1_mV, s.p2_mV
        rpm = round(s.motor_speed_rpm * 2.0) * 0.5
        volts = firmware.step(WireInputs(k, k * period_s, fr, p1_mV, p2_mV, pt_mV, xl_mV, rpm))
        d, v1, v2 = (command_mV(v) * 1e-3 for v in volts)
        speed = rpm * 2.0 * math.pi / 60.0
        if trace:
            tv = plant.truth_vector()
            row = (d, v1, v2, p1_mV, p2_mV, pt_mV, xl_mV, speed, tv[i_p1], tv[i_p2], tv[i_xl],
                   A1 * to_pa(p1_mV) - A2 * to_pa(p2_mV))
            for key, value in zip(TRACE_KEYS, row):
                log[key][k] = value
        if truth_index:
            truth_log[:, k] = plant.truth_vector()[truth_index]
        plant.step(d, v1, v2, float(x_ref[k]))
    stats = force_error_stats(t, F_ref, force, cond.settle_s)
    # the paper's figure: F from the sensor voltages (the rig's true calibration) through the paper's Butterworth
    gain, offset = params["sensors.p_gain"], params["sensors.p_offset"]
    f_paper = paper_force_N((p_mV[0] - offset) / gain, (p_mV[1] - offset) / gain, params["cylinder.A1"],
                            params["cylinder.A2"], period_s)
    paper = force_error_stats(t, F_ref, f_paper, cond.settle_s)
    stats.update(condition=cond.id, controller=controller, paper_max_N=paper["max_N"], paper_mean_N=paper["mean_N"])
    if trace:
        stats.update(t_s=t, force_ref_N=F_ref, force_N=force, **log)
    if truth:
        stats["truth"] = dict(zip(truth, truth_log))
        stats["t_s"] = t
    return stats


#: kept for callers of the earlier name
run_case = run_cell


def _job(args):
    cid, ctl, plant_set, nominal, duration, kw = args
    try:
        return run_cell(cid, ctl, plant_set, nominal, duration_s=duration, **kw)
    except Exception as err:  # noqa: BLE001 - a diverged cell is a result too
        return {"condition": cid, "controller": ctl, "max_N": None, "mean_N": None, "error": f"{type(err).__name__}: {err}"}


def run_cells(cells, plant_set=None, nominal=None, *, duration_s=None, jobs: int = 2, executor=None,
              **cell_kw) -> dict:
    """Run ``[(condition, controller), ...]``; ``{(condition, controller): stats}``.

    ``nominal``: one nominal (NominalParams or overrides dict) for all cells, or a
    mapping ``{(condition, controller): nominal}`` per cell.  ``executor``: a process
    pool to use (else one is made for this call when ``jobs > 1``); ``cell_kw`` go to
    :func:`run_cell` (``trace``, ``settle_s``, ...).
    """
    per_cell = isinstance(nominal, Mapping) and any(isinstance(k, tuple) for k in nominal)
    todo = [(c, k, dict(plant_set or {}), nominal.get((c, k)) if per_cell else nominal, duration_s, cell_kw)
            for c, k in cells]
    # longest first, so two workers finish together
    order = sorted(range(len(todo)), key=lambda i: -get_condition(todo[i][0]).duration_s)
    if executor is not None:
        results = list(executor.map(_job, [todo[i] for i in order]))
    elif jobs > 1 and len(todo) > 1:
        with ProcessPoolExecutor(min(jobs, 2)) as ex:
            results = list(ex.map(_job, [todo[i] for i in order]))
    else:
        results = [_job(todo[i]) for i in order]
    return {(r["condition"], r["controller"]): r for r in results}


def run_matrix(conditions, controllers, plant_set=None, nominal=None, *, duration_s=None, jobs: int = 2) -> dict:
    """All cells of ``conditions`` x ``controllers``."""
    return run_cells([(c, k) for c in conditions for k in controllers], plant_set, nominal,
                     duration_s=duration_s, jobs=jobs)


def _fmt(x, w=7):
    return f"{x:{w}.1f}" if isinstance(x, (int, float)) and x is not None and math.isfinite(x) else " " * (w - 1) + "-"


def table(res: Mapping, conditions, controllers) -> str:
    """Markdown table: ours max / mean (paper), reduction vs our PID (paper)."""
    lines = ["| condition | controller | max N (paper) | mean N (paper) | max red. % (paper) | mean red. % (paper) |",
             "|---|---|---|---|---|---|"]
    for c in conditions:
        pid = res.get((c, "pid"), {})
        for k in controllers:
            r = res.get((c, k))
            if r is None:
                continue
            pp = PAPER.get(c, {}).get(k, (None, None))
            red = [None, None]
            pred = list(PAPER_REDUCTIONS.get((c, k), (None, None)))
            for i, key in enumerate(("max_N", "mean_N")):
                if k != "pid" and pid.get(key) and r.get(key) is not None:
                    red[i] = reduction_rate_pct(pid[key], r[key])
            err = f" ({r['error']})" if r.get("error") else ""
            lines.append(f"| {c} | {k} | {_fmt(r.get('max_N'))} ({_fmt(pp[0]).strip()}) | {_fmt(r.get('mean_N'))} "
                         f"({_fmt(pp[1]).strip()}) | {_fmt(red[0])} ({_fmt(pred[0]).strip()}) | "
                         f"{_fmt(red[1])} ({_fmt(pred[1]).strip()}){err} |")
    return "\n".join(lines)


def _csv(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _kv(items) -> dict[str, Any]:
    out = {}
    for it in items:
        key, _, val = it.partition("=")
        out[key.strip()] = float(val)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--conditions", type=_csv, default=list(PAPER_CONDITION_IDS))
    p.add_argument("--controllers", type=_csv, default=list(CONTROLLERS))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="plant parameter override")
    p.add_argument("--nominal", default=None, metavar="FILE", help="DUT nominal file (default: the bundled one)")
    p.add_argument("--nominal-set", action="append", default=[], metavar="KEY=VALUE", help="DUT nominal override")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", default=None, help="also write the results here")
    a = p.parse_args(argv)
    nominal = load_nominal(a.nominal, _kv(a.nominal_set))
    res = run_matrix(a.conditions, a.controllers, _kv(a.set), nominal, duration_s=a.duration, jobs=a.jobs)
    print(table(res, a.conditions, a.controllers))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump([{k: v for k, v in r.items()} for r in res.values()], fh, indent=1)
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
