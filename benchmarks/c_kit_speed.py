"""Lockstep speed of the DUT routes on table1-1: the C kit, the shared-library host, the Python reference DUT.

Runs ``hil run --condition table1-1`` (recording off) with each DUT in turn, ``--repeat``
rounds interleaved so that a change in the machine's load hits all of them alike, and
prints per DUT: the run's realtime factor, the DUT's own step cost (ForceSetpoint in to
DutCommand out, from its report) and the plant's command latency.  Printed, never asserted.

    python benchmarks/c_kit_speed.py [--repeat 3] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from dut_adapters.c import build
from dut_adapters.runtime.options import RuntimeOptions
from dut_adapters.launch.sharedlib import sharedlib_argv
from hil.cli import main as hil_main


def _run(out: Path, dut_args: list[str]) -> dict:
    before = set(out.iterdir()) if out.exists() else set()
    code = hil_main(["run", "--condition", "table1-1", "--out", str(out), "-q", "--no-record", *dut_args])
    (run_dir,) = set(out.iterdir()) - before
    result = json.loads((run_dir / "result.json").read_text())
    report = json.loads((run_dir / "dut" / "dut_report.json").read_text())
    emulator = json.loads((run_dir / "emulator.json").read_text())
    return {"code": code, "realtime_factor": emulator.get("realtime_factor"),
            "step_cost_us": report.get("timing", {}).get("step_cost_us", {}),
            "latency_us": (emulator.get("timing") or {}).get("command_latency_us") or {},
            "max_force_error_N": next((m["value"] for m in result.get("measurements") or []
                                       if m.get("name") == "max_force_error_N"), None)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=None, help="where the builds and runs go (default: a temporary directory)")
    args = parser.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="c-kit-speed-"))
    kit = build(out / "build")
    duts = {
        "C kit (select)": ["--dut-cmd", str(kit.executable)],
        "C kit (--poll)": ["--dut-cmd", str(kit.executable), "--poll"],
        ".so in the Python host (--poll)": ["--dut-cmd", *sharedlib_argv(kit.shared_library, (), RuntimeOptions(poll=True))],
        "Python reference PID (--poll)": ["--controller", "pid"],
    }
    rows: dict[str, list[dict]] = {name: [] for name in duts}
    for r in range(args.repeat):
        for name, dut_args in duts.items():
            load = os.getloadavg()[0]
            res = _run(out / "runs", dut_args)
            res["load"] = load
            rows[name].append(res)
            print(f"round {r + 1} {name:34s} load {load:4.1f}  x{res['realtime_factor']:.2f}  step cost p50 "
                  f"{res['step_cost_us'].get('p50', float('nan')):7.1f} us p99 {res['step_cost_us'].get('p99', float('nan')):8.1f} us"
                  f"  latency p50 {res['latency_us'].get('p50', float('nan')):7.1f} us  max error "
                  f"{res['max_force_error_N']:.2f} N", flush=True)
    print("\nmedians over the rounds:")
    for name, results in rows.items():
        med = lambda key, sub=None: statistics.median(  # noqa: E731
            (x[key][sub] if sub else x[key]) for x in results if (x[key][sub] if sub else x[key]) is not None)
        print(f"  {name:34s} x{med('realtime_factor'):.2f} real time, step cost p50 {med('step_cost_us', 'p50'):.1f} us "
              f"p99 {med('step_cost_us', 'p99'):.1f} us, command latency p50 {med('latency_us', 'p50'):.1f} us, "
              f"load {statistics.median(x['load'] for x in results):.1f}")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
