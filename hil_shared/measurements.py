"""Every measurement a run is judged on, declared once (OpenHTF's measurements, in our units).

A :class:`Declared` measurement says what it is (name, unit, description), where its
value comes from (``source``), how the value is computed, and its default limit.
Everything else derives from :data:`DECLARED`:

- the emulator computes the ``plant`` figures that need the plant's own series
  (:func:`plant_figures`, called by :mod:`plant_emulator.summary`) and sends them in
  ``EmulatorSummary.figures`` keyed by name;
- the harness computes every value from the emulator summary and the DUT's report
  (:func:`values`, called by :func:`hil.verdict.measure`), judges it and writes
  ``result.json``'s ``measurements`` in this order;
- :data:`hil_shared.limits.MEASUREMENTS` and :data:`~hil_shared.limits.DEFAULT_LIMITS`
  are views of this table; the docs' measurement table is generated from it
  (``hil.docs_gen``).

Adding a measurement with a limit is one entry here (and, for a per-condition default,
a line in ``conditions.toml``).  Sources: ``plant`` (the plant's series, computed in
the emulator), ``summary`` (figures and counters the emulator summary already holds),
``frames`` (the frame counters of both sides), ``dut_report`` (the DUT's own report).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

if TYPE_CHECKING:
    import numpy as np

SOURCES = ("plant", "summary", "frames", "dut_report")
#: how a limit is written, for help texts and error messages
EXAMPLE_LIMIT = "rms_force_error_N <= 300"


@dataclass(frozen=True)
class PlantSeries:
    """What a ``plant`` figure is computed from: the steps run (``k`` of them) and the metrics window."""

    t_s: "np.ndarray"
    p1_Pa: "np.ndarray"
    p2_Pa: "np.ndarray"
    #: the metrics window is t >= settle_s (the condition's)
    settle_s: float


@dataclass(frozen=True)
class Declared:
    """One measurement: what it is, where it comes from, how it is computed, its default limit.

    ``plant`` (source ``plant`` only): ``PlantSeries -> value``, run by the emulator; the harness reads the
    value back from ``summary.figures``.  ``value``: ``(summary, report) -> value`` for the other sources.
    ``limit``: the default limit's right-hand side (``"<= 2e6"``), judged on every run unless a condition or
    the user replaces it.
    """

    name: str
    unit: str
    description: str
    source: str
    plant: Callable[[PlantSeries], Any] | None = None
    value: Callable[[Any, Any], Any] | None = None
    limit: str | None = None

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"measurement {self.name}: source {self.source!r} is not one of {SOURCES}")
        if (self.source == "plant") != (self.plant is not None) or (self.value is None) == (self.plant is None):
            raise ValueError(f"measurement {self.name}: a plant figure has `plant`, every other one `value`")

    def compute(self, summary: Any, report: Any) -> Any:
        """This measurement's value for a run (None: not available)."""
        if self.plant is not None:
            return (summary.figures or {}).get(self.name)
        return self.value(summary, report)


@dataclass(frozen=True)
class _Force:
    """A figure of one of the summary's force-error groups (``force_error``, ``sensor_force_error``, ...)."""

    group: str
    key: str

    def __call__(self, s, r) -> Any:
        return getattr(getattr(s, self.group), self.key)


_force = _Force


def _response(part: str, key: str) -> Callable[[Any, Any], Any]:
    """A figure of the summary's step / frequency / disturbance response (:mod:`hil_shared.response`)."""
    return lambda s, r: ((s.response or {}).get(part) or {}).get(key)


def _realtime(key: str) -> Callable[[Any, Any], Any]:
    """A realtime timing counter (None in lockstep, where there is no deadline to miss)."""
    return lambda s, r: getattr(s.timing, key) if s.timing is not None and s.mode == "realtime" else None


def _dut_fault(s, r) -> int:
    fault = bool(r is not None and r.fault) or (s.safe_stop is not None and s.safe_stop.reason == "dut_fault") or any(
        e.get("kind") == "dut_state" and e.get("to") == "fault" for e in s.events)
    return 1 if fault else 0


def _answered_fraction(s, r) -> float | None:
    done = s.steps.done or 0
    if not done:
        return None
    # steps whose ForceSetpoint an injected bus fault kept from the DUT had nothing to answer
    suppressed = int((s.faults or {}).get("suppressed_setpoint_steps") or 0)
    return min(1.0, (s.steps.answered or 0) / max(1, done - suppressed))


def _at_limit(s) -> dict:
    at = s.commands_at_limit
    if at is None:  # an older emulator: its count of commands beyond the limit
        act = s.actuators or {}
        at = {k: act.get(f"{k}_saturated", 0) for k in ("drive", "valve1", "valve2")}
    return at


def _drive_saturated(s, r) -> float | None:
    done = s.steps.done or 0
    return _at_limit(s).get("drive", 0) / done if done else None


def _valve_saturated(s, r) -> float | None:
    done = s.steps.done or 0
    at = _at_limit(s)
    return max(at.get("valve1", 0), at.get("valve2", 0)) / done if done else None


def _frames_lost(s, r) -> int:
    """Counter gaps, corrupt and malformed frames of the messages each side receives."""
    lost = 0
    for frames, names in ((s.frames, ("DutCommand", "DutHeartbeat")),
                          (r.frames if r else None, ("PlantAnalog", "PlantMotion", "ForceSetpoint", "PlantStatus"))):
        side = (frames or {}).get("by_message")
        for name in names:
            st = side.get(name) if isinstance(side, dict) else None
            st = st if isinstance(st, dict) else {}
            lost += sum(int(st.get(k) or 0) for k in ("lost", "corrupt", "bad_length") if isinstance(st.get(k), int))
    return lost


def _pressure_min(p: PlantSeries):
    from hil_shared import metrics

    return metrics.finite_min_max(p.p1_Pa, p.p2_Pa)[0]


def _pressure_max(p: PlantSeries):
    from hil_shared import metrics

    return metrics.finite_min_max(p.p1_Pa, p.p2_Pa)[1]


def _low_chamber(p: PlantSeries):
    from hil_shared import metrics

    return metrics.low_chamber_pressure_mean(p.t_s, p.p1_Pa, p.p2_Pa, p.settle_s)


D = Declared
#: every measurement, in the order result.json lists them
DECLARED: tuple[Declared, ...] = (
    D("max_force_error_N", "N", "largest |F_ref - F| over the metrics window (the plant's true force)",
      "summary", value=_force("force_error", "max_N")),
    D("mean_force_error_N", "N", "mean |F_ref - F| over the metrics window", "summary",
      value=_force("force_error", "mean_N")),
    D("rms_force_error_N", "N", "RMS of F_ref - F over the metrics window", "summary",
      value=_force("force_error", "rms_N")),
    D("sensor_max_force_error_N", "N", "largest force error with F from the pressure sensors (what a rig measures)",
      "summary", value=_force("sensor_force_error", "max_N")),
    D("sensor_rms_force_error_N", "N", "RMS force error with F from the pressure sensors", "summary",
      value=_force("sensor_force_error", "rms_N")),
    D("paper_max_force_error_N", "N", "largest force error with F = A1 p1 - A2 p2 from the pressure sensors after "
      "the paper's 2nd-order Butterworth (hil_shared.metrics.paper_force_N): the paper's own figure, the one "
      "compared with it", "summary", value=_force("paper_force_error", "max_N")),
    D("paper_mean_force_error_N", "N", "mean force error with the paper's F (as paper_max_force_error_N)",
      "summary", value=_force("paper_force_error", "mean_N")),
    D("pressure_max_Pa", "Pa", "highest true chamber pressure over the run", "plant", plant=_pressure_max),
    D("pressure_min_Pa", "Pa", "lowest true chamber pressure over the run (absolute)", "plant",
      plant=_pressure_min, limit=">= 2e4"),
    # 4x the 5-bar tank pressure the low chamber is held at; docs/results.md gives the reference's own figures
    D("low_chamber_pressure_mean_Pa", "Pa", "mean over the metrics window of min(p1, p2), the chamber the valve "
      "loops should hold at the tank pressure", "plant", plant=_low_chamber, limit="<= 2e6"),
    D("safe_stop", "", "1 when the emulator ended the run early with a safe stop, else 0", "summary",
      value=lambda s, r: 0 if s.safe_stop is None else 1, limit="== 0"),
    D("dut_fault", "", "1 when the DUT reported a fault in its heartbeat, else 0", "dut_report", value=_dut_fault,
      limit="== 0"),
    D("answered_fraction", "", "steps the DUT answered in time / steps run (less those an injected bus fault "
      "kept from it)", "summary", value=_answered_fraction, limit=">= 0.999"),
    D("drive_saturated_fraction", "", "steps whose drive command was at its +-10 V limit / steps run", "summary",
      value=_drive_saturated),
    D("valve_saturated_fraction", "", "steps with a valve command at its +-10 V limit / steps run (the valve "
      "that was there more often)", "summary", value=_valve_saturated),
    D("frames_lost", "", "frames lost (counter gaps), corrupt or malformed, both sides together", "frames",
      value=_frames_lost),
    D("missed_commands", "", "realtime: periods without an answering command (the previous one held)", "summary",
      value=_realtime("missed_commands")),
    D("overruns", "", "realtime: ticks that started more than one period late", "summary",
      value=_realtime("overruns")),
    # step and frequency response (hil_shared.response), where the condition's force or disturbance allows them
    D("rise_time_s", "s", "step condition: time from 10 % to 90 % of the force step", "summary",
      value=_response("step", "rise_time_s")),
    D("overshoot_pct", "%", "step condition: force peak beyond its final value, % of the final value", "summary",
      value=_response("step", "overshoot_pct")),
    D("settling_time_s", "s", "step condition: from the step to the last entry into +-2 % of the step around "
      "the final force", "summary", value=_response("step", "settling_time_s")),
    D("steady_state_error_N", "N", "step condition: step minus the mean force over the last 10 % of the run",
      "summary", value=_response("step", "steady_state_error_N")),
    D("bandwidth_Hz", "Hz", "chirp force condition: lowest frequency where |F/F_ref| falls 3 dB below its "
      "low-frequency gain", "summary", value=_response("frequency", "bandwidth_Hz")),
    D("phase_margin_deg", "deg", "chirp force condition: 180 deg + arg L at |L| = 1, L = T / (1 - T) the "
      "unity-feedback open loop (only where the crossing is inside the sweep)", "summary",
      value=_response("frequency", "phase_margin_deg")),
    D("disturbance_gain_max_N_per_mps", "N/(m/s)", "chirp disturbance condition: largest |force error / "
      "disturbance velocity| across the sweep", "summary", value=_response("disturbance", "max_N_per_mps")),
)
del D

BY_NAME: Mapping[str, Declared] = {d.name: d for d in DECLARED}


def plant_figures(series: PlantSeries) -> dict[str, Any]:
    """The ``plant`` figures of one run (the emulator's ``figures``), by name."""
    return {d.name: d.plant(series) for d in DECLARED if d.plant is not None}


def values(summary: Any, report: Any) -> dict[str, Any]:
    """Every measurement's value for a run (None: not available, e.g. no summary or an emulator error)."""
    if summary is None or summary.error:
        return {d.name: None for d in DECLARED}
    return {d.name: d.compute(summary, report) for d in DECLARED}


def force_figures(group: str) -> dict[str, str]:
    """measurement name -> key (``max_N``, ...) of the measurements taken from one force-error group."""
    return {d.name: d.value.key for d in DECLARED if isinstance(d.value, _Force) and d.value.group == group}


def figures_from_old_summary(data: Mapping[str, Any]) -> dict[str, Any]:
    """An ``emulator.json`` written before ``figures`` existed kept each plant figure at the top level."""
    return {d.name: data[d.name] for d in DECLARED if d.plant is not None and d.name in data}


def table_markdown() -> str:
    """The docs' measurement table (``docs/results.md``), one row per declaration."""
    rows = ["| measurement | unit | source | default limit | meaning |", "|---|---|---|---|---|"]
    for d in DECLARED:
        desc = d.description.replace("|", "\\|")
        rows.append(f"| `{d.name}` | {d.unit or '-'} | {d.source} | {d.limit or '-'} | {desc} |")
    return "\n".join(rows)
