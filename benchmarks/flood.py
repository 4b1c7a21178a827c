"""The emulator's realtime tick while another process floods the bus.

Runs the emulator in realtime mode against the reference DUT (PID) for
``--duration`` seconds on a fresh udp_multicast bus, while a third process
(this file with ``--flooder``) sends frames on the same bus as fast as it can:
stale DutCommands, unknown ids, extended ids and garbage with a DutCommand id
(bad CRC).  Prints::

    flood_frames_per_s: X     (what the flooder managed to send)
    ticks_late_p99_us: Y      (emulator tick lateness, p99)
    overruns: Z               (ticks more than one period late)

plus what the emulator counted and ignored (stale, unknown_id, extended_id,
corrupt), missed commands and the run's verdict.

Usage: ``python benchmarks/flood.py [--duration 10] [--rate 0 (= as fast as possible)]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def flooder(duration_s: float, rate_per_s: float) -> int:
    import can

    from hil_shared.bus import BusConfig, BusEndpoint
    from hil_shared.protocol.codec import default_protocol

    proto = default_protocol()
    ep = BusEndpoint(BusConfig.from_env(), "flooder")
    frames = [
        proto.can_message("DutCommand", {"StepEcho": 1000, "DriveCmd": 0, "Valve1Cmd": 0, "Valve2Cmd": 0}, 0),
        can.Message(arbitration_id=0x3AB, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True),
        can.Message(arbitration_id=0x100, data=bytes([0x55] * 8), is_extended_id=False),
    ]
    sent = 0
    t0 = time.perf_counter()
    end = t0 + duration_s
    gap = 1.0 / rate_per_s if rate_per_s > 0 else 0.0
    nxt = t0
    while True:
        now = time.perf_counter()
        if now >= end:
            break
        if gap:
            if now < nxt:
                time.sleep(min(nxt - now, 0.001))
                continue
            nxt += gap
        if ep.send(frames[sent & 3]):
            sent += 1
    elapsed = time.perf_counter() - t0
    ep.close()
    print(json.dumps({"sent": sent, "elapsed_s": elapsed}), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="realtime run length, s")
    ap.add_argument("--rate", type=float, default=0.0, help="flood frames per second (0 = as fast as possible)")
    ap.add_argument("--flooder", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.flooder:
        return flooder(args.duration, args.rate)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from host import print_host

    print_host("start")

    import hil
    from hil_shared.bus import BusConfig
    from hil_shared.conditions import get_condition

    bus = BusConfig().resolved()
    env = dict(os.environ)
    env.update(bus.to_env())
    cond = get_condition("table1-1").with_overrides(duration_s=args.duration, settle_s=min(1.0, args.duration / 2))
    with tempfile.TemporaryDirectory(prefix="flood-") as tmp:
        # the flooder starts at once and floods for start-up + the whole run
        fl = subprocess.Popen([sys.executable, __file__, "--flooder", "--duration", str(args.duration + 4.0),
                               "--rate", str(args.rate)], env=env, stdout=subprocess.PIPE, text=True)
        try:
            r = hil.run(cond, dut="pid", mode="realtime", bus=bus, out=tmp, record=False,
                        command_timeout_periods=100_000, heartbeat_timeout_s=5.0).to_json()
        finally:
            out, _ = fl.communicate(timeout=args.duration + 60)
    fstats = json.loads(out.strip().splitlines()[-1])
    t = r["timing"]
    lat = t["lateness_us"] or {}
    plant = r["frames"]["plant"] or {}
    cmd = (r["frames"]["plant_per_message"] or {}).get("DutCommand", {})
    print(f"flood_frames_per_s: {fstats['sent'] / fstats['elapsed_s']:.0f}")
    print(f"ticks_late_p99_us: {lat.get('p99')}")
    print(f"overruns: {t['overruns']}")
    print(f"ticks_late_p50_us: {lat.get('p50')}  p99_9: {lat.get('p99_9')}  max: {lat.get('max')}")
    print(f"missed_commands: {t['missed_commands']}  steps_done: {r['steps']['done']} / {r['steps']['planned']}")
    print(f"emulator_received: {plant.get('received')}  stale_commands: {cmd.get('stale')}  "
          f"corrupt: {plant.get('corrupt')}  unknown_id: {plant.get('unknown_id')}  "
          f"extended_id: {plant.get('extended_id')}  kernel_rx_drops: {plant.get('kernel_rx_drops')}")
    print(f"run_outcome: {r['outcome']}  reason: {r['reason']}")
    print_host("end")
    return 0 if r["outcome"] != "error" else 1


if __name__ == "__main__":
    sys.exit(main())
