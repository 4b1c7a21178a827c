"""Run recordings, the format: ``recording.mcap`` as :func:`read_recording` reads it.

One run directory holds one ``recording.mcap``: the raw CAN frames seen by the
plant (both directions), the plant's true states, the emulated sensor values,
the set-points, the commands as applied, the timing of every tick, events and
the run metadata, every message on one time base (simulated time in lockstep,
the run clock in realtime).  ``docs/recording.md`` describes every topic.

The package, one job per module:

* :mod:`~hil_shared.recording.topics` - topic names, message layouts and schemas, the format version;
* :mod:`~hil_shared.recording.mcap_file` - the MCAP file format, many messages per numpy operation;
* :mod:`~hil_shared.recording.reader` - :func:`read_recording`, :class:`Recording`, :class:`Table`.

The writing side (the recorder, the writer process, the spool and the time base)
is the emulator's alone and lives in :mod:`plant_emulator.recording`.  A package of
the shared floor: it imports nothing from ``plant_emulator``, ``dut_adapters``,
``reports`` or ``hil``.
"""

from hil_shared.recording.reader import Recording, Table, read_recording
from hil_shared.recording.topics import SCHEMA_VERSION, TOPICS

__all__ = ["Recording", "Table", "read_recording", "TOPICS", "SCHEMA_VERSION"]
