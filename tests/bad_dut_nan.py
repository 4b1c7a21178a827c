"""Bad DUT: from step BAD_AFTER_STEPS on commands out of range (+-16 V) and "NaN" (the wire's extreme value).

The wire cannot carry a NaN (14-bit signed mV fields); a firmware that casts NaN writes some extreme
raw value: this DUT alternates 16.382 V, -16.384 V and values beyond the +-10 V full scale.
"""
import sys

from bad_dut_common import BAD_AFTER_STEPS, Dut


def on_step(dut, step):
    if step >= BAD_AFTER_STEPS:
        k = step % 3
        if k == 0:
            return (float("nan"), float("nan"), float("nan"))
        if k == 1:
            return (-20.0, 12.0, -12.0)
        return (15.0, -15.5, 16.0)


if __name__ == "__main__":
    sys.exit(Dut().run(on_step))
