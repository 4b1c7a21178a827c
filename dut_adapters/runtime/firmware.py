"""What a firmware plugged into the DUT runtime sees and returns, once per step."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass


@dataclass(slots=True)
class WireInputs:
    """The wire values of one step, as the DBC scales them (``docs/dut.md`` section 3).

    ``step`` is unwrapped (counts on past 65535); ``t_s = step * period_s``.
    ``fresh`` is False when the sensor frames' counter is not the setpoint's
    (a delayed or frozen frame was used, as the contract says).
    """

    step: int
    t_s: float
    force_ref_N: float
    p1_mV: float
    p2_mV: float
    tank_mV: float
    xL_mV: float
    motor_speed_rpm: float
    fresh: bool = True


class Firmware(ABC):
    """The control algorithm of a DUT: the part under test.

    The runtime calls :meth:`start` once with the control period before the
    first step, then :meth:`step` once per ``ForceSetpoint``.  :meth:`step`
    returns ``(drive_V, valve1_V, valve2_V)``; the runtime saturates them to
    +-10 V and sends them.  An exception from :meth:`step` is a firmware fault:
    the runtime enters state ``fault`` (code ``internal``) and answers with 0 V.
    """

    name = "firmware"
    #: the firmware's version string, reported in ``dut_report.json`` (None: not stated)
    version: str | None = None

    def start(self, period_s: float) -> None:
        """Called once before the first step."""

    @abstractmethod
    def step(self, inputs: WireInputs) -> tuple[float, float, float]:
        """Command voltages for this step."""

    def on_sensors(self, message: str, signals: dict, counter: int) -> None:
        """Optional: every good ``PlantAnalog`` / ``PlantMotion`` frame as it arrives, before its step's :meth:`step`.

        The runtime calls it only for firmware that overrides it; an exception is a fault, as in :meth:`step`.
        """

    def describe(self) -> dict:
        """What the report says about this firmware (calibration, parameters, version)."""
        return {"name": self.name}
