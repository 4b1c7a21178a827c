"""Acceptance limits: which measurements a run is judged on, and the bound each must meet.

A limit is text a person writes (in a conditions file, on the command line with
``--limit``, in Python): ``"rms_force_error_N <= 300"``, ``"pressure_min_Pa >= 5e4"``,
``"safe_stop == 0"``, ``"answered_fraction >= 0.999"``, or ``"max_force_error_N off"``
to judge nothing on that measurement.  Every condition carries its default limits
as data (``limits`` in ``conditions.toml``) on top of :data:`DEFAULT_LIMITS`; a user's
limit replaces the one of the same measurement.  The measurements themselves are
listed in :data:`MEASUREMENTS` (name, unit, meaning); the harness computes them for
every run and records each with its limit and verdict (OpenHTF's measurements).
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from hil_shared.errors import ConfigError

#: name -> (unit, what it is); the harness computes every one for every run
MEASUREMENTS: dict[str, tuple[str, str]] = {
    "max_force_error_N": ("N", "largest |F_ref - F| over the metrics window (the plant's true force)"),
    "mean_force_error_N": ("N", "mean |F_ref - F| over the metrics window"),
    "rms_force_error_N": ("N", "RMS of F_ref - F over the metrics window"),
    "sensor_max_force_error_N": ("N", "largest force error with F from the pressure sensors (what a rig measures)"),
    "sensor_rms_force_error_N": ("N", "RMS force error with F from the pressure sensors"),
    "paper_max_force_error_N": ("N", "largest force error with F = A1 p1 - A2 p2 from the pressure sensors after the "
                                     "paper's 2nd-order Butterworth (hil_shared.metrics.paper_force_N): the paper's "
                                     "own figure, the one compared with it"),
    "paper_mean_force_error_N": ("N", "mean force error with the paper's F (as paper_max_force_error_N)"),
    "pressure_max_Pa": ("Pa", "highest true chamber pressure over the run"),
    "pressure_min_Pa": ("Pa", "lowest true chamber pressure over the run (absolute)"),
    "low_chamber_pressure_mean_Pa": ("Pa", "mean over the metrics window of min(p1, p2), the chamber the valve "
                                           "loops should hold at the tank pressure"),
    "safe_stop": ("", "1 when the emulator ended the run early with a safe stop, else 0"),
    "dut_fault": ("", "1 when the DUT reported a fault in its heartbeat, else 0"),
    "answered_fraction": ("", "steps the DUT answered in time / steps run (less those an injected bus fault "
                              "kept from it)"),
    "drive_saturated_fraction": ("", "steps whose drive command was at its +-10 V limit / steps run"),
    "valve_saturated_fraction": ("", "steps with a valve command at its +-10 V limit / steps run (the valve "
                                     "that was there more often)"),
    "frames_lost": ("", "frames lost (counter gaps), corrupt or malformed, both sides together"),
    "missed_commands": ("", "realtime: periods without an answering command (the previous one held)"),
    "overruns": ("", "realtime: ticks that started more than one period late"),
    # step and frequency response (hil_shared.response), where the condition's force or disturbance allows them
    "rise_time_s": ("s", "step condition: time from 10 % to 90 % of the force step"),
    "overshoot_pct": ("%", "step condition: force peak beyond its final value, % of the final value"),
    "settling_time_s": ("s", "step condition: from the step to the last entry into +-2 % of the step around "
                             "the final force"),
    "steady_state_error_N": ("N", "step condition: step minus the mean force over the last 10 % of the run"),
    "bandwidth_Hz": ("Hz", "chirp force condition: lowest frequency where |F/F_ref| falls 3 dB below its "
                           "low-frequency gain"),
    "phase_margin_deg": ("deg", "chirp force condition: 180 deg + arg L at |L| = 1, L = T / (1 - T) the "
                                "unity-feedback open loop (only where the crossing is inside the sweep)"),
    "disturbance_gain_max_N_per_mps": ("N/(m/s)", "chirp disturbance condition: largest |force error / "
                                                  "disturbance velocity| across the sweep"),
}

#: judged on every run unless a condition or the user says otherwise
DEFAULT_LIMITS = (
    "safe_stop == 0",
    "dut_fault == 0",
    "answered_fraction >= 0.999",
    "pressure_min_Pa >= 2e4",
    # 4x the 5-bar tank pressure the low chamber is held at; docs/results.md gives the reference's own figures
    "low_chamber_pressure_mean_Pa <= 2e6",
)

_OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt, "==": operator.eq}
_PATTERN = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|<|>)\s*(\S+)\s*$")
_OFF = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s+off\s*$")


@dataclass(frozen=True)
class Limit:
    """``name op value`` (``op`` one of ``<= >= < > ==``); ``op`` None means "not judged"."""

    name: str
    op: str | None
    value: float | None = None

    def text(self) -> str:
        return f"{self.name} off" if self.op is None else f"{self.name} {self.op} {self.value:g}"

    def bound(self) -> str | None:
        """The right-hand side as shown beside a measurement (``"<= 300"``)."""
        return None if self.op is None else f"{self.op} {self.value:g}"

    def holds(self, value: Any) -> bool | None:
        """True/False for a finite value; None when there is no finite value to check (or the limit is off).

        The verdict (:func:`hil.verdict.judge`) fails a limited measurement whose value is None here.
        """
        if self.op is None:
            return None
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return None
        return bool(_OPS[self.op](value, self.value))


def parse_limit(text: str, where: str = "limit") -> Limit:
    """``"rms_force_error_N<=300"`` -> Limit; ConfigError naming the text and what is allowed."""
    if not isinstance(text, str):
        raise ConfigError(f"{where}: {text!r} is not a limit; expected text like 'rms_force_error_N <= 300'")
    m = _OFF.match(text)
    if m:
        return Limit(_known(m.group(1), where), None)
    m = _PATTERN.match(text)
    if not m:
        raise ConfigError(f"{where}: {text!r} is not a limit; expected NAME OP NUMBER (OP one of "
                          f"{', '.join(_OPS)}) or 'NAME off', e.g. 'rms_force_error_N <= 300'")
    name, op, raw = m.groups()
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"{where}: {text!r}: {raw!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {text!r}: the bound must be finite")
    return Limit(_known(name, where), op, value)


def _known(name: str, where: str) -> str:
    if name not in MEASUREMENTS:
        raise ConfigError(f"{where}: no measurement {name!r}; known: {', '.join(MEASUREMENTS)}")
    return name


def parse_limits(texts: Iterable[str], where: str) -> tuple[Limit, ...]:
    return tuple(parse_limit(t, f"{where}[{i}]") for i, t in enumerate(texts))


def limits_from_table(table: Any, where: str) -> tuple[Limit, ...]:
    """A conditions file's ``limits`` entry: ``{rms_force_error_N = "<= 300", ...}`` or a list of limit texts."""
    if isinstance(table, Mapping):
        out = []
        for name, rhs in table.items():
            if not isinstance(rhs, str):
                raise ConfigError(f"{where}.{name} = {rhs!r}: expected text like \"<= 300\" or \"off\"")
            out.append(parse_limit(f"{name} {rhs}", f"{where}.{name}"))
        return tuple(out)
    if isinstance(table, list):
        return parse_limits(table, where)
    raise ConfigError(f"{where}: expected a table {{name = \"<= value\"}} or a list of limits, got {table!r}")


def merge(*layers: Iterable[Limit]) -> tuple[Limit, ...]:
    """Later layers replace earlier limits of the same measurement (order of first appearance kept)."""
    merged: dict[str, Limit] = {}
    for layer in layers:
        for lim in layer:
            merged[lim.name] = lim
    return tuple(merged.values())


def defaults() -> tuple[Limit, ...]:
    return parse_limits(DEFAULT_LIMITS, "default limits")


def run_limits(condition_limits: Iterable[Limit], user: Iterable[str] = (), where: str = "--limit") -> tuple[Limit, ...]:
    """The limits a run is judged on: the defaults, then the condition's, then the user's texts."""
    return merge(defaults(), condition_limits, parse_limits(user, where))
