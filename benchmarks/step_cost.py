"""CPU cost of one lockstep step, both sides, without the waiting (a measurement, not a test).

    python benchmarks/step_cost.py [--duration 5] [--no-record] [--controller pid] [--profile OUT.txt]

Plays a lockstep run in **one thread**: the real emulator (session, loop, link,
plant, recorder) and the real DUT side (the runtime's :class:`DutNode` with the
reference firmware), each on its own udp_multicast socket of one fresh bus.
Whenever the emulator waits for a frame, the DUT side first drains its socket and
answers, so nobody ever spins or sleeps.  The process's CPU time per step is then
the work one lockstep step costs on this machine: encode, send, receive, decode,
plant, firmware, recording.  It is far less sensitive to the machine's load than
a wall-clock factor (the other processes take wall time, not this one's CPU
time), which is why optimisation work is judged by it; the two-process figure
is ``benchmarks/lockstep_speed.py``'s.

Prints ``step_cpu_us`` (process CPU per step incl. start-up, the recording
writer process not included), ``loop_cpu_us`` (the loop's wall per step),
``dut_cpu_us`` (time in the DUT side per step) and ``emulator_cpu_us`` (the
rest).  Caveat: the emulator still spins while its own looped-back frames and
the DUT's answer are in flight on the socket, so the loop figure holds that wait
too; use the profile to see where the work goes.
``--profile FILE`` writes a cProfile table (by own time) of the whole run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


class _Clock:
    """Time spent in the DUT side (one thread: its wall time in the pump is the DUT's share).

    ``time.perf_counter_ns``, not ``thread_time_ns``: on this VM the latter is a real
    system call (~100 us under load) and, called twice per pump, swamped the figure.
    """

    dut_ns = 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds (default 5)")
    ap.add_argument("--no-record", dest="record", action="store_false")
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--condition", default="table1-1")
    ap.add_argument("--profile", default=None, metavar="FILE", help="cProfile table (own time) to FILE")
    args = ap.parse_args(argv)

    import hil_shared.bus as bus_mod
    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from dut_adapters.runtime.node import DutNode
    from dut_adapters.runtime.options import RuntimeOptions
    from hil_shared.bus import BusConfig, BusEndpoint
    from hil_shared.protocol.codec import default_protocol
    from hil_shared.run_settings import RunSettings
    from plant_emulator.session import prepare, run, spec_from_settings

    bus = BusConfig().resolved()
    period_s = 1e-3
    dut_ep = BusEndpoint(bus, "dut")
    node = DutNode(ReferenceFirmware(ReferenceOptions(controller=args.controller), period_s),
                   RuntimeOptions(period_s=period_s), default_protocol(), dut_ep.send)
    thread_ns = time.perf_counter_ns
    state = {"next_hb": 0.0}

    def pump() -> None:
        """The DUT's loop body, run whenever the emulator would wait."""
        t = thread_ns()
        now = time.perf_counter()
        if now >= state["next_hb"]:
            node.heartbeat()
            state["next_hb"] = now + 0.02
        for msg in dut_ep.poll():
            node.on_frame(msg)
        _Clock.dut_ns += thread_ns() - t

    class PumpedEndpoint(BusEndpoint):
        """The emulator's endpoint: lets the DUT answer before every receive."""

        def recv(self, timeout=0.0):
            pump()
            msg = super().recv(0.0)
            if msg is None and timeout:
                pump()
                msg = super().recv(0.0)
            return msg

        def wait_readable(self, timeout):  # realtime only; not used here
            pump()
            return True

    bus_mod.BusEndpoint = PumpedEndpoint
    with tempfile.TemporaryDirectory(prefix="step-cost-") as tmp:
        s = RunSettings(condition=args.condition, duration_s=args.duration, bus=bus, record=args.record,
                        heartbeat_timeout_s=30.0, lockstep_timeout_s=30.0)
        prep = prepare(spec_from_settings(s, Path(tmp) / "run"), s)
        prof = None
        if args.profile:
            import cProfile

            prof = cProfile.Profile()
        c0, w0 = time.process_time(), time.monotonic()
        if prof is not None:
            prof.enable()
        code, summary = run(prep)
        if prof is not None:
            prof.disable()
        cpu, wall = time.process_time() - c0, time.monotonic() - w0
    dut_ep.close()
    bus_mod.BusEndpoint = BusEndpoint
    steps = summary.steps.done
    if code != 0 or not steps:
        print(f"run failed: exit {code}: {summary.stop_code}: {summary.stop_text}", file=sys.stderr)
        return 1
    # start-up (plant warm-up, bus, recorder start) is in the process time too: subtract the time to step 0
    per_step = cpu / steps * 1e6
    dut_us = _Clock.dut_ns / steps * 1e-3
    print(f"condition {args.condition}, controller {args.controller}, {steps} steps, recording "
          f"{'on' if args.record else 'off'}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"force error max {summary.force_error.max_N:.6f} N (must not change with optimisations)")
    print(f"step_cpu_us: {per_step:.1f}   (whole process CPU incl. start-up / steps; wall {wall:.2f} s)")
    print(f"loop_cpu_us: {summary.wall_s / steps * 1e6:.1f}   (wall from step 0 to the last step / steps)")
    print(f"dut_cpu_us: {dut_us:.1f}")
    print(f"emulator_cpu_us: {summary.wall_s / steps * 1e6 - dut_us:.1f}   (loop wall minus the DUT's time)")
    if prof is not None:
        import pstats

        with open(args.profile, "w") as fh:
            pstats.Stats(prof, stream=fh).sort_stats("tottime").print_stats(45)
        print(f"profile: {args.profile}")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
