"""Decoded DBC signals for many frames at once (the writer's ``frame_signals="dbc"`` mode).

Per arbitration id, the payloads of all frames of a block are read as
little-endian 64-bit words and every signal is cut out with one shift and mask
over the whole column, sign-extended and scaled as the DBC says.  That gives
exactly what :meth:`hil_shared.protocol.codec.Protocol.decode_raw` returns for a valid
frame (integers stay integers when the scale and offset are integers) at a small
fraction of the cost.  Only frames the link recorded with status ``ok`` (valid
CRC and length) take this path; any other frame, a message with big-endian or
float signals, or a length other than the DBC's, is decoded one by one with
``decode_raw`` (signals only when that says ``ok``).
"""

from __future__ import annotations

import numpy as np


class _Message:
    """The vectorisable signal table of one DBC message, or None where it is not vectorisable."""

    def __init__(self, msg) -> None:
        self.length = int(msg.length)
        self.signals = []
        ok = 0 < self.length <= 8 and not msg.is_multiplexed()
        for s in msg.signals:
            if s.byte_order != "little_endian" or s.is_float or s.length > 63:
                ok = False
                break
            integral = isinstance(s.scale, int) and isinstance(s.offset, int)
            self.signals.append((s.name, s.start, s.length, s.is_signed, s.scale, s.offset, integral))
        self.ok = ok


class FrameSignals:
    """Decode the frames of a block with the protocol ``proto`` (a :class:`hil_shared.protocol.codec.Protocol`)."""

    def __init__(self, proto) -> None:
        self.proto = proto
        self._msgs = {m.frame_id: _Message(m) for m in proto.db.messages}

    def decode(self, arbitration_id: np.ndarray, is_extended: np.ndarray, ok: np.ndarray,
               payloads: list[bytes]) -> list[dict | None]:
        """Signals of every frame (None where not decodable); ``ok``: the link's status was ``ok``."""
        n = len(payloads)
        out: list[dict | None] = [None] * n
        lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
        done = np.zeros(n, dtype=bool)
        for aid in np.unique(arbitration_id[ok & ~is_extended]).tolist():
            m = self._msgs.get(aid)
            if m is None or not m.ok:
                continue
            rows = np.flatnonzero((arbitration_id == aid) & ok & ~is_extended & (lengths == m.length))
            if not len(rows):
                continue
            buf = np.zeros((len(rows), 8), dtype=np.uint8)
            buf[:, :m.length] = np.frombuffer(b"".join(payloads[i] for i in rows.tolist()),
                                              dtype=np.uint8).reshape(-1, m.length)
            words = buf.view("<u8").ravel()
            cols = []
            for name, start, length, signed, scale, offset, integral in m.signals:
                raw = ((words >> np.uint64(start)) & np.uint64((1 << length) - 1)).astype(np.int64)
                if signed:
                    raw = np.where(raw >= (1 << (length - 1)), raw - (1 << length), raw)
                if integral:
                    cols.append((name, (raw * scale + offset).tolist()))
                else:
                    cols.append((name, (raw * float(scale) + float(offset)).tolist()))
            names = [c[0] for c in cols]
            for j, i in enumerate(rows.tolist()):
                out[i] = {nm: c[1][j] for nm, c in zip(names, cols)}
            done[rows] = True
        decode_raw = self.proto.decode_raw
        for i in np.flatnonzero(~done).tolist():
            dec = decode_raw(int(arbitration_id[i]), payloads[i], is_extended_id=bool(is_extended[i]))
            out[i] = dec.signals if dec.status == "ok" else None
        return out


def protocol_for_dbc(data: bytes):
    """A :class:`hil_shared.protocol.codec.Protocol` for the DBC text ``data`` (the project's, cached, when equal)."""
    import tempfile
    from pathlib import Path

    from hil_shared.protocol.codec import DEFAULT_DBC, Protocol, default_protocol

    if data == Path(DEFAULT_DBC).read_bytes():
        return default_protocol()
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "attached.dbc"
        path.write_bytes(data)
        return Protocol(path)
