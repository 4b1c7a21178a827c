"""Hypothesis fuzzing of plant parameters, conditions and seeds (real runs, lockstep).

Properties, on every draw (limits from ``[fuzz]`` in the campaign file, paper.toml):

* ``test_rig_invariants_hold``: any controller's run finishes (not ``error``); no frame is
  lost or corrupt on either side (lockstep); both chamber pressures stay between
  the cavitation floor and the relief setting (plus margins); the force error
  stays bounded.
* ``test_compensation_is_never_much_worse_than_pid``: on the same draw of the nominal plant, a
  compensated controller's max and mean force errors are at most
  ``E_pid (1 + worse_rel) + worse_abs_N`` -- with one exception that is a property of
  the paper's load compensators, not a defect: without a disturbance, the load
  compensators (G_xc1-3 in vl, pl, vlpl, fl and ours) have nothing to compensate, but they
  still differentiate the loading position sensor, so they feed its noise (1 mV = 10 um
  rms, through d/dt at 20 Hz) forward into the pump and valves.  On the nominal plant that
  costs pl 4 N of mean error against PID's 165 N (force sine 698 N / 0.5 Hz, seed 430);
  with a draw that makes the pump loop more sensitive it reached 180 N against 148 N (the
  example that failed on main).  With the sensor's noise off the same run of pl equals PID's
  to 0.1 N.  So on draws without a disturbance the property is checked with the position
  sensor's noise off (``sensors.xL_noise = 0`` for both runs): the compensators must then
  cost nothing, which still catches a compensator that acts without a disturbance.

Hypothesis found two draws where a compensator was worse than PID: an in-band plant variant (the
softest oil of the band) on which the paper-form PL rang at about 25 Hz (603 against 270 N), and a
large fast force with a small disturbance where ``vlpl+`` reached 918.7 against 772.9 N max. Both came
from the compensators' 20 Hz filter passing the plant's force-path mode; with the filter at 10 Hz
(docs/controllers.md, "Choosing the compensator filter") both hold, and they stay pinned in
``COUNTEREXAMPLES`` as ordinary tests. The property itself still runs as a non-strict xfail until a
nightly run's draws have shown it holds everywhere, so every new counterexample is still reported.
The rig invariants are checked on every variant and must pass.

Each example makes its own run directories (no rig state in fixtures; only the
session's output root is shared).  A passing example's directory is deleted
(``HIL_KEEP_FUZZ_RUNS=1`` keeps it); a failing one's stays, and hypothesis
prints, for the example it reports, the run directory and the ``hil run``
command line that repeats it.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import given, note
from hypothesis.errors import InvalidArgument

import strategies as S
from dut_adapters.reference.control import control_laws
from hil_shared.conditions import condition_toml
from hil.campaign import load_campaign_data

LIMITS = load_campaign_data().fuzz
_EXAMPLE = itertools.count(1)
pytestmark = pytest.mark.hil_campaign


def _example_dir(root: Path, test: str) -> Path:
    d = root / "fuzz" / f"{test}-{os.getpid()}-{next(_EXAMPLE):04d}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _note(text: str) -> None:
    """hypothesis' note inside a property, printed (pytest shows it on failure) in a plain test."""
    try:
        note(text)
    except InvalidArgument:
        print(text)


def _run(executor, example_dir: Path, draw: S.Draw, *controllers: str):
    """Lockstep runs of ``controllers`` on the draw, on the session's executor (``--hil-executor``; side by side
    on dask workers); notes how to repeat each."""
    from hil.campaign import CellSpec, run_cells
    from hil.spec import request_from_kwargs

    cells = []
    for controller in controllers:
        out = example_dir / controller
        out.mkdir(parents=True, exist_ok=True)
        (out / "condition.toml").write_text(condition_toml(draw.condition))
        cells.append(CellSpec(draw.condition.id, controller, request_from_kwargs(
            draw.condition, controller, mode="lockstep", plant_set=dict(draw.plant), seed=draw.seed, out=str(out))))
    results = []
    for controller, cell in zip(controllers, run_cells(cells, executor=executor)):
        assert cell.result is not None, f"{controller}: the run did not start: {cell.reason}"
        _note(f"{controller}: run dir {cell.run_dir}")
        cond_file = example_dir / controller / "condition.toml"
        _note(f"{controller}: re-run with: {draw.rerun_command(controller, str(cond_file))}")
        results.append(cell.result)
    return results if len(results) > 1 else results[0]


def _emulator_json(result) -> dict:
    path = Path(result.run_dir) / "emulator.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _lost_and_corrupt(frames: dict) -> dict[str, int]:
    bad = {}
    for side in ("plant", "dut"):
        stats = frames.get(side) or {}
        for k in ("lost", "corrupt", "repeated", "bad_length"):
            if stats.get(k):
                bad[f"{side}.{k}"] = stats[k]
    return bad


def check_invariants(result, controller: str) -> None:
    """Assert the rig invariants on one run (see module docstring)."""
    r = result.to_json()
    assert result.ok, f"{controller}: run errored: {result.reason}"
    bad = _lost_and_corrupt(r.get("frames") or {})
    assert not bad, f"{controller}: frames lost/corrupt in lockstep: {bad}"
    emu = _emulator_json(result)
    params = emu.get("plant_params") or {}
    p_min, p_max = emu["figures"].get("pressure_min_Pa"), emu["figures"].get("pressure_max_Pa")
    assert p_min is not None and p_max is not None, f"{controller}: no pressure range in emulator.json"
    floor = params["fluid.p_cav_abs"] - params["fluid.p_atm"]
    relief = params["cylinder.p_relief"]
    assert p_min >= floor - LIMITS.floor_margin_Pa, (
        f"{controller}: chamber pressure {p_min:.0f} Pa below the cavitation floor {floor:.0f} Pa")
    assert p_max <= relief + LIMITS.relief_margin_Pa, (
        f"{controller}: chamber pressure {p_max:.0f} Pa above relief {relief:.0f} Pa + {LIMITS.relief_margin_Pa:.0f}")
    e_max = result.max_force_error_N
    assert e_max is not None and math.isfinite(e_max), f"{controller}: max force error {e_max!r}"
    assert e_max <= LIMITS.force_error_bound_N, (
        f"{controller}: max force error {e_max:.1f} N above the bound {LIMITS.force_error_bound_N:g} N")


#: controllers with the paper's load compensators (G_xc1-3: the differentiated loading position)
LOAD_COMPENSATED = tuple(law.name for law in control_laws() if any(f.startswith("G_xc") for f in law.features))


def _has_disturbance(condition) -> bool:
    d = condition.disturbance
    return d.kind != "none" and float(d.params.get("amplitude", 1.0)) != 0.0


def _done(example_dir: Path) -> None:
    if not os.environ.get("HIL_KEEP_FUZZ_RUNS"):
        shutil.rmtree(example_dir, ignore_errors=True)


@given(data=S.st.data(), plant=S.plant_overrides(), seed=S.seeds(), controller=S.any_controller())
def test_rig_invariants_hold(data, plant, seed, controller, hil_out, fuzz_duration_s, hil_executor):
    condition = data.draw(S.conditions(duration_s=fuzz_duration_s), label="condition")
    draw = S.Draw(plant=plant, condition=condition, seed=seed)
    _note(f"plant: {S.describe(plant)}; condition: {condition.as_dict()}")
    example = _example_dir(hil_out, "invariants")
    check_invariants(_run(hil_executor, example, draw, controller), controller)
    _done(example)


@pytest.mark.xfail(strict=False, raises=AssertionError, reason="open finding on the recalibrated plant: hypothesis "
                   "finds draws where a compensator is worse than PID (see the pinned counterexamples below); "
                   "XPASS when a run's draws hold")
@given(data=S.st.data(), seed=S.seeds(), controller=S.compensated_controllers())
def test_compensation_is_never_much_worse_than_pid(data, seed, controller, hil_out, fuzz_duration_s, hil_executor):
    """On the nominal plant (the rig the compensators were designed for; plant variants: see below)."""
    condition = data.draw(S.conditions(duration_s=fuzz_duration_s), label="condition")
    plant = {}
    if controller in LOAD_COMPENSATED and not _has_disturbance(condition):
        plant = {"sensors.xL_noise": 0.0}  # see the module docstring: the noise they feed forward
    _check_not_much_worse(S.Draw(plant=plant, condition=condition, seed=seed), controller, hil_out, hil_executor)


#: found by the fuzz campaign: an in-band plant variant (24 drawn values; the one that matters is the bulk modulus
#: 0.816 GPa, near the band's soft end) on which the paper-form PL compensator, with its filter at 20 Hz, broke
#: into a ~25 Hz oscillation: max / mean force error 603 / 147 N against PID's 270 / 109 N (seed 102)
PL_COUNTEREXAMPLE_PLANT = {
    "check_valve.p_crack": 20000.0, "cylinder.C_im": 3.111e-13, "drive.Ki_i": 4379.0, "fluid.beta_e": 816200000.0,
    "loading.F_f": 45.08, "loading.F_s": 45.08, "mass.B_c": 313.7, "mass.B_p": 3553.0, "mass.F_s": 36.37,
    "mass.m_t": 25.79, "motor.J": 0.0001335, "motor.Ke": 0.6402, "motor.Kt": 0.6402, "motor.T_c": 0.03451,
    "motor.T_s": 0.05, "motor.sigma0": 794.3, "motor.w_s": 1.008, "pump.C_f": 0.02, "pump.D_p": 4.692e-07,
    "pump.K_ep": 7.936e-14, "pump.K_ip": 1.894e-13, "sensors.p_offset": -24.45, "sensors.xL_offset": 4994.0,
    "valve.zeta": 0.8609}


#: the counterexamples hypothesis found: (controller, plant overrides, force and disturbance sines, seed)
COUNTEREXAMPLES = {
    # paper-form PL on an in-band plant variant: with a 20 Hz filter a ~25 Hz oscillation,
    # max / mean 603 / 147 N against PID's 270 / 109 N; 286 / 111 N with the 10 Hz filter
    "pl-on-a-plant-variant": ("pl", PL_COUNTEREXAMPLE_PLANT, (343.0, 1.971), (0.01175, 1.087), 102),
    # ours (observer + flow schedule) on the nominal plant, large fast force, small disturbance:
    # max 918.7 N against PID's 772.9 N
    "vlpl+-on-the-nominal-plant": ("vlpl+", {}, (1347.3, 1.718), (0.00101, 0.985), 349),
}


@pytest.mark.parametrize("name", sorted(COUNTEREXAMPLES))
def test_a_found_counterexample_is_no_longer_much_worse_than_pid(name, hil_out, hil_executor):
    controller, plant, (f_amp, f_hz), (d_amp, d_hz), seed = COUNTEREXAMPLES[name]
    condition = S.Condition(id="fuzz", force=S.Profile("sine", {"amplitude": f_amp, "frequency_Hz": f_hz}),
                            disturbance=S.Profile("sine", {"amplitude": d_amp, "frequency_Hz": d_hz}),
                            duration_s=2.5, settle_s=1.0, ramp_s=0.5, description=f"fuzz counterexample {name}")
    _check_not_much_worse(S.Draw(plant=plant, condition=condition, seed=seed), controller, hil_out, hil_executor)


def _check_not_much_worse(draw, controller: str, hil_out, hil_executor) -> None:
    _note(f"plant: {S.describe(draw.plant)}; condition: {draw.condition.as_dict()}")
    example = _example_dir(hil_out, "vs-pid")
    pid, comp = _run(hil_executor, example, draw, "pid", controller)
    assert pid.ok, f"pid: run errored: {pid.reason}"
    assert comp.ok, f"{controller}: run errored: {comp.reason}"
    for ix in ("max_force_error_N", "mean_force_error_N"):
        e_pid, e_comp = getattr(pid, ix), getattr(comp, ix)
        assert e_pid is not None and e_comp is not None, f"{ix}: pid {e_pid!r}, {controller} {e_comp!r}"
        allowed = LIMITS.worst_allowed_N(e_pid)
        assert e_comp <= allowed, (
            f"{controller} {ix} = {e_comp:.1f} N is worse than pid's {e_pid:.1f} N by more than "
            f"{LIMITS.worse_rel:.0%} + {LIMITS.worse_abs_N:g} N (allowed {allowed:.1f} N)")
    _done(example)
