"""The reference DUT's own sensor calibration: ADC voltages to SI units (paper eq. 25).

The gains and offsets are the DUT's *nominal* parameters (``sensors.*`` in
``nominal_params.toml``), never the plant's: a calibration error between the
two is exactly what a rig would have.  The per-sample conversions are plain
float arithmetic on values taken out of the parameter set once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from hil_shared.errors import ConfigError

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@dataclass(frozen=True, slots=True)
class LinearSensor:
    """``mV = offset_mV + gain_mV_per_unit * value``."""

    name: str
    gain_mV_per_unit: float
    offset_mV: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain_mV_per_unit) and self.gain_mV_per_unit != 0.0):
            raise ConfigError(f"sensor {self.name}: gain {self.gain_mV_per_unit!r} mV per unit must be finite and non-zero")
        if not math.isfinite(self.offset_mV):
            raise ConfigError(f"sensor {self.name}: offset {self.offset_mV!r} mV must be finite")

    def to_si(self, mV: float) -> float:
        """Physical value (SI) from the sensor voltage."""
        return (mV - self.offset_mV) / self.gain_mV_per_unit

    def to_mV(self, value: float) -> float:
        """Sensor voltage of a physical value (the inverse; for tests and docs)."""
        return self.offset_mV + self.gain_mV_per_unit * value


@dataclass(frozen=True, slots=True)
class Calibration:
    """All of the DUT's sensor calibrations."""

    pressure: LinearSensor  # both chamber pressure sensors (p1, p2)
    position: LinearSensor  # loading-cylinder position sensor (x_L)
    tank: LinearSensor  # tank pressure sensor (its own range; the chamber calibration if none is declared)

    @classmethod
    def from_nominal(cls, nominal: Any) -> "Calibration":
        """From the DUT's nominal parameters (anything indexable by the ``sensors.*`` keys)."""
        values: Mapping[str, Any] = getattr(nominal, "values", nominal)
        try:
            pressure = LinearSensor("pressure", float(values["sensors.pressure_gain_mV_per_Pa"]),
                                    float(values["sensors.pressure_offset_mV"]))
            position = LinearSensor("position", float(values["sensors.position_gain_mV_per_m"]),
                                    float(values["sensors.position_offset_mV"]))
            if "sensors.ptank_gain_mV_per_Pa" in values:
                tank = LinearSensor("tank pressure", float(values["sensors.ptank_gain_mV_per_Pa"]),
                                    float(values.get("sensors.ptank_offset_mV", 0.0)))
            else:
                tank = LinearSensor("tank pressure", pressure.gain_mV_per_unit, pressure.offset_mV)
            return cls(pressure=pressure, position=position, tank=tank)
        except KeyError as err:
            raise ConfigError(f"DUT calibration: nominal parameters lack key {err.args[0]!r}") from err

    def as_dict(self) -> dict[str, float]:
        return {
            "pressure_gain_mV_per_Pa": self.pressure.gain_mV_per_unit,
            "pressure_offset_mV": self.pressure.offset_mV,
            "position_gain_mV_per_m": self.position.gain_mV_per_unit,
            "position_offset_mV": self.position.offset_mV,
            "ptank_gain_mV_per_Pa": self.tank.gain_mV_per_unit,
            "ptank_offset_mV": self.tank.offset_mV,
        }
