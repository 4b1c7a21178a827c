"""The emulator's assembly: a spec resolved into a :class:`Prepared` run (:func:`prepare`), then played (:func:`run`).

:func:`prepare` raises every ConfigError before anything opens; :func:`run` builds the
plant, the bus endpoint, the recorder and the loop, plays the steps and closes all it
opened, returning the exit code and the summary (:mod:`plant_emulator.summary`).  The
process around them (command line, signals, publishing the summary) is
:mod:`plant_emulator.cli`.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil_shared import rundir, settings
from hil_shared.bus import BusConfig
from hil_shared.conditions import Condition, condition_from_document, resolve_condition
from hil_shared.documents import EmulatorSpec, EmulatorSummary, versions
from hil_shared.errors import ConfigError, HilError
from hil_shared.faults import FaultSchedule, parse_faults
from hil_shared.run_settings import RunSettings
from plant_emulator.summary import summarize

__all__ = ["Prepared", "prepare", "run", "spec_from_settings", "EXIT_OK", "EXIT_CONFIG", "EXIT_FAILED",
           "EXIT_INTERNAL", "EXIT_INTERRUPTED"]

EXIT_OK, EXIT_CONFIG, EXIT_FAILED, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 2, 3, 4, 130
#: realtime mode: smaller recording batches, so that the recorder never holds the loop long
REALTIME_BATCH_S = 0.01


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
