"""One control period of the plant as one compiled call: actuators -> model (RK4) -> encoder -> sensors.

:meth:`plant_emulator.model.plant.Plant.step` used to do the actuator conversion, the
load-reference bookkeeping, the encoder count and (on the next read) the sensor stage in
Python around one call into :func:`~plant_emulator.model.equations.advance`; on this
machine that Python cost as much as the model itself.  :func:`step_period` does the same
arithmetic, in the same order, inside numba, so the results are bit for bit those of the
Python stages it replaces (``tests/test_plant_interface.py`` checks it against them):

* actuators (:mod:`~plant_emulator.model.actuators`): a non-finite command becomes 0 V, one
  beyond +-10 V saturates, each counted; ``i_ref = K_V U`` clipped to +-i_max (eq. 5), spool
  references ``x_max U / 10 V`` (eq. 17); a non-finite load reference holds the previous one;
* the model over the period (eqs. 1-24 and the rig, fixed-step RK4);
* the encoder count of the motor angle and, with the next tick's noise row, the four analog
  channels (eq. 25: gain, offset, noise, ADC clip and quantisation) and the encoder speed;
* the new tick's truth vector (what the recorder and the step log take), copied into one array.

The arrays are the plant's own; ``io`` carries the scalars in and out (layout ``IO_*``),
``counts`` the actuator counters in :data:`~plant_emulator.model.actuators.COUNTER_NAMES`
order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant_emulator.model import equations as m

# io layout: inputs, then the sensor reading of the new tick
IO_DRIVE, IO_VALVE1, IO_VALVE2, IO_XLREF = 0, 1, 2, 3
IO_P1_MV, IO_P2_MV, IO_PT_MV, IO_XL_MV, IO_RPM = 4, 5, 6, 7, 8
IO_N = 9
# consts layout (actuator and sensor constants, packed once by the plant)
(C_AMPS_PER_V, C_IMAX, C_SPOOL_PER_V, C_PERIOD, C_CPR, C_RPM_PER_COUNT, C_ADC_MIN, C_ADC_MAX, C_LSB,
 C_MAX_CODE, C_G0, C_G1, C_G2, C_G3, C_O0, C_O1, C_O2, C_O3) = range(18)
C_N = 18
# state layout (integers kept between periods)
S_TICK, S_COUNT_PREV, S_COUNT_NOW = 0, 1, 2
S_N = 3


def pack_consts(actuators, sensors, control_period_s: float) -> np.ndarray:
    """The constants :func:`step_period` needs, from the plant's actuator and sensor stages."""
    c = np.zeros(C_N)
    c[C_AMPS_PER_V] = actuators.amps_per_volt
    c[C_IMAX] = actuators.i_max
    c[C_SPOOL_PER_V] = actuators.spool_m_per_volt
    c[C_PERIOD] = control_period_s
    c[C_CPR] = sensors.counts_per_rev
    c[C_RPM_PER_COUNT] = sensors.rpm_per_count
    c[C_ADC_MIN] = sensors.adc_min
    c[C_ADC_MAX] = sensors.adc_max
    c[C_LSB] = sensors.lsb
    c[C_MAX_CODE] = sensors._max_code
    c[C_G0:C_G3 + 1] = sensors.gain
    c[C_O0:C_O3 + 1] = sensors.offset
    return c


@njit(cache=True, inline="always")
def _volts(value: float, counts: np.ndarray, channel: int, applied: np.ndarray) -> float:
    v = value
    if not math.isfinite(v):
        counts[2 * channel + 1] += 1
        v = 0.0
    elif v > m.U_FULL_SCALE_V:
        counts[2 * channel] += 1
        v = m.U_FULL_SCALE_V
    elif v < -m.U_FULL_SCALE_V:
        counts[2 * channel] += 1
        v = -m.U_FULL_SCALE_V
    applied[channel] = v
    return v


@njit(cache=True, inline="always")
def _adc(mV: float, c: np.ndarray) -> float:
    lo = c[C_ADC_MIN]
    lsb = c[C_LSB]
    v = min(max(mV, lo), c[C_ADC_MAX])
    code = min(math.floor((v - lo) / lsb + 0.5), int(c[C_MAX_CODE]))
    return lo + code * lsb


@njit(cache=True, inline="always")
def encoder_count(angle_rad: float, counts_per_rev: float) -> int:
    """Encoder count of the motor shaft at ``angle_rad`` (as :meth:`Sensors.encoder_count`)."""
    return math.floor(angle_rad * counts_per_rev / (2.0 * math.pi))


@njit(cache=True)
def step_period(x: np.ndarray, u: np.ndarray, p: np.ndarray, work: np.ndarray, aux: np.ndarray, dt: float,
                n: int, io: np.ndarray, c: np.ndarray, counts: np.ndarray, applied: np.ndarray,
                state: np.ndarray, noise: np.ndarray, truth: np.ndarray) -> bool:
    """One control period with the commands in ``io`` held; the new tick's sensor reading into ``io``
    and its truth vector into ``truth`` (:func:`fill_truth`).

    ``noise`` is the new tick's noise row (4 channels, mV).  Returns False when the state became
    non-finite (the caller raises); the sensor reading and truth are then not computed.
    """
    i_ref = c[C_AMPS_PER_V] * _volts(io[IO_DRIVE], counts, 0, applied)
    i_max = c[C_IMAX]
    i_ref = min(max(i_ref, -i_max), i_max)
    x1 = c[C_SPOOL_PER_V] * _volts(io[IO_VALVE1], counts, 1, applied)
    x2 = c[C_SPOOL_PER_V] * _volts(io[IO_VALVE2], counts, 2, applied)
    x_prev = u[m.U_XLREF]
    x_ref = io[IO_XLREF]
    if not math.isfinite(x_ref):
        counts[6] += 1
        x_ref = x_prev
    u[m.U_IREF] = i_ref
    u[m.U_XV1] = x1
    u[m.U_XV2] = x2
    u[m.U_XLREF] = x_ref
    u[m.U_VLREF] = (x_ref - x_prev) / c[C_PERIOD] if state[S_TICK] > 0 else 0.0
    if not m.advance(x, u, p, dt, n, work, aux):
        return False
    state[S_TICK] += 1
    state[S_COUNT_PREV] = state[S_COUNT_NOW]
    state[S_COUNT_NOW] = encoder_count(x[m.X_TH], c[C_CPR])
    io[IO_P1_MV] = _adc(c[C_G0] * aux[m.A_P1] + c[C_O0] + noise[0], c)
    io[IO_P2_MV] = _adc(c[C_G1] * aux[m.A_P2] + c[C_O1] + noise[1], c)
    io[IO_PT_MV] = _adc(c[C_G2] * aux[m.A_PT] + c[C_O2] + noise[2], c)
    io[IO_XL_MV] = _adc(c[C_G3] * x[m.X_XL] + c[C_O3] + noise[3], c)
    io[IO_RPM] = (state[S_COUNT_NOW] - state[S_COUNT_PREV]) * c[C_RPM_PER_COUNT]
    fill_truth(truth, state[S_TICK] * c[C_PERIOD], x, aux, u, applied)
    return True


@njit(cache=True, inline="always")
def fill_truth(truth: np.ndarray, t: float, x: np.ndarray, aux: np.ndarray, u: np.ndarray,
               applied: np.ndarray) -> None:
    """The truth vector (``plant.TRUTH_NAMES`` order: t, state, aux, applied commands) into ``truth``;
    the same values as :meth:`Plant.truth_vector`'s concatenation."""
    truth[0] = t
    nx = x.shape[0]
    for j in range(nx):
        truth[1 + j] = x[j]
    na = aux.shape[0]
    for j in range(na):
        truth[1 + nx + j] = aux[j]
    k = 1 + nx + na
    truth[k] = applied[0]
    truth[k + 1] = applied[1]
    truth[k + 2] = applied[2]
    truth[k + 3] = u[m.U_XLREF]
    truth[k + 4] = u[m.U_VLREF]
    truth[k + 5] = u[m.U_XV1]
    truth[k + 6] = u[m.U_XV2]
    truth[k + 7] = x[m.X_W] * 60.0 / (2.0 * math.pi)
