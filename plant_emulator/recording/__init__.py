"""Writing a run's ``recording.mcap``: the emulator's side of the recording format.

* :mod:`~plant_emulator.recording.recorder` - :class:`RunRecorder`, the caller's cheap buffers;
* :mod:`~plant_emulator.recording.spool` - the framing of the blocks between caller and writer;
* :mod:`~plant_emulator.recording.writer` - the writer process (messages, batching, flush policy);
* :mod:`~plant_emulator.recording.timebase` - which log time each step, frame and event gets.

The format itself (topics, the MCAP file layer, the reader) is shared with every
reader of a run and lives in :mod:`hil_shared.recording`.
"""

from plant_emulator.recording.recorder import RunRecorder

__all__ = ["RunRecorder"]
