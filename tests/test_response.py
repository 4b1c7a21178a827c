"""Step and frequency-response measurements against loops whose answers are known analytically.

The loop is first order and runs in this process: an integrator plant K/s under unity feedback, so
the closed loop is T(s) = K / (s + K) (bandwidth K / 2 pi, rise time 2.197 / K, no overshoot) and the
open loop L = K / s has a phase margin of 90 degrees at its crossover K / 2 pi.  It is driven by the
harness's own chirp and step profiles (hil_shared.conditions) and measured by the functions the
emulator uses for every run (hil_shared.response).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil_shared.conditions import condition_from_dict
from hil_shared.response import closed_loop_response, run_response, step_response

PERIOD_S = 1e-3


def first_order_loop(reference: np.ndarray, bandwidth_Hz: float) -> np.ndarray:
    """The closed loop K / (s + K), K = 2 pi bandwidth, discretised exactly (zero-order hold)."""
    a = 1.0 - math.exp(-2.0 * math.pi * bandwidth_Hz * PERIOD_S)
    y = np.zeros_like(reference)
    x = 0.0
    for i, r in enumerate(reference):
        x += a * (r - x)
        y[i] = x
    return y


@pytest.mark.parametrize("bandwidth_Hz", [1.5, 4.0, 12.0])
def test_bandwidth_and_phase_margin_of_a_first_order_loop(bandwidth_Hz):
    cond = condition_from_dict("sweep", {
        "duration_s": 16.0, "settle_s": 0.5, "ramp_s": 0.0, "force": {
            "kind": "chirp", "amplitude": 200.0, "f0_Hz": bandwidth_Hz / 10, "f1_Hz": min(90.0, bandwidth_Hz * 8),
            "start_s": 0.5, "sweep_s": 15.0}}, "test")
    t = cond.times(PERIOD_S)
    ref = cond.force_ref_N(t)
    resp = run_response(cond, t, ref, first_order_loop(ref, bandwidth_Hz), np.zeros_like(t))
    fr = resp["frequency"]
    assert fr["bandwidth_Hz"] == pytest.approx(bandwidth_Hz, rel=0.05)
    assert fr["phase_margin_deg"] == pytest.approx(90.0, abs=0.05 * 90.0)
    assert fr["crossover_Hz"] == pytest.approx(bandwidth_Hz, rel=0.05)
    f = np.asarray(fr["frequency_Hz"])
    analytic = 1.0 / np.sqrt(1.0 + (f / bandwidth_Hz) ** 2)
    assert np.max(np.abs(np.asarray(fr["magnitude"]) / analytic - 1.0)) < 0.05


def test_a_loop_slower_than_the_sweep_has_no_bandwidth_inside_it():
    t = np.arange(0, 10.0, PERIOD_S)
    from hil_shared.conditions import chirp_unit

    ref = 100.0 * chirp_unit(t, 0.1, 2.0, 9.0)
    fr = closed_loop_response(t, ref, first_order_loop(ref, 50.0), 0.1, 2.0)
    assert fr["bandwidth_Hz"] is None  # |T| never fell 3 dB within 0.1-2 Hz


def test_step_response_of_a_first_order_loop():
    bw = 2.0
    k = 2.0 * math.pi * bw
    t = np.arange(0, 3.0, PERIOD_S)
    ref = np.where(t >= 0.5, 800.0, 0.0)
    s = step_response(t, first_order_loop(ref, bw), 0.5, 800.0)
    assert s["rise_time_s"] == pytest.approx(math.log(9.0) / k, rel=0.05)
    assert s["settling_time_s"] == pytest.approx(math.log(50.0) / k, rel=0.05)
    assert s["overshoot_pct"] == pytest.approx(0.0, abs=1e-6)
    assert abs(s["steady_state_error_N"]) < 0.5


def test_step_response_measures_overshoot_of_a_second_order_loop():
    zeta, wn = 0.3, 2 * math.pi * 3.0
    t = np.arange(0, 4.0, PERIOD_S)
    y = np.zeros_like(t)
    x, v = 0.0, 0.0
    for i, ti in enumerate(t):
        r = 1.0 if ti >= 0.5 else 0.0
        acc = wn * wn * (r - x) - 2 * zeta * wn * v
        v += acc * PERIOD_S
        x += v * PERIOD_S
        y[i] = x
    s = step_response(t, y, 0.5, 1.0)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))  # 37.2 %
    assert s["overshoot_pct"] == pytest.approx(expected, rel=0.05)
