"""PCDS hardware-in-the-loop harness.

Two layers:

* :mod:`hil.kernel` -- protocol (DBC, codec, E2E), bus factory, clocks,
  conditions, configuration, result and recording formats.  Both the plant
  emulator and the DUT side stand on it; it imports nothing from
  ``plant_emulator``, ``dut_adapters``, ``reports`` or the orchestration.
* :mod:`hil.orchestration` -- runner, CLI and pytest plugin.  It sits on top
  of everything and starts the emulator and DUT as separate processes.
"""

__version__ = "0.1.0"
