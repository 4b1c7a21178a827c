"""What the recording calls cost the emulator's 1 kHz loop (printed, not asserted).

Usage: python benchmarks/recording_hot_path.py [SECONDS]

Runs a 1 kHz sleep-paced loop that does ~150 us of Python work per tick, once
without and once with a RunRecorder taking the per-tick calls of a real run
(tick, 4 frames, 97 float64 truth values as one array,
sensors and set-points, command) and prints the per-tick cost of the recording
calls - with the emulator's one ``sample()`` call per step and, for comparison,
with the separate ``truth()``/``sensors()``/``setpoint()`` calls - and the
lateness percentiles of the loops.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from plant_emulator.recording import RunRecorder

NAMES = tuple(f"s{i}_m" for i in range(96)) + ("force_N",)


def loop(seconds: float, rec: RunRecorder | None, one_call: bool = True) -> tuple[np.ndarray, np.ndarray]:
    n = int(seconds * 1000)
    late = np.zeros(n)
    cost = np.zeros(n)
    vals = np.linspace(0, 1, len(NAMES))  # float64, one frombytes
    t0 = time.perf_counter_ns()
    for k in range(n):
        planned = t0 + k * 1_000_000
        while (now := time.perf_counter_ns()) < planned:
            time.sleep(max(0.0, (planned - now) * 1e-9 - 1e-4))
        late[k] = (now - planned) * 1e-3
        x = 0.0
        for i in range(3000):  # ~150 us of model work
            x += i * 1e-9
        c0 = time.perf_counter_ns()
        if rec is not None:
            t_s = k * 1e-3
            rec.tick(k, planned - t0, now - t0, now - planned, False)
            for fid in (0x110, 0x111, 0x112):
                rec.frame(now - t0, "tx", fid, False, 8, bytearray(8), "Sensors", None)
            if one_call and hasattr(rec, "sample"):
                rec.sample(k, t_s, vals, 1.0, 2.0, 3.0, 4.0, 5.0, 1.0, 2.0)
            else:
                rec.truth(k, t_s, vals)
                rec.sensors(k, t_s, 1.0, 2.0, 3.0, 4.0, 5.0)
                rec.setpoint(k, t_s, 1.0, 2.0)
            rec.frame(now - t0, "rx", 0x200, False, 8, bytearray(8), "Command", None)
            rec.command(k, t_s, 1.0, 2.0, 3.0, k, 100.0)
        cost[k] = (time.perf_counter_ns() - c0) * 1e-3
    return late, cost


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
    import os

    late0, _ = loop(seconds, None)
    pct = (50, 99, 99.9, 100)
    print(f"load_average_1min: {os.getloadavg()[0]:.2f}")
    print("lateness without recorder (us):", [round(float(np.percentile(late0, p)), 1) for p in pct])
    for one_call in (True, False):
        with tempfile.TemporaryDirectory() as d:
            with RunRecorder(Path(d) / "r.mcap", {"mode": "realtime"}, NAMES, frame_signals="dbc") as rec:
                late1, cost = loop(seconds, rec, one_call)
            size = (Path(d) / "r.mcap").stat().st_size
        how = "sample()" if one_call and hasattr(rec, "sample") else "truth()+sensors()+setpoint()"
        print(f"recording calls per tick, {how}: p50 {np.percentile(cost, 50):.1f} us, "
              f"p99 {np.percentile(cost, 99):.1f} us, max {cost.max():.1f} us")
        print(f"lateness with recorder, {how} (us):", [round(float(np.percentile(late1, p)), 1) for p in pct])
        print(f"file: {size / seconds / 1e3:.0f} kB per second of run")


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
