"""The emulator's run: start-up handshake, the step loop in either clock mode, safe stop, end.

:func:`run_loop` plays one condition against the DUT on the bus (the run
protocol of ``docs/protocol.md``) and fills a :class:`StepLog` of
preallocated per-step arrays; :mod:`plant_emulator.session` turns that into
``emulator.json``.  It never raises for a DUT that misbehaves: that ends the
run with a :class:`Outcome` carrying the reason (safe stop).  It raises only
for internal errors.

Per step ``n`` (simulated time ``t_n = n T``):

* lockstep: read the sensors (state at ``t_n``), send PlantAnalog,
  PlantMotion, ForceSetpoint of step n, wait for the DutCommand answering
  step n (timeout ``lockstep_timeout_s``), integrate ``[t_n, t_n + T]`` with
  the command chosen ``actuation_delay_steps`` steps earlier (zeros before).
* realtime: tick n+1 is due at ``t0 + (n+1) T`` on the wall clock; while
  waiting, the loop drains the bus.  At the tick it takes the newest command
  answering step n (none: hold the previous one, count a miss), integrates
  ``[t_n, t_n + T]``, then sends the frames of step n+1.

Timestamps (``*_ns``) are ``time.perf_counter_ns()`` minus the run's t0
(the moment the bus opened), in the recording too.

The package splits that by job: :mod:`.records` (the step log, the outcome,
stop signals), :mod:`.machinery` (one run's state and the per-step work both
modes share), :mod:`.lockstep` and :mod:`.realtime` (the two step loops),
:mod:`.phases` (start-up, safe stop, finish); :func:`run_loop` here puts them
together.
"""

from __future__ import annotations

import time

from hil_shared.faults import FaultSchedule
from hil_shared.run_settings import RunSettings
from plant_emulator.link import PlantLink

from .lockstep import Lockstep
from .machinery import StepMachinery, progress_line
from .phases import StartAndEnd
from .realtime import Realtime
from .records import OperatorStop, Outcome, StepLog, Stop, StopRequest

__all__ = ["StepLog", "Outcome", "OperatorStop", "StopRequest", "run_loop"]


class _Run(Lockstep, Realtime, StartAndEnd, StepMachinery):
    """One run: the shared state and step machinery with both step loops and the start / end phases."""


def run_loop(plant, link: PlantLink, condition, settings: RunSettings, log: StepLog, *, recorder=None,
             clock_ns=time.perf_counter_ns, t0_ns: int = 0, faults: FaultSchedule | None = None,
             stop_request: StopRequest | None = None, progress: bool = False, watch=None,
             dut_pid_source=None) -> Outcome:
    """Play one run; returns how it ended (``log`` holds the per-step data).

    ``settings``: the run's (mode, period, timeouts, actuation delay).  ``faults``:
    the validated schedule (:func:`hil_shared.faults.parse_faults`).  ``stop_request``: set
    it (from a signal handler) to end the run with a safe stop, Reason operator_stop.
    ``progress``: print JSON progress lines on stdout.  ``watch`` (realtime): a
    :class:`~plant_emulator.starvation.SchedWatch` sampled every tick, attached at the ready heartbeat to the
    pid ``dut_pid_source()`` returns.
    """
    out = Outcome()
    run = _Run(plant, link, condition, settings, log, recorder, out, clock_ns, t0_ns, faults or FaultSchedule(),
               progress)
    if stop_request is not None:
        run.stop_request = stop_request
    run.watch, run.dut_pid_source = watch, dut_pid_source
    link.on_event = run.event
    out.wall_start_ns = clock_ns()
    if run.injector is not None:
        out.faults = run.injector.summary()  # the same lists, filled as the run goes
    try:
        try:
            run.startup()
        except Stop as stop:
            run.safe_stop(stop, 0)
            return out
        out.wall_start_ns = clock_ns()
        run.next_status_ns = 0
        try:
            if settings.mode == "lockstep":
                run.run_lockstep()
            else:
                run.run_realtime()
        except Stop as stop:
            out.wall_end_ns = clock_ns()
            run.safe_stop(stop, log.steps_done)
            return out
        except ArithmeticError as err:  # the model diverged (ModelDivergedError)
            out.wall_end_ns = clock_ns()
            run.safe_stop(Stop("model_diverged", str(err)), log.steps_done)
            return out
        out.wall_end_ns = clock_ns()  # the run's wall time ends with its last step, not the goodbye frames
        run.finish()
        return out
    finally:
        if not out.wall_end_ns:
            out.wall_end_ns = clock_ns()
        if out.faults is not None:
            out.faults["suppressed_setpoint_steps"] = out.fault_suppressed_steps
        try:
            link.capture_kernel_drops()
        except Exception:  # noqa: BLE001 - a figure, never a reason to fail the run
            pass
        if progress:
            progress_line(log.steps_done, log.n, log.steps_done * settings.period_s)
