"""The DUT side of the run protocol, for any firmware written in Python (or loaded from a library).

Every DUT has two parts:

* the **runtime** (this package): speaks the contract of ``docs/dut.md`` -- opens the
  bus from the ``HIL_*`` environment, sends the heartbeat, follows the plant's
  status, unwraps step numbers, counts every frame by message and counter
  (:class:`~hil_shared.protocol.e2e.FrameStats`), watches for missing, stale, corrupt
  and out-of-range inputs (:mod:`.watchdog`), answers each ``ForceSetpoint`` with
  one ``DutCommand`` (``StepEcho``), and writes the report at exit;
* the **firmware** (:class:`~.firmware.Firmware`): the control algorithm under
  test.  It gets the wire values of each step (sensor voltages, encoder speed,
  force reference: :class:`~.firmware.WireInputs`) and returns the three command
  voltages.  It converts units with its own calibration, as real firmware does.

:class:`~.node.DutNode` is the protocol logic without any I/O (frames in, frames
out), so it runs the same in a process (:func:`~.loop.run_dut`), in a test on
python-can's ``virtual`` bus, or in-process beside the plant.  The bundled
reference DUT (``dut_adapters.reference``) is the runtime plus the reference
firmware; the shared-library host is the runtime plus a ``.so``; the C kit
(``dut_adapters/c``) implements the same contract in C.
"""

from dut_adapters.runtime.firmware import Firmware, WireInputs
from dut_adapters.runtime.node import DutNode
from dut_adapters.runtime.options import RuntimeOptions

__all__ = ["Firmware", "WireInputs", "DutNode", "RuntimeOptions"]
