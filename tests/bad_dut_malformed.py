"""Bad DUT: answers correctly, and after each answer from step BAD_AFTER_STEPS on sends one malformed frame,
cycling through: short frame, bad CRC, counter jump, repeated counter, unknown id, extended id, remote frame,
error frame.  Counts what it sent per kind in its report (``malformed_sent``)."""
import sys

import can

from bad_dut_common import BAD_AFTER_STEPS, Dut

KINDS = ("bad_length", "bad_crc", "counter_jump", "counter_repeat", "unknown_id", "extended_id", "remote",
         "error_frame")
sent = {k: 0 for k in KINDS}


def on_step(dut, step):
    if step < BAD_AFTER_STEPS:
        return None
    dut.send_command(step, 0.0, 0.0, 0.0)  # the real answer first
    kind = KINDS[step % len(KINDS)]
    send = dut.ep.send
    good = dut.proto.encode("DutCommand", {"StepEcho": step % 1024, "DriveCmd": 0, "Valve1Cmd": 0,
                                           "Valve2Cmd": 0}, dut.counter)
    if kind == "bad_length":
        send(can.Message(arbitration_id=0x100, data=good[:5], is_extended_id=False))
    elif kind == "bad_crc":
        send(can.Message(arbitration_id=0x100, data=bytes([good[0] ^ 0x5A]) + good[1:], is_extended_id=False))
    elif kind == "counter_jump":
        dut.counter += 5  # the next real command's counter jumps
    elif kind == "counter_repeat":
        dut.counter -= 1  # the next real command repeats this counter
    elif kind == "unknown_id":
        send(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False))
    elif kind == "extended_id":
        send(can.Message(arbitration_id=0x100, data=good, is_extended_id=True))
    elif kind == "remote":
        send(can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8, is_extended_id=False))
    else:
        send(can.Message(arbitration_id=0, is_error_frame=True, data=bytes(8)))
    sent[kind] += 1
    return "skip"


if __name__ == "__main__":
    dut = Dut()
    dut.report_extra = {"malformed_sent": sent}
    sys.exit(dut.run(on_step))
