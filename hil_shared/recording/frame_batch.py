"""``/can/frames`` as binary column batches (format 3): one ROS 1 message per batch of frames.

Formats 1 and 2 wrote each batch as JSON columns (``data_hex`` strings, repeated
names and statuses): the largest JSON in a recording, compressing to ~13 bytes a
frame.  Format 3, written when the writer decodes the frames itself
(``frame_signals="dbc"``, what the emulator uses), keeps the same columns as
little-endian arrays, one after the other (ROS 1 variable-length arrays: a
``uint32`` count, then the elements), and the strings (direction, message name,
status) as indices into a ``strings`` table of the batch.  Foxglove decodes the
message from the ``ros1msg`` schema stored in the file; :func:`decode` gives back
the very dict of columns a JSON batch holds, so the reader treats all formats alike.
"""

from __future__ import annotations

import struct

import numpy as np

SCHEMA_NAME = "hil/CanFrames"

#: (ros1 element type, column, numpy dtype, meaning) in the order the message carries them
_ARRAYS = (
    ("int64", "t_ns", "<i8", "time of each frame on the recording's time base, ns (simulated in lockstep)"),
    ("int64", "wall_ns", "<i8", "receive/send time of each frame on the run clock (wall), ns"),
    ("int32", "step", "<i4", "step during which the frame was seen; -1 = before the first step"),
    ("uint8", "direction", "u1", "index into strings: 'rx' = received by the plant, 'tx' = sent by it"),
    ("uint32", "arbitration_id", "<u4", "CAN arbitration id"),
    ("uint8", "is_extended", "u1", "1 = 29-bit id"),
    ("uint8", "dlc", "u1", "data length code"),
    ("uint8", "data_length", "u1", "bytes of each frame's payload in data"),
    ("uint8", "data", "u1", "the payloads, one after the other"),
    ("int16", "name", "<i2", "index into strings of the DBC message name; -1 = unknown"),
    ("uint8", "status", "u1", "index into strings: ok, bad_crc, bad_length, unknown_id, lost, ..."),
)
_COUNT = struct.Struct("<I")


def schema_text() -> str:
    """The ``ros1msg`` schema stored in the file, a comment line with the meaning of every field."""
    lines = [f"# {SCHEMA_NAME}: CAN frames as seen by the plant, one message per batch, one array entry per",
             "# frame (data: the payloads back to back, data_length bytes each); the log_time is the first",
             "# frame's time, the publish_time the last one's."]
    for typ, name, _, desc in _ARRAYS:
        lines += [f"# {name}: {desc}", f"{typ}[] {name}"]
    lines += ["# strings: the direction, name and status strings the indices point to", "string[] strings"]
    return "\n".join(lines) + "\n"


def encode(cols: dict[str, list]) -> bytes:
    """One batch message from JSON-batch columns (``data_hex`` payloads, string direction/name/status)."""
    strings: dict[str, int] = {}

    def index(values: list) -> list[int]:
        return [-1 if v is None else strings.setdefault(v, len(strings)) for v in values]

    payloads = [bytes.fromhex(h) for h in cols["data_hex"]]
    arrays = {
        "t_ns": cols["t_ns"], "wall_ns": cols["wall_ns"], "step": cols["step"],
        "direction": index(cols["direction"]), "arbitration_id": cols["arbitration_id"],
        "is_extended": cols["is_extended"], "dlc": cols["dlc"], "data_length": [len(p) for p in payloads],
        "name": index(cols["name"]), "status": index(cols["status"]),
    }
    if len(strings) > 255:
        raise ValueError(f"frame batch: {len(strings)} distinct strings, at most 255 fit the uint8 indices")
    parts = []
    for _, name, dtype, _ in _ARRAYS:
        raw = b"".join(payloads) if name == "data" else np.asarray(arrays[name], dtype=dtype).tobytes()
        parts += [_COUNT.pack(len(raw) // np.dtype(dtype).itemsize), raw]
    parts.append(_COUNT.pack(len(strings)))
    for s in strings:
        b = s.encode()
        parts += [_COUNT.pack(len(b)), b]
    return b"".join(parts)


def _count(data: bytes, pos: int) -> int:
    if pos + 4 > len(data):
        raise ValueError("frame batch: the message ends inside a field (cut short, or runs past the end)")
    return _COUNT.unpack_from(data, pos)[0]


def decode(data: bytes) -> dict[str, list]:
    """The JSON-batch columns of one batch message (raises ValueError when it does not parse)."""
    pos = 0
    arrays = {}
    for _, name, dtype, _ in _ARRAYS:
        n = _count(data, pos)
        size = n * np.dtype(dtype).itemsize
        if pos + 4 + size > len(data):
            raise ValueError(f"frame batch: {name} runs past the end of the message")
        arrays[name] = np.frombuffer(data, dtype=dtype, count=n, offset=pos + 4)
        pos += 4 + size
    n = _count(data, pos)
    pos += 4
    strings = []
    for _ in range(n):
        k = _count(data, pos)
        if pos + 4 + k > len(data):
            raise ValueError("frame batch: a string runs past the end of the message")
        strings.append(data[pos + 4:pos + 4 + k].decode())
        pos += 4 + k
    if pos != len(data):
        raise ValueError(f"frame batch: {len(data) - pos} bytes after the last field")
    n_frames = len(arrays["t_ns"])
    if any(len(a) != n_frames for k, a in arrays.items() if k != "data") \
            or int(arrays["data_length"].sum()) != len(arrays["data"]):
        raise ValueError("frame batch: its columns are not all one entry per frame")
    table = np.asarray(strings + [None], dtype=object)  # index -1 -> None
    ends = np.cumsum(arrays["data_length"], dtype=np.int64)
    payload = arrays["data"].tobytes()
    return {
        "t_ns": arrays["t_ns"].tolist(), "wall_ns": arrays["wall_ns"].tolist(), "step": arrays["step"].tolist(),
        "direction": table[arrays["direction"]].tolist(), "arbitration_id": arrays["arbitration_id"].tolist(),
        "is_extended": (arrays["is_extended"] != 0).tolist(), "dlc": arrays["dlc"].tolist(),
        "data_hex": [payload[a:b].hex() for a, b in zip(np.r_[0, ends[:-1]].tolist(), ends.tolist())],
        "name": table[arrays["name"]].tolist(), "status": table[arrays["status"]].tolist(),
    }
