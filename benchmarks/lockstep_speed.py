"""How fast lockstep runs, end to end, and what the bus allows.

Prints (one ``name: value`` per line):

* ``lockstep_realtime_factor``: simulated / wall time of a 20 s condition in
  lockstep, emulator + a DUT process on a fresh udp_multicast bus, recording
  on, measured by the emulator from step 0 to the last step (start-up and the
  goodbye frames excluded).  The DUT is the reference DUT
  (``python -m dut_adapters.reference --controller pid``) when it is
  installed, else ``benchmarks/bench_dut.py``; the line above says which.
* the same with ``benchmarks/bench_dut.py --spin`` (a DUT that does nothing
  but answer, polling busily) and recording on and off: the emulator's own
  limit on this machine;
* ``bus_roundtrip_us``: median of a bare request-reply between two processes
  over the same kind of bus, both sides polling (no ``select`` wake-up): the
  floor one lockstep step cannot go below (one step needs 3 frames out, 1 in).

Usage: ``python benchmarks/lockstep_speed.py [--duration 20] [--repeat 1]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _env(bus) -> dict:
    env = dict(os.environ)
    env.update(bus.to_env())
    return env


def lockstep_run(dut_cmd: list[str], duration_s: float, record: bool) -> dict:
    from hil.kernel.bus import BusConfig

    bus = BusConfig().resolved()
    env = _env(bus)
    with tempfile.TemporaryDirectory(prefix="lockstep-speed-") as tmp:
        run_dir = Path(tmp) / "run"
        emu_cmd = [sys.executable, "-m", "plant_emulator", "--condition", "table1-1", "--duration", str(duration_s),
                   "--run-dir", str(run_dir)] + ([] if record else ["--no-record"])
        emu = subprocess.Popen(emu_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        dut = subprocess.Popen(dut_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            _, err = emu.communicate(timeout=600)
            dut.wait(timeout=30)
        finally:
            for p in (emu, dut):
                if p.poll() is None:
                    p.kill()
                    p.wait()
        summary = json.loads((run_dir / "emulator.json").read_text())
        if not summary.get("ok"):
            raise RuntimeError(f"lockstep run failed: {summary.get('reason')}\n{err}")
        return summary


def _echo_main() -> int:
    """The far end of the round-trip measurement: answer every frame 0x110 with a frame 0x100."""
    import can

    from hil.kernel.bus import BusConfig, BusEndpoint

    ep = BusEndpoint(BusConfig.from_env(), "echo")
    reply = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        msg = ep.recv(0.0)
        if msg is None:
            continue
        if msg.arbitration_id == 0x7FF:
            break
        if msg.arbitration_id == 0x110:
            ep.send(reply)
    ep.close()
    return 0


def bus_roundtrip_us(n: int = 3000) -> float:
    import can

    from hil.kernel.bus import BusConfig, BusEndpoint

    bus = BusConfig().resolved()
    echo = subprocess.Popen([sys.executable, __file__, "--echo"], env=_env(bus))
    ep = BusEndpoint(bus, "rtt")
    req = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
    samples = []
    try:
        # wait until the echo process answers
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            ep.send(req)
            t_end = time.monotonic() + 0.05
            got = False
            while time.monotonic() < t_end:
                m = ep.recv(0.0)
                if m is not None and m.arbitration_id == 0x100:
                    got = True
                    break
            if got:
                break
        ep.poll()
        for _ in range(n):
            t0 = time.perf_counter_ns()
            ep.send(req)
            while True:
                m = ep.recv(0.0)
                if m is not None and m.arbitration_id == 0x100:
                    break
            samples.append(time.perf_counter_ns() - t0)
    finally:
        ep.send(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
        ep.close()
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return statistics.median(samples) / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default 20)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration; the median is printed")
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.echo:
        return _echo_main()

    if importlib.util.find_spec("dut_adapters.reference.__main__") is not None:
        dut_name = "reference DUT: python -m dut_adapters.reference --controller pid"
        dut_cmd = [sys.executable, "-m", "dut_adapters.reference", "--controller", "pid"]
    else:
        dut_name = "benchmarks/bench_dut.py (reference DUT not installed)"
        dut_cmd = [sys.executable, str(HERE / "bench_dut.py")]
    bench_spin = [sys.executable, str(HERE / "bench_dut.py"), "--spin"]

    def median_factor(cmd, record):
        vals = [lockstep_run(cmd, args.duration, record)["realtime_factor"] for _ in range(args.repeat)]
        return statistics.median(vals)

    print(f"condition: table1-1, duration {args.duration:g} s simulated, period 1 ms, lockstep, "
          f"{os.cpu_count()} CPUs, median of {args.repeat}")
    print(f"dut: {dut_name}")
    print(f"lockstep_realtime_factor: {median_factor(dut_cmd, True):.2f}")
    print(f"lockstep_realtime_factor_no_record: {median_factor(dut_cmd, False):.2f}")
    print("dut: benchmarks/bench_dut.py --spin (answers only, polls busily)")
    print(f"lockstep_realtime_factor_bench_dut: {median_factor(bench_spin, True):.2f}")
    print(f"lockstep_realtime_factor_bench_dut_no_record: {median_factor(bench_spin, False):.2f}")
    print(f"bus_roundtrip_us: {bus_roundtrip_us():.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
