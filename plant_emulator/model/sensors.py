"""Sensor emulation: true plant quantities to the values an ECU's inputs see.

Analog channels (eq. 25 and its siblings): ``U = gain * q + offset + noise``,
clipped to the ADC input range and quantised to the ADC step
``(adc_max - adc_min) / 2**adc_bits``, reported in mV:

* ``p1_mV``: rodless chamber pressure (sensor 16.1), gauge Pa in;
* ``p2_mV``: rod chamber pressure (sensor 16.2);
* ``ptank_mV``: pressurized tank pressure (sensor 16.3);
* ``xL_mV``: loading-cylinder position as the rig measures it.

The motor encoder reports speed in rpm from the count difference over one
control period (quantised to ``60 / (counts_per_rev * T)`` rpm), no noise.

Noise is Gaussian, drawn from a numpy Generator seeded by ``(seed, block)``, one
block of ticks at a time: the value at tick k depends only on the seed and k, not
on how often or whether readings were taken before.  Seeding a Generator costs a
few hundred microseconds, so the emulator draws the next block ahead, a slice a
tick over the last ticks of a block and after the tick's frames went out
(:meth:`Sensors.prefetch`): no tick pays for a whole block before its send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant_emulator.model.params import PlantParams

_BLOCK = 1024  # ticks of noise drawn at once
_NOISY_CHANNELS = 4  # p1, p2, ptank, xL
_PREFETCH_TICKS = 64  # the next block is drawn over this many last ticks of a block ...
_PREFETCH_ROWS = 64  # ... this many rows a tick (a Generator's draws in slices equal one draw)


@dataclass(frozen=True, slots=True)
class SensorReading:
    """One control period's sensor values as the ECU sees them."""

    p1_mV: float
    p2_mV: float
    ptank_mV: float
    xL_mV: float
    motor_speed_rpm: float


class Sensors:
    """Gain, offset, noise, clipping and ADC quantisation of every measured quantity."""

    def __init__(self, params: PlantParams, control_period_s: float, seed: int = 0):
        s = params.sensors
        self.gain = (float(s.p_gain), float(s.p_gain), float(s.ptank_gain), float(s.xL_gain))
        self.offset = (float(s.p_offset), float(s.p_offset), float(s.ptank_offset), float(s.xL_offset))
        self.noise = np.array([s.p_noise, s.p_noise, s.ptank_noise, s.xL_noise])
        self.adc_min = float(s.adc_min)
        self.adc_max = float(s.adc_max)
        self.lsb = (self.adc_max - self.adc_min) / float(2**s.adc_bits)
        self._max_code = 2**s.adc_bits - 1
        self.counts_per_rev = int(params.encoder.counts_per_rev)
        self.rpm_per_count = 60.0 / (self.counts_per_rev * control_period_s)
        self.seed = int(seed)
        self.forget()

    def forget(self) -> None:
        """Drop every drawn block (after a reset of the tick count)."""
        self._block_index = -1
        self._block = np.zeros((_BLOCK, _NOISY_CHANNELS))
        self._next_index = -1
        self._next_block = np.zeros((_BLOCK, _NOISY_CHANNELS))
        self._next_rows = 0
        self._next_rng: np.random.Generator | None = None

    def _draw(self, tick: int) -> None:
        b = tick // _BLOCK
        if b == self._block_index:
            return
        if b != self._next_index:
            self._start_next(b)
        while self._next_rows < _BLOCK:
            self._draw_next_rows(_BLOCK)
        self._block, self._next_block = self._next_block, self._block
        self._block_index = b
        self._next_index = -1

    def _start_next(self, b: int) -> None:
        self._next_index = b
        self._next_rng = np.random.default_rng([self.seed, b])
        self._next_rows = 0

    def _draw_next_rows(self, rows: int) -> None:
        n = self._next_rows
        k = min(rows, _BLOCK - n)
        self._next_block[n:n + k] = self._next_rng.standard_normal((k, _NOISY_CHANNELS)) * self.noise
        self._next_rows = n + k

    def prefetch(self, tick: int) -> None:
        """Draw a slice of the block after ``tick``'s when ``tick`` is one of its block's last
        :data:`_PREFETCH_TICKS` (one call a tick, off the critical path): the Generator on the first such
        tick, :data:`_PREFETCH_ROWS` rows on each later one.  The values are those of a draw at once."""
        if _BLOCK - tick % _BLOCK > _PREFETCH_TICKS:
            return
        b = tick // _BLOCK + 1
        if b != self._next_index:
            self._start_next(b)
        elif self._next_rows < _BLOCK:
            self._draw_next_rows(_PREFETCH_ROWS)

    def _noise_at(self, tick: int) -> list[float]:
        self._draw(tick)
        return self._block[tick % _BLOCK].tolist()

    def noise_row(self, tick: int) -> np.ndarray:
        """The noise of tick ``tick`` (mV, channels p1, p2, ptank, xL) as a view of its block."""
        self._draw(tick)
        return self._block[tick % _BLOCK]

    def adc(self, mV: float) -> float:
        """Clip to the ADC range and quantise to its step (mid-tread)."""
        v = min(max(mV, self.adc_min), self.adc_max)
        code = min(math.floor((v - self.adc_min) / self.lsb + 0.5), self._max_code)
        return self.adc_min + code * self.lsb

    def encoder_count(self, angle_rad: float) -> int:
        """Encoder count of the motor shaft at ``angle_rad``."""
        return math.floor(angle_rad * self.counts_per_rev / (2.0 * math.pi))

    def read(self, tick: int, p1_Pa: float, p2_Pa: float, ptank_Pa: float, xL_m: float, delta_counts: int) -> SensorReading:
        """Sensor values at control tick ``tick`` from the true quantities."""
        n = self._noise_at(tick)
        g = self.gain
        o = self.offset
        return SensorReading(
            p1_mV=self.adc(g[0] * p1_Pa + o[0] + n[0]),
            p2_mV=self.adc(g[1] * p2_Pa + o[1] + n[1]),
            ptank_mV=self.adc(g[2] * ptank_Pa + o[2] + n[2]),
            xL_mV=self.adc(g[3] * xL_m + o[3] + n[3]),
            motor_speed_rpm=delta_counts * self.rpm_per_count,
        )
