"""End-to-end protection of cyclic frames: CRC-8 and 4-bit rolling counters.

In the spirit of AUTOSAR E2E profile 1: byte 0 of every frame is a CRC-8
(SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF) computed over
the message's 16-bit data id (little endian) followed by bytes 1..7; the low
nibble of byte 1 is a rolling counter 0..15.  The data id is the frame's
``E2EDataId`` attribute in the DBC, so two messages with identical payloads
never share a CRC.

The CRC is a 256-entry table lookup written out here because it sits on the
per-frame path of both processes and a generic CRC library call costs more
than the table; ``tests/test_protocol.py`` checks it against the catalogued
check value of CRC-8/SAE-J1850 (0x4B for ``b"123456789"``) and against a
bitwise reference.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

COUNTER_MODULO = 16


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: the CRC-8/SAE-J1850 table (polynomial 0x1D), for fast paths that fold bytes in themselves
CRC_TABLE = _make_table(0x1D)
_TABLE = CRC_TABLE


def crc8_sae_j1850(data: bytes | bytearray | memoryview, crc: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of ``data`` (init 0xFF, xorout 0xFF)."""
    table = _TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def frame_crc(data_id: int, payload: bytes | bytearray) -> int:
    """CRC of a frame: data id (2 bytes, little endian) then bytes 1..7 of the payload."""
    table = _TABLE
    crc = table[0xFF ^ (data_id & 0xFF)]
    crc = table[crc ^ ((data_id >> 8) & 0xFF)]
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def protect(data_id: int, payload: bytes | bytearray, counter: int) -> bytes:
    """``payload`` (8 bytes or fewer) with the rolling ``counter`` in the low nibble of byte 1 and the CRC in byte 0.

    What a sender does to every cyclic frame after packing its signals; ``data_id`` is the
    message's ``E2EDataId`` (:meth:`hil_shared.protocol.codec.Protocol.data_id`).
    """
    data = bytearray(payload)
    if len(data) < 2:
        raise ValueError(f"protect: a protected frame has at least 2 bytes (CRC, counter), got {len(data)}")
    data[1] = (data[1] & 0xF0) | (int(counter) % COUNTER_MODULO)
    data[0] = frame_crc(data_id, data)
    return bytes(data)


def check(data_id: int, payload: bytes | bytearray) -> bool:
    """Whether byte 0 of a received frame is the CRC of its data id and bytes 1..7."""
    return len(payload) >= 2 and payload[0] == frame_crc(data_id, payload)


def counter_of(payload: bytes | bytearray) -> int:
    """The rolling counter of a frame (low nibble of byte 1)."""
    return payload[1] & 0x0F


class CounterMonitor:
    """Classifies each received rolling counter against the previous one.

    ``check`` returns the number of frames lost since the previous one
    (0 when in sequence), or -1 when the counter repeated.  The first frame
    is always in sequence.
    """

    __slots__ = ("last", "modulo")

    def __init__(self, modulo: int = COUNTER_MODULO) -> None:
        self.modulo = modulo
        self.last: int | None = None

    def check(self, counter: int) -> int:
        last, self.last = self.last, counter
        if last is None:
            return 0
        gap = (counter - last) % self.modulo
        if gap == 0:
            return -1
        return gap - 1

    def reset(self) -> None:
        self.last = None


@dataclass
class FrameStats:
    """Frame counters of one side of the bus (or one message on it).

    ``lost`` counts frames missing from a counter sequence, ``repeated`` a
    counter seen twice in a row, ``stale`` frames that arrived but answer an
    older step than expected.  The malformed kinds count frames dropped on
    receipt; they never raise out of the receive path.
    """

    sent: int = 0
    received: int = 0
    ok: int = 0
    lost: int = 0
    repeated: int = 0
    stale: int = 0
    corrupt: int = 0  # bad CRC
    bad_length: int = 0
    unknown_id: int = 0
    extended_id: int = 0
    remote: int = 0
    error_frame: int = 0
    fd_frame: int = 0
    undecodable: int = 0  # bus backend could not even unpack it
    own_echo: int = 0  # our own frames delivered back (udp_multicast loopback), dropped

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def count_sequence(self, gap: int) -> None:
        """Count what :meth:`CounterMonitor.check` said of one frame's counter (lost frames or a repeat)."""
        if gap > 0:
            self.lost += gap
        elif gap < 0:
            self.repeated += 1

    @classmethod
    def total(cls, parts) -> "FrameStats":
        """The sum of several FrameStats (one side's totals from its per-message counters)."""
        out = cls()
        for st in parts:
            for f in fields(cls):
                setattr(out, f.name, getattr(out, f.name) + getattr(st, f.name))
        return out

    def count(self, status: str) -> None:
        """Count one received frame by its decode status."""
        self.received += 1
        if status == "ok":
            self.ok += 1
        elif status == "bad_crc":
            self.corrupt += 1
        else:
            setattr(self, status, getattr(self, status) + 1)
