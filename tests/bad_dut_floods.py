"""Bad DUT: answers correctly but floods the bus from step BAD_AFTER_STEPS on with FLOOD_PER_STEP extra frames
per step (default 20: ~20 000 frames/s at 1 kHz): stale DutCommands, unknown ids, extended ids, garbage."""
import os
import sys

import can

from bad_dut_common import BAD_AFTER_STEPS, Dut

PER_STEP = int(os.environ.get("FLOOD_PER_STEP", "20"))


def on_step(dut, step):
    if step >= BAD_AFTER_STEPS:
        send = dut.ep.send
        for i in range(PER_STEP):
            k = i % 4
            if k == 0:  # a well-formed command answering an old step
                dut.send_command(step - 10, 0.0, 0.0, 0.0)
            elif k == 1:
                send(can.Message(arbitration_id=0x3AB, data=bytes(8), is_extended_id=False))
            elif k == 2:
                send(can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True))
            else:
                send(can.Message(arbitration_id=0x100, data=bytes([i & 0xFF] * 8), is_extended_id=False))


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
