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

* ``plant_step_us``: median cost of one ``Plant.step`` + ``sensor_voltages``
  in this process (the model's share of a step, measured in the same run);
* ``lockstep_limit``: the factor the bus and the model allow,
  ``period / (bus_roundtrip_us + plant_step_us)``, and
  ``lockstep_limit_ratio``: the headline factor divided by that limit (1.0
  would mean the loop costs nothing beyond one round trip and the model).

The headline, ``lockstep_realtime_factor: X`` (median of ``--repeat`` runs,
5 by default, reference DUT, recording on), is printed last with the limit
ratio beside it, and the per-run factors and the load average before each run
above it (the machine may be shared: figures taken under load say so).

By default (``--pin``, on a machine with 2+ CPUs) the emulator runs on the
last CPU and the DUT on the others (``taskset``): two busy-polling processes
that the scheduler puts on one CPU wait for each other's time slices
(command latency p50 ~200 us instead of ~30 us measured here).  The
recording writer process moves itself off the emulator's CPU and runs at
SCHED_IDLE.  ``--no-pin`` leaves placement to the scheduler.

Usage: ``python benchmarks/lockstep_speed.py [--duration 20] [--repeat 5] [--no-pin] [--quick]``
(``--quick``: 3 s runs, reference DUT only, recording on (median of ``--repeat``) and off (one run),
a shorter round-trip measurement: about a minute on a quiet machine).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import shutil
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


def _pins(pin: bool) -> tuple[list[str], list[str]]:
    """taskset prefixes (emulator, DUT): emulator on the last CPU, DUT on the others."""
    cpus = sorted(os.sched_getaffinity(0))
    if not pin or len(cpus) < 2 or shutil.which("taskset") is None:
        return [], []
    others = ",".join(str(c) for c in cpus[:-1])
    return ["taskset", "-c", str(cpus[-1])], ["taskset", "-c", others]


def lockstep_run(dut_cmd: list[str], duration_s: float, record: bool, pin: bool = True) -> dict:
    from hil_shared.bus import BusConfig

    bus = BusConfig().resolved()
    env = _env(bus)
    with tempfile.TemporaryDirectory(prefix="lockstep-speed-") as tmp:
        run_dir = Path(tmp) / "run"
        t_start = time.monotonic()
        emu_cmd = [sys.executable, "-m", "plant_emulator", "--condition", "table1-1", "--duration", str(duration_s),
                   "--run-dir", str(run_dir), "--startup-timeout-s", "60",
                   # liveness limits patient enough for a loaded machine (they do not change the figures)
                   "--lockstep-timeout-s", "10", "--heartbeat-timeout-s", "5"] + ([] if record else ["--no-record"])
        pin_emu, pin_dut = _pins(pin)
        emu = subprocess.Popen(pin_emu + emu_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
        dut = subprocess.Popen(pin_dut + dut_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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
            raise RuntimeError(f"lockstep run failed: {summary.get('safe_stop') or summary.get('error')}\n{err}")
        summary["_wall_total_s"] = time.monotonic() - t_start
        return summary


def _echo_main() -> int:
    """The far end of the round-trip measurement: answer every frame 0x110 with a frame 0x100."""
    import can

    from hil_shared.bus import BusConfig, BusEndpoint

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

    from hil_shared.bus import BusConfig, BusEndpoint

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
        lost = 0
        for _ in range(n):
            t0 = time.perf_counter_ns()
            give_up = t0 + 1_000_000_000  # a lost frame costs one second, not the benchmark
            ep.send(req)
            while True:
                m = ep.recv(0.0)
                if m is not None and m.arbitration_id == 0x100:
                    samples.append(time.perf_counter_ns() - t0)
                    break
                if time.perf_counter_ns() > give_up:
                    lost += 1
                    break
            if lost > 10:
                raise RuntimeError("bus round trip: more than 10 replies lost")
    finally:
        ep.send(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
        ep.close()
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return statistics.median(samples) / 1e3


def plant_step_us(seconds: float = 2.0) -> float:
    """Median wall cost of one control period of the plant (``Plant.step`` + ``sensor_voltages``), us."""
    import math

    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    plant = Plant(load_plant_params())
    plant.step(0.0, 0.0, 0.0, 0.0)  # compile / load the numba cache
    plant.reset()
    T = plant.control_period_s
    clock = time.perf_counter_ns
    samples = []
    for k in range(int(round(seconds / T))):
        t = k * T
        t0 = clock()
        plant.step(3.0 * math.sin(math.pi * t), 2.0 * math.sin(6 * math.pi * t), 0.0, 0.012 * math.sin(4 * math.pi * t))
        plant.sensor_voltages()
        samples.append(clock() - t0)
    return statistics.median(samples) / 1e3


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default 20)")
    ap.add_argument("--repeat", type=int, default=5,
                    help="runs of the headline configuration (reference DUT, recording on); the median is printed "
                         "(default 5; the other configurations run once)")
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--no-pin", dest="pin", action="store_false", help="leave CPU placement to the scheduler")
    ap.add_argument("--quick", action="store_true",
                    help="3 s runs, reference DUT only (recording on and off), shorter round-trip measurement")
    args = ap.parse_args(argv)
    if args.quick and args.duration == ap.get_default("duration"):
        args.duration = 3.0
    if args.echo:
        return _echo_main()
    sys.path.insert(0, str(HERE))
    from host import print_host, print_limit_ratio

    print_host("start")

    help_text = ""
    if importlib.util.find_spec("dut_adapters.reference.__main__") is not None:
        help_text = subprocess.run([sys.executable, "-m", "dut_adapters.reference", "--help"], capture_output=True,
                                   text=True).stdout
        poll = ["--poll"] if "--poll" in help_text else []
        dut_name = "reference DUT: python -m dut_adapters.reference --controller pid " + " ".join(poll)
        dut_cmd = [sys.executable, "-m", "dut_adapters.reference", "--controller", "pid"] + poll
    else:
        dut_name = "benchmarks/bench_dut.py (reference DUT not installed)"
        dut_cmd = [sys.executable, str(HERE / "bench_dut.py")]
    bench_spin = [sys.executable, str(HERE / "bench_dut.py"), "--spin"]

    def line(tag, cmd, record, repeat):
        runs, failed = [], []
        for _ in range(repeat):
            load = _load()
            try:
                runs.append(lockstep_run(cmd, args.duration, record, args.pin))
            except RuntimeError as err:  # one run stopped early (a starved DUT on a loaded machine): say so, go on
                failed.append(f"{str(err).splitlines()[0]} (load {load})")
                print(f"  run failed: {failed[-1]}", file=sys.stderr, flush=True)
                continue
            runs[-1]["_load"] = load
        if not runs:
            print(f"lockstep_realtime_factor{tag}: nan   (all {repeat} runs failed: {failed[0]})", flush=True)
            return float("nan")
        f = statistics.median(r["realtime_factor"] for r in runs)
        lat = statistics.median(r["timing"]["command_latency_us"]["p50"] for r in runs)
        wall = statistics.median(r["_wall_total_s"] for r in runs)
        print(f"lockstep_realtime_factor{tag}: {f:.2f}   (median of {len(runs)}"
              f"{f', {len(failed)} failed' if failed else ''}; command latency p50 {lat:.0f} us; "
              f"whole run incl. start-up and writing the recording {wall:.1f} s wall)", flush=True)
        if repeat > 1:
            print("  runs: " + "; ".join(f"{r['realtime_factor']:.2f}x (load {r['_load']})" for r in runs), flush=True)
        return f

    print(f"condition: table1-1, duration {args.duration:g} s simulated, period 1 ms, lockstep, "
          f"{os.cpu_count()} CPUs, pinning {'on' if _pins(args.pin)[0] else 'off'}, load average {_load()}")
    print(f"dut: {dut_name}")
    headline = line("", dut_cmd, True, max(1, args.repeat))
    line("_no_record", dut_cmd, False, 1)
    if not args.quick:
        print("dut: benchmarks/bench_dut.py --spin (answers only, polls busily)")
        line("_bench_dut", bench_spin, True, 1)
        line("_bench_dut_no_record", bench_spin, False, 1)
    rtt = bus_roundtrip_us(1000 if args.quick else 3000)
    step_us = plant_step_us(1.0 if args.quick else 2.0)
    period_us = 1000.0
    limit = period_us / (rtt + step_us)
    print(f"bus_roundtrip_us: {rtt:.1f}   (median, two processes polling; load average {_load()})")
    print(f"plant_step_us: {step_us:.1f}   (median Plant.step + sensor_voltages in this process)")
    print(f"lockstep_limit: {limit:.1f}   (= {period_us:g} us / (bus_roundtrip_us + plant_step_us))")
    print_host("end")
    print(f"lockstep_realtime_factor: {headline:.2f}  lockstep_limit_ratio: {headline / limit:.3f}")
    print_limit_ratio("lockstep_realtime_factor", headline, limit)
    return 0


if __name__ == "__main__":
    sys.exit(main())
