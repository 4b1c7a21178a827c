"""The DUT side: how a DUT is started, the DUT runtime, the reference firmware, the C kit.

Four parts, each its own sub-package (``docs/dut.md``):

* :mod:`dut_adapters.launch` -- how a DUT is started, watched and stopped: one adapter
  per module (``process``, ``external``, ``sharedlib``) chosen by name through
  :mod:`dut_adapters.launch.registry` (entry-point group ``hil.dut_adapters``), and the
  test doubles;
* :mod:`dut_adapters.runtime` -- the run protocol for any firmware written in Python
  (heartbeat, watchdog, step answers, the report);
* :mod:`dut_adapters.reference` -- the bundled reference firmware (``python -m
  dut_adapters.reference``) and its control design (:mod:`dut_adapters.reference.control`:
  the control laws, registered by name in :mod:`dut_adapters.reference.control.registry`,
  and the paper's linear models that give their gains);
* :mod:`dut_adapters.c` -- the C kit: the same run protocol for firmware written in C
  (``python -m dut_adapters.c build``).

Nothing in this package imports ``plant_emulator``, ``reports`` or ``hil``.
"""
