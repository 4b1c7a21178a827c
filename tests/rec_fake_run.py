"""Helper for tests/test_recording.py: record a fake 1 kHz run until killed.

Usage: python rec_fake_run.py OUT.mcap [N_STEPS]

Every step k records truth/sensors/setpoint/command/tick and two frames whose
values are simple functions of k (see ``expected_truth``), paced at 1 kHz on
the wall clock like the real-time emulator.  Every 10 steps it prints the last
recorded step to stdout (flushed), so a test that kills it with SIGKILL knows
how far the run got.  Its first line is ``writer PID`` (the recorder's
writer process), so a test can kill that too.
"""

from __future__ import annotations

import sys
import time

from plant_emulator.recording import RunRecorder

TRUTH_NAMES = ("force_N", "p1_Pa", "p2_Pa", "x_p_m", "x_L_m")
PERIOD_S = 1e-3


def expected_truth(k: int) -> tuple[float, ...]:
    """The truth values the fake run records at step k."""
    return (0.5 * k, 5e5 + k, 5e5 - k, 1e-6 * k, -1e-6 * k)


def main() -> None:
    out = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 60_000
    with RunRecorder(out, {"condition": "fake", "period_s": PERIOD_S}, TRUTH_NAMES) as rec:
        print(f"writer {rec.writer_pid}", flush=True)
        t0 = time.perf_counter_ns()
        for k in range(n):
            planned = t0 + int(k * PERIOD_S * 1e9)
            while (now := time.perf_counter_ns()) < planned:
                time.sleep(max(0.0, (planned - now) * 1e-9 - 2e-4))
            t_s = k * PERIOD_S
            rec.tick(k, planned - t0, now - t0, now - planned, False)
            rec.frame(now - t0, "tx", 0x110, False, 8, k.to_bytes(8, "little"), "Sensors", {"step": k})
            rec.truth(k, t_s, expected_truth(k))
            rec.sensors(k, t_s, 1000.0 + k, 2000.0, 500.0, 2500.0, 0.1 * k)
            rec.setpoint(k, t_s, 1000.0, 0.0)
            rec.command(k, t_s, 0.001 * k, 0.0, 0.0, k, 250.0)
            rec.frame(now - t0 + 1000, "rx", 0x200, False, 8, bytes(8), "Command", None)
            if k % 10 == 0:
                print(k, flush=True)


if __name__ == "__main__":
    main()
