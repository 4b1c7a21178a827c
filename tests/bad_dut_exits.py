"""Bad DUT: exits with code 3 by itself at step BAD_AFTER_STEPS (a firmware crash that still exits)."""
import sys

from bad_dut_common import BAD_AFTER_STEPS, Dut


def on_step(dut, step):
    if step >= BAD_AFTER_STEPS:
        print(f"bad_dut_exits: giving up at step {step}", file=sys.stderr, flush=True)
        sys.exit(3)


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
