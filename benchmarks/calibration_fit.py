"""Calibrate the plant's uncertain parameters to the paper's figures with the paper's own controllers.

    python benchmarks/calibration_fit.py [--config benchmarks/calibration_fit.toml]
                                         [--log FILE.jsonl] [--maxiter N] [--evaluate-only]
                                         [--write-params] [--write-doc docs/calibration.md]

One evaluation of a candidate plant (:func:`evaluate`):

1. the PID baseline runs of every target condition (in-process, :func:`calibrate.run_cell`);
2. the shaft's nominal ``J``, ``B``, ``T_c`` identified from the PID runs named in
   ``[fit] identify_from`` with :mod:`dut_adapters.reference.identify` (sensor voltages
   and commands only), as the firmware team would after its first rig runs; every
   other nominal value is the DUT's file;
3. the compensated cells with that nominal (the paper's forms: pt, vl, pl, vlpl, fl);
4. the objective of the config file (sum of squared deviations normalised by each
   target's tolerance, plus a penalty for every target outside its band).

The fit itself is scipy's differential evolution over the parameters' bands
(log-scaled where the file says so) with the file's seed, so it is reproducible.
Every evaluation is appended to the log (JSON lines) with its parameters, objective
and figures, and progress is printed as it goes.  ``--write-params`` writes the best
parameters into ``plant_emulator/model/default_params.toml`` (values and sources),
``--write-doc`` replaces the table between the calibration markers of the doc.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import load_nominal, run_cells  # noqa: E402

from hil_shared.config import read_toml  # noqa: E402
from hil_shared.errors import ConfigError  # noqa: E402
from hil_shared.metrics import reduction_rate_pct  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIG = HERE / "calibration_fit.toml"
PARAMS_FILE = HERE.parent / "plant_emulator" / "model" / "default_params.toml"
DOC_BEGIN = "<!-- calibration-fit:begin -->"
DOC_END = "<!-- calibration-fit:end -->"
_KINDS = ("value", "ratio", "current_loop")
_TARGET_KINDS = ("relative", "reduction", "claim")
_OUT_OF_BAND_WEIGHT = 4.0
_FAILED_CELL_PENALTY = 100.0


@dataclass(frozen=True)
class Param:
    key: str
    lo: float
    hi: float
    log: bool = False
    kind: str = "value"
    of: str | None = None
    why: str = ""
    #: uncertainty band written beside the fitted value: relative (+-u, uniform) or a factor (log band [v/f, v f])
    uncertainty: float | None = None
    uncertainty_factor: float | None = None

    def band_around(self, value: float) -> tuple[float, float, bool] | None:
        """The plant file's uncertainty band for the fitted ``value`` (None: no band declared)."""
        if self.uncertainty_factor:
            return value / self.uncertainty_factor, value * self.uncertainty_factor, True
        if self.uncertainty is not None:
            return value * (1.0 - self.uncertainty), value * (1.0 + self.uncertainty), False
        return None

    def value(self, u: float) -> float:
        """The parameter at fraction ``u`` of its band."""
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + (self.hi - self.lo) * u

    def fraction(self, value: float) -> float:
        if self.log:
            return math.log(value / self.lo) / math.log(self.hi / self.lo)
        return (value - self.lo) / (self.hi - self.lo)


@dataclass(frozen=True)
class Target:
    condition: str
    controller: str
    index: str  # "max" | "mean"
    paper: float
    kind: str  # relative | reduction | claim
    tolerance: float

    @property
    def cell(self) -> tuple[str, str]:
        return (self.condition, self.controller)

    def label(self) -> str:
        what = "PID error" if self.kind == "relative" else "reduction"
        return f"{self.condition} {self.controller} {self.index} {what}"


@dataclass
class FitConfig:
    params: list[Param]
    targets: list[Target]
    fixed: dict[str, float]
    fit: dict[str, Any]
    path: Path = DEFAULT_CONFIG
    start: dict[str, float] = field(default_factory=dict)
    fixed_why: dict[str, str] = field(default_factory=dict)
    plant_cells: list[tuple[str, str]] = field(default_factory=list)


def paper_figure(condition: str, controller: str, index: str, kind: str) -> float:
    """The paper's figure a target aims at, from the campaign file (the one copy of the paper's numbers).

    ``relative``: the cell's max or mean force error (N); ``reduction``: its reported reduction (%);
    ``claim``: the bound the paper states for a group of conditions that includes this one (%).
    """
    from hil.campaign.data import DEFAULT_CAMPAIGN_FILE, load_campaign_data

    data = load_campaign_data(DEFAULT_CAMPAIGN_FILE)
    if kind == "claim":
        key = f"{index}_reduction_pct_min"
        for claim in data.claims:
            if claim.get("controller") == controller and condition in claim.get("conditions", ()) and key in claim:
                return float(claim[key])
        raise KeyError(f"no paper claim {key} for {condition}/{controller} in {data.path}")
    key = f"{index}_force_error_N" if kind == "relative" else f"{index}_reduction_pct"
    value = data.paper_figures(condition, controller).get(key)
    if value is None:
        raise KeyError(f"the paper reports no {key} for {condition}/{controller} ({data.path})")
    return float(value)


def parse_targets(rows, where: str) -> list[Target]:
    """``[[target]]`` tables -> Targets, the paper's figure taken from the campaign file (:func:`paper_figure`)."""
    targets = []
    for i, t in enumerate(rows):
        if "paper" in t:
            raise ConfigError(f"{where}[{i}] {t!r}: the paper's figure is stated once, in the campaign file "
                              f"(hil/campaign/paper.toml [paper]); remove 'paper' here")
        try:
            cond, ctrl = t["cell"][0], t["cell"][1]
            tgt = Target(cond, ctrl, t["index"], paper_figure(cond, ctrl, t["index"], t["kind"]), t["kind"],
                         float(t["tolerance"]))
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise ConfigError(f"{where}[{i}] {t!r}: {err}") from err
        if tgt.index not in ("max", "mean") or tgt.kind not in _TARGET_KINDS or not tgt.tolerance > 0:
            raise ConfigError(f"{where}[{i}] {t!r}: index max|mean, kind {'|'.join(_TARGET_KINDS)}, tolerance > 0")
        targets.append(tgt)
    return targets


def load_config(path: str | Path = DEFAULT_CONFIG) -> FitConfig:
    """Read and check the fit's config file (parameters, targets, fixed values, optimizer settings)."""
    path = Path(path)
    doc = read_toml(path)
    where = str(path)
    params = []
    for i, p in enumerate(doc.get("param", [])):
        try:
            lo, hi = (float(v) for v in p["band"])
            kind = p.get("kind", "value")
            if kind not in _KINDS:
                raise ConfigError(f"{where}: param[{i}] kind {kind!r}; expected one of {', '.join(_KINDS)}")
            if not lo < hi or (p.get("log") and lo <= 0):
                raise ConfigError(f"{where}: param[{i}] {p['key']!r} band {p['band']!r}: need lo < hi (lo > 0 if log)")
            if kind == "ratio" and "of" not in p:
                raise ConfigError(f"{where}: param[{i}] {p['key']!r}: a ratio needs 'of'")
            params.append(Param(p["key"], lo, hi, bool(p.get("log", False)), kind, p.get("of"), p.get("why", ""),
                                p.get("uncertainty"), p.get("uncertainty_factor")))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{where}: param[{i}] {p!r}: {err}") from err
    targets = parse_targets(doc.get("target", []), f"{where}: target")
    if not params or not targets:
        raise ConfigError(f"{where}: needs at least one [[param]] and one [[target]]")
    fixed = {k: float(v) for k, v in doc.get("fixed", {}).items()}
    cfg = FitConfig(params, targets, fixed, dict(doc.get("fit", {})), path,
                    start={k: float(v) for k, v in doc.get("start", {}).items()},
                    fixed_why={k: str(v) for k, v in doc.get("fixed_why", {}).items()})
    cells = {t.cell for t in targets} | {(t.condition, "pid") for t in targets}
    cells |= {(c, "pid") for c in cfg.fit.get("identify_from", [])}
    cfg.plant_cells = sorted(cells)
    return cfg


def plant_overrides(cfg: FitConfig, u: Sequence[float], base: Mapping[str, float]) -> dict[str, float]:
    """Plant overrides for the point ``u`` of the unit cube (one fraction per parameter)."""
    out = dict(cfg.fixed)
    ratios = []
    for p, ui in zip(cfg.params, u):
        v = p.value(ui)
        if p.kind == "value":
            out[p.key] = v
        elif p.kind == "ratio":
            ratios.append((p, v))
        elif p.kind == "current_loop":
            out["drive.Kp_i"] = base["motor.L"] * v
            out["drive.Ki_i"] = base["motor.R"] * v
    for p, v in ratios:
        out[p.key] = v * out.get(p.of, base[p.of])
    return out


def current_fractions(cfg: FitConfig, values: Mapping[str, float]) -> list[float]:
    """Where the given plant values sit in each parameter's band (for starting from the defaults)."""
    u = []
    for p in cfg.params:
        if p.kind == "value":
            v = values[p.key]
        elif p.kind == "ratio":
            v = values[p.key] / values[p.of]
        else:
            v = values["drive.Kp_i"] / values["motor.L"]
        u.append(min(max(p.fraction(v), 0.0), 1.0))
    return u


# ------------------------------------------------------------------ one evaluation
def identified_nominal(pid_results: Mapping, runs: Sequence[str], nominal) -> tuple[dict, Any]:
    """The shaft's nominal values identified from the PID traces of ``runs`` (sensor voltages and commands)."""
    from dut_adapters.reference import identify as idf
    from dut_adapters.reference.calibration import Calibration

    cal = Calibration.from_nominal(nominal)
    to_pa = np.vectorize(cal.pressure.to_si, otypes=[float])
    signals = []
    for c in runs:
        r = pid_results[(c, "pid")]
        if r.get("error") or "p1_mV" not in r:
            raise ConfigError(f"identification run {c} pid failed: {r.get('error')}")
        signals.append(idf.rotor_signals(r["t_s"], r["drive_V"], to_pa(r["p1_mV"]), to_pa(r["p2_mV"]), r["speed_rad_s"]))
    fit = idf.identify_rotor(signals, K_V=nominal["motor.K_V"], K_t=nominal["motor.K_t"], D_p=nominal["pump.D_p"])
    updates = idf.nominal_updates(fit, nominal, f"the PID runs of {', '.join(runs)}")
    return {k: e["value"] for k, e in updates.items()}, fit


def figure(results: Mapping, target: Target) -> float | None:
    """Our figure for a target: the PID error (N) or the reduction against our PID (%)."""
    key = f"{target.index}_N"
    r = results.get(target.cell, {})
    if target.kind == "relative":
        return r.get(key)
    pid = results.get((target.condition, "pid"), {})
    return reduction_rate_pct(pid.get(key), r.get(key))


def deviation(target: Target, ours: float | None) -> float | None:
    """Normalised deviation e (|e| <= 1: inside the band); None when the cell failed."""
    if ours is None or not math.isfinite(ours):
        return None
    if target.kind == "relative":
        return (ours / target.paper - 1.0) / target.tolerance
    if target.kind == "reduction":
        return (ours - target.paper) / target.tolerance
    return min(ours - target.paper, 0.0) / target.tolerance  # claim: only falling short counts


def objective(devs: Sequence[float | None]) -> float:
    total = 0.0
    for e in devs:
        if e is None:
            total += _FAILED_CELL_PENALTY
        else:
            total += e * e + _OUT_OF_BAND_WEIGHT * max(abs(e) - 1.0, 0.0) ** 2
    return total


def evaluate(cfg: FitConfig, plant: Mapping[str, float], *, executor=None, nominal_path=None) -> dict:
    """Run one candidate plant through the targets' cells; returns figures, deviations, objective."""
    base_nominal = load_nominal(nominal_path)
    ident_runs = list(cfg.fit.get("identify_from", []))
    pid_cells = [c for c in cfg.plant_cells if c[1] == "pid"]
    comp_cells = [c for c in cfg.plant_cells if c[1] != "pid"]
    res = run_cells(pid_cells, plant, base_nominal, executor=executor, jobs=2, trace=True)
    try:
        ident, fit = identified_nominal(res, ident_runs, base_nominal) if ident_runs else ({}, None)
        nominal = base_nominal.with_overrides(ident)
    except ConfigError as err:
        ident, fit, nominal = {}, None, None
        ident_error = str(err)
    else:
        ident_error = None
    if nominal is not None:
        res.update(run_cells(comp_cells, plant, nominal, executor=executor, jobs=2))
    figures, devs = [], []
    for t in cfg.targets:
        ours = figure(res, t) if nominal is not None or t.kind == "relative" else None
        figures.append(ours)
        devs.append(deviation(t, ours))
    slim = {f"{c}/{k}": {"max_N": r.get("max_N"), "mean_N": r.get("mean_N"), "error": r.get("error")}
            for (c, k), r in res.items()}
    return {"plant": dict(plant), "identified": ident, "ident_error": ident_error,
            "ident_fit": None if fit is None else {"J_eff": fit.J_eff, "B": fit.B, "T_c": fit.T_c,
                                                   "se": [fit.J_eff_se, fit.B_se, fit.T_c_se], "n": fit.n},
            "figures": figures, "deviations": devs, "objective": objective(devs), "cells": slim}


# ------------------------------------------------------------------ reporting
def report_table(cfg: FitConfig, before: Mapping | None, after: Mapping) -> str:
    """Markdown table: per target, the paper's figure, the band, before and after the fit, in band or not."""
    lines = ["| target | paper | band | before | after | after in band |", "|---|---|---|---|---|---|"]
    for i, t in enumerate(cfg.targets):
        if t.kind == "relative":
            band = f"{t.paper * (1 - t.tolerance):.0f}-{t.paper * (1 + t.tolerance):.0f} N"
            fmt = lambda v: "-" if v is None else f"{v:.1f} N"  # noqa: E731
        elif t.kind == "reduction":
            band = f"{t.paper - t.tolerance:.1f}-{t.paper + t.tolerance:.1f} %"
            fmt = lambda v: "-" if v is None else f"{v:.1f} %"  # noqa: E731
        else:
            band = f">= {t.paper - t.tolerance:.0f} % (claim > {t.paper:.0f} %)"
            fmt = lambda v: "-" if v is None else f"{v:.1f} %"  # noqa: E731
        b = before["figures"][i] if before else None
        a = after["figures"][i]
        e = after["deviations"][i]
        ok = "yes" if e is not None and abs(e) <= 1.0 else ("**no**" if e is not None else "failed")
        lines.append(f"| {t.label()} | {t.paper:g} | {band} | {fmt(b)} | {fmt(a)} | {ok} |")
    return "\n".join(lines)


def param_table(cfg: FitConfig, before: Mapping[str, float], after: Mapping[str, float]) -> str:
    lines = ["| parameter | search band | before | after | why this band |", "|---|---|---|---|---|"]
    for p in cfg.params:
        if p.kind == "current_loop":
            b = before["drive.Kp_i"] / before["motor.L"]
            a = after["drive.Kp_i"] / after["motor.L"]
            name = "current-loop bandwidth (rad/s)"
        else:
            b, a, name = before.get(p.key), after.get(p.key), f"`{p.key}`"
        lines.append(f"| {name} | [{p.lo:g}, {p.hi:g}]{' log' if p.log else ''} | {b:.4g} | {a:.4g} | {p.why} |")
    for k, v in cfg.fixed.items():
        lines.append(f"| `{k}` | fixed | {before.get(k, float('nan')):.4g} | {v:.4g} | held at this value during the fit |")
    return "\n".join(lines)


def fitted_bands(cfg: FitConfig, plant: Mapping[str, float]) -> dict[str, tuple[float, float, bool]]:
    """Uncertainty bands of the fitted parameters around their fitted values (keys as in the plant file)."""
    out = {}
    for p in cfg.params:
        keys = ("drive.Kp_i", "drive.Ki_i") if p.kind == "current_loop" else (p.key,)
        for k in keys:
            band = p.band_around(plant[k]) if k in plant else None
            if band is not None:
                out[k] = band
    return out


def write_params(values: Mapping[str, float], note: str, path: Path = PARAMS_FILE,
                 bands: Mapping[str, tuple[float, float, bool]] | None = None,
                 sources: Mapping[str, str] | None = None) -> None:
    """Replace the values (and append ``note`` to the sources) of ``values``' keys in the plant file.

    ``bands`` (key -> (lo, hi, log)) replace or add the keys' uncertainty bands;
    ``sources`` (key -> text) replace a key's source before ``note`` is appended.
    """
    bands = dict(bands or {})
    sources = dict(sources or {})
    text = path.read_text().splitlines()
    table = None
    done = set()
    for i, line in enumerate(text):
        s = line.strip()
        if s.startswith("[") and s.endswith("]"):
            table = s[1:-1]
            continue
        m = re.match(r"^(\w+)\s*=\s*\{\s*value\s*=\s*([^,]+),(.*)$", line)
        if table is None or m is None:
            continue
        key = f"{table}.{m.group(1)}"
        if key not in values:
            continue
        rest = m.group(3)
        def new_source(mm, key=key):
            old = sources.get(key, mm.group(1).split(" [calibrated")[0]).replace('"', "'")
            return f'source = "{old} [{note}]"'

        rest = re.sub(r'source = "([^"]*)"', new_source, rest)
        if key in bands:
            rest = re.sub(r"\s*band = \[[^\]]*\],", "", rest)
            rest = re.sub(r"\s*band_log = \w+,", "", rest)
            lo, hi, log = bands[key]
            band = f" band = [{lo:.4g}, {hi:.4g}]," + (" band_log = true," if log else "")
            rest = re.sub(r'(unit = "[^"]*",)', lambda mm: mm.group(1) + band, rest, count=1)
        text[i] = f"{m.group(1)} = {{ value = {float(values[key]):.6g},{rest}"
        done.add(key)
    missing = set(values) - done
    if missing:
        raise ConfigError(f"{path}: no entries for {', '.join(sorted(missing))}")
    path.write_text("\n".join(text) + "\n")


def write_doc(path: Path, block: str) -> None:
    text = path.read_text()
    if DOC_BEGIN not in text or DOC_END not in text:
        raise ConfigError(f"{path}: needs the markers {DOC_BEGIN} and {DOC_END}")
    head, rest = text.split(DOC_BEGIN, 1)
    _, tail = rest.split(DOC_END, 1)
    path.write_text(f"{head}{DOC_BEGIN}\n{block}\n{DOC_END}{tail}")


# ------------------------------------------------------------------ fit
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(DEFAULT_CONFIG))
    ap.add_argument("--log", default=None, help="append every evaluation here (JSON lines)")
    ap.add_argument("--maxiter", type=int, default=None, help="generations (default: the config's)")
    ap.add_argument("--evaluate-only", action="store_true", help="evaluate the current default plant and stop")
    ap.add_argument("--start", default=None, help="JSON file of plant overrides to evaluate (with --evaluate-only)")
    ap.add_argument("--write-params", action="store_true", help="write the best parameters into default_params.toml")
    ap.add_argument("--write-doc", default=None, help="doc file whose calibration-fit block is replaced")
    ap.add_argument("--result", default=None, help="write the best evaluation here (JSON)")
    ap.add_argument("--from-log", default=None,
                    help="take the best evaluation of an earlier fit's log instead of fitting (it is re-evaluated)")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    from plant_emulator.model.params import load_plant_params
    from scipy.optimize import differential_evolution

    defaults = load_plant_params().as_dict()
    log = open(a.log, "a") if a.log else None
    t0 = time.time()
    best: dict = {"objective": math.inf}
    count = [0]

    with ProcessPoolExecutor(min(int(cfg.fit.get("jobs", 2)), 2)) as ex:
        before = evaluate(cfg, dict(cfg.fixed), executor=ex)
        print(f"[{time.time() - t0:6.0f} s] defaults (+ fixed): objective {before['objective']:.2f}", flush=True)
        if a.evaluate_only:
            start = json.loads(Path(a.start).read_text()) if a.start else None
            after = evaluate(cfg, start, executor=ex) if start else before
            print(report_table(cfg, before, after))
            if a.result:
                Path(a.result).write_text(json.dumps(after, indent=1))
            return 0
        if a.from_log:
            rows = [json.loads(line) for line in Path(a.from_log).read_text().splitlines() if line.strip()]
            if not rows:
                raise ConfigError(f"{a.from_log}: no evaluations")
            chosen = min(rows, key=lambda r: r["objective"])
            print(f"[{time.time() - t0:6.0f} s] best of {len(rows)} logged evaluations: eval {chosen.get('n')} "
                  f"objective {chosen['objective']:.2f}; re-evaluating", flush=True)
            best.update(evaluate(cfg, chosen["plant"], executor=ex))

        def f(u):
            plant = plant_overrides(cfg, u, defaults)
            r = evaluate(cfg, plant, executor=ex)
            count[0] += 1
            if log:
                log.write(json.dumps({"n": count[0], "u": list(map(float, u)), **r}) + "\n")
                log.flush()
            if r["objective"] < best["objective"]:
                best.clear()
                best.update(r)
                out = sum(1 for e in r["deviations"] if e is None or abs(e) > 1.0)
                print(f"[{time.time() - t0:6.0f} s] eval {count[0]}: new best {r['objective']:.2f} "
                      f"({out} of {len(cfg.targets)} targets outside)", flush=True)
            elif count[0] % 10 == 0:
                print(f"[{time.time() - t0:6.0f} s] eval {count[0]}: {r['objective']:.2f} (best {best['objective']:.2f})",
                      flush=True)
            return r["objective"]

        fit = cfg.fit
        # the start is part of the config (so the fit repeats after --write-params changed the file)
        x0 = np.array(current_fractions(cfg, {**defaults, **cfg.fixed, **cfg.start}))
        if a.from_log:
            x0 = None
        res = None if a.from_log else differential_evolution(
            f, [(0.0, 1.0)] * len(cfg.params), seed=int(fit.get("seed", 0)), popsize=int(fit.get("popsize", 4)),
            maxiter=int(a.maxiter if a.maxiter is not None else fit.get("maxiter", 8)),
            mutation=tuple(fit.get("mutation", (0.5, 0.9))), recombination=float(fit.get("recombination", 0.7)),
            init=fit.get("init", "sobol"), polish=False, tol=0.0, x0=x0, updating="immediate",
        )
        if res is not None:
            print(f"[{time.time() - t0:6.0f} s] done: {count[0]} evaluations, best objective {res.fun:.2f}", flush=True)

    after = best
    print(report_table(cfg, before, after))
    print(param_table(cfg, defaults, {**defaults, **after["plant"]}))
    if a.result:
        Path(a.result).write_text(json.dumps({"before": before, "after": after}, indent=1))
    if a.write_params:
        why = {}
        for p in cfg.params:
            for k in (("drive.Kp_i", "drive.Ki_i") if p.kind == "current_loop" else (p.key,)):
                why[k] = f"fitted in {p.lo:g}-{p.hi:g} ({p.why})"
        write_params(after["plant"], "calibrated: benchmarks/calibration_fit.py, docs/calibration.md",
                     bands=fitted_bands(cfg, after["plant"]), sources={**why, **cfg.fixed_why})
    if a.write_doc:
        block = "\n\n".join([param_table(cfg, defaults, {**defaults, **after["plant"]}), report_table(cfg, before, after)])
        write_doc(Path(a.write_doc), block)
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
