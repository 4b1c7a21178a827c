"""Example DUTs that ship with the package, to copy from.

* :mod:`dut_adapters.examples.python_can_dut`: a firmware written with nothing but
  python-can and cantools (no import of this project): it opens the bus with
  ``can.Bus()`` from the environment the harness exports, computes the E2E CRC and
  counters itself, and answers every step.  Run it with
  ``hil run --dut-cmd python -m dut_adapters.examples.python_can_dut``.
"""
