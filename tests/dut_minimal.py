"""A minimal DUT written only against docs/dut.md (no dut_adapters import): used by ``--dut-cmd`` tests.

It stands on the protocol layer of the kernel (DBC codec + bus factory), as a
Python DUT outside this project would: heartbeat every 20 ms, answer every
ForceSetpoint with a proportional force law on the pump drive, exit 0 on
PlantStatus finished/safe_stop or SIGTERM, report counts to $HIL_DUT_REPORT.
"""

import json
import os
import signal
import sys
import time

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import Protocol

A1, A2 = 1.2566e-3, 7.658e-4  # m^2
P_GAIN_MV_PER_PA, P_OFFSET_MV = float(os.environ.get("DUT_P_GAIN", "4e-4")), float(os.environ.get("DUT_P_OFFSET", "0"))
KP_V_PER_N = 2e-3


def main() -> int:
    proto = Protocol(os.environ.get("HIL_DBC") or None)
    ep = BusEndpoint(BusConfig.from_env(), "dut-minimal")
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append("sigterm"))
    received = {}
    sent = {"DutCommand": 0, "DutHeartbeat": 0}
    analog = None
    state = 0
    counter = hb = 0
    t0 = time.monotonic()
    next_hb = 0.0
    while not stop:
        now = time.monotonic()
        if now >= next_hb:
            ep.send(proto.can_message("DutHeartbeat", {"State": state, "FaultCode": 0,
                                                       "Uptime": int((now - t0) * 1000)}, hb))
            hb += 1
            sent["DutHeartbeat"] += 1
            next_hb = now + 0.02
        if not ep.wait_readable(0.0002):
            continue
        for msg in ep.poll():
            d = proto.decode(msg)
            received[d.name or d.status] = received.get(d.name or d.status, 0) + 1
            if d.status != "ok":
                continue
            if d.name == "PlantStatus":
                state = max(state, 1)
                if d.signals["State"] in (2, 3):
                    stop.append("plant_state")
            elif d.name == "PlantAnalog":
                analog = d.signals
            elif d.name == "ForceSetpoint":
                state = 2
                drive = 0.0
                if analog is not None:
                    p1 = (analog["P1Voltage"] - P_OFFSET_MV) / P_GAIN_MV_PER_PA
                    p2 = (analog["P2Voltage"] - P_OFFSET_MV) / P_GAIN_MV_PER_PA
                    drive = max(-10.0, min(10.0, KP_V_PER_N * (d.signals["ForceRef"] - (A1 * p1 - A2 * p2))))
                ep.send(proto.can_message("DutCommand", {"StepEcho": int(d.signals["Step"]) % 1024,
                                                         "DriveCmd": round(drive * 500) * 2,
                                                         "Valve1Cmd": 0, "Valve2Cmd": 0}, counter))
                counter += 1
                sent["DutCommand"] += 1
    ep.close()
    report = {"format": "hil.dut_report/1", "name": "dut_minimal", "pid": os.getpid(), "exit_reason": stop[0],
              "frames": {"sent": sum(sent.values()), "received": sum(received.values()),
                         "by_message": {**{k: {"received": v} for k, v in received.items()},
                                        **{k: {"sent": v} for k, v in sent.items()}}}}
    with open(os.environ["HIL_DUT_REPORT"], "w") as fh:
        json.dump(report, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
