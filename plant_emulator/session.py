"""The plant emulator process: one run from a spec to ``emulator.json``.

``python -m plant_emulator`` (and ``hil emulate``) call :func:`main`.  The harness
starts it with ``--spec RUN_DIR/spec.json`` (an :class:`~hil_shared.documents.EmulatorSpec`:
the emulator-scoped run settings and the resolved condition); run by hand it takes
the same settings as flags (``hil emulate --help``), derived from
:class:`~hil_shared.run_settings.RunSettings`.  One call plays one condition against a DUT
on the bus (``docs/protocol.md``) and writes ``RUN_DIR/recording.mcap`` and, last,
after the recording is closed, ``RUN_DIR/emulator.json``
(:class:`~hil_shared.documents.EmulatorSummary`).

Exit codes: 0 finished; 2 configuration error (nothing run, no recording);
3 safe stop (the run ended early; the summary says why); 4 internal error;
130 interrupted before the run started.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hil_shared import metrics, rundir, settings
from hil_shared.bus import BusConfig
from hil_shared.conditions import Condition, condition_from_document, resolve_condition
from hil_shared.documents import EmulatorSpec, EmulatorSummary, EmulatorTiming, ForceError, SafeStop, Steps, versions
from hil_shared.errors import ConfigError, HilError
from hil_shared.faults import FaultSchedule, parse_faults
from hil_shared.protocol import command_limit_V, command_resolution_V
from hil_shared.run_settings import RunSettings

__all__ = ["main", "prepare", "run", "spec_from_settings", "EXIT_OK", "EXIT_CONFIG", "EXIT_FAILED", "EXIT_INTERNAL"]

EXIT_OK, EXIT_CONFIG, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 2, 3, 4, 130
#: command voltages at the actuators' limit (DBC DriveCmd/Valve1Cmd/Valve2Cmd: +-10 V in 2 mV steps)
COMMAND_LIMIT_V, COMMAND_RESOLUTION_V = command_limit_V(), command_resolution_V()
#: realtime mode: smaller recording batches, so that the recorder never holds the loop long
REALTIME_BATCH_S = 0.01
PROG = "hil emulate"


@dataclass
class Prepared:
    """Everything one run needs, resolved and validated before anything opens."""

    settings: RunSettings
    run_dir: Path | None
    progress: bool
    condition: Condition
    params: Any  # plant_emulator.model.params.PlantParams
    n_steps: int
    bus: BusConfig
    faults: FaultSchedule


def spec_from_settings(s: RunSettings, run_dir: str | os.PathLike | None, progress: bool = False) -> EmulatorSpec:
    """The spec a run with these settings plays (condition looked up and its faults validated)."""
    if not s.condition:
        raise ConfigError("no condition given (--condition ID; see `hil conditions`)")
    cond = resolve_condition(s.condition, s.conditions_file, duration_s=s.duration_s, seed=s.seed)
    faults = list(cond.faults) + [dict(f) for f in s.faults]
    parse_faults(faults, s.period_s, f"condition {cond.id}")
    return EmulatorSpec(run_dir=str(run_dir) if run_dir is not None else "", settings=s.emulator_part(),
                        condition=cond.as_dict(), faults=faults, progress=progress)


def prepare(spec: EmulatorSpec, overrides: RunSettings | None = None) -> Prepared:
    """Resolve parameters, bus and faults; every ConfigError surfaces here, before anything runs."""
    from plant_emulator.model.params import load_plant_params

    s = overrides or settings.load(RunSettings, file_values=spec.settings, use_env=False, where="spec.json settings")
    cond = condition_from_document(spec.condition, "spec.json condition")
    params = load_plant_params(s.plant_params, dict(s.plant_set) or None, rig=cond.rig)
    n = int(round(cond.duration_s / s.period_s))
    if n < 1:
        raise ConfigError(f"duration_s = {cond.duration_s} is shorter than one period_s = {s.period_s}")
    plan = parse_faults(spec.faults, s.period_s, f"condition {cond.id}")
    bus = s.bus.resolved()
    return Prepared(s, Path(spec.run_dir) if spec.run_dir else None, spec.progress, cond, params, n, bus, plan)


def _force_error(fe: dict, window_from_s: float) -> ForceError:
    return ForceError(max_N=fe["max_N"], mean_N=fe["mean_N"], rms_N=fe["rms_N"], samples=fe["n"],
                      nonfinite=fe["nonfinite"], window_from_s=window_from_s)


def _response(cond, log, k: int) -> dict | None:
    """Step, frequency-response and disturbance-rejection figures of the steps run (None when the condition
    has no step or sweep, or the figures cannot be computed)."""
    from hil_shared.response import run_response

    if k < 16 or not np.all(np.isfinite(log.force_N[:k])):
        return None
    try:
        return rundir.jsonable(run_response(cond, log.t_s[:k], log.force_ref_N[:k], log.force_N[:k],
                                            log.x_L_ref_m[:k]))
    except (ValueError, FloatingPointError, ZeroDivisionError):
        return None


def summarize(prep: Prepared, log, out, link, plant, rt: dict | None, recording: dict | None,
              t0_ns: int | None = None, host: dict | None = None) -> EmulatorSummary:
    """The ``emulator.json`` document (see docs/emulator.md)."""
    s, cond = prep.settings, prep.condition
    k = log.steps_done
    period_ns = int(round(s.period_s * 1e9))
    fe = metrics.force_error_stats(log.t_s[:k], log.force_ref_N[:k], log.force_N[:k], cond.settle_s)
    # the force as the rig measures it: the pressure-sensor voltages through the plant's own (true) calibration
    pv = prep.params
    gain, offset = pv["sensors.p_gain"], pv["sensors.p_offset"]
    f_sensor = (pv["cylinder.A1"] * (log.p1_mV[:k] - offset) - pv["cylinder.A2"] * (log.p2_mV[:k] - offset)) / gain
    fs = metrics.force_error_stats(log.t_s[:k], log.force_ref_N[:k], f_sensor, cond.settle_s)
    # the paper's measurement: the same pressures through the paper's 2nd-order Butterworth
    to_pa = lambda mv: (mv - offset) / gain  # noqa: E731
    f_paper = metrics.paper_force_N(to_pa(log.p1_mV[:k]), to_pa(log.p2_mV[:k]), pv["cylinder.A1"], pv["cylinder.A2"],
                                    s.period_s)
    fp = metrics.force_error_stats(log.t_s[:k], log.force_ref_N[:k], f_paper, cond.settle_s)
    wall_s = max(0.0, (out.wall_end_ns - out.wall_start_ns) * 1e-9)
    sim_s = k * s.period_s
    realtime = s.mode == "realtime"
    lateness = log.lateness_ns[: k + 1] if realtime else np.zeros(0)
    pmin, pmax = metrics.finite_min_max(log.p1_Pa[:k], log.p2_Pa[:k])
    p_low = metrics.low_chamber_pressure_mean(log.t_s[:k], log.p1_Pa[:k], log.p2_Pa[:k], cond.settle_s)
    at_limit = {name: metrics.steps_at_limit(getattr(log, f"{name}_V")[:k], COMMAND_LIMIT_V, COMMAND_RESOLUTION_V)
                for name in ("drive", "valve1", "valve2")}
    safe_stop = None
    if not out.ok and out.code is not None:
        safe_stop = SafeStop(reason=out.code, text=out.text or "", step=out.step, t_s=out.t_s,
                             tail_steps=log.tail_steps, dut_alive=getattr(out, "dut_alive", None))
    return EmulatorSummary(
        ok=bool(out.ok), safe_stop=safe_stop, condition=cond.as_dict(), mode=s.mode, period_s=s.period_s,
        seed=cond.seed, steps=Steps(planned=log.n, done=k, answered=int(np.count_nonzero(log.answered[:k]))),
        duration_s=sim_s, wall_s=wall_s, realtime_factor=(sim_s / wall_s) if wall_s > 0 and k else None,
        force_error=_force_error(fe, cond.settle_s), sensor_force_error=_force_error(fs, cond.settle_s),
        paper_force_error=_force_error(fp, cond.settle_s),
        force_demand_N=cond.force_demand_N(),
        timing=EmulatorTiming(
            period_s=s.period_s,
            lateness_us=metrics.lateness_stats_us(lateness) if realtime else None,
            overruns=metrics.count_overruns(lateness, period_ns) if realtime else 0,
            missed_commands=int(out.missed_commands),
            command_latency_us=metrics.latency_stats_us(log.latency_ns[:k]),
            actuation_delay_steps=s.actuation_delay_steps, realtime_measures=rt, t0_ns=t0_ns,
            host=host),
        final_commands_V=dict(zip(("drive_V", "valve1_V", "valve2_V"), map(float, out.final_commands_V))),
        frames=link.frame_stats() if link is not None else None,
        actuators=plant.actuator_counters if plant is not None else None,
        pressure_min_Pa=pmin, pressure_max_Pa=pmax, low_chamber_pressure_mean_Pa=p_low, commands_at_limit=at_limit,
        response=_response(cond, log, k),
        plant_params=prep.params.as_dict(), plant_params_origin=prep.params.origin,
        bus={"interface": prep.bus.interface, "channel": prep.bus.channel, "port": prep.bus.port},
        recording=recording, events=rundir.jsonable(out.events), faults=rundir.jsonable(out.faults),
        versions=versions(), pid=os.getpid())


def run(prep: Prepared, stop_request=None) -> tuple[int, EmulatorSummary]:
    """Play one prepared run; returns (exit code, summary).  Closes everything it opened.

    ``stop_request`` (:class:`plant_emulator.loop.StopRequest`): set it to end the run early, safely.
    """
    from hil_shared.bus import BusEndpoint
    from plant_emulator.clock import apply_realtime
    from hil_shared.protocol.codec import default_protocol
    from plant_emulator.link import PlantLink
    from plant_emulator.loop import Outcome, StepLog, run_loop
    from plant_emulator.model.plant import Plant

    s, cond = prep.settings, prep.condition
    early = _stopped_before_start(prep, stop_request)  # e.g. the DUT died while this process was importing
    if early is not None:
        return early
    # Build the plant once to compile/load the model, then the real one (fresh state and noise stream).
    warm = Plant(prep.params, s.period_s, cond.seed)
    warm.step(0.0, 0.0, 0.0, 0.0)
    for fault in prep.faults.actuator:  # fault values the plant rejects are configuration errors, found now
        try:
            warm.set_actuator_fault(**fault.settings)
        except ConfigError as err:
            raise ConfigError(f"condition {cond.id}: fault at step {fault.step} {fault.settings}: {err}") from err
    early = _stopped_before_start(prep, stop_request)  # the warm-up can take seconds on a loaded machine
    if early is not None:
        return early
    plant = Plant(prep.params, s.period_s, cond.seed)
    plant.reset(x_L0_m=float(cond.x_L_ref_m(np.zeros(1))[0]))
    log = StepLog(prep.n_steps, s.period_s)
    log.force_ref_N[:] = cond.force_ref_N(log.t_s)
    log.x_L_ref_m[:] = cond.x_L_ref_m(log.t_s)
    recorder = rec_info = endpoint = link = rt = out = internal = watch = host = None
    t0 = time.perf_counter_ns()
    try:
        if s.record and prep.run_dir is not None:
            from plant_emulator.model.plant import recorded_truth
            from plant_emulator.recording import RunRecorder

            rec_path = rundir.RunDir(prep.run_dir).recording
            recorder = RunRecorder(rec_path, {
                "condition": cond.as_dict(), "mode": s.mode, "period_s": s.period_s, "seed": cond.seed,
                "steps_planned": prep.n_steps, "actuation_delay_steps": s.actuation_delay_steps,
                "plant_params": prep.params.as_dict(), "bus": prep.bus.describe(),
                "clock": "wall times: time.perf_counter_ns() - t0 (t0 = bus opened); time base: simulated "
                         "in lockstep, that run clock in realtime", "versions": versions(),
                # the run's start as a date (CAN log headers): the wall clock when the recording began
                "start_unix_s": time.time(),
                "recording_profile": s.recording_profile,
            }, recorded_truth(s.recording_profile)[0],
                batch_seconds=REALTIME_BATCH_S if s.mode == "realtime" else 0.05, frame_signals="dbc",
                max_backlog=None if s.mode == "realtime" else 2000,
                truth_type="float32" if s.recording_profile == "lean" else "float64",
                indexed=s.recording_profile != "lean")
            rec_info = {"path": rundir.RECORDING}
        endpoint = BusEndpoint(prep.bus, "plant")
        t0 = time.perf_counter_ns()
        link = PlantLink(endpoint, default_protocol(), recorder=recorder, t0_ns=t0)
        if s.mode == "realtime" and s.realtime_measures:
            import threading

            # the recording writer is its own (nice) process: keep it off the loop's CPU
            helpers = [t for t in threading.enumerate() if t.name.startswith("RunRecorder")]
            rt = apply_realtime(cpu=None if s.cpu == "none" else s.cpu, helper_threads=helpers,
                                helper_processes=[recorder.writer_pid] if recorder is not None else ())
        elif s.mode == "lockstep":
            import gc
            gc.collect()
            gc.freeze()  # fewer, shorter collections over the run's long-lived objects
        pid_source = None
        if s.mode == "realtime":
            from plant_emulator.starvation import SchedWatch, read_dut_pid

            watch = SchedWatch(prep.n_steps + 1, int(round(s.period_s * 1e9)))
            if prep.run_dir is not None:
                pid_file = rundir.RunDir(prep.run_dir).dut_pid
                pid_source = lambda: read_dut_pid(pid_file)  # noqa: E731
        out = run_loop(plant, link, cond, s, log, recorder=recorder, t0_ns=t0, faults=prep.faults,
                       stop_request=stop_request, progress=prep.progress, watch=watch, dut_pid_source=pid_source)
    except BaseException as err:  # noqa: BLE001 - internal error: still tell the DUT, summarize, close
        internal = err
        tb = traceback.format_exc()
        print(f"plant_emulator: internal error at step {log.steps_done}: {err!r}\n{tb}", file=sys.stderr)
        out = Outcome(ok=False, code="internal_error", text=f"{type(err).__name__}: {err}",
                      step=log.steps_done, t_s=log.steps_done * s.period_s,
                      wall_start_ns=t0, wall_end_ns=time.perf_counter_ns())
        out.events.append({"t_ns": time.perf_counter_ns() - t0, "kind": "internal_error", "text": out.text,
                           "traceback": tb})
        if link is not None:
            try:
                link.send_status("safe_stop", log.steps_done, "internal_error")
            except Exception:  # noqa: BLE001 - the bus may be what failed
                pass
    finally:
        if rt is not None:
            rt.restore()
        if endpoint is not None:
            endpoint.close()
        if watch is not None:
            watch.close()
            k = log.steps_done
            sent = log.sent_ns[: k + 1]  # when each step's frames went out, against its tick's planned time
            send_late = np.where(sent > 0, sent - t0 - log.planned_ns[: sent.size], 0)
            host = watch.judge(np.asarray(out.missed_steps if out is not None else [], dtype=np.int64),
                               log.lateness_ns[: k + 2], out.stop_steps if out is not None else None,
                               send_late_ns=send_late)
    summary = summarize(prep, log, out, link, plant, rt.as_dict() if rt is not None else None, rec_info, t0, host)
    if internal is not None:
        summary.error = {"code": "internal_error", "text": out.text, "traceback": out.events[-1].get("traceback")}
        summary.safe_stop = None
    if recorder is not None:
        try:
            recorder.close({"ok": summary.ok, "stop": summary.stop_code, "steps_done": summary.steps.done,
                            "force_error": summary.to_json()["force_error"]})
            rec_info["stats"] = recorder.stats
        except HilError as err:
            rec_info["error"] = str(err)
            rec_info["stats"] = recorder.stats
    if internal is not None:
        return (EXIT_INTERRUPTED if isinstance(internal, KeyboardInterrupt) else EXIT_INTERNAL), summary
    return (EXIT_OK if out.ok else EXIT_FAILED), summary


def _stopped_before_start(prep: Prepared, stop_request) -> tuple[int, EmulatorSummary] | None:
    """The run's end when a stop was asked before the plant and the bus are up (nothing ran, nothing recorded):
    the same safe stop at step 0 the start-up handshake would make, without the seconds of model loading."""
    if stop_request is None or stop_request.signame is None:
        return None
    from plant_emulator.loop import Outcome, StepLog

    now = time.perf_counter_ns()
    out = Outcome(ok=False, code=stop_request.code, text=stop_request.text, step=0, t_s=0.0, wall_start_ns=now,
                  wall_end_ns=now)
    out.events.append({"t_ns": 0, "kind": "safe_stop", "reason": out.code, "text": out.text, "step": 0, "t_s": 0.0,
                       "before": "the plant and the bus were up"})
    print(f"plant_emulator: safe stop before the run started: {out.code}: {out.text}", file=sys.stderr)
    summary = summarize(prep, StepLog(prep.n_steps, prep.settings.period_s), out, None, None, None, None, now)
    return EXIT_FAILED, summary


class _stop_on_signals:
    """SIGTERM and SIGINT (Reason operator_stop) and the harness's DUT-exited signal (Reason dut_exited) during
    the run request a safe stop; the summary is written (:mod:`plant_emulator.stop_request`)."""

    def __init__(self, request) -> None:
        self.request = request
        self._old: dict = {}

    def __enter__(self):
        from plant_emulator.stop_request import arm

        self._old = arm(self.request)
        return self

    def __exit__(self, *exc):
        from plant_emulator.stop_request import disarm

        disarm(self._old)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # configuration errors go through our own path (exit 2, summary written)
        raise ConfigError(f"command line: {message}")


def build_parser() -> argparse.ArgumentParser:
    """``hil emulate`` options: the emulator-scoped run settings, plus where the spec and the run directory are."""
    ap = _Parser(prog=PROG, description="PCDS plant emulator: plays one condition against a DUT over CAN "
                 "(docs/emulator.md). Every option is a run setting (docs/settings.md).")
    ap.add_argument("--spec", default=argparse.SUPPRESS, metavar="FILE",
                    help="spec.json written by the harness (options given here override it)")
    ap.add_argument("--run-dir", default=argparse.SUPPRESS, metavar="DIR",
                    help="write emulator.json and recording.mcap here")
    ap.add_argument("--progress", action="store_true", default=False, help="JSON progress lines on stdout (~10 Hz)")
    ap.add_argument("--summary-stdout", action="store_true", default=False,
                    help="also print the summary as one marked line on stdout (the harness's private channel; "
                         "--spec - reads the spec from stdin)")
    settings.add_arguments(ap, RunSettings, scope="emulator")
    return ap


def parse(argv: Sequence[str] | None) -> tuple[EmulatorSpec, RunSettings, str | None]:
    """Command line (and an optional spec file) -> (spec, settings, run_dir); ConfigError on anything wrong."""
    ns = build_parser().parse_args(list(argv) if argv is not None else None)
    given = vars(ns)
    run_dir = given.pop("run_dir", None)
    progress = given.pop("progress", False)
    given.pop("summary_stdout", None)
    spec_path = given.pop("spec", None)
    if spec_path is not None:
        spec = _load_spec(spec_path)
        run_dir = run_dir or spec.run_dir or None
        s = settings.load(RunSettings, file_values=spec.settings, args=ns, use_env=False, where=str(spec_path))
        if any(k in given for k in ("condition", "conditions_file", "duration_s", "seed")) or ns_has_faults(given):
            spec = spec_from_settings(s, run_dir, progress or spec.progress)
        else:
            spec.run_dir, spec.progress = run_dir or "", progress or spec.progress
        return spec, s, run_dir
    s = settings.load(RunSettings, args=ns, where="hil emulate")
    return spec_from_settings(s, run_dir, progress), s, run_dir


def _load_spec(spec_path: str) -> EmulatorSpec:
    """The spec from its file, or from stdin (``-``: the harness's pipe, which no DUT can reach)."""
    from hil_shared.channel import SPEC_FROM_STDIN, read_spec

    if spec_path != SPEC_FROM_STDIN:
        return EmulatorSpec.load(spec_path)
    data, problem = read_spec()
    if problem is not None:
        raise ConfigError(problem)
    return EmulatorSpec.parse(data, "spec (stdin)")


def _publish(run_dir, summary: EmulatorSummary, to_stdout: bool) -> None:
    """The summary as the marked line on stdout for the harness (which publishes ``emulator.json`` itself, from
    that copy, once the DUT is gone), else to ``RUN_DIR/emulator.json``."""
    if to_stdout:
        from hil_shared.channel import summary_line

        try:
            sys.stdout.flush()
            sys.stdout.buffer.write(summary_line(summary.to_json()))
            sys.stdout.buffer.flush()
        except (OSError, ValueError) as err:
            print(f"plant_emulator: cannot print the summary: {err}", file=sys.stderr)
    elif run_dir:
        try:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
            summary.write(rundir.RunDir(run_dir).emulator_summary)
        except OSError as err:
            print(f"plant_emulator: cannot write {rundir.EMULATOR_SUMMARY} in {run_dir}: {err}", file=sys.stderr)


def ns_has_faults(given: dict) -> bool:
    return "faults" in given


def _failure_summary(run_dir, code: str, text: str, t_start: float, tb: str | None = None,
                     to_stdout: bool = False) -> None:
    _publish(run_dir, EmulatorSummary(ok=False, error={"code": code, "text": text, "traceback": tb},
                                      wall_s=time.time() - t_start, pid=os.getpid()), to_stdout)


def _run_dir_from_argv(argv: Sequence[str]) -> str | None:
    """Best effort: the run dir of a command line that failed to parse (option, else the spec file's)."""
    argv = list(argv)
    for i, a in enumerate(argv):
        if a == "--run-dir" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--run-dir="):
            return a.split("=", 1)[1]
    for i, a in enumerate(argv):
        if a == "--spec" and i + 1 < len(argv) and argv[i + 1] != "-":
            data, _ = rundir.read_json_bounded(argv[i + 1])
            value = data.get("run_dir") if isinstance(data, dict) else None
            return str(value) if value else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m plant_emulator`` / ``hil emulate``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    run_dir = None
    t_start = time.time()
    out = "--summary-stdout" in argv  # the harness's channel: every summary goes there too
    try:
        spec, s, run_dir = parse(argv)
        prep = prepare(spec, s)
    except ConfigError as err:
        print(f"plant_emulator: configuration error: {err}", file=sys.stderr)
        _failure_summary(run_dir or _run_dir_from_argv(argv), "config_error", str(err), t_start, to_stdout=out)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        _failure_summary(run_dir, "operator_stop", "interrupted before the run started", t_start, to_stdout=out)
        return EXIT_INTERRUPTED
    from plant_emulator.stop_request import PROCESS_REQUEST, StopRequest, armed_early

    # ``python -m plant_emulator`` armed the signals before its imports: keep what arrived since
    stop_request = PROCESS_REQUEST if armed_early() else StopRequest()
    try:
        with _stop_on_signals(stop_request):
            code, summary = run(prep, stop_request)
    except ConfigError as err:  # e.g. a fault value the plant rejects
        print(f"plant_emulator: configuration error: {err}", file=sys.stderr)
        _failure_summary(run_dir, "config_error", str(err), t_start, to_stdout=out)
        return EXIT_CONFIG
    except BaseException as err:  # noqa: BLE001 - always leave an emulator.json behind
        tb = traceback.format_exc()
        print(f"plant_emulator: internal error: {err!r}\n{tb}", file=sys.stderr)
        _failure_summary(run_dir, "internal_error", f"{type(err).__name__}: {err}", t_start, tb, to_stdout=out)
        return EXIT_INTERRUPTED if isinstance(err, KeyboardInterrupt) else EXIT_INTERNAL
    _publish(run_dir, summary, out)
    if code != EXIT_OK:
        print(f"plant_emulator: run ended early: {summary.stop_code}: {summary.stop_text}", file=sys.stderr)
    return code
