"""The fault-table format: what a condition or a run may schedule, validated (``docs/faults.md``).

A condition (``faults = [...]`` in its TOML table) or a run (``RunSettings.faults``)
schedules faults in simulated time.  Every table has a ``kind`` and a start
``at_s``; sensor and bus faults may end at ``until_s`` (default: the end of the
run).  Actuator faults replace the plant's actuator faults at ``at_s`` (an empty
actuator table clears them).

========== ================================================================
kind        keys
========== ================================================================
actuator    ``drive_torque_limit_Nm``, ``valve1_stuck_at``, ``valve2_stuck_at``,
            ``tank_pressure_lost`` (the plant's ``set_actuator_fault``)
sensor      ``channel`` (p1, p2, ptank, xL, motor_speed), ``mode``:
            ``stuck_at`` [``value_mV``, default: the value when the fault starts],
            ``offset`` ``offset_mV``, ``gain`` ``gain`` (factor), ``noise``
            ``sigma_mV``, ``open`` (0 mV), ``short`` [``supply_mV``, 10000]
bus         ``message`` (PlantAnalog, PlantMotion, ForceSetpoint, PlantStatus),
            ``mode``: ``drop`` [``fraction``, 1.0], ``delay`` ``steps`` (k >= 1),
            ``duplicate`` [``fraction``, 1.0], ``corrupt_crc`` [``fraction``, 1.0],
            ``freeze_counter``
========== ================================================================

This module only parses and validates (the harness checks a run's faults before
anything starts); the emulator applies them (``plant_emulator.injector``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from hil_shared.errors import ConfigError

__all__ = ["FAULT_KINDS", "SENSOR_CHANNELS", "SENSOR_MODES", "BUS_MESSAGES", "BUS_MODES", "SensorFault",
           "BusFault", "ActuatorFault", "FaultSchedule", "parse_faults"]

FAULT_KINDS = ("actuator", "sensor", "bus")
ACTUATOR_KEYS = ("drive_torque_limit_Nm", "valve1_stuck_at", "valve2_stuck_at", "tank_pressure_lost")
#: sensor channel name -> SensorReading field
SENSOR_CHANNELS = {"p1": "p1_mV", "p2": "p2_mV", "ptank": "ptank_mV", "xL": "xL_mV",
                   "motor_speed": "motor_speed_rpm"}
#: sensor mode -> (required keys, optional keys)
SENSOR_MODES = {
    "stuck_at": ((), ("value_mV",)),
    "offset": (("offset_mV",), ()),
    "gain": (("gain",), ()),
    "noise": (("sigma_mV",), ()),
    "open": ((), ()),
    "short": ((), ("supply_mV",)),
}
BUS_MESSAGES = ("PlantAnalog", "PlantMotion", "ForceSetpoint", "PlantStatus")
BUS_MODES = {
    "drop": ((), ("fraction",)),
    "delay": (("steps",), ()),
    "duplicate": ((), ("fraction",)),
    "corrupt_crc": ((), ("fraction",)),
    "freeze_counter": ((), ()),
}
DEFAULT_SUPPLY_MV = 10_000.0
_COMMON = ("kind", "at_s", "until_s")


@dataclass(frozen=True)
class ActuatorFault:
    """At ``step`` the plant's actuator faults become ``settings`` (``Plant.set_actuator_fault`` kwargs)."""

    index: int
    step: int
    settings: dict


@dataclass(frozen=True)
class SensorFault:
    """A voltage-level fault on one sensor channel over steps [start, end)."""

    index: int
    start: int
    end: int | None
    channel: str
    mode: str
    value: float | None = None  # value_mV / offset_mV / gain / sigma_mV / supply_mV, by mode

    @property
    def field_name(self) -> str:
        return SENSOR_CHANNELS[self.channel]


@dataclass(frozen=True)
class BusFault:
    """A fault on one outgoing message over steps [start, end)."""

    index: int
    start: int
    end: int | None
    message: str
    mode: str
    fraction: float = 1.0
    steps: int = 0


@dataclass
class FaultSchedule:
    """Every fault of one run, validated; ``tables`` are the normalized tables (for result.json)."""

    actuator: list[ActuatorFault] = field(default_factory=list)
    sensor: list[SensorFault] = field(default_factory=list)
    bus: list[BusFault] = field(default_factory=list)
    tables: list[dict] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.actuator or self.sensor or self.bus)

    def actuator_pairs(self) -> list[tuple[int, dict]]:
        """``[(step, kwargs)]`` of the actuator faults (the loop's older interface)."""
        return [(f.step, dict(f.settings)) for f in self.actuator]


def _number(here: str, key: str, value: Any, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False, what: str = "a number") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{here}.{key} = {value!r}: expected {what}")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v <= lo)):
        raise ConfigError(f"{here}.{key} = {value!r}: expected {what}")
    if hi is not None and v > hi:
        raise ConfigError(f"{here}.{key} = {value!r}: expected {what}")
    return v


def _check_actuator_values(here: str, settings: Mapping[str, Any]) -> None:
    """The ranges ``Plant.set_actuator_fault`` accepts, checked before anything starts."""
    if settings.get("drive_torque_limit_Nm") is not None:
        _number(here, "drive_torque_limit_Nm", settings["drive_torque_limit_Nm"], lo=0.0, what="a torque >= 0 N*m")
    for key in ("valve1_stuck_at", "valve2_stuck_at"):
        if settings.get(key) is not None:
            _number(here, key, settings[key], lo=-1.0, hi=1.0, what="a fraction of stroke in [-1, 1]")
    if "tank_pressure_lost" in settings and not isinstance(settings["tank_pressure_lost"], bool):
        raise ConfigError(f"{here}.tank_pressure_lost = {settings['tank_pressure_lost']!r}: expected true or false")


def _check_keys(here: str, table: Mapping, required: Sequence[str], optional: Sequence[str], what: str) -> None:
    allowed = set(_COMMON) | set(required) | set(optional)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{here}: unknown key(s) {', '.join(unknown)} for {what}; allowed: "
                          + ", ".join(sorted(allowed)))
    missing = [k for k in required if k not in table]
    if missing:
        raise ConfigError(f"{here}: {what} needs key(s) {', '.join(missing)}")


def _choice(here: str, key: str, value: Any, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ConfigError(f"{here}.{key} = {value!r}: expected one of {', '.join(allowed)}")
    return value


def parse_faults(tables: Sequence[Mapping[str, Any]], period_s: float, where: str) -> FaultSchedule:
    """Validate fault tables and turn times into steps; raises ConfigError naming ``where``, the index and key."""
    sched = FaultSchedule()
    for i, table in enumerate(tables):
        here = f"{where}: faults[{i}]"
        if not isinstance(table, Mapping):
            raise ConfigError(f"{here} = {table!r}: expected a table")
        kind = _choice(here, "kind", table.get("kind", "actuator"), FAULT_KINDS)
        at = _number(here, "at_s", table.get("at_s"), lo=0.0, what="a time >= 0 s")
        start = int(round(at / period_s))
        end = None
        if table.get("until_s") is not None:
            until = _number(here, "until_s", table["until_s"], lo=at, lo_open=True,
                            what=f"a time > at_s = {at} s")
            end = int(round(until / period_s))
        if kind == "actuator":
            if "until_s" in table:
                raise ConfigError(f"{here}.until_s: actuator faults last until the next actuator table "
                                  "(an empty one clears them); allowed: at_s, kind, " + ", ".join(ACTUATOR_KEYS))
            _check_keys(here, table, (), ACTUATOR_KEYS, "kind 'actuator'")
            settings = {k: v for k, v in table.items() if k not in _COMMON}
            _check_actuator_values(here, settings)
            sched.actuator.append(ActuatorFault(i, start, settings))
        elif kind == "sensor":
            channel = _choice(here, "channel", table.get("channel"), tuple(SENSOR_CHANNELS))
            mode = _choice(here, "mode", table.get("mode"), tuple(SENSOR_MODES))
            req, opt = SENSOR_MODES[mode]
            _check_keys(here, table, ("channel", "mode") + req, opt, f"a sensor fault of mode {mode!r}")
            value = None
            if mode == "stuck_at" and "value_mV" in table:
                value = _number(here, "value_mV", table["value_mV"], what="a voltage in mV")
            elif mode == "offset":
                value = _number(here, "offset_mV", table["offset_mV"], what="a voltage in mV")
            elif mode == "gain":
                value = _number(here, "gain", table["gain"], lo=0.0, what="a factor >= 0")
            elif mode == "noise":
                value = _number(here, "sigma_mV", table["sigma_mV"], lo=0.0, lo_open=True, what="a sigma > 0 mV")
            elif mode == "short":
                value = _number(here, "supply_mV", table.get("supply_mV", DEFAULT_SUPPLY_MV), what="a voltage in mV")
            elif mode == "open":
                value = 0.0
            sched.sensor.append(SensorFault(i, start, end, channel, mode, value))
        else:
            message = _choice(here, "message", table.get("message"), BUS_MESSAGES)
            mode = _choice(here, "mode", table.get("mode"), tuple(BUS_MODES))
            req, opt = BUS_MODES[mode]
            _check_keys(here, table, ("message", "mode") + req, opt, f"a bus fault of mode {mode!r}")
            fraction = 1.0
            if "fraction" in table:
                fraction = _number(here, "fraction", table["fraction"], lo=0.0, hi=1.0, lo_open=True,
                                   what="a fraction in (0, 1]")
            steps = 0
            if mode == "delay":
                k = table["steps"]
                if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 1000:
                    raise ConfigError(f"{here}.steps = {k!r}: expected an integer number of steps 1..1000")
                steps = int(k)
            sched.bus.append(BusFault(i, start, end, message, mode, fraction, steps))
        sched.tables.append({"kind": kind, **{k: v for k, v in table.items() if k != "kind"}})
    return sched
