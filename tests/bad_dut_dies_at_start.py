"""Bad DUT: a firmware that cannot come up: it says why on stderr and exits with code 2 about 70 ms after
its start, before it ever sends a heartbeat (``DIE_AFTER_S``, ``DIE_WITH_SIGNAL`` change when and how)."""
import os
import signal
import sys
import time

time.sleep(float(os.environ.get("DIE_AFTER_S", "0.07")))
print("bad_dut_dies_at_start: cannot open the calibration table", file=sys.stderr)
print("bad_dut_dies_at_start: giving up", file=sys.stderr, flush=True)
if os.environ.get("DIE_WITH_SIGNAL"):
    os.kill(os.getpid(), signal.Signals[os.environ["DIE_WITH_SIGNAL"]])
sys.exit(2)
