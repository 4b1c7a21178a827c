"""A tiny DUT for the emulator's tests: speaks the run protocol, nothing more.

Bus from the ``HIL_CAN_*`` environment.  Heartbeat every 20 ms (init, then
ready once a PlantStatus was heard, running once steps arrive); on each
ForceSetpoint answers with a DutCommand whose StepEcho is the step mod 1024.
Commands: constant (``--drive/--valve1/--valve2`` V) or, with ``--kp``,
a P force loop on the drive (force estimated from the pressure voltages with
``--p-gain-mV-per-Pa``/``--p-offset-mV`` and the areas ``--a1/--a2``).

``--silent-after N``: stop answering (but keep the heartbeat) from step N on.
``--heartbeat-stop-after N``: stop the heartbeat (but keep answering) from step N on.
``--no-ready``: never leave state init.  ``--fault-at N``: report state fault
from step N.  ``--report FILE``: on exit write JSON frame counts
(received/lost/... per message, sent per message) and the steps answered.
Exits 0 on PlantStatus finished or safe_stop, or on SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import default_protocol
from hil_shared.protocol.e2e import CounterMonitor, FrameStats


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drive", type=float, default=0.0)
    ap.add_argument("--valve1", type=float, default=0.0)
    ap.add_argument("--valve2", type=float, default=0.0)
    ap.add_argument("--kp", type=float, default=None, help="V per N of force error on the drive")
    ap.add_argument("--p-gain-mV-per-Pa", type=float, default=0.0004)
    ap.add_argument("--p-offset-mV", type=float, default=0.0)
    ap.add_argument("--a1", type=float, default=4.909e-4)
    ap.add_argument("--a2", type=float, default=3.369e-4)
    ap.add_argument("--silent-after", type=int, default=None)
    ap.add_argument("--fault-at", type=int, default=None)
    ap.add_argument("--heartbeat-stop-after", type=int, default=None, help="no heartbeat once N steps answered")
    ap.add_argument("--no-ready", action="store_true")
    ap.add_argument("--report", default=None)
    ap.add_argument("--max-wall-s", type=float, default=120.0)
    args = ap.parse_args()

    stop = {"flag": False}

    def on_term(signum, frame):
        stop["flag"] = True
    signal.signal(signal.SIGTERM, on_term)

    proto = default_protocol()
    ep = BusEndpoint(BusConfig.from_env(), "dut")
    rx = {name: FrameStats() for name in proto.names}
    other = FrameStats()
    counters = {name: CounterMonitor() for name in proto.names}
    sent = {"DutCommand": 0, "DutHeartbeat": 0}
    state = 0  # init
    fault = 0
    hb_counter = 0
    cmd_counter = 0
    last_hb = 0.0
    answered = 0
    first_step = last_step = None
    analog = None
    end_state = None
    t_start = time.monotonic()
    while not stop["flag"] and time.monotonic() - t_start < args.max_wall_s:
        now = time.monotonic()
        hb_on = args.heartbeat_stop_after is None or answered < args.heartbeat_stop_after
        if hb_on and now - last_hb >= 0.02:
            ep.send(proto.can_message("DutHeartbeat", {"State": state, "FaultCode": fault,
                                                       "Uptime": int((now - t_start) * 1000)}, hb_counter))
            hb_counter = (hb_counter + 1) & 15
            sent["DutHeartbeat"] += 1
            last_hb = now
        msg = ep.recv(0.005)
        if msg is None:
            continue
        d = proto.decode(msg)
        st = rx.get(d.name, other) if d.name else other
        st.count(d.status)
        if d.status != "ok":
            continue
        gap = counters[d.name].check(d.counter) if d.name != "PlantStatus" else 0
        if gap > 0:
            st.lost += gap
        elif gap < 0:
            st.repeated += 1
        sig = d.signals
        if d.name == "PlantStatus":
            if sig["State"] in (2, 3):  # safe_stop, finished
                end_state = int(sig["State"])
                break
            if state == 0 and not args.no_ready:
                state = 1
        elif d.name == "PlantAnalog":
            analog = sig
        elif d.name == "ForceSetpoint":
            step = int(sig["Step"])
            if state in (0, 1) and not args.no_ready:
                state = 2
            if args.fault_at is not None and answered >= args.fault_at:
                state, fault = 3, 6
            if args.silent_after is not None and answered >= args.silent_after:
                continue
            drive = args.drive
            if args.kp is not None and analog is not None:
                p1 = (analog["P1Voltage"] - args.p_offset_mV) / args.p_gain_mV_per_Pa
                p2 = (analog["P2Voltage"] - args.p_offset_mV) / args.p_gain_mV_per_Pa
                force = args.a1 * p1 - args.a2 * p2
                drive = max(-10.0, min(10.0, args.kp * (sig["ForceRef"] - force)))
            ep.send(proto.can_message("DutCommand", {
                "StepEcho": step & 1023, "DriveCmd": round(drive * 1000.0 / 2) * 2,
                "Valve1Cmd": round(args.valve1 * 500.0) * 2, "Valve2Cmd": round(args.valve2 * 500.0) * 2,
            }, cmd_counter))
            cmd_counter = (cmd_counter + 1) & 15
            sent["DutCommand"] += 1
            answered += 1
            if first_step is None:
                first_step = step
            last_step = step
    ep.close()
    if args.report:
        with open(args.report, "w") as f:
            json.dump({"received": {k: v.as_dict() for k, v in rx.items()}, "other": other.as_dict(),
                       "sent": sent, "answered": answered, "first_step": first_step, "last_step": last_step,
                       "end_state": end_state, "terminated": stop["flag"]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
