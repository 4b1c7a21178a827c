"""Compiled encoding of several frames in one call: conversion, range check or saturation, packing, E2E CRC.

:class:`FrameBatch` encodes a fixed set of messages (the emulator's three step frames)
with one numba call instead of one codec encode per frame.  A call into numba costs
about as much as encoding one frame in Python, so it pays only where it replaces several
frames' Python (``docs/timing.md``, "The emulator's step frames"); the DUT runtime keeps
the codec, which also spares every DUT process numba's import.  The bytes are those of
:meth:`~hil_shared.protocol.codec.Protocol.encode` for the same values
(``tests/test_protocol_kernel.py``):

* the rolling counter (``counter % 16``) in every frame's Counter, 0 in its CRC signal;
* each value range-checked against its signal's minimum and maximum (NaN fails), or, with
  ``saturate``, clipped to them (NaN to the minimum), every clipped value counted;
* raw = ``(value - offset) / scale`` rounded half to even (Python's ``round``), checked
  against the signal's bit width, packed at its start bit (little-endian signals);
* the CRC over the message's data id and bytes 1.. into byte 0.

Decoding stays with the codec: one frame arrives at a time and each must be judged on
arrival, and a numba call per frame costs more than the codec's decode.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from numba import njit

from hil_shared.errors import ProtocolError
from hil_shared.protocol.e2e import COUNTER_MODULO, CRC_TABLE as _CRC

__all__ = ["FrameBatch", "encode_frames"]

#: layout columns: minimum, maximum, scale, offset, start bit, bit length, signed (1/0), frame index
L_MIN, L_MAX, L_SCALE, L_OFFSET, L_START, L_LENGTH, L_SIGNED, L_FRAME = range(8)
#: the CRC-8/SAE-J1850 table as an array (a compile-time constant of the kernel)
CRC_TABLE = np.array(_CRC, dtype=np.int64)


@njit(cache=True)
def encode_frames(values, counter: int, lay: np.ndarray, given: np.ndarray, frames: np.ndarray,
                  saturate: bool):
    """Pack ``values`` (a tuple of floats, value ``i`` for layout row ``given[i]``) and the rolling
    ``counter`` into one frame per row of ``frames`` (``[CRC register after the data id, length,
    Counter row]``); rows of frame ``f`` have ``L_FRAME == f``, every row not given is 0 (CRC).

    Returns ``(0, clipped, words)`` with ``words[f]`` frame ``f``'s bytes as one signed little-endian
    64-bit integer, or ``(k + 1, 0, words)`` when the value of row ``k`` is outside its range (only
    without ``saturate``), or ``(-(k + 1), 0, words)`` when its raw value does not fit its bits.
    """
    n_frames = frames.shape[0]
    words = np.zeros(n_frames, dtype=np.int64)
    row = np.zeros(lay.shape[0])
    for i in range(len(values)):
        row[given[i]] = values[i]
    for f in range(n_frames):
        row[frames[f, 2]] = counter % COUNTER_MODULO
    clipped = 0
    acc = np.zeros(n_frames, dtype=np.uint64)
    for k in range(lay.shape[0]):
        v = row[k]
        low, high = lay[k, L_MIN], lay[k, L_MAX]
        if not (low <= v <= high):
            if not saturate:
                return k + 1, 0, words
            clipped += 1
            v = high if v > high else low  # NaN: the low rail
        raw = np.int64(np.rint((v - lay[k, L_OFFSET]) / lay[k, L_SCALE]))
        n = np.int64(lay[k, L_LENGTH])
        if lay[k, L_SIGNED] != 0.0:
            half = np.int64(1) << (n - 1)
            if raw < -half or raw >= half:
                return -(k + 1), 0, words
        elif raw < 0 or raw >= (np.int64(1) << n):
            return -(k + 1), 0, words
        mask = (np.uint64(1) << np.uint64(n)) - np.uint64(1)
        acc[np.int64(lay[k, L_FRAME])] |= (np.uint64(raw) & mask) << np.uint64(lay[k, L_START])
    for f in range(n_frames):
        word = acc[f]
        crc = frames[f, 0]
        for i in range(1, frames[f, 1]):
            crc = CRC_TABLE[crc ^ np.int64((word >> np.uint64(8 * i)) & np.uint64(0xFF))]
        words[f] = np.int64((word & ~np.uint64(0xFF)) | np.uint64(crc ^ 0xFF))
    return 0, clipped, words


class FrameBatch:
    """Messages ``names`` of ``protocol`` encoded together, one compiled call per :meth:`encode`.

    ``given`` names the ``(message, signal)`` values the caller passes, in that order; it must
    cover every signal but Counter and CRC.  ``saturate``: clip values to their signal's range
    (counted in :attr:`clipped`) instead of raising :class:`ProtocolError`.  Raises
    :class:`ProtocolError` at construction for a message the kernel cannot encode (not
    little-endian integer signals, longer than 8 bytes, no Counter and CRC).  Constructing one
    compiles the kernel for it (or loads it from numba's cache), so build it before the run starts.
    """

    def __init__(self, protocol, names: Sequence[str], given: Sequence[tuple[str, str]], *,
                 saturate: bool = False) -> None:
        self.names = tuple(names)
        self.saturate = bool(saturate)
        self.clipped = 0
        rows, self._keys, where = [], [], {}
        self._counter_rows = []
        for f, name in enumerate(self.names):
            msg = protocol.message(name)
            if msg.length > 8 or msg.is_multiplexed() or msg.is_container:
                raise ProtocolError(f"FrameBatch: {name} is not a plain frame of at most 8 bytes")
            for sig in msg.signals:
                if sig.byte_order != "little_endian" or sig.is_float or sig.length > 63:
                    raise ProtocolError(f"FrameBatch: {name}.{sig.name} is not a little-endian integer signal")
                where[(name, sig.name)] = len(rows)
                if sig.name == "Counter":
                    self._counter_rows.append(len(rows))
                rows.append((-np.inf if sig.minimum is None else sig.minimum,
                             np.inf if sig.maximum is None else sig.maximum, sig.scale, sig.offset, sig.start,
                             sig.length, 1.0 if sig.is_signed else 0.0, f))
                self._keys.append((name, sig.name))
            if not {"Counter", "CRC"} <= {s.name for s in msg.signals}:
                raise ProtocolError(f"FrameBatch: {name} has no Counter and CRC signals")
        self._given = np.array([where[g] for g in given], dtype=np.int64)
        missing = set(where) - set(given) - {(n, s) for n in self.names for s in ("Counter", "CRC")}
        if missing or len(set(given)) != len(given) or not set(given) <= set(where):
            raise ProtocolError(f"FrameBatch: the given signals {list(given)} do not cover "
                                f"{sorted(missing)} exactly once")
        self._layout = np.array(rows, dtype=np.float64)
        self._lengths = tuple(protocol.message(n).length for n in self.names)
        self._frames = np.array([(_CRC[_CRC[0xFF ^ (d & 0xFF)] ^ ((d >> 8) & 0xFF)], length, counter_row)
                                 for d, length, counter_row in zip((protocol.data_id(n) for n in self.names),
                                                                   self._lengths, self._counter_rows)],
                                dtype=np.int64)
        # compile (or load from numba's cache) this batch's specialisation now, not at the first step:
        # a cold compile takes seconds on a loaded host, longer than a DUT waits for a silent plant
        encode_frames((0.0,) * len(self._given), 0, self._layout, self._given, self._frames, True)

    def encode(self, values: Sequence[float], counter: int) -> list[bytes]:
        """The payloads of every message (in ``names`` order) with ``values`` (in ``given`` order)."""
        try:
            floats = tuple(map(float, values))
        except (TypeError, ValueError) as err:
            raise ProtocolError(f"cannot encode {', '.join(self.names)}: values {list(values)!r}: {err}") from err
        if len(floats) != len(self._given):
            raise ProtocolError(f"cannot encode {', '.join(self.names)}: {len(floats)} values for "
                                f"{len(self._given)} signals")
        code, clipped, words = encode_frames(floats, counter, self._layout, self._given, self._frames,
                                             self.saturate)
        if code:
            k = abs(code) - 1
            name, key = self._keys[k]
            value = floats[self._given.tolist().index(k)]
            if code > 0:
                low, high = self._layout[k, L_MIN], self._layout[k, L_MAX]
                raise ProtocolError(f"cannot encode {name}: {key} = {value!r} outside [{low:g}, {high:g}]")
            raise ProtocolError(f"cannot encode {name}: {key} = {value!r} does not fit its "
                                f"{int(self._layout[k, L_LENGTH])} bits")
        self.clipped += clipped
        return [w.to_bytes(8, "little", signed=True)[:n] for w, n in zip(words.tolist(), self._lengths)]

    def signals(self, values: Sequence[float]) -> list[Mapping[str, float]]:
        """``values`` (in ``given`` order) as one signals dict per message (what a recorder keeps)."""
        out: list[dict] = [{} for _ in self.names]
        index = {n: i for i, n in enumerate(self.names)}
        for (name, key), v in zip((self._keys[r] for r in self._given), values):
            out[index[name]][key] = v
        return out
