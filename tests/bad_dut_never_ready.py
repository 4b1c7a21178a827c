"""Bad DUT: sends heartbeats forever but stays in state init (never reports ready); ``--mute``: sends nothing."""
import sys

from bad_dut_common import Dut

if __name__ == "__main__":
    dut = Dut(ready=False)
    dut.heartbeat_on = "--mute" not in sys.argv
    sys.exit(dut.run())
