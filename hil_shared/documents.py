"""The documents processes hand each other through the run directory: typed, versioned, checked on read.

=====================  ========================  ================================================
file                   class                     written by -> read by
=====================  ========================  ================================================
``spec.json``          :class:`EmulatorSpec`     harness -> emulator
``emulator.json``      :class:`EmulatorSummary`  emulator -> harness, reports
``dut_report.json``    :class:`DutReport`        DUT (any language) -> harness
``result.json``        :class:`RunResult`        harness -> users, reports, campaigns, ``hil.load_run``
=====================  ========================  ================================================

Each is a dataclass with a ``format`` tag (``"hil.<kind>/<version>"``).  A reader
checks the tag (an unknown format is refused with a message that names the file,
the tag found and the ones understood) and the type of every field it knows
(:func:`check_fields`), so the harness reads fields, never guesses at dictionaries.
A DUT's report is untrusted input: :meth:`DutReport.read` never raises, it returns
the problem instead, and every field of it is optional.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from hil_shared.rundir import read_json_bounded
from hil_shared.typed_json import Document, DocumentError, from_json, to_json

__all__ = ["Document", "DocumentError", "from_json", "to_json", "EmulatorSpec", "EmulatorSummary", "DutReport",
           "RunResult", "Measurement", "ForceError", "ForceWindow", "SafeStop", "Steps", "EmulatorTiming", "DutInfo", "Failure",
           "versions", "last_json_line", "OUTCOMES"]

SPEC_FORMAT = "hil.spec/2"
EMULATOR_FORMAT = "hil.emulator/2"
DUT_REPORT_FORMAT = "hil.dut_report/2"
RESULT_FORMAT = "hil.result/2"

OUTCOMES = ("pass", "fail", "error")

#: a frame counter (a count, a figure or nothing)
Count = int | float | None
#: one side's frame counts: totals, ``by_message`` (name -> counters), ``other`` (counters): checked to the leaf,
#: so a report whose counters are of the wrong type is dropped and named, never trusted
FrameCounts = dict[str, Count | dict[str, Count | dict[str, Count]]]


#: distributions whose versions every document records
VERSIONED_DISTRIBUTIONS = (
    "pcds-hil", "numpy", "scipy", "numba", "python-can", "cantools", "mcap", "rerun-sdk", "hypothesis", "pytest",
)


def versions() -> dict[str, Any]:
    """Versions of the project, its dependencies, Python and the platform (None if not installed)."""
    import os
    import platform
    from importlib import metadata

    out: dict[str, Any] = {}
    for dist in VERSIONED_DISTRIBUTIONS:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    out["python"] = platform.python_version()
    out["python_implementation"] = platform.python_implementation()
    out["platform"] = platform.platform()
    out["machine"] = platform.machine()
    out["cpu_count"] = os.cpu_count()
    return out


# ---------------------------------------------------------------------------
# spec.json


@dataclass
class EmulatorSpec(Document):
    """What the harness asks the emulator to run (``spec.json``).

    ``settings`` are the emulator-scoped :class:`~hil_shared.run_settings.RunSettings`;
    ``condition`` is the condition resolved by the harness (its full table, so the
    emulator reads no condition files); ``faults`` the validated fault tables.
    """

    FORMAT: ClassVar[str] = SPEC_FORMAT
    run_dir: str
    settings: dict[str, Any]
    condition: dict[str, Any]
    format: str = SPEC_FORMAT
    faults: list[dict[str, Any]] = field(default_factory=list)
    progress: bool = True


# ---------------------------------------------------------------------------
# emulator.json


@dataclass
class ForceError:
    """Force-error figures over the metrics window ``t >= window_from_s`` (``None``: no finite sample)."""

    max_N: float | None = None
    mean_N: float | None = None
    rms_N: float | None = None
    samples: int = 0
    nonfinite: int = 0
    window_from_s: float = 0.0


@dataclass
class ForceWindow:
    """The metrics window ``t >= window_from_s`` of a run's force errors: samples in it, and the non-finite ones."""

    samples: int = 0
    nonfinite: int = 0
    window_from_s: float = 0.0


@dataclass
class SafeStop:
    """How the emulator ended a run early (``reason`` is a PlantStatus Reason name or an internal code)."""

    reason: str
    text: str
    step: int | None = None
    t_s: float | None = None
    tail_steps: int = 0
    #: True when DUT heartbeats were still arriving at the stop (the DUT was alive, not hung)
    dut_alive: bool | None = None


@dataclass
class EmulatorTiming:
    period_s: float
    lateness_us: dict[str, Any] | None = None
    overruns: int = 0
    missed_commands: int = 0
    command_latency_us: dict[str, Any] | None = None
    actuation_delay_steps: int = 0
    realtime_measures: dict[str, Any] | None = None
    #: realtime: who had the CPU around each missed deadline (``plant_emulator.starvation``; docs/timing.md)
    host: dict[str, Any] | None = None
    #: the run's t0 (bus opened) on the host's CLOCK_MONOTONIC, ns: ``t0_ns + event t_ns`` is comparable with
    #: the harness's ``time.monotonic_ns()``
    t0_ns: int | None = None


@dataclass
class Steps:
    planned: int | None = None
    done: int | None = None
    answered: int | None = None


@dataclass
class EmulatorSummary(Document):
    """The emulator's account of one run (``emulator.json``), written last, after the recording closed.

    ``ok`` is True when every planned step ran; otherwise ``safe_stop`` (a stop the
    protocol defines) or ``error`` (configuration or internal error) says why.
    """

    FORMAT: ClassVar[str] = EMULATOR_FORMAT
    ok: bool
    format: str = EMULATOR_FORMAT
    error: dict[str, Any] | None = None  # {"code": config_error | internal_error, "text", "traceback"}
    safe_stop: SafeStop | None = None
    condition: dict[str, Any] | None = None
    mode: str | None = None
    period_s: float | None = None
    seed: int | None = None
    steps: Steps = field(default_factory=Steps)
    duration_s: float | None = None
    wall_s: float | None = None
    realtime_factor: float | None = None
    force_error: ForceError = field(default_factory=ForceError)
    #: the same figures for the force computed from the pressure-sensor voltages (F = A1 p1 - A2 p2,
    #: through the plant's true sensor calibration): what the rig measured
    sensor_force_error: ForceError = field(default_factory=ForceError)
    #: the paper's force measurement: the same sensors, each pressure through the paper's 2nd-order
    #: Butterworth (hil_shared.metrics.paper_force_N); the campaign compares these with the paper
    paper_force_error: ForceError = field(default_factory=ForceError)
    force_demand_N: float | None = None
    timing: EmulatorTiming | None = None
    final_commands_V: dict[str, float] = field(default_factory=dict)
    frames: FrameCounts | None = None
    actuators: dict[str, int] | None = None
    #: the measurements computed from the plant's own series, by name (:func:`hil_shared.measurements.plant_figures`)
    figures: dict[str, float | None] = field(default_factory=dict)
    #: steps with each command (drive, valve1, valve2) at the +-10 V limit
    commands_at_limit: dict[str, int] | None = None
    #: step / closed-loop frequency / disturbance-rejection figures the condition allows (hil_shared.response)
    response: dict[str, Any] | None = None
    plant_params: dict[str, Any] | None = None
    plant_params_origin: Any = None
    bus: dict[str, Any] | None = None
    recording: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    faults: dict[str, Any] | None = None
    versions: dict[str, Any] | None = None
    pid: int | None = None

    @classmethod
    def parse(cls, data: Any, where: str) -> "EmulatorSummary":
        """As :meth:`Document.parse`; a summary from before ``figures`` keeps its plant figures at the top level."""
        if isinstance(data, dict) and "figures" not in data:
            from hil_shared.measurements import figures_from_old_summary

            data = {**data, "figures": figures_from_old_summary(data)}
        return super().parse(data, where)

    @property
    def stop_code(self) -> str | None:
        """Why the run did not finish: the safe stop's reason or the error's code (None when ok)."""
        if self.ok:
            return None
        if self.safe_stop is not None:
            return self.safe_stop.reason
        if self.error:
            return str(self.error.get("code") or "internal_error")
        return "emulator_failed"

    @property
    def stop_text(self) -> str | None:
        if self.ok:
            return None
        if self.safe_stop is not None:
            return self.safe_stop.text
        if self.error:
            return str(self.error.get("text") or "")
        return "no reason given"


# ---------------------------------------------------------------------------
# dut_report.json


@dataclass
class DutReport(Document):
    """A DUT's own account (``docs/dut.md`` section 7): everything optional, checked field by field.

    ``problems`` lists the fields that had the wrong type (they read as their
    default); a report that cannot be read at all is ``None`` with a problem text.
    """

    FORMAT: ClassVar[str] = DUT_REPORT_FORMAT
    ACCEPTS: ClassVar[tuple[str, ...]] = ("hil.dut_report/1",)
    format: str = DUT_REPORT_FORMAT
    name: str | None = None
    version: str | None = None
    pid: int | None = None
    exit_reason: str | None = None
    exit_code: int | None = None
    state: str | None = None
    fault: dict[str, Any] | None = None
    plant: dict[str, Any] | None = None
    steps: dict[str, Any] | None = None
    frames: FrameCounts | None = None
    timing: dict[str, dict[str, Count]] | None = None  # {"step_cost_us": {"p50": ..., "n": ...}}
    period_s: float | None = None
    firmware: dict[str, Any] | None = None
    bus: str | None = None
    realtime_measures: dict[str, Any] | None = None
    error: str | None = None
    problems: list[str] = field(default_factory=list)

    @classmethod
    def read(cls, path: str | Path, stdout: str | Path | None = None) -> tuple["DutReport | None", str | None]:
        """The report at ``path`` (else the last JSON line of ``stdout``), and what was wrong; never raises."""
        data, problem = read_json_bounded(path)
        where = str(path)
        if data is None and stdout is not None:
            data, where = last_json_line(stdout), str(stdout)
            problem = None if data is not None else problem
        if data is None:
            return None, problem
        if not isinstance(data, dict):
            return None, f"{Path(where).name}: not a JSON object"
        if data.get("format") not in (None, cls.FORMAT, *cls.ACCEPTS):
            return None, f"{Path(where).name}: format {data.get('format')!r:.60} is not understood"
        try:
            return from_json(cls, {**data, "format": cls.FORMAT}, Path(where).name, strict=False), None
        except DocumentError as err:  # pragma: no cover - every field is optional
            return None, str(err)

    def step_count(self, key: str) -> int | None:
        v = (self.steps or {}).get(key)
        return v if isinstance(v, int) and not isinstance(v, bool) else None


def last_json_line(path: str | Path, max_bytes: int = 1 << 20) -> dict | None:
    """The last line of a text file that parses as a JSON object (a DUT that prints its report).

    Reads at most the last ``max_bytes`` of a regular file (no symlink followed), each line
    through :func:`~hil_shared.rundir.parse_json_bounded` (size, nesting)."""
    from hil_shared.rundir import parse_json_bounded, read_tail

    raw = read_tail(path, max_bytes)
    if raw is None:
        return None
    for line in reversed(raw.splitlines()):
        line = line.strip()
        if line.startswith(b"{"):
            data, _ = parse_json_bounded(line, "stdout")
            if isinstance(data, dict):
                return data
    return None


# ---------------------------------------------------------------------------
# result.json


@dataclass
class Measurement:
    """One named figure of a run, its limit and its verdict (OpenHTF's measurement, in our units)."""

    name: str
    value: Any
    unit: str = ""
    limit: str | None = None  # e.g. "<= 300", None: recorded, not judged
    outcome: str = "pass"  # pass | fail (a limited one without a finite value fails too) | skip (unlimited, no value)
    description: str = ""


@dataclass
class DutInfo:
    adapter: str | None = None
    label: str | None = None
    #: the DUT's name as people know it (``--dut-name``; else the label)
    name: str | None = None
    #: the firmware's version (``--firmware-version``; else the one its report gives)
    firmware_version: str | None = None
    controller: str | None = None
    argv: list[str] | None = None
    pid: int | None = None
    exit_code: int | None = None
    signal: int | None = None
    started_at: str | None = None
    ended_at: str | None = None
    stopped_by_harness: bool = False
    report: DutReport | None = None
    report_problem: str | None = None


@dataclass
class Failure:
    """What went wrong, when and where (None on a pass)."""

    code: str
    text: str
    step: int | None = None
    t_s: float | None = None
    wall_s: float | None = None
    detected_by: str = "harness"  # harness | emulator | limits


@dataclass
class RunResult(Document):
    """The verdict of one run and everything it rests on (``result.json``; ``docs/results.md``).

    ``outcome`` is ``pass`` (every measurement within its limit), ``fail`` (the
    firmware ran and missed a limit) or ``error`` (the harness, the bus or the DUT
    process broke; nothing was judged).  ``exit_code`` is ``hil run``'s status.
    """

    FORMAT: ClassVar[str] = RESULT_FORMAT
    outcome: str
    exit_code: int
    run_dir: str
    condition: str
    format: str = RESULT_FORMAT
    reason_code: str | None = None
    reason: str | None = None
    measurements: list[Measurement] = field(default_factory=list)
    failure: Failure | None = None
    created_at: str | None = None
    started_at: str | None = None
    condition_detail: dict[str, Any] | None = None
    mode: str | None = None
    duration_s: float | None = None
    period_s: float | None = None
    seed: int | None = None
    dut: DutInfo = field(default_factory=DutInfo)
    #: the metrics window of the force-error measurements (their figures are ``measurements``)
    force_window: ForceWindow = field(default_factory=lambda: ForceWindow())
    steps: Steps = field(default_factory=Steps)
    safe_stop: SafeStop | None = None
    timing: dict[str, Any] = field(default_factory=dict)
    frames: dict[str, Any] = field(default_factory=dict)
    actuators: dict[str, int] | None = None
    faults: dict[str, Any] | None = None
    #: step response, closed-loop frequency response (Bode data), disturbance rejection (hil_shared.response)
    response: dict[str, Any] | None = None
    emulator: dict[str, Any] = field(default_factory=dict)
    bus: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: variables of the harness's environment that look like settings and are none (PCDS_*): warned, never applied
    undeclared_environment: dict[str, str] = field(default_factory=dict)
    versions: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    #: SHA-256 of each document the harness wrote or was told over a private channel (``docs/security.md``)
    documents: dict[str, str] = field(default_factory=dict)
    #: the harness's documents found changed on disk at the end of the run (replaced by the harness's copy)
    tampered: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise DocumentError(f"result: outcome {self.outcome!r} is not one of {', '.join(OUTCOMES)}")

    @property
    def passed(self) -> bool:
        return self.outcome == "pass"

    @property
    def ok(self) -> bool:
        """The run itself worked (pass or fail): the firmware was judged."""
        return self.outcome != "error"

    def measurement(self, name: str) -> Measurement | None:
        return next((m for m in self.measurements if m.name == name), None)

    def failed_measurements(self) -> list[Measurement]:
        return [m for m in self.measurements if m.outcome == "fail"]

    @classmethod
    def parse(cls, data: Any, where: str) -> "RunResult":
        """As :meth:`Document.parse`; a result from before ``force_window`` stored the window with its figures
        in ``force_error`` (the figures, a second copy of the measurements, are not read)."""
        if isinstance(data, dict) and "force_window" not in data and isinstance(data.get("force_error"), dict):
            old = data["force_error"]
            data = {**data, "force_window": {k: old[k] for k in ("samples", "nonfinite", "window_from_s") if k in old}}
        return super().parse(data, where)

    def value(self, name: str) -> Any:
        """The value of the measurement ``name`` (None when the run has no such measurement)."""
        m = self.measurement(name)
        return None if m is None else m.value

    def _force_group(self, group: str) -> ForceError:
        from hil_shared.measurements import force_figures

        w = self.force_window
        figures = {key: self.value(name) for name, key in force_figures(group).items()}
        return ForceError(**figures, samples=w.samples, nonfinite=w.nonfinite, window_from_s=w.window_from_s)

    @property
    def force_error(self) -> ForceError:
        """The true-force error figures (from ``measurements``) over ``force_window``."""
        return self._force_group("force_error")

    @property
    def sensor_force_error(self) -> ForceError:
        return self._force_group("sensor_force_error")

    @property
    def paper_force_error(self) -> ForceError:
        return self._force_group("paper_force_error")

    def __getattr__(self, name: str) -> Any:
        """A declared measurement's value as an attribute (``res.NAME``, :mod:`hil_shared.measurements`)."""
        from hil_shared.measurements import BY_NAME

        if name in BY_NAME:
            return self.value(name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
