"""The step machinery shared by both clock modes: one run's state, sampling, integrating, recording, checks."""

from __future__ import annotations

import json
import sys

import numpy as np

from hil_shared.faults import FaultSchedule
from hil_shared.run_settings import RunSettings
from plant_emulator.link import PlantLink
from plant_emulator.model.plant import recorded_truth

from .records import (FOREIGN_STOP_S, PROGRESS_PERIOD_NS, STATUS_PERIOD_NS, Outcome, Stop, OperatorStop, StepLog,
                      StopRequest)

FOREIGN_STOP_NS = int(FOREIGN_STOP_S * 1e9)

__all__ = ["StepMachinery", "progress_line"]


def progress_line(step: int, total: int, t_s: float) -> None:
    """One JSON progress line on stdout (the harness reads them)."""
    sys.stdout.write(json.dumps({"progress": step, "total": total, "t_s": round(t_s, 6)}) + "\n")
    sys.stdout.flush()


class StepMachinery:
    """State of one run and what every step does in either clock mode: sample and send, integrate, record,
    the periodic status / progress / DUT checks.  The phases (:mod:`.lockstep`, :mod:`.realtime`,
    :mod:`.phases`) are mixins over this state."""

    def __init__(self, plant, link: PlantLink, condition, settings: RunSettings, log: StepLog,
                 recorder, outcome: Outcome, clock_ns, t0_ns: int, faults: FaultSchedule, progress: bool) -> None:
        self.plant = plant
        self.link = link
        self.cond = condition
        self.s = settings
        self.heartbeat_s = settings.heartbeat_limit_s()
        self.heartbeat_ns = int(self.heartbeat_s * 1e9)
        self.progress = progress
        self.log = log
        self.rec = recorder
        self.out = outcome
        self.clock = clock_ns
        self.t0 = t0_ns
        self.period_ns = int(round(settings.period_s * 1e9))
        self.n = log.n
        d = int(settings.actuation_delay_steps)
        self.delay = d
        # ring of chosen commands: command chosen for step k is applied at step k + d
        self.ring = np.zeros((d + 1, 3))
        self.next_status_ns = 0
        self.next_progress_ns = 0
        from plant_emulator.injector import FaultInjector

        # None when nothing is scheduled: the step loop then pays one attribute test per step
        self.injector = FaultInjector(faults, plant, self.event, seed=int(getattr(condition, "seed", 0) or 0)) \
            if faults else None
        link.use_bus_faults(self.injector.bus if self.injector is not None else None)
        names = plant.TRUTH_NAMES
        #: the recorded truth values (without t_s: the recorder adds step and t_s) and where they are
        self.truth_names, self.truth_index = recorded_truth(settings.recording_profile)
        self.i_force = names.index("force_N")
        self.i_p1 = names.index("p1_Pa")
        self.i_p2 = names.index("p2_Pa")
        self.i_xp = names.index("piston_position_m")
        from plant_emulator.interlock import Interlock

        # the rig's safety PLC (None when the run turns it off): trips raise Stop("rig_trip", ...)
        self.interlock = Interlock(plant.params, settings.period_s) if settings.interlock else None
        self.stop_request = StopRequest()
        self.pending_command = -1
        #: realtime: the DUT's and the loop's CPU figures per tick (:class:`plant_emulator.starvation.SchedWatch`)
        self.watch = None
        #: ``f() -> pid | None``: the DUT's pid as the harness tells it (the watch is attached at the ready heartbeat)
        self.dut_pid_source = None

    # -------------------------------------------------------------- helpers
    def now(self) -> int:
        return self.clock() - self.t0

    def event(self, kind: str, detail: dict) -> None:
        t = self.now()
        self.out.events.append({"t_ns": t, "kind": kind, **detail})
        if self.rec is not None:
            self.rec.event(t, kind, detail)

    def periodic(self, step: int) -> None:
        """Status frame every 20 ms, progress line every 100 ms, heartbeat checks (wall clock)."""
        now = self.clock()
        if now >= self.next_status_ns:
            self.link.send_status("running", step)
            self.next_status_ns = now + STATUS_PERIOD_NS
        if self.progress and now >= self.next_progress_ns:
            progress_line(step, self.n, step * self.s.period_s)
            self.next_progress_ns = now + PROGRESS_PERIOD_NS
        self.check_dut(now)

    def check_bus(self) -> None:
        """End the run (Stop ``foreign_traffic``) :data:`FOREIGN_STOP_S` after the first foreign frame."""
        link = self.link
        first = link.foreign_first_ns
        if first is None:
            return
        elapsed = link.clock() - first  # on the link's clock, which stamped the first one
        if elapsed >= FOREIGN_STOP_NS:
            raise Stop("foreign_traffic", f"{link.foreign_frames} frames from a sender that is not this run's plant "
                                          f"or DUT in {elapsed * 1e-9:.2f} s since the first: another node is on "
                                          f"this run's bus")

    def check_dut(self, now: int) -> None:
        if self.stop_request.signame is not None:
            raise OperatorStop(self.stop_request)
        self.check_bus()
        link = self.link
        if link.hb_state == link.DUT_STATE["fault"]:
            raise Stop("dut_fault", f"DUT heartbeat reports state fault (FaultCode {link.hb_fault_code})")
        last = link.hb_last_ns
        if last is not None and now - last > self.heartbeat_ns:
            raise Stop("heartbeat_timeout",
                        f"no DutHeartbeat for {(now - last) * 1e-9:.3f} s (> {self.heartbeat_s:g} s)")

    def apply_faults(self, step: int) -> None:
        inj = self.injector
        if inj is not None:
            inj.on_step(step)

    def sample(self, step: int, send: bool = True) -> None:
        """Read the sensors at t_step (before integrating step ``step``), send them, then log and record.

        The frames go out first: logging and recording happen while the DUT computes.
        """
        plant = self.plant
        log = self.log
        s = plant.sensor_voltages()
        inj = self.injector
        if inj is not None and inj.sensor_active:
            s = inj.apply_sensors(s)
        if send:
            log.sent_ns[step] = self.link.send_step(step, s.p1_mV, s.p2_mV, s.ptank_mV, s.xL_mV,
                                                    s.motor_speed_rpm, log.force_ref_N[step])
        if self.pending_command >= 0:
            self.record_command()
        tv = plant.truth_vector()
        log.force_N[step] = tv[self.i_force]
        log.p1_Pa[step] = tv[self.i_p1]
        log.p2_Pa[step] = tv[self.i_p2]
        log.p1_mV[step] = s.p1_mV
        log.p2_mV[step] = s.p2_mV
        rec = self.rec
        if rec is not None:
            rec.sample(step, log.t_s[step], tv[1:] if self.truth_index is None else tv[self.truth_index], s.p1_mV, s.p2_mV, s.ptank_mV, s.xL_mV, s.motor_speed_rpm,
                       log.force_ref_N[step], log.x_L_ref_m[step])
        if send and self.interlock is not None:
            self.interlock.check_state(step, tv[self.i_p1], tv[self.i_p2], tv[self.i_xp])
        plant.prefetch_noise()  # the next ticks' sensor noise, while the DUT computes

    def integrate(self, step: int, chosen) -> None:
        """Put the command chosen for ``step`` in the delay ring and integrate step ``step``."""
        d = self.delay
        ring = self.ring
        slot = step % (d + 1)
        ring[slot, 0], ring[slot, 1], ring[slot, 2] = chosen
        if step >= d:
            a = ring[(step - d) % (d + 1)]
            drive, v1, v2 = float(a[0]), float(a[1]), float(a[2])
        else:
            drive = v1 = v2 = 0.0
        log = self.log
        log.drive_V[step] = drive
        log.valve1_V[step] = v1
        log.valve2_V[step] = v2
        if self.interlock is not None:
            self.interlock.check_drive(step, drive)
        self.plant.step(drive, v1, v2, log.x_L_ref_m[step])
        log.steps_done = step + 1
        self.pending_command = step  # recorded after the next frames went out (off the critical path)

    def record_command(self) -> None:
        step = self.pending_command
        if step < 0:
            return
        self.pending_command = -1
        rec = self.rec
        if rec is not None:
            log = self.log
            lat = log.latency_ns[step]
            rec.command(step, log.t_s[step], log.drive_V[step], log.valve1_V[step], log.valve2_V[step],
                        step if log.answered[step] else None, None if lat != lat else lat * 1e-3)

    # --------------------------------------------------------------- phases
