"""Identify the paper's rig: every parameter the paper does not give, fitted to every figure it reports.

    nice -n 19 python benchmarks/identify_rig.py run [--config benchmarks/identify_rig.toml]
                                                   [--state-dir benchmarks/identification] [--evaluations N]
                                                   [--stop-at HH:MM] [--jobs 2]
    python benchmarks/identify_rig.py evaluate [--best | --candidate FILE.json] [--heldout]
    python benchmarks/identify_rig.py plot [--out docs/identification_convergence.png]

What is fitted (``[[param]]`` of the config, each in a band written with its basis):
the plant's geometry (bore, rod, pump displacement, pump and pipe volumes), bulk
modulus, link stiffness and damping, moving mass, shaft and seal friction, shaft
inertia, leakages, valve gain, bandwidth and null leakage, check valves, the drive's
current loop, and ONE set of PID gains of the firmware shared by every condition and
every controller.  The firmware learns of a candidate only what a team would have:
its drawing and datasheet values (bore and rod, the pump's catalogue displacement,
hose volumes estimated, the valve's rated flow, the weighed mass; ``nominal_for``),
and the shaft's J, B, T_c identified from the candidate's own PID runs
(:mod:`dut_adapters.reference.identify`).  Every other nominal value stays the
firmware's file; no value is copied from the candidate plant.

One evaluation (:func:`evaluate_candidate`): the paper's Tables 1-2 cells, in-process
(:func:`calibrate.run_cell`, the lockstep run without the bus) with the shortest
windows that give the full runs' figures (``[fit] durations``), the paper's forms of
the controllers on the paper's rig (the conditions' ``rig``).  The objective sums the
squared normalised deviations from the paper's figures (PID errors relative, tolerance
15 %; reductions in points, tolerance 10; the paper's claims one-sided) plus a penalty
for each figure outside its band.  An ambiguous condition (``[fit.readings]``: Table 2
row 2 at 2 Hz or 1 Hz) counts with the reading the candidate explains better; both
readings' objectives are logged.  Table 3 is held out (``[[heldout]]``) and only
predicted (``evaluate --heldout``).

The optimizer is CMA-ES (``cma``) in the unit cube of the bands.  Each generation's
candidates run on ``--jobs`` worker processes; every evaluation is appended to
``log.jsonl`` and the optimizer's state is pickled to ``state.pkl`` after every
generation, so a stopped run resumes where it was (``run`` again).  SIGTERM / SIGINT
or ``--stop-at`` end it after the generation in progress is told.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibrate import load_nominal, run_cell  # noqa: E402
from calibration_fit import (Param, Target, deviation, figure, identified_nominal, objective,  # noqa: E402
                             parse_targets)

from hil_shared.config import read_toml  # noqa: E402
from hil_shared.errors import ConfigError  # noqa: E402

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIG = HERE / "identify_rig.toml"
DEFAULT_STATE = HERE / "identification"
_KINDS = ("value", "ratio", "current_loop", "bore_mm", "rod_ratio", "pipe_volume", "pump_cc_rev", "valve_W", "nominal",
          "mass")
#: the pump's true displacement over its catalogue value (the 2.95 / 3.0 cm^3/rev of the plant file: -1.6 %,
#: inside a gear pump's +-2-3 % displacement tolerance); the firmware knows the catalogue value
PUMP_TOLERANCE = 4.70e-7 / 4.77464829275686e-07
#: the firmware's estimate of pump port + hose volume over the true one (4 + 22 against 5 + 20 cm^3 before)
VOLUME_ESTIMATE = 26.0 / 25.0
#: the firmware's weighed mass over the true one (25.4 / 25 kg)
MASS_WEIGHED = 25.4 / 25.0
#: the valve datasheet's rated-flow K_d over the plant's C_d W sqrt(2/rho) (7.4536e-5 / 7.40e-5)
KD_DATASHEET = 7.453559924999299e-05 / (0.61 * 2.5e-3 * math.sqrt(2.0 / 850.0))
STROKE_HALF_M = 0.05


@dataclass
class Config:
    params: list[Param]
    targets: list[Target]
    heldout: list[Target]
    fixed: dict[str, float]
    fit: dict[str, Any]
    readings: dict[str, list[str]]
    start: dict[str, float]
    path: Path


def load_config(path: str | Path = DEFAULT_CONFIG) -> Config:
    path = Path(path)
    doc = read_toml(path)
    params = []
    for i, p in enumerate(doc.get("param", [])):
        try:
            lo, hi = (float(v) for v in p["band"])
            kind = p.get("kind", "value")
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{path}: param[{i}] {p!r}: {err}") from err
        if kind not in _KINDS:
            raise ConfigError(f"{path}: param[{i}] kind {kind!r}; expected one of {', '.join(_KINDS)}")
        if not lo < hi or (p.get("log") and lo <= 0):
            raise ConfigError(f"{path}: param[{i}] {p.get('key')!r} band {p['band']!r}: need lo < hi (lo > 0 if log)")
        if kind == "ratio" and "of" not in p:
            raise ConfigError(f"{path}: param[{i}] {p.get('key')!r}: a ratio needs 'of'")
        if not p.get("why"):
            raise ConfigError(f"{path}: param[{i}] {p.get('key')!r}: every band needs its basis ('why')")
        params.append(Param(p["key"], lo, hi, bool(p.get("log", False)), kind, p.get("of"), p["why"]))
    cfg = Config(params, parse_targets(doc.get("target", []), f"{path}: target"),
                 parse_targets(doc.get("heldout", []), f"{path}: heldout"),
                 {k: float(v) for k, v in doc.get("fixed", {}).items()}, dict(doc.get("fit", {})),
                 {k: list(v) for k, v in doc.get("fit", {}).get("readings", {}).items()},
                 {k: float(v) for k, v in doc.get("start", {}).items()}, path)
    if not cfg.params or not cfg.targets:
        raise ConfigError(f"{path}: needs at least one [[param]] and one [[target]]")
    return cfg


# ------------------------------------------------------------------ a candidate
def candidate(cfg: Config, u: Sequence[float]) -> tuple[dict[str, float], dict[str, float]]:
    """``(plant overrides, firmware PID overrides)`` at the point ``u`` of the unit cube."""
    from plant_emulator.model.params import load_plant_params

    base = load_plant_params().as_dict()
    plant = dict(cfg.fixed)
    gains: dict[str, float] = {}
    later = []
    for p, ui in zip(cfg.params, u):
        v = p.value(ui)
        if p.kind == "value":
            plant[p.key] = v
        elif p.kind == "nominal":
            gains[p.key] = v
        elif p.kind == "current_loop":
            later.append((p, v))
        elif p.kind == "bore_mm":
            plant["cylinder.A1"] = math.pi * (v * 1e-3) ** 2 / 4.0
        elif p.kind == "pump_cc_rev":
            plant["pump.D_p"] = v * 1e-6 / (2.0 * math.pi) * PUMP_TOLERANCE
        elif p.kind == "pipe_volume":
            plant["cylinder.V_g1"] = plant["cylinder.V_g2"] = v
        elif p.kind == "valve_W":
            plant["valve.W"] = v
        elif p.kind == "mass":
            plant["mass.m_t"] = v
        else:  # ratio, rod_ratio: after the values they refer to
            later.append((p, v))
    for p, v in later:
        if p.kind == "current_loop":
            plant["drive.Kp_i"] = plant.get("motor.L", base["motor.L"]) * v
            plant["drive.Ki_i"] = plant.get("motor.R", base["motor.R"]) * v
        elif p.kind == "rod_ratio":
            A1 = plant.get("cylinder.A1", base["cylinder.A1"])
            bore = math.sqrt(4.0 * A1 / math.pi)
            plant["cylinder.A2"] = A1 - math.pi * (v * bore) ** 2 / 4.0
        elif p.kind == "ratio":
            plant[p.key] = v * plant.get(p.of, base[p.of])
    return plant, gains


def nominal_for(plant: Mapping[str, float], gains: Mapping[str, float]) -> dict[str, float]:
    """The firmware's nominal overrides for a candidate rig: what its drawings and datasheets say, its PID gains.

    Bore and rod from the drawing (exact), chamber volumes from the drawing plus the hose
    estimate (:data:`VOLUME_ESTIMATE`), the pump's catalogue displacement (the plant's is off by
    :data:`PUMP_TOLERANCE`), the valve's datasheet K_d for its rated flow (:data:`KD_DATASHEET`),
    the weighed mass (:data:`MASS_WEIGHED`).  The shaft's J, B, T_c are identified from runs
    (:func:`evaluate_candidate`); every other nominal value is the firmware's own file.
    """
    from plant_emulator.model.params import load_plant_params

    v = {**load_plant_params().as_dict(), **plant}
    dead1 = (v["pump.V_P"] + v["cylinder.V_g1"]) * VOLUME_ESTIMATE
    dead2 = (v["pump.V_P"] + v["cylinder.V_g2"]) * VOLUME_ESTIMATE
    out = {
        "cylinder.A1": v["cylinder.A1"], "cylinder.A2": v["cylinder.A2"],
        "cylinder.V1": dead1 + v["cylinder.A1"] * STROKE_HALF_M, "cylinder.V2": dead2 + v["cylinder.A2"] * STROKE_HALF_M,
        "pump.D_p": v["pump.D_p"] / PUMP_TOLERANCE,
        "valve.K_d": v["valve.Cd"] * v["valve.W"] * math.sqrt(2.0 / v["fluid.rho"]) * KD_DATASHEET,
        "load.m_t": v["mass.m_t"] * MASS_WEIGHED,
    }
    out.update(gains)
    return out


def _duration(cfg: Config, condition: str) -> float | None:
    d = cfg.fit.get("durations", {}).get(condition)
    return None if d is None else float(d)


def cells_of(cfg: Config, targets: Sequence[Target]) -> list[tuple[str, str]]:
    """Every (condition, controller) the targets need, on every reading of an ambiguous condition, PID first."""
    cells = set()
    for t in targets:
        for c in cfg.readings.get(t.condition, [t.condition]):
            cells.add((c, t.controller))
            cells.add((c, "pid"))
    for c in cfg.fit.get("identify_from", []):
        cells.add((c, "pid"))
    return sorted(cells, key=lambda ck: (ck[1] != "pid", ck))


def _on_reading(t: Target, condition: str) -> Target:
    return Target(condition, t.controller, t.index, t.paper, t.kind, t.tolerance)


def score(cfg: Config, targets: Sequence[Target], res: Mapping) -> dict:
    """Figures and deviations per target; the objective with each ambiguous condition at its better reading."""
    rows, total, readings = [], 0.0, {}
    groups: dict[str, list[Target]] = {}
    for t in targets:
        groups.setdefault(t.condition, []).append(t)
    for cond, ts in groups.items():
        options = {}
        for reading in cfg.readings.get(cond, [cond]):
            figs = [figure(res, _on_reading(t, reading)) for t in ts]
            devs = [deviation(t, f) for t, f in zip(ts, figs)]
            options[reading] = (objective(devs), figs, devs)
        best = min(options, key=lambda r: options[r][0])
        total += options[best][0]
        if len(options) > 1:
            readings[cond] = {r: o[0] for r, o in options.items()} | {"chosen": best}
        for t, f, d in zip(ts, options[best][1], options[best][2]):
            rows.append({"target": t.label(), "reading": best, "paper": t.paper, "ours": f, "deviation": d,
                         "in_band": d is not None and abs(d) <= 1.0})
    return {"objective": total, "rows": rows, "readings": readings,
            "in_band": sum(r["in_band"] for r in rows), "of": len(rows)}


def evaluate_candidate(cfg: Config, plant: Mapping[str, float], gains: Mapping[str, float],
                       targets: Sequence[Target] | None = None) -> dict:
    """Run one candidate through the cells of ``targets`` (default: the fit's); figures, objective, cost."""
    t0, c0 = time.time(), time.process_time()
    targets = cfg.targets if targets is None else targets
    nominal = load_nominal(None, nominal_for(plant, gains))
    cells = cells_of(cfg, targets)
    res: dict = {}
    ident_runs = list(cfg.fit.get("identify_from", []))
    for c, k in cells:
        if k != "pid":
            continue
        res[(c, k)] = _cell(c, k, plant, nominal, _duration(cfg, c), trace=c in ident_runs,
                            paper_force=cfg.fit.get("force") == "paper", rig=cfg.fit.get("rig"))
    ident, ident_error = {}, None
    try:
        ident, _ = identified_nominal(res, ident_runs, nominal) if ident_runs else ({}, None)
    except ConfigError as err:
        ident_error = str(err)
    comp_nominal = nominal.with_overrides(ident) if ident else nominal
    for c, k in cells:
        if k == "pid":
            continue
        res[(c, k)] = _cell(c, k, plant, comp_nominal, _duration(cfg, c), paper_force=cfg.fit.get("force") == "paper",
                            rig=cfg.fit.get("rig"))
    out = score(cfg, targets, res)
    slim = {f"{c}/{k}": {"max_N": r.get("max_N"), "mean_N": r.get("mean_N"), "true_max_N": r.get("true_max_N"),
                         "true_mean_N": r.get("true_mean_N"), "error": r.get("error")} for (c, k), r in res.items()}
    out.update(plant=dict(plant), gains=dict(gains), identified=ident, ident_error=ident_error, cells=slim,
               wall_s=time.time() - t0, cpu_s=time.process_time() - c0)
    return out


def _cell(c, k, plant, nominal, duration, trace=False, paper_force=True, rig=None) -> dict:
    """One cell's figures on ``rig`` (its settings under the candidate's values); with ``paper_force`` the
    paper's measurement (F from the filtered pressure sensors)."""
    from plant_emulator.model.params import rig_settings

    if rig:
        plant = {**rig_settings(rig), **plant}
    try:
        r = run_cell(c, k, plant, nominal, duration_s=duration, trace=trace)
    except Exception as err:  # noqa: BLE001 - a diverged or rejected candidate is a result too
        return {"max_N": None, "mean_N": None, "error": f"{type(err).__name__}: {err}"}
    if paper_force:
        r["true_max_N"], r["true_mean_N"] = r["max_N"], r["mean_N"]
        r["max_N"], r["mean_N"] = r["paper_max_N"], r["paper_mean_N"]
    for key in ("max_N", "mean_N"):
        if r.get(key) is not None and not math.isfinite(r[key]):
            r[key] = None
    return r


# ------------------------------------------------------------------ workers
_CFG: Config | None = None


def _init_worker(config_path: str) -> None:
    global _CFG
    try:
        os.nice(19)
    except OSError:
        pass
    _CFG = load_config(config_path)


def _evaluate_u(u: Sequence[float]) -> dict:
    assert _CFG is not None
    plant, gains = candidate(_CFG, u)
    try:
        r = evaluate_candidate(_CFG, plant, gains)
    except ConfigError as err:  # a candidate the plant's cross-checks reject (e.g. rod larger than bore)
        r = {"objective": 1e4, "rows": [], "readings": {}, "in_band": 0, "of": len(_CFG.targets),
             "plant": plant, "gains": gains, "error": str(err), "wall_s": 0.0, "cpu_s": 0.0}
    r["u"] = [float(x) for x in u]
    return r


# ------------------------------------------------------------------ the run
class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:  # noqa: ARG002
        self.requested = True
        print(f"signal {signum}: stopping after this generation", flush=True)


def _stop_time(text: str | None) -> float | None:
    if not text:
        return None
    hh, mm = (int(x) for x in text.split(":"))
    now = time.gmtime()
    stop = time.mktime((now.tm_year, now.tm_mon, now.tm_mday, hh, mm, 0, 0, 0, 0)) - time.timezone
    return stop if stop > time.time() else stop + 86400.0


def run(cfg: Config, state_dir: Path, evaluations: int, jobs: int, stop_at: float | None) -> int:
    import cma

    state_dir.mkdir(parents=True, exist_ok=True)
    state_file, log_file = state_dir / "state.pkl", state_dir / "log.jsonl"
    n_logged = sum(1 for line in log_file.open() if line.strip()) if log_file.exists() else 0
    if state_file.exists():
        es = pickle.loads(state_file.read_bytes())
        print(f"resumed: generation {es.countiter}, {es.countevals} evaluations told, best {es.result.fbest:.3f}, "
              f"{n_logged} logged", flush=True)
    else:
        from plant_emulator.model.params import load_plant_params

        x0 = start_point(cfg, load_plant_params().as_dict())
        opts = {"bounds": [0.0, 1.0], "seed": int(cfg.fit.get("seed", 1)), "verbose": -9,
                "popsize": int(cfg.fit.get("popsize", 0)) or None}
        es = cma.CMAEvolutionStrategy(x0, float(cfg.fit.get("sigma0", 0.25)), {k: v for k, v in opts.items() if v})
        print(f"new CMA-ES: {len(x0)} parameters, population {es.popsize}, sigma0 {es.sigma0}", flush=True)
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    t0 = time.time()
    with ProcessPoolExecutor(max(1, min(jobs, 2)), initializer=_init_worker, initargs=(str(cfg.path),)) as ex, \
            log_file.open("a") as log:
        while es.countevals < evaluations and not stop.requested and not es.stop():
            if stop_at is not None and time.time() >= stop_at:
                print("stop time reached", flush=True)
                break
            xs = es.ask()
            results = []
            # each evaluation is logged as it arrives: a run stopped mid-generation keeps what it computed
            # (the optimizer's state stays at the last told generation and asks anew on resuming)
            for r in ex.map(_evaluate_u, [list(map(float, x)) for x in xs]):
                results.append(r)
                n_logged += 1
                log.write(json.dumps({"n": n_logged, "generation": es.countiter + 1, "time": time.time(), **r},
                                     default=float) + "\n")
                log.flush()
            es.tell(xs, [r["objective"] for r in results])
            tmp = state_file.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(es))
            tmp.replace(state_file)
            best = min(results, key=lambda r: r["objective"])
            print(f"[{time.time() - t0:6.0f} s] generation {es.countiter}: {es.countevals} evaluations, "
                  f"best of generation {best['objective']:.2f} ({best['in_band']}/{best['of']} in band), "
                  f"best so far {es.result.fbest:.2f}, sigma {es.sigma:.3f}, "
                  f"{sum(r['wall_s'] for r in results) / len(results):.1f} s wall / "
                  f"{sum(r['cpu_s'] for r in results) / len(results):.1f} s cpu per evaluation; "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    print(f"stopped: {es.countevals} evaluations told, best objective {es.result.fbest:.3f}", flush=True)
    return 0


def start_point(cfg: Config, defaults: Mapping[str, float]) -> list[float]:
    """Where the search starts: the config's ``[start]`` values (band fractions of the current plant where absent)."""
    out = []
    for p in cfg.params:
        if p.key in cfg.start:
            out.append(min(max(p.fraction(cfg.start[p.key]), 0.0), 1.0))
        elif p.kind == "value" and p.key in defaults:
            out.append(min(max(p.fraction(defaults[p.key]), 0.0), 1.0))
        else:
            out.append(0.5)
    return out


def read_log(state_dir: Path) -> list[dict]:
    path = state_dir / "log.jsonl"
    if not path.exists():
        raise ConfigError(f"{path}: no log yet (run the fit first)")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def best_logged(state_dir: Path) -> dict:
    rows = read_log(state_dir)
    return min(rows, key=lambda r: r["objective"])


def plot(state_dir: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_log(state_dir)
    n = [r["n"] for r in rows]
    f = [min(r["objective"], 1e4) for r in rows]
    best, cur = [], math.inf
    for v in f:
        cur = min(cur, v)
        best.append(cur)
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    a.semilogy(n, f, ".", ms=3, color="0.6", label="evaluation")
    a.semilogy(n, best, "-", color="C0", lw=2, label="best so far")
    start = state_dir / "start.json"  # the start point's evaluation (the plant file before), if recorded
    if start.exists():
        s0 = json.loads(start.read_text())["fit"]
        a.axhline(s0["objective"], color="C3", ls="--", label=f"start (plant file): {s0['objective']:.0f}, "
                                                             f"{s0['in_band']}/{s0['of']} in band")
    a.set_ylabel("objective")
    a.set_title(f"Identification of the paper's rig: CMA-ES, {len(rows)} evaluations")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    inb = [r.get("in_band", 0) for r in rows]
    b.plot(n, inb, ".", ms=3, color="0.6")
    run_best, cur_o, cur_in = [], math.inf, 0
    for r in rows:
        if r["objective"] < cur_o:
            cur_o, cur_in = r["objective"], r.get("in_band", 0)
        run_best.append(cur_in)
    b.plot(n, run_best, "-", color="C1", lw=2, label="figures in band at the best")
    b.set_ylabel(f"figures in band (of {rows[-1].get('of', '?')})")
    b.set_xlabel("evaluation")
    b.legend()
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def write_files(cfg: Config, plant: Mapping[str, float], gains: Mapping[str, float], note: str,
                plant_file: Path | None = None, nominal_file: Path | None = None) -> None:
    """Write a candidate: its plant values into the plant file, its drawings, datasheets and gains into the firmware's.

    Each plant key that carries an uncertainty band keeps the band's relative width around
    the new value.  The firmware's identified shaft values (J, B_m, T_c) are not written here:
    ``python -m dut_adapters.reference.identify`` on recorded PID runs of the new plant does that.
    """
    from calibration_fit import PARAMS_FILE, write_params

    from dut_adapters.reference.nominal import DEFAULT_PATH
    from plant_emulator.model.params import load_plant_params

    plant_file = plant_file or PARAMS_FILE
    nominal_file = nominal_file or DEFAULT_PATH
    old = load_plant_params()
    bands = {}
    for key, value in plant.items():
        b = old.bands.get(key)
        if b is not None and old[key]:
            f = value / old[key]
            lo, hi = sorted((b.lo * f, b.hi * f))
            bands[key] = (lo, hi, b.log)
    why = {p.key: f"identified in {p.lo:g}-{p.hi:g} ({p.why})" for p in cfg.params if p.kind in ("value", "ratio")}
    write_params(dict(plant), note, path=plant_file, bands=bands, sources=why)
    write_params(nominal_for(plant, gains), note, path=nominal_file)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run (or resume) the CMA-ES fit")
    r.add_argument("--evaluations", type=int, default=None, help="budget (default: the config's)")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--stop-at", default=None, metavar="HH:MM", help="UTC time after which no generation starts")
    e = sub.add_parser("evaluate", help="evaluate a candidate (the best logged by default)")
    e.add_argument("--candidate", default=None, help="JSON file {plant: {...}, gains: {...}}")
    e.add_argument("--heldout", action="store_true", help="also predict the held-out figures (Table 3)")
    e.add_argument("--json", default=None, help="write the evaluation here")
    pl = sub.add_parser("plot", help="the convergence plot from the log")
    pl.add_argument("--out", default=str(HERE.parent / "docs" / "identification_convergence.png"))
    w = sub.add_parser("write", help="write the best logged candidate into the plant and nominal files")
    for p in (r, e, pl, w):
        p.add_argument("--config", default=str(DEFAULT_CONFIG))
        p.add_argument("--state-dir", default=str(DEFAULT_STATE))
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    state = Path(a.state_dir)
    if a.cmd == "run":
        budget = a.evaluations if a.evaluations is not None else int(cfg.fit.get("evaluations", 1000))
        return run(cfg, state, budget, a.jobs, _stop_time(a.stop_at))
    if a.cmd == "plot":
        plot(state, Path(a.out))
        print(a.out)
        return 0
    if a.cmd == "write":
        b = best_logged(state)
        write_files(cfg, b["plant"], b["gains"], f"identified: benchmarks/identify_rig.py, evaluation {b['n']}, "
                                                 f"objective {b['objective']:.3g}")
        print(f"wrote evaluation {b['n']} (objective {b['objective']:.3f}); identify the shaft from new PID runs next")
        return 0
    if a.candidate:
        doc = json.loads(Path(a.candidate).read_text())
        plant, gains = doc["plant"], doc.get("gains", {})
    else:
        b = best_logged(state)
        plant, gains = b["plant"], b["gains"]
    res = evaluate_candidate(cfg, plant, gains)
    out = {"fit": res}
    if a.heldout and cfg.heldout:
        out["heldout"] = evaluate_candidate(cfg, plant, gains, cfg.heldout)
    for name, r in out.items():
        print(f"## {name}: objective {r['objective']:.3f}, {r['in_band']} of {r['of']} in band, readings {r['readings']}")
        for row in r["rows"]:
            ours = "-" if row["ours"] is None else f"{row['ours']:.1f}"
            print(f"  {row['target']:40s} [{row['reading']}] paper {row['paper']:g} ours {ours} "
                  f"dev {row['deviation'] if row['deviation'] is None else round(row['deviation'], 2)}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
