"""What the LuGre friction costs the plant step, and whether its integration sets the step (a measurement).

    python benchmarks/friction_cost.py [--steps 20000]

Prints, in one round with the host's CPU probe and load beside them:

* ``plant_step_us``: ``Plant.step`` + ``sensor_voltages`` per control period (table1-1-like drive);
* ``advance_us``: the compiled model alone over one period (10 RK4 sub-steps, 41 right-hand sides);
* ``friction_us``: the three contacts' Stribeck level and bristle rate, compiled, evaluated 41 times
  over the same states as one period's right-hand sides see (what LuGre adds per period), and its share
  of ``advance_us``;
* ``rk4_dt_max_s``: the largest stable RK4 step at the operating point (``equations.rk4_stability_dt``)
  and the bristles' own limit ``2.78 / rate_max``: which of the two needs the 100 us sub-step.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant_emulator.model import equations as m  # noqa: E402
from plant_emulator.model.friction import bristle_rate, stribeck_level  # noqa: E402


@njit(cache=True)
def _friction_only(states: np.ndarray, p: np.ndarray, reps: int) -> float:
    """The three contacts' friction terms for every row of ``states`` (w, z_m, dp12, vp, z_p, vl, z_l)."""
    acc = 0.0
    for _ in range(reps):
        for r in range(states.shape[0]):
            w, zm, dp12, vp, zp, vl, zl = states[r, 0], states[r, 1], states[r, 2], states[r, 3], states[r, 4], \
                states[r, 5], states[r, 6]
            g_m = stribeck_level(w, p[m.P_TC], p[m.P_TS], p[m.P_WS]) + p[m.P_CF] * p[m.P_DP] * abs(dp12)
            acc += bristle_rate(w, zm, g_m, p[m.P_SIG0M], p[m.P_RMAX])
            acc += bristle_rate(vp, zp, stribeck_level(vp, p[m.P_FF], p[m.P_FS], p[m.P_VS]), p[m.P_SIG0], p[m.P_RMAX])
            acc += bristle_rate(vl, zl, stribeck_level(vl, p[m.P_FFL], p[m.P_FSL], p[m.P_VS]), p[m.P_SIG0],
                                p[m.P_RMAX])
    return acc


def main(argv=None) -> int:
    from host import print_host

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args(argv)
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    print_host()
    plant = Plant(load_plant_params(), 1e-3, seed=1)
    n = args.steps
    drive = 3.0 * np.sin(2 * np.pi * 0.5 * np.arange(n) * 1e-3)
    plant.step(0.0, 0.0, 0.0, 0.0)  # load the compiled code
    states = np.empty((n, 7))
    x_ops = []
    t0 = time.process_time()
    for k in range(n):
        plant.step(drive[k], 0.0, 0.0, 0.0)
        plant.sensor_voltages()
    step_s = time.process_time() - t0
    # the friction inputs along the same trajectory (replayed, so the timing above had no bookkeeping)
    plant.reset()
    for k in range(n):
        plant.step(drive[k], 0.0, 0.0, 0.0)
        x = plant._x
        states[k] = (x[m.X_W], x[m.X_ZM], plant._aux[m.A_P1] - plant._aux[m.A_P2], x[m.X_VP], x[m.X_ZP],
                     x[m.X_VL], x[m.X_ZLD])
        if k == n // 2:
            x_ops = (x.copy(), plant._u.copy())
    p = plant._p
    rhs_per_period = 4 * plant.substeps + 1
    _friction_only(states[:2], p, 1)
    t0 = time.process_time()
    _friction_only(states, p, rhs_per_period)
    fric_s = time.process_time() - t0
    x0 = plant._x.copy()
    u0 = plant._u.copy()
    work, aux = np.zeros((5, m.NX)), np.zeros(m.NA)
    m.advance(x0, u0, p, plant.dt_s, plant.substeps, work, aux)
    t0 = time.process_time()
    for _ in range(n):
        m.advance(x0, u0, p, plant.dt_s, plant.substeps, work, aux)
    adv_s = time.process_time() - t0
    dt_max, _ = m.rk4_stability_dt(*x_ops, p)
    print(f"plant_step_us: {step_s / n * 1e6:.2f}   (Plant.step + sensor_voltages, {plant.substeps} sub-steps)")
    print(f"advance_us: {adv_s / n * 1e6:.2f}   (the model alone, {rhs_per_period} right-hand sides)")
    print(f"friction_us: {fric_s / n * 1e6:.2f}   (3 contacts x {rhs_per_period}; "
          f"{100 * fric_s / adv_s:.0f} % of advance_us)")
    print(f"rk4_dt_max_s: {dt_max:.3g}   (whole model at mid-run; the bristles alone: 2.78 / rate_max = "
          f"{2.78 / p[m.P_RMAX]:.3g} s; sub-step {plant.dt_s:.3g} s)")
    print_host("end")
    return 0 if math.isfinite(dt_max) else 1


if __name__ == "__main__":
    sys.exit(main())
