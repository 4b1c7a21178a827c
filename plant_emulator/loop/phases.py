"""The run's start and end: the start-up handshake, the safe stop with its tail, the regular finish."""

from __future__ import annotations

import sys
import time

from .records import END_REPEATS, END_SPACING_S, SAFE_TAIL_S, STATUS_PERIOD_NS, OperatorStop, Stop

__all__ = ["StartAndEnd"]


class StartAndEnd:
    """Start-up, safe stop, finish (a mixin over :class:`~.machinery.StepMachinery`)."""

    def startup(self) -> None:
        """Send idle status every 20 ms until a ready/running heartbeat arrives."""
        link = self.link
        deadline = self.clock() + int(self.s.startup_timeout_s * 1e9)
        next_status = 0
        ready = (link.DUT_STATE["ready"], link.DUT_STATE["running"])
        while True:
            now = self.clock()
            if self.stop_request.signame is not None:
                raise OperatorStop(self.stop_request)
            self.check_bus()
            if link.hb_state in ready:
                self.event("dut_ready", {"dut_state": link.hb_state, "after_s": (now - self.t0) * 1e-9})
                self.attach_watch()
                return
            if link.hb_state == link.DUT_STATE["fault"]:
                raise Stop("dut_fault", f"DUT reported fault (FaultCode {link.hb_fault_code}) during start-up")
            if now >= deadline:
                raise Stop("startup_timeout", f"no ready DUT within {self.s.startup_timeout_s:g} s: "
                                               f"{link.heard_summary()}")
            if now >= next_status:
                link.send_status("idle", 0)
                next_status = now + STATUS_PERIOD_NS
            link.recv_one(max(0.0, min(next_status, deadline) - now) * 1e-9)

    def attach_watch(self) -> None:
        """Point the starvation watch at the DUT's process, whose pid the harness wrote before the DUT could
        be ready; without a pid the watch still measures the loop thread and says what is missing."""
        watch = self.watch
        if watch is None:
            return
        pid = self.dut_pid_source() if self.dut_pid_source is not None else None
        if pid is None:
            watch.problem = "the harness gave no DUT pid (dut.pid): the DUT's CPU figures were not measured"
        else:
            watch.attach(pid)

    def safe_stop(self, stop: Stop, step: int) -> None:
        """Drive 0 V, valves 0 V (closed); tell the DUT; integrate a short tail; record why."""
        self.record_command()
        out = self.out
        out.ok = False
        out.code = stop.code
        out.text = stop.text
        out.step = step
        out.t_s = step * self.s.period_s
        out.final_commands_V = (0.0, 0.0, 0.0)
        self.event("safe_stop", {"reason": stop.code, "text": stop.text, "step": step, "t_s": out.t_s,
                                 "commands_V": [0.0, 0.0, 0.0]})
        print(f"plant_emulator: safe stop at step {step} (t = {out.t_s:.3f} s): {stop.code}: {stop.text}",
              file=sys.stderr)
        link = self.link
        reason = stop.code if stop.code in link.STOP_REASON else "internal_error"
        last_hb = link.hb_last_ns
        out.dut_alive = last_hb is not None and self.clock() - last_hb < max(self.heartbeat_s, 0.1) * 1e9
        link.send_status("safe_stop", step, reason)
        # keep the plant running in its safe state for a moment (simulated), recorded
        log = self.log
        plant = self.plant
        tail = min(self.n - log.steps_done, int(round(SAFE_TAIL_S / self.s.period_s)))
        start = log.steps_done
        for k in range(start, start + tail):
            if k > start:
                self.sample(k, send=False)
            try:
                plant.step(0.0, 0.0, 0.0, log.x_L_ref_m[k])
            except ArithmeticError:
                break
            if self.rec is not None:
                self.rec.command(k, log.t_s[k], 0.0, 0.0, 0.0, None, None)
            log.tail_steps += 1
        for _ in range(END_REPEATS - 1):
            time.sleep(END_SPACING_S)
            link.drain()
            link.send_status("safe_stop", step, reason)
            if self.watch is not None:
                self.watch.sample_after()

    def finish(self) -> None:
        self.record_command()
        self.out.ok = True
        link = self.link
        for i in range(END_REPEATS):
            link.send_status("finished", self.n)
            if i < END_REPEATS - 1:
                time.sleep(END_SPACING_S)
                link.drain()
        self.event("finished", {"steps": self.n})
