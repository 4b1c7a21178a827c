"""Lockstep: every step waits for the DUT's answer to it, so simulated time runs as fast as both sides allow."""

from __future__ import annotations

from plant_emulator.clock import LockstepClock

from .records import Stop

__all__ = ["Lockstep"]

#: the longest one blocking wait for an answer lasts before the loop looks at its stop request again
WAIT_SLICE_NS = 20_000_000


class Lockstep:
    """The lockstep step loop (a mixin over :class:`~.machinery.StepMachinery`)."""

    def run_lockstep(self) -> None:
        link = self.link
        log = self.log
        clock = self.clock
        recv = link.ep.recv
        handle = link.handle
        timeout_ns = int(self.s.lockstep_timeout_s * 1e9)
        spin_ns = int(self.s.lockstep_spin_us * 1e3)
        hb_ns = self.heartbeat_ns
        rec = self.rec
        lc = LockstepClock(self.period_ns, clock)
        lc.start(0)
        held = (0.0, 0.0, 0.0)
        for n in range(self.n):
            if rec is not None:  # at the step's start: the recording places this step's frames after it
                rec.tick(n, n * self.period_ns, clock() - self.t0, 0, False)
            self.apply_faults(n)
            self.sample(n)
            _, wall = lc.wait()
            log.planned_ns[n] = wall - self.t0
            self.periodic(n)
            if link.suppressed_step == n:  # an injected bus fault kept ForceSetpoint n from the DUT: no answer due
                link.drain()
                self.out.fault_suppressed_steps += 1
                self.integrate(n, held)
                continue
            # wait for the answer to step n: spin briefly, then block in select
            start = clock()
            deadline = start + timeout_ns
            spin_until = start + spin_ns
            while link.answer_step != n:
                now = clock()
                if now >= deadline:
                    raise Stop("command_timeout",
                                f"no DutCommand answering step {n} within {self.s.lockstep_timeout_s} s")
                if now < spin_until:
                    msg = recv(0.0)
                else:  # bounded, so that a stop request (the DUT died) is seen within WAIT_SLICE_NS
                    msg = recv(min(deadline - now, hb_ns, WAIT_SLICE_NS) * 1e-9)
                if msg is not None:
                    handle(msg)
                self.check_dut(now)  # a fault heartbeat or a stop request ends the wait at once
            log.answered[n] = True
            log.latency_ns[n] = link.answer_ns - log.sent_ns[n]
            held = link.answer_cmd
            self.out.final_commands_V = held
            self.integrate(n, held)
