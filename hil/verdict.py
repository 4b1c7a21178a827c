"""The verdict of one run: ``pass``, ``fail`` or ``error``, its reason, and every measurement judged.

Rules, first match wins (``docs/results.md``, "Outcomes"):

========================================================  =========  ===================
what happened                                             outcome    reason_code
========================================================  =========  ===================
interrupted (Ctrl-C, SIGTERM to ``hil``)                  error      operator_stop
the harness itself failed                                 error      internal_error
the DUT could not be started                              error      dut_start_failed
frames from a sender that is not this run's plant or DUT  error      foreign_traffic
(a run's bus shared with another run stalls it: this first)
the run exceeded its wall-clock bound                     error      wall_timeout
the emulator left no readable summary                     error      emulator_failed
the emulator refused its configuration / crashed          error      config_error / internal_error
the DUT process ended (crash, signal, exit) before        error      dut_exited
the run finished
the DUT never got ready (start-up timeout)                error      startup_timeout
the DUT went silent (heartbeat timeout), or stopped       error      heartbeat_timeout /
answering while its heartbeat stopped too                            command_timeout
the model diverged                                        error      model_diverged
the recording is not whole (not finished, missing, or     error      recording_incomplete
changed after the writer wrote it)
the DUT exited non-zero after a finished run              error      dut_exit_code
the rig's safety interlock tripped (over-pressure,        fail       rig_trip
pressure floor, end stop, drive saturated too long):
the plant was stopped as the rig's safety PLC would
realtime: every failing measurement is one of the misses  error      host_overloaded
(safe stop for unanswered steps, answered_fraction,
missed_commands, overruns) and passes once the misses
made while the DUT waited for a CPU or the emulator was
held off its own are taken out (``timing.host``)
any measurement outside its limit, or a limited           fail       limits
measurement without a finite value (unset, NaN, inf);
a safe stop for a DUT fault or for steps the live DUT
did not answer counts as ``safe_stop = 1``, ``dut_fault = 1``
otherwise                                                 pass       -
========================================================  =========  ===================

``error`` means nothing about the firmware could be judged (the harness, the bus
or the DUT process broke); ``fail`` means the firmware ran and missed a limit.
The measurements are recorded in every case where the emulator left figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable

from hil_shared.documents import DutReport, EmulatorSummary, Failure, Measurement
from hil_shared import measurements
from hil_shared.limits import MEASUREMENTS, Limit
from hil_shared.process import exit_text

EXIT_PASS, EXIT_FAIL, EXIT_CONFIG, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: exit statuses of every ``hil`` subcommand (shown in each subcommand's --help)
EXIT_CODES_HELP = ("exit status: 0 pass, 1 fail (the firmware missed a limit), 2 usage or configuration error, "
                   "3 error (the harness, the bus or the DUT process broke), 130 interrupted")

#: safe-stop reasons that say the DUT process is broken (hung, silent, never ready), not the firmware's control
_ERROR_STOPS = {"startup_timeout", "heartbeat_timeout", "operator_stop", "internal_error", "model_diverged",
                "dut_exited", "config_error"}


@dataclass
class Supervision:
    """What the harness saw while it ran the processes."""

    interrupted: str | None = None  # SIGINT / SIGTERM
    internal_error: str | None = None
    dut_start_failed: str | None = None
    #: the recording is not whole (:mod:`hil.record_check`): what is wrong and what was kept
    recording_problem: str | None = None
    wall_timeout: str | None = None  # what was still running
    emulator_exit: int | None = None
    emulator_started: str | None = None  # "warm worker" (hil.warm) or "fresh process"
    dut_exit: int | None = None  # the DUT's exit status
    dut_ended_early: bool = False  # it ended while the emulator still ran the steps
    dut_ended_wall_s: float | None = None
    dut_ended_step: int | None = None
    dut_stopped_by_harness: bool = False  # it did not exit by itself after the run: SIGTERM
    #: time.monotonic_ns() when the harness saw the DUT's early end, told the emulator, saw the emulator end
    dut_exit_seen_ns: int | None = None
    #: the pid of the DUT process the harness started (the emulator's starvation figures must name it)
    dut_pid: int | None = None
    #: realtime: where and how the harness scheduled the DUT's process (:mod:`hil.placement`)
    dut_placement: dict | None = None
    emulator_told_ns: int | None = None
    emulator_ended_ns: int | None = None
    dut_stderr_tail: str = ""
    emulator_stderr_tail: str = ""
    notes: list[str] = field(default_factory=list)
    #: PCDS_* variables in the harness's environment: no settings, recorded (hil.environment)
    undeclared_environment: dict[str, str] = field(default_factory=dict)


def measure(summary: EmulatorSummary | None, report: DutReport | None) -> dict[str, Any]:
    """Every declared measurement (:mod:`hil_shared.measurements`) this run has a value for (None: not available)."""
    return measurements.values(summary, report)


def judge(values: dict[str, Any], limits: Iterable[Limit]) -> list[Measurement]:
    """Every measurement with its limit and verdict.

    A limited measurement without a finite value (unset, NaN, infinite) is ``fail``:
    a limit that could not be checked was not met (OpenHTF's
    ``allow_unset_measurements=False``).  Without a limit a measurement is recorded:
    ``pass`` with a value, ``skip`` without one.
    """
    by_name = {lim.name: lim for lim in limits}
    out = []
    for name, (unit, desc) in MEASUREMENTS.items():
        lim = by_name.get(name)
        value = values.get(name)
        if lim is None or lim.op is None:
            outcome = "pass" if value is not None else "skip"
            out.append(Measurement(name, value, unit, None, outcome, desc))
            continue
        held = lim.holds(value)
        outcome = "pass" if held else "fail"  # None (no finite value to check) fails too
        out.append(Measurement(name, value, unit, lim.bound(), outcome, desc))
    return out


def unset_text(value: Any) -> str | None:
    """Why ``value`` cannot be checked against a limit (``"no value"``, ``"not finite (nan)"``), or None."""
    if value is None:
        return "no value"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"not a number ({value!r})"
    if not math.isfinite(value):
        return f"not finite ({value})"
    return None


def _fmt(value: Any, unit: str) -> str:
    if isinstance(value, float):
        text = f"{value:.4g}"
    else:
        text = str(value)
    return f"{text} {unit}".strip()


def decide(summary: EmulatorSummary | None, summary_problem: str | None, report: DutReport | None,
           sup: Supervision, measurements: list[Measurement]) -> tuple[str, str | None, str | None, Failure | None]:
    """``(outcome, reason_code, reason, failure)`` by the rules of the module docstring."""
    def error(code: str, text: str, step=None, t_s=None, by="harness"):
        return "error", code, f"{code}: {text}", Failure(code, text, step, t_s, sup.dut_ended_wall_s, by)

    if sup.interrupted:
        return error("operator_stop", f"the run was interrupted ({sup.interrupted}); both processes were stopped")
    if sup.internal_error:
        return error("internal_error", f"the harness failed: {sup.internal_error}")
    if sup.dut_start_failed:
        return error("dut_start_failed", sup.dut_start_failed)
    foreign = _foreign_frames(summary, report)
    if foreign:
        return error("foreign_traffic", f"frames from a sender that is not this run's plant or DUT were heard "
                     f"({foreign}); another node is on this run's bus, so nothing here can be judged (use a "
                     f"bus of the run's own: the default udp_multicast draws a fresh group and port per run)")
    if sup.wall_timeout:
        return error("wall_timeout", sup.wall_timeout)
    stop = summary.safe_stop if summary is not None else None
    step = stop.step if stop else None
    t_s = stop.t_s if stop else None
    if sup.dut_ended_early and (summary is None or not summary.ok) and not _dut_followed_plant(sup.dut_exit, report):
        text = f"the DUT process ended with {exit_text(sup.dut_exit)}"
        if sup.dut_ended_wall_s is not None:
            text += f" at t={sup.dut_ended_wall_s:.2f} s after the start"
        s = step if step is not None else sup.dut_ended_step
        if s is not None:
            text += f", step {s}"
        text += ", before the run finished"
        if sup.dut_stderr_tail:
            text += f"; its stderr: {sup.dut_stderr_tail}"
        if stop is not None:
            text += f"; emulator: {stop.reason}: {stop.text}"
        elif summary is None:
            text += f"; the emulator ({exit_text(sup.emulator_exit)}) left no summary"
        return error("dut_exited", text, s, t_s)
    if summary is None:
        text = f"the emulator ({exit_text(sup.emulator_exit)}) left no summary: {summary_problem}"
        if sup.emulator_stderr_tail:
            text += f"; its stderr: {sup.emulator_stderr_tail}"
        return error("emulator_failed", text)
    if summary.error:
        code = str(summary.error.get("code") or "internal_error")
        text = f"emulator {exit_text(sup.emulator_exit)}: {summary.error.get('text')}"
        if code != "config_error" and sup.emulator_stderr_tail:
            text += f"; its stderr: {sup.emulator_stderr_tail}"
        return error(code, text, by="emulator")
    if stop is not None and (stop.reason in _ERROR_STOPS or (stop.reason == "command_timeout" and not stop.dut_alive)):
        what = {"startup_timeout": "the DUT never got ready", "heartbeat_timeout": "the DUT went silent (hung)",
                "command_timeout": "the DUT stopped answering and its heartbeat stopped too (hung)",
                "model_diverged": "the plant model diverged"}.get(stop.reason, "the run was stopped")
        return error(stop.reason, f"{what}: {stop.text}", step, t_s, "emulator")
    if sup.recording_problem:  # a host or harness failure (a full disk above all): before what the DUT did after
        return error("recording_incomplete", sup.recording_problem)
    if sup.dut_exit not in (0, None) and not sup.dut_stopped_by_harness:
        text = f"the run finished but the DUT exited with {exit_text(sup.dut_exit)}"
        if sup.dut_stderr_tail:
            text += f"; its stderr: {sup.dut_stderr_tail}"
        return error("dut_exit_code", text)
    failed = [m for m in measurements if m.outcome == "fail"]
    if stop is not None and stop.reason == "rig_trip":
        text = f"the rig's safety interlock tripped: {stop.text}"
        others = [m.name for m in failed if m.name != "safe_stop"]
        if others:
            text += f"; also outside their limits: {', '.join(others)}"
        return "fail", "rig_trip", f"rig_trip: {text}", Failure("rig_trip", text, step, t_s, None, "interlock")
    host = host_excuse(summary, sup, failed)
    if host is not None:
        return error("host_overloaded", host, step, t_s, "emulator")
    if failed:
        parts = [f"{m.name} = {_fmt(m.value, m.unit)} (limit {m.limit})" if unset_text(m.value) is None
                 else f"{m.name}: {unset_text(m.value)}, so its limit {m.limit} is not met" for m in failed]
        text = "; ".join(parts)
        if stop is not None:
            text += f"; safe stop: {stop.reason}: {stop.text}"
        return "fail", "limits", f"limits: {text}", Failure("limits", text, step, t_s, None, "limits")
    return "pass", None, None, None


#: the measurements a realtime miss or a late tick moves (the ones the host's starvation can fail)
MISS_MEASUREMENTS = ("safe_stop", "answered_fraction", "missed_commands", "overruns")


def host_figures(summary: EmulatorSummary | None, sup: Supervision) -> dict | None:
    """The emulator's starvation figures (``timing.host``) if they can be trusted: a realtime run, and the
    DUT pid watched is the one the harness started (the DUT could have written ``dut.pid``) or none."""
    if summary is None or summary.mode != "realtime" or summary.timing is None:
        return None
    host = summary.timing.host
    if not isinstance(host, dict):
        return None
    watched = host.get("dut_pid")
    if watched is not None and watched != sup.dut_pid:
        return None
    return host


def host_excuse(summary: EmulatorSummary | None, sup: Supervision, failed: list[Measurement]) -> str | None:
    """Why the run is ``error``/``host_overloaded`` (None: it is not).

    When the run of misses that made a command-timeout safe stop holds one of the host's, the host ended the
    run: every miss measurement (:data:`MISS_MEASUREMENTS`) and every measurement it left without a value
    (the run ended before its metrics window) is excused.  Without such a stop, each failing measurement must
    be a miss measurement that passes with the host's misses taken out: ``answered_fraction`` and
    ``missed_commands`` with them counted as answered, ``overruns`` less the host's.  A run that fails
    anything else too (a valued force error, a pressure) stays the firmware's ``fail``.
    """
    host = host_figures(summary, sup)
    if host is None or not failed:
        return None
    host_misses = int(host.get("host_misses") or 0)
    host_overruns = int(host.get("host_overruns") or 0)
    stop = host.get("stop") or {}
    ss = summary.safe_stop
    host_stop = ss is not None and ss.reason == "command_timeout" and stop.get("cause") == "host"
    done = summary.steps.done or 0
    excused = []
    for m in failed:
        if m.name not in MISS_MEASUREMENTS:
            # a figure the host's stop left without a value (the run ended before its metrics window)
            ok = host_stop and unset_text(m.value) is not None
        elif host_stop:  # the host ended the run: its miss figures over the part that ran judge nothing
            ok = True
        elif m.name == "answered_fraction" and isinstance(m.value, (int, float)) and done:
            in_run = min(host_misses, done)
            ok = _limit_holds(m, min(1.0, m.value + in_run / done))
        elif m.name == "missed_commands" and isinstance(m.value, int):
            ok = _limit_holds(m, m.value - host_misses)
        elif m.name == "overruns" and isinstance(m.value, int):
            ok = _limit_holds(m, m.value - host_overruns)
        else:
            ok = False
        if not ok:
            return None
        excused.append(f"{m.name} = {_fmt(m.value, m.unit)} (limit {m.limit})")
    worst = max((f for f in host.get("listed") or [] if f.get("cause") == "host"),
                key=lambda f: max(f.get("dut_wait_us") or 0, f.get("emulator_wait_us") or 0,
                                  f.get("emulator_late_us") or 0), default=None)
    text = (f"{host_misses} of {host.get('misses')} missed deadlines came while the DUT waited for a CPU "
            f"({host.get('dut_waiting_misses')}), the emulator was held off its own "
            f"({host.get('emulator_held_misses')}), or the DUT's CPU did not answer wake-ups "
            f"({host.get('cpu_unresponsive_misses')})")
    if host_overruns:
        text += f", and {host_overruns} of {host.get('overruns')} late ticks while the emulator was held off"
    if worst is not None:
        text += (f"; around step {worst['step']} the DUT waited {worst.get('dut_wait_us')} us for a CPU and "
                 f"computed {worst.get('dut_cpu_us')} us, the emulator waited {worst.get('emulator_wait_us')} us "
                 f"and ticked {worst.get('emulator_late_us')} us late")
    text += (f"; DUT run-queue wait {host.get('dut_wait_total_us')} us and {host.get('dut_involuntary_switches')} "
             f"involuntary context switches over the run")
    if ss is not None:
        text += f"; safe stop: {ss.reason}: {ss.text}"
    return text + f"; failing only because of them: {', '.join(excused)}"


def _limit_holds(m: Measurement, value: float) -> bool:
    """Does ``value`` meet the limit written ``m.limit`` (e.g. ``>= 0.999``)?"""
    from hil_shared.limits import parse_limit

    lim = parse_limit(f"{m.name} {m.limit}")
    return bool(lim.holds(value))


@dataclass(frozen=True)
class Verdict:
    """One run judged: the outcome, why, and every measurement with its limit."""

    outcome: str
    reason_code: str | None
    reason: str | None
    failure: Failure | None
    measurements: list[Measurement]

    def failed(self) -> list[Measurement]:
        return [m for m in self.measurements if m.outcome == "fail"]


def evaluate(summary: EmulatorSummary | None, summary_problem: str | None, report: DutReport | None,
             limits: Iterable[Limit], sup: Supervision | None = None) -> Verdict:
    """Measure, judge against ``limits`` and decide: the one path every run's verdict takes.

    Two-process runs pass what the harness saw (``sup``); an in-process run
    (:func:`evaluate_inprocess`) has no processes to supervise.
    """
    sup = sup if sup is not None else Supervision()
    measurements = judge(measure(summary, report), limits)
    outcome, code, reason, failure = decide(summary, summary_problem, report, sup, measurements)
    return Verdict(outcome, code, reason, failure, measurements)


def evaluate_inprocess(run: Any, limits: Iterable[Limit]) -> Verdict:
    """The verdict of an :class:`~hil.inprocess.InProcessRun` (same rules, same measurements)."""
    from hil_shared.typed_json import from_json

    report = None
    if run.dut_report:
        report = from_json(DutReport, {**run.dut_report, "format": DutReport.FORMAT}, "in-process DUT report",
                           strict=False)
    sup = Supervision(dut_exit=run.dut_exit_code)
    return evaluate(run.summary, None, report, limits, sup)


def _foreign_frames(summary: EmulatorSummary, report: DutReport | None) -> str | None:
    """Who heard foreign frames and how many (:class:`hil_shared.protocol.e2e.BusMembers`), None if nobody."""
    parts = []
    for side, frames in (("the plant", summary.frames if summary else None),
                         ("the DUT", report.frames if report else None)):
        n = (frames or {}).get("foreign")
        if isinstance(n, int) and not isinstance(n, bool) and n > 0:
            parts.append(f"{side} heard {n}")
    return ", ".join(parts) or None


def _dut_followed_plant(status: int | None, report: DutReport | None) -> bool:
    """True if the DUT ended with 0 because the plant told it to (PlantStatus finished / safe_stop)."""
    return status == 0 and report is not None and report.exit_reason in ("plant_finished", "plant_safe_stop")


def exit_code(outcome: str, reason_code: str | None) -> int:
    """``hil run``'s exit status for an outcome."""
    if outcome == "pass":
        return EXIT_PASS
    if outcome == "fail":
        return EXIT_FAIL
    if reason_code == "operator_stop":
        return EXIT_INTERRUPTED
    if reason_code == "config_error":
        return EXIT_CONFIG
    return EXIT_ERROR
