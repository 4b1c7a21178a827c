"""How long a reference DUT process takes to start, and which imports cost it (a measurement, not a test).

    python benchmarks/dut_startup.py [--repeat 7] [--controller pid] [--quick]

Starts ``python -c`` processes that do what the reference DUT does before its
first frame: import the runtime and the reference firmware and build the
firmware (controller, filters, calibration).  Prints the median wall time of

* ``dut_startup_s``: as the code is now;
* ``dut_startup_with_scipy_signal_s``: the same with ``import scipy.signal``
  first, i.e. what start-up cost while the DUT imported scipy (the Butterworth
  design and the linear models, before they were made lazy / scipy-free);

back to back, one after the other per round (so the load hits both alike), and
the ten costliest top-level imports of one ``python -X importtime`` start.
``--quick``: 3 rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

BUILD = ("from dut_adapters.runtime.node import DutNode\n"
         "from dut_adapters.reference.firmware import ReferenceFirmware\n"
         "from dut_adapters.reference.options import ReferenceOptions\n"
         "ReferenceFirmware(ReferenceOptions(controller={controller!r}), 1e-3)\n")


def _wall(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - t0


def top_imports(code: str, n: int = 10) -> list[tuple[float, str]]:
    """The ``n`` costliest imports (cumulative, s) of one start, any depth, without their parents' double count."""
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", code], check=True, capture_output=True,
                         text=True).stderr
    rows = []
    for line in err.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cum, name = line.split("|")
        if not cum.strip().isdigit():
            continue
        depth = (len(name) - len(name.lstrip())) // 2
        if depth <= 1:  # top level (depth 0 after the leading space)
            rows.append((int(cum) * 1e-6, name.strip()))
    return sorted(rows, reverse=True)[:n]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--quick", action="store_true", help="3 rounds")
    args = ap.parse_args(argv)
    repeat = 3 if args.quick else args.repeat
    code = BUILD.format(controller=args.controller)
    _wall(code)  # warm the page cache and the bytecode caches
    now, before = [], []
    for _ in range(repeat):
        now.append(_wall(code))
        before.append(_wall("import scipy.signal\n" + code))
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"reference DUT start-up (imports + firmware build), controller {args.controller}, median of {repeat}, "
          f"load average {load}")
    for cost, name in top_imports(code):
        print(f"  import {name}: {cost:.3f} s")
    print(f"dut_startup_with_scipy_signal_s: {statistics.median(before):.3f}")
    print(f"dut_startup_s: {statistics.median(now):.3f}")
    return 0


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
