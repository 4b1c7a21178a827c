"""Where the motor's torque goes in a force-tracking run, and how much of it the printed PT can supply.

    python benchmarks/torque_budget.py [--conditions table1-1,table1-2] [--controllers pid,pt] [--duration S]

The paper's pump-loop tracking compensator (PT, G_ff3 of eq. 67) inverts the motor model of
eq. 5, which leaves out the external torque on the motor shaft (Sec. II: "the influence of the
external disturbance torque ... is ignored"). In torque mode the drive sets the shaft torque
``K_t i``, and eq. 4 balances it against ``J dw/dt + B w + T_f + T_L`` with ``T_L = D_p (p1 - p2)``,
the gear pump's load torque. A feedforward built on eq. 5 can supply only ``J dw/dt + B w``.
This script runs each cell in-process (:func:`calibrate.run_cell`) and prints, over the metrics
window, the rms of each term of that balance from the plant's truth, and the share of the motor
torque that the unloaded-motor model accounts for: an upper bound on the share of the drive command
the printed PT can take over from the PID, hence on its error reduction.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from calibrate import load_nominal, run_cell
from hil_shared.conditions import get_condition
from plant_emulator.model.params import load_plant_params

TRUTH = ("motor_torque_Nm", "pump_torque_Nm", "motor_friction_Nm", "motor_speed_rad_s")


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def torque_budget(condition: str, controller: str, duration_s: float | None = None) -> dict:
    """rms (N m) over the metrics window of each term of eq. 4, and the unloaded model's share of ``K_t i``."""
    cond = get_condition(condition)
    params = load_plant_params(rig=cond.rig)
    res = run_cell(condition, controller, None, load_nominal(), duration_s=duration_s, truth=TRUTH)
    window = res["t_s"] >= cond.settle_s
    tr = {k: v[window] for k, v in res["truth"].items()}
    w = tr["motor_speed_rad_s"]
    period_s = float(res["t_s"][1] - res["t_s"][0])
    unloaded = params["motor.J"] * np.gradient(w, period_s) + params["motor.B"] * w
    motor = _rms(tr["motor_torque_Nm"])
    return {"condition": condition, "controller": controller, "max_force_error_N": res["max_N"],
            "motor_Nm": motor, "pump_load_Nm": _rms(tr["pump_torque_Nm"]), "friction_Nm": _rms(tr["motor_friction_Nm"]),
            "unloaded_model_Nm": _rms(unloaded), "unloaded_share": _rms(unloaded) / motor}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--conditions", default="table1-1,table1-2")
    p.add_argument("--controllers", default="pid,pt")
    p.add_argument("--duration", type=float, default=None)
    a = p.parse_args(argv)
    print("| condition | controller | max error N | K_t i rms N m | D_p (p1-p2) rms | friction rms | "
          "J dw/dt + B w rms | unloaded share |")
    print("|---|---|---|---|---|---|---|---|")
    for cid in a.conditions.split(","):
        for ctl in a.controllers.split(","):
            b = torque_budget(cid.strip(), ctl.strip(), a.duration)
            print(f"| {cid} | {ctl} | {b['max_force_error_N']:.1f} | {b['motor_Nm']:.3f} | {b['pump_load_Nm']:.3f} | "
                  f"{b['friction_Nm']:.3f} | {b['unloaded_model_Nm']:.4f} | {b['unloaded_share']:.3f} |")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
