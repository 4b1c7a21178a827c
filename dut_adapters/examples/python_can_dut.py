"""A DUT that knows only python-can, cantools and docs/dut.md: it opens the bus with ``can.Bus()``.

No argument reaches ``can.Bus()``: python-can reads ``CAN_INTERFACE``, ``CAN_CHANNEL`` and
``CAN_CONFIG`` (the port and the udp_multicast options), which the harness exports
beside ``HIL_CAN_*``.  Frames are encoded and decoded with cantools from ``$HIL_DBC``;
the E2E CRC and the rolling counters are computed here, as docs/dut.md section 5 says;
own echoes (udp_multicast hands a sender its own datagrams back) are dropped by the
``channel`` tag this DUT puts on what it sends.  The control law is a PI force loop
on the pump drive with the valves closed; the report follows docs/dut.md section 9.
Nothing of this project is imported.
"""

import json
import os
import secrets
import signal
import sys
import time

import can
import cantools

A1_M2, A2_M2 = 4.909e-4, 3.369e-4  # the cylinder's areas (docs/dut.md: the force the DUT controls)
P_GAIN_MV_PER_PA = 4e-4  # chamber pressure sensors: 0.4 mV/kPa, 0 mV at 0 Pa
KP_V_PER_N, KI_V_PER_NS = 2e-3, 1.4e-2
PERIOD_S = float(os.environ.get("HIL_PERIOD_S", "0.001"))


def _crc_table():
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


CRC_TABLE = _crc_table()


def e2e_crc(data_id, data):
    """CRC-8/SAE-J1850 over the data id (2 bytes, little endian) then bytes 1..7."""
    crc = 0xFF
    for byte in bytes((data_id & 0xFF, data_id >> 8)) + bytes(data[1:]):
        crc = CRC_TABLE[crc ^ byte]
    return crc ^ 0xFF


def main():
    db = cantools.database.load_file(os.environ["HIL_DBC"])
    by_id = {m.frame_id: m for m in db.messages}
    data_id = {m.name: int(m.dbc.attributes["E2EDataId"].value) for m in db.messages}
    bus = can.Bus()  # configured by CAN_INTERFACE / CAN_CHANNEL / CAN_CONFIG
    tag = f"dut-python-can-{os.getpid()}-{secrets.token_hex(3)}"
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append("sigterm"))
    counts = {m.name: {"sent": 0, "received": 0, "ok": 0, "lost": 0, "corrupt": 0} for m in db.messages}
    last_counter, tx_counter = {}, {"DutCommand": 0, "DutHeartbeat": 0}
    own_echo = 0

    def send(name, signals):
        msg = db.get_message_by_name(name)
        data = bytearray(msg.encode({**signals, "Counter": tx_counter[name] % 16, "CRC": 0}))
        data[0] = e2e_crc(data_id[name], data)
        bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False, channel=tag))
        tx_counter[name] += 1
        counts[name]["sent"] += 1

    state, integral, analog, answered = 0, 0.0, None, 0
    t0 = time.monotonic()
    next_hb = t0
    while not stop:
        now = time.monotonic()
        if now >= next_hb:
            send("DutHeartbeat", {"State": state, "FaultCode": 0, "Uptime": int((now - t0) * 1000)})
            next_hb = now + 0.02
        frame = bus.recv(timeout=0.002)
        if frame is None:
            continue
        if frame.channel == tag:  # our own frame, delivered back by udp_multicast
            own_echo += 1
            continue
        msg = by_id.get(frame.arbitration_id)
        if msg is None or frame.is_extended_id:
            continue
        c = counts[msg.name]
        c["received"] += 1
        if len(frame.data) != 8 or frame.data[0] != e2e_crc(data_id[msg.name], frame.data):
            c["corrupt"] += 1
            continue
        c["ok"] += 1
        sig = msg.decode(bytes(frame.data), decode_choices=False)
        counter = int(sig["Counter"])
        if msg.name in last_counter:
            c["lost"] += (counter - last_counter[msg.name] - 1) % 16
        last_counter[msg.name] = counter
        if msg.name == "PlantStatus":
            state = max(state, 1)  # ready once the plant is heard
            if sig["State"] in (2, 3):  # safe_stop, finished
                stop.append("plant_safe_stop" if sig["State"] == 2 else "plant_finished")
        elif msg.name == "PlantAnalog":
            analog = sig
        elif msg.name == "ForceSetpoint":
            state = 2
            drive = 0.0
            if analog is not None:
                force = (A1_M2 * analog["P1Voltage"] - A2_M2 * analog["P2Voltage"]) / P_GAIN_MV_PER_PA
                error = sig["ForceRef"] - force
                u = KP_V_PER_N * error + integral
                drive = max(-10.0, min(10.0, u))
                if drive == u:  # integrate only while unsaturated
                    integral += KI_V_PER_NS * error * PERIOD_S
            send("DutCommand", {"StepEcho": int(sig["Step"]) % 1024, "DriveCmd": round(drive * 500) * 2,
                                "Valve1Cmd": 0, "Valve2Cmd": 0})
            answered += 1
    send("DutHeartbeat", {"State": state, "FaultCode": 0, "Uptime": int((time.monotonic() - t0) * 1000)})
    bus.shutdown()
    totals = {k: sum(c[k] for c in counts.values()) for k in ("sent", "received", "ok", "lost", "corrupt")}
    report = {"format": "hil.dut_report/2", "name": "python-can DUT", "pid": os.getpid(), "exit_reason": stop[0],
              "exit_code": 0, "state": ("init", "ready", "running")[state],
              "steps": {"answered": answered},
              "frames": {**totals, "own_echo": own_echo, "by_message": counts},
              "python_can_config": {k: os.environ.get(k) for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG",
                                                                    "HIL_CAN_CHANNEL", "HIL_CAN_PORT")}}
    with open(os.environ["HIL_DUT_REPORT"], "w") as fh:
        json.dump(report, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
