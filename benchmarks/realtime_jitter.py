"""Tick lateness of the emulator in realtime mode, next to cyclictest on the same machine.

Runs, one after the other on a fresh udp_multicast bus each:

1. the emulator, realtime at 1 kHz for 20 s, recording on, against a DUT
   process (``benchmarks/bench_dut.py``, blocking; ``--dut reference`` for the
   reference PID DUT);
2. the same with recording off;
3. ``cyclictest`` (package rt-tests) for the same time at the same period,
   priority (SCHED_FIFO 10), CPU and with mlockall, as the machine's own
   baseline for wake-up latency.

and prints the lateness percentiles (p50, p99, p99.9, max, us), overruns
(ticks more than one period late) and missed commands side by side.  The
emulator's lateness is ``actual - planned`` start of every tick on
``time.perf_counter_ns``; cyclictest's is its wake-up latency.  If cyclictest
is not installed the benchmark says so and prints the emulator's figures.

Usage: ``python benchmarks/realtime_jitter.py [--duration 20] [--dut bench|reference]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def realtime_run(duration_s: float, record: bool, dut: str, cpu: str) -> dict:
    from hil.kernel.bus import BusConfig

    bus = BusConfig().resolved()
    env = dict(os.environ)
    env.update(bus.to_env())
    if dut == "reference":
        dut_cmd = [sys.executable, "-m", "dut_adapters.reference", "--controller", "pid"]
    else:
        dut_cmd = [sys.executable, str(HERE / "bench_dut.py")]
    with tempfile.TemporaryDirectory(prefix="rt-jitter-") as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "plant_emulator", "--condition", "table1-1", "--duration", str(duration_s),
               "--mode", "realtime", "--run-dir", str(run_dir), "--cpu", cpu,
               "--command-timeout-periods", "100000"] + ([] if record else ["--no-record"])
        emu = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        d = subprocess.Popen(dut_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            _, err = emu.communicate(timeout=duration_s * 5 + 120)
            d.wait(timeout=30)
        finally:
            for p in (emu, d):
                if p.poll() is None:
                    p.kill()
                    p.wait()
        s = json.loads((run_dir / "emulator.json").read_text())
        if not s.get("ok"):
            raise RuntimeError(f"realtime run failed: {s.get('reason')}\n{err}")
        return s


def cyclictest(duration_s: float, cpu: int, period_us: int = 1000, priority: int = 10) -> dict | None:
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    loops = int(duration_s * 1e6 / period_us)
    with tempfile.TemporaryDirectory(prefix="cyclictest-") as tmp:
        out = Path(tmp) / "ct.json"
        cmd = [exe, "-m", "-q", "-p", str(priority), "-i", str(period_us), "-l", str(loops), "-a", str(cpu),
               "-h", "20000", f"--json={out}"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=duration_s * 3 + 60)
        data = json.loads(out.read_text())
    t = data["thread"]["0"]
    hist = {int(k): int(v) for k, v in t["histogram"].items()}
    values = np.repeat(np.array(list(hist), dtype=float), list(hist.values()))
    cycles = int(t["cycles"])
    overflow = cycles - values.size  # samples beyond the histogram range: count them at the max
    if overflow > 0:
        values = np.concatenate([values, np.full(overflow, float(t["max"]))])
    return {
        "p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99)),
        "p99_9": float(np.percentile(values, 99.9)), "max": float(t["max"]),
        "overruns": int(np.count_nonzero(values > period_us)), "cycles": cycles, "cmd": " ".join(cmd[:-1]),
    }


def _row(name: str, lat: dict, overruns, missed) -> str:
    def f(x):
        return "-" if x is None else f"{x:9.1f}"
    return (f"{name:<22}{f(lat.get('p50'))}{f(lat.get('p99'))}{f(lat.get('p99_9'))}{f(lat.get('max'))}"
            f"{overruns!s:>10}{missed!s:>8}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per measurement (default 20)")
    ap.add_argument("--dut", choices=("bench", "reference"), default="bench")
    args = ap.parse_args(argv)
    cpu = sorted(os.sched_getaffinity(0))[-1]

    runs = {}
    for record in (True, False):
        runs[record] = realtime_run(args.duration, record, args.dut, str(cpu))
    ct = cyclictest(args.duration, cpu)

    rt = runs[True]["timing"]["realtime_measures"]
    print(f"realtime, period 1 ms, {args.duration:g} s each, CPU {cpu}, DUT: "
          f"{'reference pid' if args.dut == 'reference' else 'benchmarks/bench_dut.py'}")
    print(f"real-time measures applied: {rt['applied']}; skipped: {rt['skipped']}")
    print(f"{'':<22}{'p50_us':>9}{'p99_us':>9}{'p99.9_us':>9}{'max_us':>9}{'overruns':>10}{'missed':>8}")
    for record, label in ((True, "emulator record on"), (False, "emulator record off")):
        t = runs[record]["timing"]
        print(_row(label, t["lateness_us"], t["overruns"], t["missed_commands"]))
    if ct is None:
        print("cyclictest: NOT INSTALLED (apt-get install -y rt-tests); no machine baseline measured")
    else:
        print(_row("cyclictest", ct, ct["overruns"], "-"))
        print(f"cyclictest command: {ct['cmd']}")
    for record, tag in ((True, "record"), (False, "no_record")):
        t = runs[record]["timing"]
        lat = t["lateness_us"]
        print(f"lateness_p50_us_{tag}: {lat['p50']:.1f}")
        print(f"lateness_p99_us_{tag}: {lat['p99']:.1f}")
        print(f"lateness_p99_9_us_{tag}: {lat['p99_9']:.1f}")
        print(f"lateness_max_us_{tag}: {lat['max']:.1f}")
        print(f"overruns_{tag}: {t['overruns']}")
        cl = t["command_latency_us"]
        print(f"command_latency_p50_us_{tag}: {cl['p50']:.1f}  p99: {cl['p99']:.1f}  missed: {t['missed_commands']}")
    if ct is not None:
        print(f"cyclictest_p50_us: {ct['p50']:.1f}")
        print(f"cyclictest_p99_us: {ct['p99']:.1f}")
        print(f"cyclictest_p99_9_us: {ct['p99_9']:.1f}")
        print(f"cyclictest_max_us: {ct['max']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
