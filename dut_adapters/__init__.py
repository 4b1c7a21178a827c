"""How a DUT is started, watched and stopped, and the bundled reference DUT.

One adapter per module behind :class:`dut_adapters.base.DutAdapter`, chosen by
name through :mod:`dut_adapters.registry` (entry-point group
``hil.dut_adapters`` for user adapters):

* ``process`` -- :class:`dut_adapters.process.ProcessAdapter`: any executable (firmware
  built for the host, a script in any language, the reference DUT);
* ``external`` -- :class:`dut_adapters.external.ExternalAdapter`: a DUT already running on
  real hardware; nothing to start, its heartbeat is all the emulator watches.

Nothing in this package imports ``plant_emulator``.
"""
