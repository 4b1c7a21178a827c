"""The harness kernel: what both the emulator and the DUT side stand on.

Nothing in here imports ``plant_emulator``, ``dut_adapters``, ``reports`` or
``hil.orchestration`` (``tests/test_layering.py`` checks it).
"""
