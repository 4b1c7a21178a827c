"""Tick lateness of the emulator in realtime mode, next to cyclictest on the same machine.

Runs, one after the other on a fresh udp_multicast bus each:

1. a realtime run at 1 kHz for 20 s through ``hil.run`` (so the emulator's loop
   and the DUT are placed and scheduled as in any realtime run, ``hil.placement``),
   recording on, against the reference PID firmware (``--dut-wait``: its waiting
   strategy; ``--dut bench`` for the answering-only ``benchmarks/bench_dut.py``);
2. the same with recording off;
3. ``cyclictest`` (package rt-tests) for the same time at the same period,
   priority (SCHED_FIFO 10), CPU and with mlockall, as the machine's own
   baseline for wake-up latency.

and prints the lateness percentiles (p50, p99, p99.9, max, us), overruns
(ticks more than one period late), missed commands and how many of them the host
caused (``timing.host``) side by side.  Each measurement is preceded by the load
average and a CPU probe (a Python loop of 2 million additions), printed beside it.  The
emulator's lateness is ``actual - planned`` start of every tick on
``time.perf_counter_ns``; cyclictest's is its wake-up latency.  If cyclictest
is not installed the benchmark says so and prints the emulator's figures.

With ``--repeat N`` the three measurements run N times (interleaved, so
the machine's load hits all three alike) and the table shows each figure's
median over the N rounds.  Below it, one line per round puts the emulator's
p99 and overruns (recording on and off) beside cyclictest's of the same round,
with the loads and probes, and whether the round meets the target (recording
on: 0 overruns where cyclictest had at most 1, p99 <= cyclictest's p99).

``--period-us 500`` measures at 2 kHz instead (emulator and cyclictest alike).
``--quick``: 3 s per measurement, one round (about 15 s).

Usage: ``python benchmarks/realtime_jitter.py [--duration 20] [--dut reference|bench]
[--dut-wait deadline|select|poll] [--repeat 1] [--period-us 1000] [--quick]``.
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

from host import cpu_probe_s  # benchmarks/ is sys.path[0] when a script there runs

HERE = Path(__file__).resolve().parent


def dut_argv(dut: str, wait: str) -> list[str] | str:
    """The DUT of a round: the reference PID firmware with one waiting strategy, or the answering-only
    bench DUT.  Either runs as a DUT process that the harness places (``hil.placement``)."""
    if dut == "bench":
        return [sys.executable, str(HERE / "bench_dut.py")]
    argv = [sys.executable, "-m", "dut_adapters.reference", "--controller", "pid"]
    return argv + {"select": ["--select-timeout-s", "0.0002"], "deadline": ["--select-timeout-s", "0.02"],
                   "poll": ["--poll"]}[wait]


def realtime_run(duration_s: float, record: bool, dut: str, wait: str, cpu: str, period_us: int = 1000) -> dict:
    """One realtime run through ``hil.run`` (the harness's placement of the emulator's loop and the DUT);
    returns the emulator's summary with the run's placement and host figures beside it."""
    import hil

    with tempfile.TemporaryDirectory(prefix="rt-jitter-") as tmp:
        res = hil.run("table1-1", dut=dut_argv(dut, wait), mode="realtime", duration_s=duration_s, record=record,
                      period_s=period_us * 1e-6, cpu=cpu, command_timeout_periods=100000, heartbeat_timeout_s=5.0,
                      startup_timeout_s=120.0, out=tmp)
        s = json.loads((Path(res.run_dir) / "emulator.json").read_text())
        if not s.get("ok"):
            raise RuntimeError(f"realtime run failed: {res.reason}")
        s["placement"] = res.timing.get("dut_placement")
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
            "cmd_p50": t["command_latency_us"]["p50"], "cmd_p99": t["command_latency_us"]["p99"],
            "host_misses": (t.get("host") or {}).get("host_misses", 0)}


def _median(rows: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds per measurement (default 20)")
    ap.add_argument("--dut", choices=("reference", "bench"), default="reference",
                    help="the reference PID firmware (default) or the answering-only bench DUT")
    ap.add_argument("--dut-wait", choices=("deadline", "select", "poll"), default="deadline",
                    help="reference DUT: block until a frame or its next heartbeat (default), wake every 0.2 ms, "
                         "or spin")
    ap.add_argument("--repeat", type=int, default=1, help="rounds; the table shows medians")
    ap.add_argument("--period-us", type=int, default=1000, help="tick period, us (default 1000 = 1 kHz)")
    ap.add_argument("--quick", action="store_true", help="3 s per measurement, one round")
    args = ap.parse_args(argv)
    if args.quick:
        args.duration = min(args.duration, 3.0)
        args.repeat = 1
    cpu = sorted(os.sched_getaffinity(0))[-1]

    rounds: dict[str, list[dict]] = {"record": [], "no_record": [], "cyclictest": []}
    host: list[dict] = []
    measures = placement = None
    ct_cmd = None
    for _ in range(args.repeat):
        here = {}
        for record, tag in ((True, "record"), (False, "no_record")):
            here[f"load_{tag}"], here[f"probe_{tag}"] = os.getloadavg()[0], cpu_probe_s(repeat=1)
            run = realtime_run(args.duration, record, args.dut, args.dut_wait, str(cpu), args.period_us)
            measures = measures or run["timing"]["realtime_measures"]
            placement = placement or run.get("placement")
            rounds[tag].append(_figures(run))
        here["load_ct"], here["probe_ct"] = os.getloadavg()[0], cpu_probe_s(repeat=1)
        ct = cyclictest(args.duration, cpu, args.period_us)
        if ct is not None:
            rounds["cyclictest"].append({**{k: ct[k] for k in ("p50", "p99", "p99_9", "max", "overruns")},
                                         "missed": "-", "cmd_p50": None, "cmd_p99": None, "host_misses": 0})
            ct_cmd = ct["cmd"]
        host.append(here)

    dut_name = (f"reference pid, waiting: {args.dut_wait}" if args.dut == "reference"
                else "benchmarks/bench_dut.py")
    print(f"realtime, period {args.period_us} us, {args.duration:g} s each, emulator loop on CPU {cpu}, DUT: "
          f"{dut_name}, median of {args.repeat}")
    print(f"emulator real-time measures applied: {measures['applied']}; skipped: {measures['skipped']}")
    print(f"DUT placement (hil.placement): {placement}")
    print(f"{'':<22}{'p50_us':>9}{'p99_us':>9}{'p99.9_us':>9}{'max_us':>9}{'overruns':>10}{'missed':>8}"
          f"{'host_missed':>12}")
    med = {}
    for tag, label in (("record", "emulator record on"), ("no_record", "emulator record off")):
        med[tag] = m = _median(rounds[tag])
        print(_row(label, m, int(m["overruns"]), int(m["missed"])) + f"{int(m['host_misses']):>12}")
    if not rounds["cyclictest"]:
        print("cyclictest: NOT INSTALLED (apt-get install -y rt-tests); no machine baseline measured")
    else:
        ct_rows = [{k: v for k, v in r.items() if k not in ("missed", "cmd_p50", "cmd_p99", "host_misses")}
                   for r in rounds["cyclictest"]]
        med["cyclictest"] = m = _median(ct_rows)
        print(_row("cyclictest", m, int(m["overruns"]), "-"))
        print(f"cyclictest command: {ct_cmd}")
    for tag in ("record", "no_record"):
        m = med[tag]
        print(f"lateness_p99_us_{tag}: {m['p99']:.1f}  p99_9: {m['p99_9']:.1f}  max: {m['max']:.1f}  "
              f"overruns_{tag}: {int(m['overruns'])}")
        print(f"command_latency_p50_us_{tag}: {m['cmd_p50']:.1f}  p99: {m['cmd_p99']:.1f}  missed: {int(m['missed'])}"
              f"  of them the host's: {int(m['host_misses'])}")
    if "cyclictest" in med:
        m = med["cyclictest"]
        print("  ".join(f"cyclictest_{k}_us: {m[k]:.1f}" for k in ("p50", "p99", "p99_9", "max")))
    print("\nper round, side by side, each with the load (1 min) and the CPU probe (2M additions, s) taken just "
          "before it:")
    print(f"{'round':>5}{'load':>6}{'probe':>7}{'rec_p99':>9}{'rec_over':>9}{'rec_miss':>9}{'load':>6}{'probe':>7}"
          f"{'norec_p99':>10}{'norec_over':>11}{'load':>6}{'probe':>7}{'ct_p99':>8}{'ct_over':>8}  target (rec on)")
    for i in range(args.repeat):
        r, nr, h = rounds["record"][i], rounds["no_record"][i], host[i]
        ct = rounds["cyclictest"][i] if rounds["cyclictest"] else None
        if ct is None:
            ct_cols, verdict = f"{'-':>8}{'-':>8}", "no cyclictest: not judged"
        else:
            ct_cols = f"{ct['p99']:>8.1f}{ct['overruns']:>8}"
            over_ok = ct["overruns"] > 1 or r["overruns"] == 0
            verdict = "met" if over_ok and r["p99"] <= ct["p99"] else (
                "MISSED: " + ", ".join(x for x, bad in (("overruns", not over_ok), ("p99", r["p99"] > ct["p99"]))
                                       if bad))
        print(f"{i + 1:>5}{h['load_record']:>6.1f}{h['probe_record']:>7.3f}{r['p99']:>9.1f}{r['overruns']:>9}"
              f"{r['missed']:>9}{h['load_no_record']:>6.1f}{h['probe_no_record']:>7.3f}{nr['p99']:>10.1f}"
              f"{nr['overruns']:>11}{h['load_ct']:>6.1f}{h['probe_ct']:>7.3f}{ct_cols}  {verdict}")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
