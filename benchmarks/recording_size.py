"""What the recording costs: file size, caller's per-step cost, writer CPU, close time (printed, not asserted).

Usage::

    python benchmarks/recording_size.py [--seconds S] [--lockstep-speed X]

Drives a :class:`hil_shared.recording.RunRecorder` with the calls of a lockstep run of
the reference emulator: per step one tick, the three plant frames and the DUT's
command frame (real payloads from the project DBC), the true plant values of
the real model (``plant_emulator.model.plant.Plant`` stepped with a sine drive,
so the truth columns are as hard to compress as a real run's), sensors,
set-points and the applied command; a status frame every 20 steps.  The calls
are paced at ``X`` times real time (default 10, what lockstep runs reach) so the
writer works beside the caller as it does in a run.

Prints, one ``name: value`` per line: bytes per simulated second, the
extrapolation to the 42-run paper campaign (254 s simulated), the caller's cost
of the recording calls per step (median, p99), the writer's CPU time per
simulated second, and the wall time ``close()`` took.  To compare with another
checkout, run it with ``PYTHONPATH=/path/to/other/checkout`` (recorders without
``sample()`` get the three separate calls).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from hil_shared.protocol.codec import default_protocol
from hil_shared.recording import read_recording
from plant_emulator.recording import RunRecorder

PAPER_CAMPAIGN_SIMULATED_S = 254.0  # 42 runs (issue 22)


def plant_truth(n: int, period_s: float = 1e-3):
    """``n`` truth vectors of the real plant model driven by a 0.5 Hz sine, and their names."""
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant

    plant = Plant(load_plant_params(None, None), period_s, 0)
    plant.reset(x_L0_m=0.0)
    out = np.empty((n, len(plant.TRUTH_NAMES) - 1))
    for k in range(n):
        plant.step(2.0 * math.sin(2 * math.pi * 0.5 * k * period_s), 0.0, 0.0, 0.0)
        out[k] = plant.truth_vector()[1:]
    return tuple(plant.TRUTH_NAMES[1:]), out


def run(seconds: float, speed: float, out: Path, profile: str = "full") -> dict:
    period = 1e-3
    n = int(seconds / period)
    names, truth = plant_truth(n, period)
    extra = {}
    if profile != "full":  # what the emulator records with this profile (plant_emulator.model.plant.recorded_truth)
        from plant_emulator.model.plant import recorded_truth

        names, index = recorded_truth(profile)
        truth = np.ascontiguousarray(truth[:, index - 1])  # truth rows start after t_s
        extra["truth_type"] = "float32"
        extra["indexed"] = False  # plant_emulator.session: a lean recording has no MCAP indexes
    proto = default_protocol()
    ids = {m: proto.message(m).frame_id for m in ("PlantAnalog", "PlantMotion", "ForceSetpoint", "DutCommand",
                                                  "PlantStatus")}
    rec = RunRecorder(out, {"mode": "lockstep", "period_s": period, "condition": "bench"}, names,
                      frame_signals="dbc", max_backlog=2000, **extra)
    has_sample = hasattr(rec, "sample")
    cost = np.empty(n)
    t0 = time.perf_counter_ns()
    step_ns = int(period * 1e9 / speed)
    for k in range(n):
        due = t0 + k * step_ns
        while time.perf_counter_ns() < due:  # the emulator and the DUT at work
            pass
        t_s = k * period
        f_ref = 1000.0 * math.sin(math.pi * t_s)
        frames = [(ids["PlantAnalog"], proto.encode("PlantAnalog", {"P1Voltage": 1000 + k % 300, "P2Voltage": 2000,
                                                                     "TankVoltage": 500}, k)),
                  (ids["PlantMotion"], proto.encode("PlantMotion", {"LoadPosVoltage": 2500, "MotorSpeed": 10.5,
                                                                     "Step": k % 65536}, k)),
                  (ids["ForceSetpoint"], proto.encode("ForceSetpoint", {"ForceRef": round(f_ref, 2),
                                                                         "Step": k % 65536}, k))]
        cmd = proto.encode("DutCommand", {"StepEcho": k % 1024, "DriveCmd": 100, "Valve1Cmd": 0, "Valve2Cmd": 0}, k)
        tv = truth[k]
        c0 = time.perf_counter_ns()
        wall = c0 - t0
        rec.tick(k, k * 1_000_000, wall, 0, False)
        for fid, data in frames:
            rec.frame(wall, "tx", fid, False, 8, data, None, None, "ok")
        if has_sample:
            rec.sample(k, t_s, tv, 1000.0 + k % 300, 2000.0, 500.0, 2500.0, 10.5, f_ref, 0.0)
        else:
            rec.truth(k, t_s, tv)
            rec.sensors(k, t_s, 1000.0 + k % 300, 2000.0, 500.0, 2500.0, 10.5)
            rec.setpoint(k, t_s, f_ref, 0.0)
        rec.frame(wall + 50_000, "rx", ids["DutCommand"], False, 8, cmd, None, None, "ok")
        if k % 20 == 0:
            rec.frame(wall + 60_000, "tx", ids["PlantStatus"], False, 8,
                      proto.encode("PlantStatus", {"State": 2, "Reason": 0, "Step": k}, k), None, None, "ok")
        rec.command(k, t_s, 0.2, 0.0, 0.0, k, 150.0)
        cost[k] = (time.perf_counter_ns() - c0) * 1e-3
    steps_wall = (time.perf_counter_ns() - t0) * 1e-9
    c0 = time.perf_counter()
    rec.close({"ok": True})
    close_s = time.perf_counter() - c0
    stats = rec.stats
    size = out.stat().st_size
    r = read_recording(out)
    assert r.truth.n_rows == n and not r.truncated, "benchmark recording incomplete"
    writer_cpu = stats.get("writer_cpu_s")
    if writer_cpu is None:  # older recorders do not report it: the reaped child's CPU time
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        writer_cpu = ru.ru_utime + ru.ru_stime
    return {"steps": n, "size_bytes": size, "steps_wall_s": steps_wall, "close_s": close_s,
            "cost_us": cost, "writer_cpu_s": writer_cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds recorded (default 10)")
    ap.add_argument("--lockstep-speed", type=float, default=10.0, help="pace of the calls, x real time")
    ap.add_argument("--profile", default="full", choices=("full", "lean"), help="recording profile (default full)")
    args = ap.parse_args()
    import hil_shared.recording as impl

    with tempfile.TemporaryDirectory() as d:
        res = run(args.seconds, args.lockstep_speed, Path(d) / "recording.mcap", args.profile)
    per_s = res["size_bytes"] / args.seconds
    print(f"implementation: {Path(impl.__file__).parent} (schema_version {impl.SCHEMA_VERSION})")
    print(f"load_average_1min: {os.getloadavg()[0]:.2f}")
    print(f"simulated_s: {args.seconds:g}  (calls paced at {args.lockstep_speed:g}x real time; profile {args.profile})")
    print(f"recording_bytes_per_simulated_s: {per_s:.0f}")
    print(f"recording_bytes_per_step: {per_s / 1000:.0f}")
    print(f"paper_campaign_recordings_MB: {per_s * PAPER_CAMPAIGN_SIMULATED_S / 1e6:.1f}  "
          f"(x {PAPER_CAMPAIGN_SIMULATED_S:g} s simulated)")
    print(f"caller_cost_per_step_us: p50 {np.percentile(res['cost_us'], 50):.1f}, "
          f"p99 {np.percentile(res['cost_us'], 99):.1f}")
    print(f"writer_cpu_s_per_simulated_s: {res['writer_cpu_s'] / args.seconds:.3f}")
    print(f"close_s: {res['close_s']:.3f}  (after {res['steps_wall_s']:.2f} s of steps)")


if __name__ == "__main__":
    from host import run_with_host  # benchmarks/ is sys.path[0] when a script there runs

    sys.exit(run_with_host(main))
