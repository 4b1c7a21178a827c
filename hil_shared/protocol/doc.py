"""Generate the frame tables of docs/protocol.md (and the DBC parts of docs/dut.md) from the DBC.

``python -m hil_shared.protocol.doc`` prints them; ``tests/test_protocol_doc.py``
checks that the document carries exactly this text, so the document cannot
drift from the DBC.  :func:`frames_by_sender` and :func:`datagram_anatomy` are
the DBC- and wire-derived sections of the DUT contract (docs/dut.md; assembled by
``dut_adapters/c/contract_doc.py``, ``tests/test_dut_doc.py``).
"""

from __future__ import annotations

from hil_shared.protocol.codec import Protocol
from hil_shared.protocol.e2e import COUNTER_MODULO

BEGIN = "<!-- generated from pcds.dbc: begin -->"
END = "<!-- generated from pcds.dbc: end -->"


def frame_tables(proto: Protocol | None = None) -> str:
    proto = proto or Protocol()
    lines = [BEGIN, ""]
    for msg in sorted(proto.db.messages, key=lambda m: m.frame_id):
        sender = ", ".join(msg.senders) or "-"
        cycle = f"{msg.cycle_time} ms" if msg.cycle_time else "event"
        lines.append(f"### {msg.name} (0x{msg.frame_id:03X}, {msg.length} bytes, from {sender}, every {cycle})")
        lines.append("")
        if msg.comment:
            lines.append(msg.comment)
            lines.append("")
        lines.append("| signal | start bit | bits | signed | scale | offset | range | unit | values |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for sig in msg.signals:
            choices = ", ".join(f"{int(k)}={v}" for k, v in (sig.choices or {}).items())
            lines.append(
                f"| {sig.name} | {sig.start} | {sig.length} | {'yes' if sig.is_signed else 'no'} | "
                f"{sig.scale:g} | {sig.offset:g} | {sig.minimum:g} .. {sig.maximum:g} | {sig.unit or ''} | {choices} |"
            )
        lines.append("")
    load = proto.bus_load(1_000_000)
    lines.append(
        f"Worst-case bus load at the DBC cycle times on a 1 Mbit/s bus: "
        f"{load['bits_per_s'] / 1000:.1f} kbit/s ({100 * load['load_fraction']:.1f} %)."
    )
    lines.append("")
    lines.append(END)
    return "\n".join(lines)


#: what the signals the DBC carries no comment for mean (the protocol's conventions, docs/protocol.md)
_UNCOMMENTED = {
    "CRC": "E2E CRC-8 over the data id and bytes 1..7",
    "Counter": f"rolling counter 0..{COUNTER_MODULO - 1}",
    "Step": "step number, modulo 2^bits",
    "StepEcho": "the step this command answers, modulo 2^bits",
    "ForceRef": "force reference F_ref of this step (F = A1 p1 - A2 p2)",
    "Uptime": "time since the DUT started",
}


def _meaning(sig) -> str:
    if sig.choices:
        return ", ".join(f"{int(k)} {v}" for k, v in sig.choices.items())
    text = sig.comment or _UNCOMMENTED.get(sig.name, "")
    return text.replace("2^bits", str(1 << sig.length))


def frames_by_sender(proto: Protocol | None = None) -> str:
    """One table per sending node (the plant's frames, then the DUT's), every signal with its meaning."""
    proto = proto or Protocol()
    senders: dict[str, list] = {}
    for msg in sorted(proto.db.messages, key=lambda m: m.frame_id):
        senders.setdefault(", ".join(msg.senders) or "-", []).append(msg)
    lines = []
    for sender in sorted(senders, key=lambda n: (n != "PLANT", n)):
        lines += [f"#### Sent by {sender}", "",
                  "| frame | id | every | signal | start\\|bits | signed | scale | unit | range | meaning |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for msg in senders[sender]:
            first = True
            for sig in msg.signals:
                head = (f"{msg.name} | 0x{msg.frame_id:03X} | {f'{msg.cycle_time} ms' if msg.cycle_time else 'event'}"
                        if first else " | | ")
                lines.append(f"| {head} | {sig.name} | {sig.start}\\|{sig.length} | {'yes' if sig.is_signed else 'no'} | "
                             f"{sig.scale:g} | {sig.unit or ''} | {sig.minimum:g} .. {sig.maximum:g} | {_meaning(sig)} |")
                first = False
        lines.append("")
    return "\n".join(lines).rstrip("\n")


#: an example frame for :func:`datagram_anatomy`: a DutCommand answering step 7
EXAMPLE_COMMAND = {"StepEcho": 7, "DriveCmd": 1234, "Valve1Cmd": -500, "Valve2Cmd": 0}
EXAMPLE_TAG = "dut-4242-a1b2c3"
EXAMPLE_TIMESTAMP = 1765900000.125


def _msgpack_items(raw: bytes):
    """``(offset, bytes, what, value)`` for each msgpack item of a python-can datagram (its subset of msgpack)."""
    import struct

    i = 0
    while i < len(raw):
        c = raw[i]
        if 0x80 <= c <= 0x8F:
            yield i, raw[i:i + 1], f"fixmap, {c & 0x0F} pairs", None
            i += 1
        elif 0xA0 <= c <= 0xBF:
            n = c & 0x1F
            yield i, raw[i:i + 1 + n], f"fixstr, {n} bytes", raw[i + 1:i + 1 + n].decode()
            i += 1 + n
        elif c == 0xD9:
            n = raw[i + 1]
            yield i, raw[i:i + 2 + n], f"str 8, {n} bytes", raw[i + 2:i + 2 + n].decode()
            i += 2 + n
        elif c <= 0x7F:
            yield i, raw[i:i + 1], "positive fixint", c
            i += 1
        elif c in (0xCC, 0xCD, 0xCE):
            n = {0xCC: 1, 0xCD: 2, 0xCE: 4}[c]
            yield i, raw[i:i + 1 + n], f"uint {8 * n}, big endian", int.from_bytes(raw[i + 1:i + 1 + n], "big")
            i += 1 + n
        elif c == 0xCB:
            yield i, raw[i:i + 9], "float 64, big endian", struct.unpack(">d", raw[i + 1:i + 9])[0]
            i += 9
        elif c in (0xC2, 0xC3):
            yield i, raw[i:i + 1], "false" if c == 0xC2 else "true", c == 0xC3
            i += 1
        elif c == 0xC4:
            n = raw[i + 1]
            yield i, raw[i:i + 2 + n], f"bin 8, {n} bytes", raw[i + 2:i + 2 + n]
            i += 2 + n
        elif c == 0xC0:
            yield i, raw[i:i + 1], "nil", None
            i += 1
        else:  # pragma: no cover - python-can never writes anything else
            raise ValueError(f"msgpack byte 0x{c:02x} at offset {i} is outside python-can's datagram subset")


def datagram_anatomy(proto: Protocol | None = None) -> str:
    """The udp_multicast datagram of one DutCommand, as python-can's ``pack_message`` writes it, byte by byte."""
    from can.interfaces.udp_multicast.utils import pack_message

    from hil_shared.protocol.e2e import frame_crc

    proto = proto or Protocol()
    msg = proto.can_message("DutCommand", EXAMPLE_COMMAND, counter=7)
    msg.channel, msg.timestamp = EXAMPLE_TAG, EXAMPLE_TIMESTAMP
    raw = pack_message(msg)
    data = bytes(msg.data)
    data_id = int(proto.message("DutCommand").dbc.attributes["E2EDataId"].value)
    signals = ", ".join(f"{k} = {v}" for k, v in EXAMPLE_COMMAND.items())
    lines = [f"DutCommand with {signals} and Counter = 7, sent by a node whose tag is `{EXAMPLE_TAG}` "
             f"({len(raw)} bytes):", "", "```", *_hexdump(raw), "```", "",
             "| offset | bytes | msgpack | value |", "|---|---|---|---|"]
    for offset, chunk, what, value in _msgpack_items(raw):
        if isinstance(value, bytes):
            shown = "CAN data `" + value.hex(" ") + "`"
        elif isinstance(value, str):
            shown = f'"{value}"'
        elif isinstance(value, float):
            shown = repr(value)
        else:
            shown = str(value).lower() if isinstance(value, bool) else ("" if value is None else str(value))
        lines.append(f"| {offset} | `{chunk.hex(' ')}` | {what} | {shown} |")
    crc_input = bytes((data_id & 0xFF, data_id >> 8)) + data[1:]
    lines += ["", f"The CAN data: byte 0 `{data[0]:02x}` is the CRC-8/SAE-J1850 of `{crc_input.hex(' ')}` "
              f"(data id 0x{data_id:04X} little endian, then bytes 1..7) = 0x{frame_crc(data_id, data):02X}; "
              f"the low nibble of byte 1 (`{data[1]:02x}`) is the counter {data[1] & 0x0F}."]
    return "\n".join(lines)


def _hexdump(raw: bytes, width: int = 16) -> list[str]:
    return [f"{i:04x}  {raw[i:i + width].hex(' '):<{3 * width - 1}}  "
            + "".join(chr(b) if 32 <= b < 127 else "." for b in raw[i:i + width]) for i in range(0, len(raw), width)]


if __name__ == "__main__":
    print(frame_tables())
