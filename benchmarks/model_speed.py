"""Speed of the nonlinear plant model (one core, after numba compilation).

Prints ``key: value`` lines:

* ``model_realtime_factor``: simulated seconds per wall second of the compiled
  model alone (``model.simulate``: 20 s, sinusoidal drive current and a 12 mm /
  2 Hz loading disturbance, default sub-steps);
* ``plant_step_realtime_factor``: the same run through ``Plant.step`` once per
  control period (what the emulator process pays: actuators, one compiled call,
  encoder bookkeeping);
* ``python_realtime_factor``: the same model with numba disabled
  (``NUMBA_DISABLE_JIT=1``, in a subprocess, shorter run), and ``speedup``;
* ``solve_ivp_realtime_factor``: scipy's RK45 on the compiled ``rhs`` (variable step).

Usage: ``python benchmarks/model_speed.py [--seconds 20]``.  Figures, not tests.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time

import numpy as np


def _inputs(seconds: float, period: float):
    from plant_emulator.model import equations as m

    n = int(round(seconds / period))
    t = np.arange(n) * period
    u = np.zeros((n, m.NU))
    u[:, m.U_IREF] = 3.0 * np.sin(2 * np.pi * 0.5 * t)
    u[:, m.U_XV1] = 1e-4 * np.sin(2 * np.pi * 3.0 * t)
    u[:, m.U_XLREF] = 0.012 * np.sin(2 * np.pi * 2.0 * t)
    u[:, m.U_VLREF] = 0.012 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)
    u[:, m.U_ILIM] = np.inf
    return u


def model_rtf(seconds: float) -> tuple[float, int]:
    from plant_emulator.model import equations as m
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    plant = Plant(load_plant_params())
    u = _inputs(seconds, plant.control_period_s)
    rec = np.zeros((u.shape[0], m.NA))
    m.simulate(plant.state, u[:5], plant.param_vector, plant.dt_s, plant.substeps, rec[:5])  # compile / load cache
    x = plant.state
    t0 = time.perf_counter()
    m.simulate(x, u, plant.param_vector, plant.dt_s, plant.substeps, rec)
    return seconds / (time.perf_counter() - t0), plant.substeps


def plant_step_rtf(seconds: float) -> float:
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    plant = Plant(load_plant_params())
    plant.step(0.0, 0.0, 0.0, 0.0)
    plant.reset()
    n = int(round(seconds / plant.control_period_s))
    T = plant.control_period_s
    t0 = time.perf_counter()
    for k in range(n):
        t = k * T
        plant.step(3.0 * math.sin(math.pi * t), 2.0 * math.sin(6 * math.pi * t), 0.0, 0.012 * math.sin(4 * math.pi * t))
        plant.sensor_voltages()
    return seconds / (time.perf_counter() - t0)


def solve_ivp_rtf(seconds: float) -> float:
    from scipy.integrate import solve_ivp

    from plant_emulator.model import equations as m
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    plant = Plant(load_plant_params())
    u = _inputs(seconds, plant.control_period_s)
    x = plant.state
    p = plant.param_vector
    m.rhs(x, u[0], p)
    T = plant.control_period_s
    t0 = time.perf_counter()
    for k in range(u.shape[0]):  # zero-order hold per control period, as the emulator does
        sol = solve_ivp(m.rhs_ivp, (0.0, T), x, args=(u[k], p), method="RK45", rtol=1e-6, atol=1e-12)
        x = sol.y[:, -1]
    return seconds / (time.perf_counter() - t0)


def python_rtf_subprocess(seconds: float) -> float:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    code = f"import model_speed; print(model_speed.model_rtf({seconds!r})[0])"
    here = os.path.dirname(os.path.abspath(__file__))  # model_speed is importable from here
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=here, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of the compiled runs")
    ap.add_argument("--python-seconds", type=float, default=0.05, help="simulated seconds of the pure-Python run")
    ap.add_argument("--ivp-seconds", type=float, default=0.2, help="simulated seconds of the solve_ivp run")
    args = ap.parse_args()
    rtf, n = model_rtf(args.seconds)
    step_rtf = plant_step_rtf(args.seconds)
    py_rtf = python_rtf_subprocess(args.python_seconds)
    ivp_rtf = solve_ivp_rtf(args.ivp_seconds)
    print(f"model_realtime_factor: {rtf:.1f}")
    print(f"plant_step_realtime_factor: {step_rtf:.1f}")
    print(f"python_realtime_factor: {py_rtf:.4f}")
    print(f"speedup: {rtf / py_rtf:.0f}")
    print(f"solve_ivp_realtime_factor: {ivp_rtf:.3f}")
    print(f"substeps_per_period: {n} (dt = {1e-3 / n * 1e6:.0f} us at 1 kHz)")


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
