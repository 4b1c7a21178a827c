"""One MCAP channel per DBC message: the frames as the bus carried them, with their signals decoded.

Beside the raw frames (``/can/frames``), the writer puts every frame that the
link received or sent intact (status ``ok``) on the channel of its message,
``/can/<Message>`` (``/can/DutCommand``, ``/can/PlantAnalog``, ...): one MCAP
message per frame, at the frame's log time, a fixed-layout ROS 1 message
generated from the DBC: ``int32 step`` (the step during which the frame was
seen, -1 before step 0), then one ``float64`` per signal in physical units
(the DBC's scale and offset applied; ``DriveCmd`` in mV).  Foxglove's Plot
panel then draws ``/can/DutCommand.DriveCmd`` exactly as the DUT sent it.

The same DBC that encodes the frames is the only source: the message names,
the signal names, units and comments in the schema text, and the order of the
messages within a control step (:func:`step_order`, the plant's messages first,
then the DUT's, as the DBC lists them).  This module needs cantools, not the CAN
stack, so the writer process can use it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil_shared.recording.topics import Layout

TOPIC_PREFIX = "/can/"
#: the node whose messages open a control step (it sends the sensor frames the other node answers)
FIRST_SENDER = "PLANT"


def decoded_topic(message: str) -> str:
    """The channel of one DBC message's decoded frames."""
    return f"{TOPIC_PREFIX}{message}"


def load_dbc(path: str | Path):
    """The cantools database of a DBC file."""
    import cantools

    return cantools.database.load_file(str(path), strict=True)


def step_order(db) -> tuple[str, ...]:
    """Message names in the order they occur in a step: the first sender's messages, then the others'."""
    msgs = list(db.messages)
    first = [m.name for m in msgs if FIRST_SENDER in (m.senders or [])]
    return tuple(first + [m.name for m in msgs if m.name not in first])


class DecodedMessage:
    """One DBC message's decoded channel: its layout and a column-wise decoder for many frames at once."""

    def __init__(self, msg) -> None:
        self.name = msg.name
        self.frame_id = int(msg.frame_id)
        self.is_extended = bool(msg.is_extended_frame)
        self.length = int(msg.length)
        fields = [("int32", "step", "emulator step during which the frame was seen; -1 = before step 0")]
        self.signals = []
        for s in msg.signals:
            if s.byte_order != "little_endian" or s.is_float or s.length > 63 or msg.is_multiplexed():
                raise ValueError(f"DBC message {msg.name}: signal {s.name} is not a plain little-endian "
                                 "integer signal; the decoded channels support only those")
            unit = s.unit or "1"
            what = (s.comment or "").strip().replace("\n", " ")
            fields.append(("float64", s.name, f"{what + ', ' if what else ''}{unit} "
                                              f"(raw x {s.scale} + {s.offset})"))
            self.signals.append((s.name, s.start, s.length, s.is_signed, float(s.scale), float(s.offset)))
        sender = ", ".join(msg.senders or []) or "unknown"
        self.layout = Layout(decoded_topic(msg.name), fields, schema_name=f"pcds/{msg.name}",
                             description=f"DBC message {msg.name} (id 0x{msg.frame_id:X}, sent by {sender}), "
                                         "signals decoded in physical units", per="CAN frame")

    def decode(self, payloads: list[bytes]) -> np.ndarray:
        """The layout's rows (``step`` left 0) for payloads of exactly this message's length."""
        n = len(payloads)
        rows = np.zeros(n, dtype=self.layout.dtype)
        if not n:
            return rows
        buf = np.zeros((n, 8), dtype=np.uint8)
        buf[:, :self.length] = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, self.length)
        words = buf.view("<u8").ravel()
        for name, start, length, signed, scale, offset in self.signals:
            raw = ((words >> np.uint64(start)) & np.uint64((1 << length) - 1)).astype(np.int64)
            if signed:
                raw = np.where(raw >= (1 << (length - 1)), raw - (1 << length), raw)
            rows[name] = raw * scale + offset
        return rows


def decoded_messages(db) -> dict[int, DecodedMessage]:
    """``frame id -> DecodedMessage`` for every message of the database."""
    return {int(m.frame_id): DecodedMessage(m) for m in db.messages}
