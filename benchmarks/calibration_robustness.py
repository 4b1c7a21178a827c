"""Robustness and verdict-window reports of the paper's cells, in-process.

    python benchmarks/calibration_robustness.py variants  [--variants 4] [--seed 1] [--cells C/K,...]
    python benchmarks/calibration_robustness.py nominal   [--draws 8] [--rel 0.3] [--seed 7] [--cells C/K,...]
    python benchmarks/calibration_robustness.py windows   [--cells C/K,...]

* ``variants``: :func:`cell_robustness` runs a cell and its PID baseline on the
  nominal plant and on ``n`` plant variants drawn from the plant file's uncertainty
  bands (:func:`plant_emulator.model.uncertainty.draw_variants`, fixed seed), and
  reports the worst case beside the nominal.  This is the function a campaign
  engine can call per asserted cell.
* ``nominal``: the same cells with the *DUT's* nominal parameters off by
  ``+-rel`` (every physical nominal value at once, random signs, fixed seed):
  how far the firmware may misjudge its rig before a verdict changes.
* ``windows``: each cell's reductions with the metric window starting at 0.5,
  1.0 and 1.5 s, for the plant's true force and for the force the DUT computes
  from the pressure sensors (raw voltages through its calibration, and after its
  150 Hz Butterworth filters).

Every figure comes from :func:`calibrate.run_cell`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import PAPER_REDUCTIONS, load_nominal, run_cell, run_cells  # noqa: E402

from hil_shared.metrics import force_error_stats, reduction_rate_pct  # noqa: E402

#: the asserted cells of the paper campaign (the paper reports a reduction for each)
PAPER_CELLS = tuple(PAPER_REDUCTIONS)
#: nominal keys ``nominal`` perturbs: every physical model value except drawings, set points,
#: the drive's configuration and the sensor calibrations (the team knows those as exactly as they matter)
PERTURBED_NOMINAL_KEYS = (
    "cylinder.V1", "cylinder.V2", "cylinder.C_ce", "fluid.beta_e", "load.m_t", "load.B_p", "load.K",
    "pump.D_p", "pump.C_ip", "valve.omega_v", "valve.zeta_v", "valve.K_d",
    "motor.L", "motor.R", "motor.J", "motor.B_m", "motor.T_c", "motor.K_c", "motor.K_t",
)
WINDOW_STARTS_S = (0.5, 1.0, 1.5)


def _reductions(pid: Mapping, ctl: Mapping) -> tuple[float | None, float | None]:
    return (reduction_rate_pct(pid.get("max_N"), ctl.get("max_N")),
            reduction_rate_pct(pid.get("mean_N"), ctl.get("mean_N")))


def cell_robustness(condition: str, controller: str, *, n: int = 4, seed: int = 1,
                    plant_set: Mapping[str, float] | None = None, nominal=None, executor=None,
                    variants: Sequence[Mapping[str, float]] | None = None, duration_s: float | None = None) -> dict:
    """A cell (and its PID baseline) on the nominal plant and on ``n`` band variants; the worst case beside it.

    Returns ``{"nominal": {max_N, mean_N, pid_max_N, pid_mean_N, max_red_pct, mean_red_pct},
    "variants": [same per variant, with its "plant" overrides], "worst": {...}}``; worst is the
    largest error and the smallest reduction over nominal and variants.
    """
    from plant_emulator.model.uncertainty import draw_variants

    base = dict(plant_set or {})
    plants = [base] + [{**base, **v} for v in (variants if variants is not None else draw_variants(n, seed))]
    rows = []
    for i, plant in enumerate(plants):
        res = run_cells([(condition, "pid"), (condition, controller)], plant, nominal, executor=executor,
                        duration_s=duration_s)
        pid, ctl = res[(condition, "pid")], res[(condition, controller)]
        mx, mn = _reductions(pid, ctl)
        rows.append({"plant": plant, "max_N": ctl.get("max_N"), "mean_N": ctl.get("mean_N"),
                     "pid_max_N": pid.get("max_N"), "pid_mean_N": pid.get("mean_N"),
                     "max_red_pct": mx, "mean_red_pct": mn, "error": ctl.get("error") or pid.get("error")})

    def worst(key: str, fn: Callable) -> float | None:
        vals = [r[key] for r in rows if r[key] is not None]
        return fn(vals) if len(vals) == len(rows) else None

    return {
        "condition": condition, "controller": controller, "seed": seed,
        "nominal": rows[0], "variants": rows[1:],
        "worst": {"max_N": worst("max_N", max), "mean_N": worst("mean_N", max),
                  "max_red_pct": worst("max_red_pct", min), "mean_red_pct": worst("mean_red_pct", min)},
    }


def nominal_perturbations(n: int, rel: float = 0.3, seed: int = 7,
                          keys: Iterable[str] = PERTURBED_NOMINAL_KEYS) -> list[dict[str, float]]:
    """``n`` override sets of the DUT's nominal file: every key times ``1 +- rel``, random signs, fixed seed."""
    base = load_nominal()
    keys = tuple(keys)
    out = []
    for i in range(int(n)):
        rng = np.random.default_rng([int(seed), i])
        signs = rng.choice([-1.0, 1.0], size=len(keys))
        out.append({k: base[k] * (1.0 + s * rel) for k, s in zip(keys, signs)})
    return out


def window_report(condition: str, controller: str, *, plant_set=None, nominal=None,
                  starts: Sequence[float] = WINDOW_STARTS_S) -> dict:
    """Reductions of one cell for each window start, on the true, the sensed and the filtered sensed force."""
    from dut_adapters.reference.biquad import Biquad

    nominal = load_nominal() if nominal is None else nominal
    runs = {k: run_cell(condition, k, plant_set, nominal, trace=True) for k in ("pid", controller)}
    A1, A2 = nominal["cylinder.A1"], nominal["cylinder.A2"]
    g, o = nominal["sensors.pressure_gain_mV_per_Pa"], nominal["sensors.pressure_offset_mV"]

    def filtered_force(r):  # the DUT's own 150 Hz Butterworth on each pressure, then A1 p1 - A2 p2
        out = np.empty(r["t_s"].size)
        f1, f2 = Biquad.butter_lowpass(150.0, 1000.0), Biquad.butter_lowpass(150.0, 1000.0)
        for k, (a, b) in enumerate(zip(r["p1_mV"], r["p2_mV"])):
            out[k] = A1 * f1((a - o) / g) - A2 * f2((b - o) / g)
        return out

    forces = {name: {"true": r["force_N"], "sensed": r["force_sensed_N"], "sensed_filtered": filtered_force(r)}
              for name, r in runs.items()}
    table = {}
    for which in ("true", "sensed", "sensed_filtered"):
        for start in starts:
            stats = {name: force_error_stats(r["t_s"], r["force_ref_N"], forces[name][which], start)
                     for name, r in runs.items()}
            mx, mn = _reductions(stats["pid"], stats[controller])
            table[f"{which}@{start:g}"] = {"max_red_pct": mx, "mean_red_pct": mn,
                                            "pid_max_N": stats["pid"]["max_N"], "max_N": stats[controller]["max_N"],
                                            "pid_mean_N": stats["pid"]["mean_N"], "mean_N": stats[controller]["mean_N"]}
    return {"condition": condition, "controller": controller, "windows": table}


def _cells(text: str | None) -> list[tuple[str, str]]:
    if not text:
        return list(PAPER_CELLS)
    return [tuple(c.split("/")) for c in text.split(",") if c.strip()]  # type: ignore[misc]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    v = sub.add_parser("variants")
    v.add_argument("--variants", type=int, default=4)
    v.add_argument("--seed", type=int, default=1)
    n = sub.add_parser("nominal")
    n.add_argument("--draws", type=int, default=8)
    n.add_argument("--rel", type=float, default=0.3)
    n.add_argument("--seed", type=int, default=7)
    w = sub.add_parser("windows")
    for p in (v, n, w):
        p.add_argument("--cells", default=None, help="condition/controller,... (default: the paper's cells)")
        p.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    cells = _cells(a.cells)
    out = []
    if a.what == "variants":
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(2) as ex:
            for c, k in cells:
                r = cell_robustness(c, k, n=a.variants, seed=a.seed, executor=ex)
                out.append(r)
                nom, wst = r["nominal"], r["worst"]
                print(f"{c} {k}: nominal {nom['max_red_pct']:.1f} / {nom['mean_red_pct']:.1f} %, "
                      f"worst of {a.variants} variants {wst['max_red_pct']:.1f} / {wst['mean_red_pct']:.1f} %; "
                      f"PID nominal {nom['pid_max_N']:.1f} / {nom['pid_mean_N']:.1f} N", flush=True)
    elif a.what == "nominal":
        from concurrent.futures import ProcessPoolExecutor

        draws = nominal_perturbations(a.draws, a.rel, a.seed)
        base = load_nominal()
        with ProcessPoolExecutor(2) as ex:
            for c, k in cells:
                results = []
                ref = run_cells([(c, "pid"), (c, k)], None, base, executor=ex)
                mx0, mn0 = _reductions(ref[(c, "pid")], ref[(c, k)])
                for d in draws:
                    r = run_cells([(c, k)], None, base.with_overrides(d), executor=ex)[(c, k)]
                    results.append(_reductions(ref[(c, "pid")], r))
                mxs = [x for x, _ in results if x is not None]
                mns = [y for _, y in results if y is not None]
                row = {"condition": c, "controller": k, "nominal": (mx0, mn0), "draws": results,
                       "max_red_band": (min(mxs), max(mxs)) if mxs else None,
                       "mean_red_band": (min(mns), max(mns)) if mns else None}
                out.append(row)
                print(f"{c} {k}: exact nominal {mx0:.1f} / {mn0:.1f} %; with every nominal value +-{a.rel:.0%} "
                      f"({a.draws} draws): max {min(mxs):.1f}..{max(mxs):.1f} %, mean {min(mns):.1f}..{max(mns):.1f} %",
                      flush=True)
    else:
        for c, k in cells:
            r = window_report(c, k)
            out.append(r)
            parts = [f"{key} {row['max_red_pct']:.1f}/{row['mean_red_pct']:.1f}" for key, row in r["windows"].items()]
            print(f"{c} {k}: " + "; ".join(parts), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
