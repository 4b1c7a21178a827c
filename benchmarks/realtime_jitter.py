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

With ``--repeat N`` the three measurements run N times (interleaved, so
the machine's load hits all three alike) and the table shows each figure's
median over the N rounds.  Below it, one line per round puts the emulator's
p99 and overruns (recording on and off) beside cyclictest's of the same round,
with the round's load average and whether the round meets the target (recording
on: 0 overruns where cyclictest had 0, p99 <= cyclictest's p99).

``--period-us 500`` measures at 2 kHz instead (emulator and cyclictest alike).
``--quick``: 3 s per measurement, one round (about 15 s).

Usage: ``python benchmarks/realtime_jitter.py [--duration 20] [--dut bench|reference] [--repeat 1]
[--period-us 1000] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def realtime_run(duration_s: float, record: bool, dut: str, cpu: str, period_us: int = 1000) -> dict:
    from hil_shared.bus import BusConfig

    bus = BusConfig().resolved()
    env = dict(os.environ)
    env.update(bus.to_env())
    env["HIL_PERIOD_S"] = repr(period_us * 1e-6)  # both processes: the emulator and the DUT read it
    if dut == "reference":
        dut_cmd = [sys.executable, "-m", "dut_adapters.reference", "--controller", "pid"]
    else:
        dut_cmd = [sys.executable, str(HERE / "bench_dut.py")]
    with tempfile.TemporaryDirectory(prefix="rt-jitter-") as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "plant_emulator", "--condition", "table1-1", "--duration", str(duration_s),
               "--mode", "realtime", "--run-dir", str(run_dir), "--cpu", cpu,
               "--command-timeout-periods", "100000", "--startup-timeout-s", "60", "--heartbeat-timeout-s", "5"]
        cmd += [] if record else ["--no-record"]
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
            raise RuntimeError(f"realtime run failed: {s.get('safe_stop') or s.get('error')}\n{err}")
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


def _figures(run: dict) -> dict:
    t = run["timing"]
    lat = t["lateness_us"]
    return {"p50": lat["p50"], "p99": lat["p99"], "p99_9": lat["p99_9"], "max": lat["max"],
            "overruns": t["overruns"], "missed": t["missed_commands"],
            "cmd_p50": t["command_latency_us"]["p50"], "cmd_p99": t["command_latency_us"]["p99"]}


def _median(rows: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per measurement (default 20)")
    ap.add_argument("--dut", choices=("bench", "reference"), default="bench")
    ap.add_argument("--repeat", type=int, default=1, help="rounds; the table shows medians")
    ap.add_argument("--period-us", type=int, default=1000, help="tick period, us (default 1000 = 1 kHz)")
    ap.add_argument("--quick", action="store_true", help="3 s per measurement, one round")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration = min(args.duration, 3.0)
        args.repeat = 1
    cpu = sorted(os.sched_getaffinity(0))[-1]

    rounds: dict[str, list[dict]] = {"record": [], "no_record": [], "cyclictest": []}
    measures = None
    loads = []
    for _ in range(args.repeat):
        loads.append(os.getloadavg()[0])
        for record, tag in ((True, "record"), (False, "no_record")):
            run = realtime_run(args.duration, record, args.dut, str(cpu), args.period_us)
            measures = measures or run["timing"]["realtime_measures"]
            rounds[tag].append(_figures(run))
        ct = cyclictest(args.duration, cpu, args.period_us)
        if ct is not None:
            rounds["cyclictest"].append({**{k: ct[k] for k in ("p50", "p99", "p99_9", "max", "overruns")},
                                         "missed": "-", "cmd_p50": None, "cmd_p99": None})
            ct_cmd = ct["cmd"]

    print(f"realtime, period {args.period_us} us, {args.duration:g} s each, CPU {cpu}, DUT: "
          f"{'reference pid' if args.dut == 'reference' else 'benchmarks/bench_dut.py'}, median of {args.repeat}, "
          f"load average (1 min) at each round start: {', '.join(f'{x:.2f}' for x in loads)}")
    print(f"real-time measures applied: {measures['applied']}; skipped: {measures['skipped']}")
    print(f"{'':<22}{'p50_us':>9}{'p99_us':>9}{'p99.9_us':>9}{'max_us':>9}{'overruns':>10}{'missed':>8}")
    med = {}
    for tag, label in (("record", "emulator record on"), ("no_record", "emulator record off")):
        med[tag] = m = _median(rounds[tag])
        print(_row(label, m, int(m["overruns"]), int(m["missed"])))
    if not rounds["cyclictest"]:
        print("cyclictest: NOT INSTALLED (apt-get install -y rt-tests); no machine baseline measured")
    else:
        ct_rows = [{k: v for k, v in r.items() if k not in ("missed", "cmd_p50", "cmd_p99")}
                   for r in rounds["cyclictest"]]
        med["cyclictest"] = m = _median(ct_rows)
        print(_row("cyclictest", m, int(m["overruns"]), "-"))
        print(f"cyclictest command: {ct_cmd}")
    for tag in ("record", "no_record"):
        m = med[tag]
        print(f"lateness_p50_us_{tag}: {m['p50']:.1f}")
        print(f"lateness_p99_us_{tag}: {m['p99']:.1f}")
        print(f"lateness_p99_9_us_{tag}: {m['p99_9']:.1f}")
        print(f"lateness_max_us_{tag}: {m['max']:.1f}")
        print(f"overruns_{tag}: {int(m['overruns'])}")
        print(f"command_latency_p50_us_{tag}: {m['cmd_p50']:.1f}  p99: {m['cmd_p99']:.1f}  missed: {int(m['missed'])}")
        print(f"per round {tag}: " + "; ".join(f"p99 {r['p99']:.0f} us, {r['overruns']} overruns"
                                               for r in rounds[tag]))
    if "cyclictest" in med:
        m = med["cyclictest"]
        for k in ("p50", "p99", "p99_9", "max"):
            print(f"cyclictest_{k}_us: {m[k]:.1f}")
        print("per round cyclictest: " + "; ".join(f"p99 {r['p99']:.0f} us, {r['overruns']} overruns"
                                                   for r in rounds["cyclictest"]))
    print("\nper round, side by side (emulator recording on | recording off | cyclictest):")
    print(f"{'round':>5}{'load':>7}{'rec_p99_us':>12}{'rec_over':>9}{'norec_p99_us':>14}{'norec_over':>11}"
          f"{'ct_p99_us':>11}{'ct_over':>9}  target (recording on)")
    for i in range(args.repeat):
        r, nr = rounds["record"][i], rounds["no_record"][i]
        ct = rounds["cyclictest"][i] if rounds["cyclictest"] else None
        if ct is None:
            ct_cols, verdict = f"{'-':>11}{'-':>9}", "no cyclictest: not judged"
        else:
            ct_cols = f"{ct['p99']:>11.1f}{ct['overruns']:>9}"
            over_ok = ct["overruns"] > 0 or r["overruns"] == 0
            verdict = "met" if over_ok and r["p99"] <= ct["p99"] else (
                "MISSED: " + ", ".join(x for x, bad in (("overruns", not over_ok), ("p99", r["p99"] > ct["p99"]))
                                       if bad))
        print(f"{i + 1:>5}{loads[i]:>7.2f}{r['p99']:>12.1f}{r['overruns']:>9}{nr['p99']:>14.1f}{nr['overruns']:>11}"
              f"{ct_cols}  {verdict}")
    if not rounds["cyclictest"]:
        print("(cyclictest column skipped: cyclictest is not installed; apt-get install -y rt-tests)")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
