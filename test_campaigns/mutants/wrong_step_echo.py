"""Mutant: ``StepEcho`` truncated to 8 bits (a protocol-layer bug).

What is broken: the DUT answers each ``ForceSetpoint`` with ``StepEcho = step mod
256`` where the DBC defines the low 10 bits (``step mod 1024``): the echo field
was packed as a byte.  The control law (the reference PID) and everything else
are right.  This DUT has its own protocol layer, written on python-can and the
DBC alone (``hil_shared.bus`` + ``hil_shared.protocol.codec``, as ``docs/dut.md`` describes),
not on the DUT runtime, because the runtime would set the echo correctly.
What a rig would show: the first 256 steps are answered, then every command
names a step the plant is not waiting for; a lockstep plant gets no answer and
safe-stops at step 256, a realtime plant holds the last command and stops a few
periods later, while the DUT's heartbeat says all is well.

``--echo-modulo 1024`` makes it a correct DUT (the control for this mutant).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

HEARTBEAT_PERIOD_S = 0.02


def command_mV(volts: float) -> int:
    """A command voltage as the DBC's DutCommand value: mV, 2 mV steps, within +-10 V."""
    mV = max(-10_000.0, min(10_000.0, volts * 1000.0 if volts == volts else 0.0))
    return int(round(mV / 2.0)) * 2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wrong_step_echo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--echo-modulo", type=int, default=256,
                        help="StepEcho = step mod this (the DBC's field holds mod 1024; default 256: the bug)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    from dut_adapters.reference.firmware import ReferenceFirmware
    from dut_adapters.reference.options import ReferenceOptions
    from dut_adapters.runtime.firmware import WireInputs
    from hil_shared.bus import BusConfig, BusEndpoint
    from hil_shared.protocol.codec import Protocol

    proto = Protocol(os.environ.get("HIL_DBC") or None)
    period_s = float(os.environ.get("HIL_PERIOD_S", "0.001"))
    firmware = ReferenceFirmware(ReferenceOptions(controller="pid"), period_s)
    states = proto.value_table("DutHeartbeat", "State")
    plant_states = {v: k for k, v in proto.value_table("PlantStatus", "State").items()}
    step_modulo = proto.modulo("ForceSetpoint", "Step")

    stop: list[str] = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append("sigterm"))
    signal.signal(signal.SIGINT, lambda *a: stop.append("sigint"))
    sent = {"DutCommand": 0, "DutHeartbeat": 0}
    received: dict[str, int] = {}
    analog = motion = None
    state = states["init"]
    counters = {"DutCommand": 0, "DutHeartbeat": 0}
    step = None
    t0 = time.monotonic()
    next_hb = t0

    def send(name: str, signals: dict) -> None:
        if ep.send(proto.can_message(name, signals, counters[name] % 16)):
            sent[name] += 1
        counters[name] += 1

    ep = BusEndpoint(BusConfig.from_env(), "dut-wrong-echo")
    try:
        while not stop:
            now = time.monotonic()
            if now >= next_hb:
                send("DutHeartbeat", {"State": state, "FaultCode": 0, "Uptime": int((now - t0) * 1000) & 0xFFFFFFFF})
                next_hb = max(next_hb + HEARTBEAT_PERIOD_S, now)
            if not ep.wait_readable(0.0002):
                continue
            for msg in ep.poll():
                d = proto.decode(msg)
                key = d.name or d.status
                received[key] = received.get(key, 0) + 1
                if d.status != "ok":
                    continue
                sig = d.signals
                if d.name == "PlantStatus":
                    state = max(state, states["ready"])
                    if plant_states.get(int(sig["State"])) in ("finished", "safe_stop"):
                        stop.append(f"plant_{plant_states[int(sig['State'])]}")
                elif d.name == "PlantAnalog":
                    analog = sig
                elif d.name == "PlantMotion":
                    motion = sig
                elif d.name == "ForceSetpoint":
                    state = states["running"]
                    step16 = int(sig["Step"])
                    step = step16 if step is None else step + (step16 - step) % step_modulo
                    drive = v1 = v2 = 0.0
                    if analog is not None and motion is not None:
                        w = WireInputs(step, step * period_s, sig["ForceRef"], analog["P1Voltage"],
                                       analog["P2Voltage"], analog["TankVoltage"], motion["LoadPosVoltage"],
                                       motion["MotorSpeed"])
                        drive, v1, v2 = firmware.step(w)
                    send("DutCommand", {"StepEcho": step % args.echo_modulo, "DriveCmd": command_mV(drive),
                                        "Valve1Cmd": command_mV(v1), "Valve2Cmd": command_mV(v2)})
        # one last heartbeat so the plant sees the final state
        send("DutHeartbeat", {"State": state, "FaultCode": 0, "Uptime": int((time.monotonic() - t0) * 1000)})
    finally:
        ep.close()
    report = {"format": "hil.dut_report/2", "name": "mutant:WrongStepEcho", "pid": os.getpid(),
              "exit_reason": stop[0] if stop else None, "exit_code": 0,
              "frames": {"sent": sum(sent.values()), "received": sum(received.values()),
                         "by_message": {**{k: {"received": v} for k, v in received.items()},
                                        **{k: {"sent": v} for k, v in sent.items()}}},
              "firmware": {"name": "mutant:WrongStepEcho", "echo_modulo": args.echo_modulo}}
    path = os.environ.get("HIL_DUT_REPORT")
    if path:
        with open(path + ".tmp", "w") as fh:
            json.dump(report, fh)
        os.replace(path + ".tmp", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
