"""Bad DUT: at step BAD_AFTER_STEPS stops answering; with ``--silent`` its heartbeat stops too (a hung task).

Default: the heartbeat keeps going (the heartbeat task lives, the control task hangs) -> command timeout.
``--silent``: the whole process hangs (sleeps) -> heartbeat timeout or command timeout, whichever first.
"""
import sys
import time

from bad_dut_common import BAD_AFTER_STEPS, Dut

SILENT = "--silent" in sys.argv


def on_step(dut, step):
    if step >= BAD_AFTER_STEPS:
        if SILENT:
            while not dut.stop:
                time.sleep(0.05)  # hung: no heartbeat, no answers, until SIGTERM
        return "skip"


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
