"""The emulator's summary of one run (``emulator.json``, :class:`~hil_shared.documents.EmulatorSummary`).

:func:`summarize` turns the step log, the loop's outcome and the counters of the link
and the plant into the document: the force-error groups (true, sensor and the paper's
force), the timing, the frame counts and the plant figures of the declared
measurements (:func:`hil_shared.measurements.plant_figures`).
"""

from __future__ import annotations

import os

import numpy as np

from hil_shared import measurements, metrics, rundir
from hil_shared.documents import EmulatorSummary, EmulatorTiming, ForceError, SafeStop, Steps, versions
from hil_shared.protocol import command_limit_V, command_resolution_V

__all__ = ["summarize", "COMMAND_LIMIT_V", "COMMAND_RESOLUTION_V"]

#: command voltages at the actuators' limit (DBC DriveCmd/Valve1Cmd/Valve2Cmd: +-10 V in 2 mV steps)
COMMAND_LIMIT_V, COMMAND_RESOLUTION_V = command_limit_V(), command_resolution_V()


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
    figures = measurements.plant_figures(measurements.PlantSeries(t_s=log.t_s[:k], p1_Pa=log.p1_Pa[:k],
                                                                  p2_Pa=log.p2_Pa[:k], settle_s=cond.settle_s))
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
        figures=figures, commands_at_limit=at_limit,
        response=_response(cond, log, k),
        plant_params=prep.params.as_dict(), plant_params_origin=prep.params.origin,
        bus={"interface": prep.bus.interface, "channel": prep.bus.channel, "port": prep.bus.port},
        recording=recording, events=rundir.jsonable(out.events), faults=rundir.jsonable(out.faults),
        versions=versions(), pid=os.getpid())
