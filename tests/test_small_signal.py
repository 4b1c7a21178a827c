"""Small-signal frequency response of the nonlinear plant against the linear models (hil.kernel.linear_models).

Validity range: the servo-valve spool path (eq. 17) is linear for spool amplitudes
below the stroke limit (``valve.x_max``), at any frequency the 10 kHz integration
resolves; it is checked here at 5-50 Hz with 5 % of full stroke.  The pressure and
force paths of the torque-mode pump are *not* checked here yet (see
docs/calibration.md, "Remaining gaps"): around every reachable rest point a
chamber sits on its check valve or on an open valve land, which the linear models
do not contain.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dut_adapters.reference.nominal import load_nominal_params
from hil.kernel import linear_models as lm
from plant_emulator.params import load_plant_params
from plant_emulator.plant import Plant

DT = 1e-4


def _response(f_hz: float, amp_V: float, output: str) -> complex:
    """Complex gain output/valve1 voltage of the nonlinear plant at ``f_hz`` (least-squares sine fit)."""
    plant = Plant(load_plant_params(), DT)
    i_out = plant.TRUTH_NAMES.index(output)
    for _ in range(int(0.05 / DT)):
        plant.step(0.0, 0.0, 0.0, 0.0)
    n = int(4.0 / f_hz / DT)
    t = np.arange(n) * DT
    y = np.empty(n)
    for k in range(n):
        plant.step(0.0, amp_V * math.sin(2 * math.pi * f_hz * t[k]), 0.0, 0.0)
        y[k] = plant.truth_vector()[i_out]
    t_end = t + DT  # the output is read at the end of each held step
    M = np.column_stack([np.sin(2 * math.pi * f_hz * t_end), np.cos(2 * math.pi * f_hz * t_end), np.ones(n)])
    s, c, _ = np.linalg.lstsq(M, y, rcond=None)[0]
    # zero-order hold of the input: half a step of delay
    return complex(s, c) / amp_V * np.exp(1j * math.pi * f_hz * DT)


@pytest.mark.parametrize("f_hz", [5.0, 20.0, 50.0])
def test_valve_spool_follows_eq_17_within_3_dB_and_20_degrees(f_hz):
    lp = load_nominal_params().linear()
    h = _response(f_hz, 0.5, "valve1_spool_m")
    tf = lm.valve_spool_tf(lp)
    s = 2j * math.pi * f_hz
    h_lin = np.polyval(tf.num, s) / np.polyval(tf.den, s)
    ratio = h / h_lin
    assert abs(20 * math.log10(abs(ratio))) < 3.0
    assert abs(math.degrees(np.angle(ratio))) < 20.0
    # and much closer than that: the spool model is linear below the stroke limit
    assert abs(ratio) == pytest.approx(1.0, abs=0.01)
