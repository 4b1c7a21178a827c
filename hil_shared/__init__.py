"""The shared floor of the PCDS HIL harness: what the emulator, the DUT side, the reports and the harness all stand on.

* :mod:`~hil_shared.protocol` - the DBC, the codec and the E2E counters and CRCs (the wire);
* :mod:`~hil_shared.bus` - opening a python-can bus for a run, the default ``udp_multicast`` group;
  :mod:`~hil_shared.udp_interface` - ``hil_udp``, the python-can interface every node opens on that wire;
* :mod:`~hil_shared.settings` and :mod:`~hil_shared.run_settings` - every run setting declared once;
* :mod:`~hil_shared.conditions`, :mod:`~hil_shared.limits`, :mod:`~hil_shared.faults` - what a run plays and how it is judged, as data;
* :mod:`~hil_shared.rundir` and :mod:`~hil_shared.documents` - the run directory and its typed documents;
* :mod:`~hil_shared.recording` - the recording format and its reader;
* :mod:`~hil_shared.process`, :mod:`~hil_shared.errors`, :mod:`~hil_shared.config`, :mod:`~hil_shared.typed_json`, :mod:`~hil_shared.metrics`, :mod:`~hil_shared.lazy` - the small common pieces.

It imports nothing of ``plant_emulator``, ``dut_adapters``, ``reports`` or ``hil``
(``tests/test_layering.py``): the emulator and a DUT process load this floor and their own
package, never the harness.  Users import :mod:`hil`.
"""
