"""How a DUT is started, watched and stopped: one adapter per module behind :class:`~.base.DutAdapter`.

Chosen by name through :mod:`.registry` (entry-point group ``hil.dut_adapters`` for
users' own adapters):

* ``process`` -- :class:`.process.ProcessAdapter`: any executable (firmware built for
  the host, a script in any language, the reference DUT);
* ``external`` -- :class:`.external.ExternalAdapter`: a DUT already running on real
  hardware; nothing to start, its heartbeat is all the emulator watches;
* ``sharedlib`` -- :class:`.sharedlib.SharedLibraryAdapter`: a firmware ``.so`` hosted by
  the Python runtime (``python -m dut_adapters.launch.sharedlib --library libfw.so``).

:mod:`.doubles` holds the test doubles (scripted and replaying DUTs).
"""
