"""Realtime: ticks on the wall clock; an answer that misses its tick is counted and the previous command held."""

from __future__ import annotations

from plant_emulator.clock import PeriodicScheduler

from .records import Stop

__all__ = ["Realtime"]


class Realtime:
    """The realtime tick loop (a mixin over :class:`~.machinery.StepMachinery`)."""

    def run_realtime(self) -> None:
        link = self.link
        log = self.log
        rec = self.rec
        t0 = self.t0
        sched = PeriodicScheduler(self.period_ns, wait_readable=link.ep.wait_readable, drain=link.drain,
                                  clock=self.clock)
        held = (0.0, 0.0, 0.0)
        misses = 0
        limit = int(self.s.command_timeout_periods)
        n_steps = self.n
        watch = self.watch
        # tick 0: step 0's frames go out now, and the grid starts one period after tick 0's work is done, so
        # the first calls' costs (first sends, first recorder appends) never make step 0 look late
        begun = self.clock()
        log.planned_ns[0] = begun - t0
        log.lateness_ns[0] = 0
        if rec is not None:
            rec.tick(0, begun - t0, begun - t0, 0, False)
        self.apply_faults(0)
        self.sample(0)
        self.periodic(0)
        if watch is not None:
            watch.sample(0, link.handled)
        sched.start(self.clock() + self.period_ns)
        for n in range(n_steps):
            planned, actual = sched.wait()  # tick n + 1
            link.drain()
            late = actual - planned
            if link.answer_step == n:
                held = link.answer_cmd
                log.answered[n] = True
                log.latency_ns[n] = link.answer_ns - log.sent_ns[n]
                misses = 0
            elif link.suppressed_step == n:  # injected bus fault: ForceSetpoint n never reached the DUT
                self.out.fault_suppressed_steps += 1
            else:
                self.out.missed_commands += 1
                self.out.missed_steps.append(n)
                misses += 1
                if misses >= limit:
                    self.out.stop_steps = range(n - misses + 1, n + 1)
                    log.lateness_ns[n + 1] = late  # the stopping tick's figures, for the starvation judgement
                    if watch is not None:
                        watch.sample(n + 1, link.handled)
                        watch.end_of_steps()
                        watch.settle(n + 1)
                    raise Stop("command_timeout", f"no DutCommand answering steps {n - misses + 1}..{n} "
                                                   f"({misses} periods >= command_timeout_periods = {limit})")
            self.out.final_commands_V = held
            began = self.clock()
            self.integrate(n, held)
            if watch is not None:  # the compiled plant step is fixed work: its wall time shows a slowed host
                watch.step_ns[n + 1] = self.clock() - began
            m = n + 1
            log.planned_ns[m] = planned - t0
            log.lateness_ns[m] = late
            if rec is not None:
                rec.tick(m, planned - t0, actual - t0, late, late > self.period_ns)
            if m < n_steps:
                self.apply_faults(m)
                self.sample(m)
            self.periodic(m)
            if watch is not None:  # after the step's frames went out: who had the CPU (plant_emulator.starvation)
                watch.sample(m, link.handled)
        if watch is not None:
            watch.end_of_steps()
