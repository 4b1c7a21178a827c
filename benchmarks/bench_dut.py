"""A minimal DUT for benchmarks: answers every step with zero commands, as fast as it can.

Bus from the ``HIL_CAN_*`` environment.  Heartbeat every 20 ms (ready at once
once a PlantStatus is heard, running once steps arrive); every ForceSetpoint
is answered with DutCommand(StepEcho = step mod 1024, all commands 0 V).
With ``--spin`` it polls the socket busily (no ``select`` wake-up latency;
burns one core), otherwise it blocks in ``select`` between frames.
It decodes only what it must (the ForceSetpoint and PlantStatus frames);
this measures the emulator and the bus, not a controller.  Exits on
PlantStatus finished/safe_stop or SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import default_protocol


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spin", action="store_true", help="poll the socket busily instead of blocking")
    ap.add_argument("--max-wall-s", type=float, default=600.0)
    args = ap.parse_args()
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *a: stop.__setitem__("flag", True))

    proto = default_protocol()
    ep = BusEndpoint(BusConfig.from_env(), "bench-dut")
    id_fs = proto.frame_id("ForceSetpoint")
    id_status = proto.frame_id("PlantStatus")
    state, hb_counter, cmd_counter = 0, 0, 0
    next_hb = 0.0
    t_start = time.monotonic()
    timeout = 0.0 if args.spin else 0.005
    recv, send, decode, make = ep.recv, ep.send, proto.decode, proto.can_message
    while not stop["flag"]:
        msg = recv(timeout)
        now = time.monotonic()
        if now >= next_hb:
            send(make("DutHeartbeat", {"State": state, "FaultCode": 0, "Uptime": int((now - t_start) * 1e3)},
                      hb_counter))
            hb_counter = (hb_counter + 1) & 15
            next_hb = now + 0.02
            if now - t_start > args.max_wall_s:
                break
        if msg is None:
            continue
        aid = msg.arbitration_id
        if aid == id_fs:
            d = decode(msg)
            if d.status != "ok":
                continue
            state = 2
            send(make("DutCommand", {"StepEcho": int(d.signals["Step"]) & 1023, "DriveCmd": 0, "Valve1Cmd": 0,
                                     "Valve2Cmd": 0}, cmd_counter))
            cmd_counter = (cmd_counter + 1) & 15
        elif aid == id_status:
            d = decode(msg)
            if d.status != "ok":
                continue
            if d.signals["State"] in (2, 3):
                break
            if state == 0:
                state = 1
    ep.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
