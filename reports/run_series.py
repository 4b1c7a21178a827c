"""The signals of one run a person looks at, read from its recording and result: :func:`run_series`.

Everything on the recording's one time base (simulated time in lockstep), SI
units inside, with the bounds the figures draw (metrics window, limits, sensor
range, relief, command saturation) taken from the run's own documents:

* force reference and true force (``setpoint``, ``truth``), force error F_ref - F;
* chamber pressures p1, p2; the pressure sensors' full scale (eq. 25: the ADC's top
  voltage through the plant's sensor gain and offset) and the relief setting;
* drive and valve commands as applied, and the +-10 V at which they saturate;
* the loading cylinder's position x_L and its reference (the disturbance);
* the run's events (state changes, faults, safe stops) as times.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hil_shared.protocol import command_limit_V
from hil_shared.recording import Recording
from hil_reports.rerun_view import pick_truth_columns

#: the command voltage at which the emulator saturates drive and valve commands (the DBC's CommandLimit)
COMMAND_LIMIT_V = command_limit_V()
COMMANDS = ("drive_V", "valve1_V", "valve2_V")
#: events that are the run's routine start and end, not worth a marker
ROUTINE_EVENTS = frozenset({"finished", "dut_ready"})


@dataclass
class RunSeries:
    """One run's signals (arrays on a common time axis per table) and the bounds drawn around them."""

    t_s: np.ndarray
    force_ref_N: np.ndarray
    force_N: np.ndarray
    error_N: np.ndarray
    t_truth_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p1_Pa: np.ndarray | None = None
    p2_Pa: np.ndarray | None = None
    x_L_m: np.ndarray | None = None
    t_setpoint_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_L_ref_m: np.ndarray | None = None
    t_command_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    commands_V: dict[str, np.ndarray] = field(default_factory=dict)
    window_from_s: float = 0.0
    sensor_full_scale_Pa: float | None = None
    relief_Pa: float | None = None
    cavitation_floor_Pa: float | None = None
    events: list[tuple[float, str, bool]] = field(default_factory=list)  # (t_s, text, is_fault)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    def saturated(self, name: str) -> np.ndarray:
        """Mask of the samples of one command at (or beyond) the saturation voltage."""
        v = self.commands_V.get(name)
        return np.zeros(0, dtype=bool) if v is None else np.abs(v) >= COMMAND_LIMIT_V - 1e-9

    def signal(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """``(t_s, values)`` of one of :data:`SIGNALS` (None when the recording lacks it)."""
        if name in ("force_N", "error_N"):
            return self.t_s, getattr(self, name)
        if name in ("p1_Pa", "p2_Pa"):
            v = getattr(self, name)
            return None if v is None else (self.t_truth_s, v)
        v = self.commands_V.get(name)
        return None if v is None else (self.t_command_s, v)

    def first_divergence(self, other: "RunSeries", tolerance_N: float) -> float | None:
        """First time (s) the two runs' true forces differ by more than ``tolerance_N`` (None: never)."""
        return first_parting(self.t_s, self.force_N, other.t_s, other.force_N, tolerance_N)[0]


#: the signals two runs are compared on, in the order a change travels through the loop (the firmware's
#: commands, the chamber pressures they move, the force, its error): name -> unit
SIGNALS = {"drive_V": "V", "valve1_V": "V", "valve2_V": "V", "p1_Pa": "Pa", "p2_Pa": "Pa", "force_N": "N",
           "error_N": "N"}


def first_parting(t_a: np.ndarray, a: np.ndarray, t_b: np.ndarray, b: np.ndarray, tolerance: float
                  ) -> tuple[float | None, float | None]:
    """``(first time the two series differ by more than tolerance, largest difference)`` on their common
    sample times; ``(None, largest)`` when they never part, ``(None, None)`` with no common time."""
    common, ia, ib = np.intersect1d(np.round(t_a, 9), np.round(t_b, 9), return_indices=True)
    if not len(common):
        return None, None
    diff = np.abs(a[ia] - b[ib])
    hit = np.flatnonzero(~(diff <= tolerance))  # NaN counts as parted
    largest = float(np.nanmax(diff)) if np.isfinite(diff).any() else None
    return (float(common[hit[0]]) if len(hit) else None), largest


def _param(params: dict, key: str) -> float | None:
    v = params.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def run_series(rec: Recording, window_from_s: float | None = None) -> RunSeries | None:
    """The signals of a recording (None when it has no force to show)."""
    roles = pick_truth_columns(rec.truth_names)
    tr, sp, cm = rec.truth, rec.setpoint, rec.command
    if "force" not in roles or sp.n_rows == 0 or tr.n_rows == 0:
        return None
    _, i_sp, i_tr = np.intersect1d(sp["step"], tr["step"], assume_unique=True, return_indices=True)
    t = tr["t_s"][i_tr]
    f_ref = sp["force_ref_N"][i_sp]
    f = tr[roles["force"]][i_tr]
    s = RunSeries(t_s=t, force_ref_N=f_ref, force_N=f, error_N=f_ref - f, t_truth_s=tr["t_s"])
    for role, attr in (("p1", "p1_Pa"), ("p2", "p2_Pa")):
        if role in roles:
            name = roles[role]
            setattr(s, attr, tr[name] * (1e5 if name.endswith("_bar") else 1.0))
    if "x_L" in roles:
        s.x_L_m = tr[roles["x_L"]]
    s.t_setpoint_s = sp["t_s"]
    s.x_L_ref_m = sp["x_L_ref_m"]
    if cm.n_rows:
        s.t_command_s = cm["t_s"]
        s.commands_V = {n: cm[n] for n in COMMANDS if n in cm}
    md = rec.metadata or {}
    cond = md.get("condition") if isinstance(md.get("condition"), dict) else {}
    if window_from_s is None:
        window_from_s = cond.get("settle_s") if isinstance(cond.get("settle_s"), (int, float)) else 0.0
    s.window_from_s = float(window_from_s or 0.0)
    params = md.get("plant_params") if isinstance(md.get("plant_params"), dict) else {}
    gain, offset, top = (_param(params, k) for k in ("sensors.p_gain", "sensors.p_offset", "sensors.adc_max"))
    if gain and top is not None:
        s.sensor_full_scale_Pa = (top - (offset or 0.0)) / gain
    s.relief_Pa = _param(params, "cylinder.p_relief")
    cav, atm = _param(params, "fluid.p_cav_abs"), _param(params, "fluid.p_atm")
    if cav is not None and atm is not None:
        s.cavitation_floor_Pa = cav - atm
    for ev in rec.events:
        kind = str(ev.get("kind", "?"))
        if kind in ROUTINE_EVENTS:
            continue
        detail = ev.get("detail") or {}
        if kind == "dut_state" and isinstance(detail, dict):
            if detail.get("to") in ("init", "ready", "running") and not detail.get("fault_code"):
                continue  # the DUT's normal start-up
            text = f"DUT {detail.get('from')} -> {detail.get('to')}"
        else:
            text = kind if not detail else f"{kind}: {_short(detail)}"
        is_fault = any(w in kind for w in ("fault", "stop", "error", "timeout", "lost")) or \
            (isinstance(detail, dict) and bool(detail.get("fault_code")))
        s.events.append((float(ev.get("t_ns", 0)) * 1e-9, text, is_fault))
    return s


def _short(detail: Any, n: int = 48) -> str:
    if isinstance(detail, dict):
        text = ", ".join(f"{k}={v}" for k, v in detail.items() if v not in (None, "", {}, []))
    else:
        text = str(detail)
    return text if len(text) <= n else text[: n - 3] + "..."
