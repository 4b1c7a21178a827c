"""``python -m plant_emulator``: run the plant emulator process (see docs/emulator.md).

The stop signals are armed first, before numpy and numba load: a DUT that dies while the emulator is still
starting is then a safe stop (``dut_exited``), not a killed emulator.
"""

import sys

from plant_emulator.stop_request import arm

arm()

from plant_emulator.session import main  # noqa: E402 - after the signals are armed

if __name__ == "__main__":
    sys.exit(main())
