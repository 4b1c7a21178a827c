"""Bad DUT: SIGKILLs itself at step BAD_AFTER_STEPS (a hard crash: no report, no goodbye)."""
import os
import signal
import sys

from bad_dut_common import BAD_AFTER_STEPS, Dut


def on_step(dut, step):
    if step >= BAD_AFTER_STEPS:
        os.kill(os.getpid(), signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
