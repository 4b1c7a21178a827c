"""Encode and decode the harness's CAN frames, as the DBC defines them.

The DBC (``pcds.dbc`` beside this module) is the single definition of every
frame; this module is a thin, generic layer over :mod:`cantools` that adds the
E2E CRC and counter (:mod:`hil_shared.protocol.e2e`).  Encoding is strict: a
value outside a signal's range is a :class:`~hil_shared.errors.ProtocolError`
naming the message, the signal and the value.  Decoding never raises: every
frame comes back as a :class:`Decoded` with a ``status``, so the receive path
can count malformed frames by kind and carry on.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Mapping

import can
import cantools

from hil_shared.errors import ProtocolError
from hil_shared.protocol.e2e import CRC_TABLE as _CRC_TABLE
from hil_shared.protocol.e2e import COUNTER_MODULO, frame_crc

DEFAULT_DBC = Path(str(resources.files("hil_shared.protocol") / "pcds.dbc"))
#: environment variable that tells a DUT process where the DBC is (docs/dut.md)
ENV_DBC = "HIL_DBC"

#: Decode statuses, each also a :class:`~hil_shared.protocol.e2e.FrameStats` counter.
STATUSES = ("ok", "bad_crc", "bad_length", "unknown_id", "extended_id", "remote", "error_frame", "fd_frame")


@dataclass(frozen=True, slots=True)
class Decoded:
    """One received frame, decoded as far as it could be."""

    name: str | None
    signals: dict | None
    status: str
    counter: int | None = None


class Protocol:
    """The harness protocol, loaded once from a DBC file.

    >>> proto = Protocol()
    >>> data = proto.encode("ForceSetpoint", {"ForceRef": 12.5, "Step": 7}, counter=7)
    >>> proto.decode_raw(0x112, data).signals["ForceRef"]
    12.5
    """

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        path = Path(dbc_path) if dbc_path is not None else DEFAULT_DBC
        try:
            self.db = cantools.database.load_file(str(path), strict=True)
        except FileNotFoundError as err:
            raise ProtocolError(f"DBC file {path} not found") from err
        except Exception as err:  # cantools raises several parse error types
            raise ProtocolError(f"DBC file {path} cannot be parsed: {err}") from err
        self.path = path
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._data_id = {}
        # (signal, minimum, maximum) per message: the strict range check done once
        # here with plain comparisons, which costs less than cantools' strict mode.
        self._limits = {
            m.name: tuple((s.name, s.minimum, s.maximum) for s in m.signals) for m in self.db.messages
        }
        for m in self.db.messages:
            attr = m.dbc.attributes.get("E2EDataId") if m.dbc else None
            self._data_id[m.name] = int(attr.value) if attr is not None else m.frame_id
        # Fast path: per message, cantools' own compiled bitstruct codecs and each
        # signal's scale/offset, taken from the DBC once here and called directly
        # (cantools' encode/decode redo type checks and dict copies on every frame).
        # Messages the fast path does not cover (multiplexed, containers) use cantools.
        self._fast = {}
        for m in self.db.messages:
            fast = _fast_codec(m, self._data_id[m.name])
            if fast is not None:
                self._fast[m.name] = fast
                self._fast[m.frame_id] = fast

    # -- lookup ---------------------------------------------------------
    def message(self, name: str) -> cantools.database.can.Message:
        try:
            return self._by_name[name]
        except KeyError:
            raise ProtocolError(f"no message {name!r} in {self.path.name}; known: {', '.join(self._by_name)}") from None

    def data_id(self, name: str) -> int:
        """The E2E data id of message ``name`` (its ``E2EDataId`` DBC attribute; the frame id without one)."""
        self.message(name)  # names the message in the error when unknown
        return self._data_id[name]

    def frame_id(self, name: str) -> int:
        return self.message(name).frame_id

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def value_table(self, message: str, signal: str) -> dict[str, int]:
        """A signal's DBC value table as ``{name: value}`` (e.g. DutHeartbeat.State: init 0, ready 1, ...)."""
        sig = self.message(message).get_signal_by_name(signal)
        return {str(name): int(value) for value, name in (sig.choices or {}).items()}

    def modulo(self, message: str, signal: str) -> int:
        """How many values an unsigned integer signal has (``2 ** length``: Step 65536, StepEcho 1024)."""
        sig = self.message(message).get_signal_by_name(signal)
        if sig.is_signed or sig.scale != 1 or sig.offset != 0:
            raise ProtocolError(f"{message}.{signal} is not an unsigned integer signal")
        return 1 << sig.length

    # -- encode ---------------------------------------------------------
    def encode(self, name: str, signals: Mapping[str, float], counter: int) -> bytes:
        """Payload of message ``name`` with ``signals``, rolling ``counter`` and CRC filled in."""
        fast = self._fast.get(name)
        if fast is not None:
            return self._encode_fast(fast, name, signals, counter)
        msg = self.message(name)
        values = dict(signals)
        values["Counter"] = counter % COUNTER_MODULO
        values["CRC"] = 0
        for key, low, high in self._limits[name]:
            value = values.get(key)
            if value is None:
                raise ProtocolError(f"cannot encode {name}: signal {key!r} missing")
            if not (low <= value <= high):  # also false for NaN
                raise ProtocolError(f"cannot encode {name}: {key} = {value!r} outside [{low}, {high}]")
        try:
            data = bytearray(msg.encode(values, strict=False, padding=False))
        except Exception as err:  # cantools: EncodeError, KeyError for missing signals
            raise ProtocolError(f"cannot encode {name} with {values}: {err}") from err
        data[0] = frame_crc(self._data_id[name], data)
        return bytes(data)

    @staticmethod
    def _encode_fast(fast: "_FastCodec", name: str, signals: Mapping[str, float], counter: int) -> bytes:
        """:meth:`encode` through the precomputed codec: same range check, same bytes as cantools."""
        # Counter and CRC: their range check was done once at load (_fast_codec)
        raw = {"Counter": counter % COUNTER_MODULO, "CRC": 0}
        get = signals.get
        for key, low, high, kind, scale, offset, is_float in fast.enc:
            value = get(key)
            if value is None:
                raise ProtocolError(f"cannot encode {name}: signal {key!r} missing")
            if not (low <= value <= high):  # also false for NaN
                raise ProtocolError(f"cannot encode {name}: {key} = {value!r} outside [{low}, {high}]")
            # the conversions of cantools.database.conversion, numeric_scaled_to_raw
            if kind == _K_IDENTITY:
                raw[key] = value if is_float else round(value)
            elif kind == _K_LINEAR:
                r = (value - offset) / scale
                raw[key] = r if is_float else round(r)
            else:  # _K_LINEAR_INT
                r = value - offset
                quotient, remainder = divmod(r, scale)
                if remainder == 0:
                    r = quotient
                else:
                    r /= scale
                raw[key] = round(r)
        try:
            if fast.big is None:
                data = bytearray(fast.little.pack(raw)[::-1])
            else:
                packed = int.from_bytes(fast.big.pack(raw), "big") | int.from_bytes(fast.little.pack(raw), "little")
                data = bytearray(packed.to_bytes(fast.length, "big"))
        except Exception as err:
            raise ProtocolError(f"cannot encode {name} with {dict(signals)}: {err}") from err
        crc = fast.crc_init  # frame_crc with the data id's two bytes folded in at load
        for byte in data[1:]:
            crc = _CRC_TABLE[crc ^ byte]
        data[0] = crc ^ 0xFF
        return bytes(data)

    def can_message(self, name: str, signals: Mapping[str, float], counter: int, **kwargs) -> can.Message:
        """A python-can message ready to send (classic CAN, standard id)."""
        data = self.encode(name, signals, counter)
        return can.Message(
            arbitration_id=self.frame_id(name), data=data, is_extended_id=False, is_fd=False, **kwargs
        )

    # -- decode ---------------------------------------------------------
    def decode_raw(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended_id: bool = False,
        is_remote_frame: bool = False,
        is_error_frame: bool = False,
        is_fd: bool = False,
    ) -> Decoded:
        """Decode one frame; never raises."""
        if is_error_frame:
            return Decoded(None, None, "error_frame")
        if is_remote_frame:
            return Decoded(self._name_of(arbitration_id, is_extended_id), None, "remote")
        if is_fd:
            return Decoded(self._name_of(arbitration_id, is_extended_id), None, "fd_frame")
        if is_extended_id:
            return Decoded(None, None, "extended_id")
        fast = self._fast.get(arbitration_id)
        if fast is not None:
            name = fast.name
            if len(data) != fast.length:
                return Decoded(name, None, "bad_length")
            crc = fast.crc_init  # frame_crc with the data id's two bytes folded in at load
            for byte in data[1:]:
                crc = _CRC_TABLE[crc ^ byte]
            if data[0] != crc ^ 0xFF:
                return Decoded(name, None, "bad_crc")
            data = bytes(data)
            try:
                unpacked = fast.little.unpack(data[::-1])
                if fast.big is not None:
                    unpacked.update(fast.big.unpack(data))
            except Exception:  # pragma: no cover - length and CRC already checked
                return Decoded(name, None, "bad_length")
            signals = {}
            for key, scaled, scale, offset in fast.dec:
                value = unpacked[key]
                signals[key] = value * scale + offset if scaled else value
            return Decoded(name, signals, "ok", int(signals["Counter"]))
        msg = self._by_id.get(arbitration_id)
        if msg is None:
            return Decoded(None, None, "unknown_id")
        if len(data) != msg.length:
            return Decoded(msg.name, None, "bad_length")
        if data[0] != frame_crc(self._data_id[msg.name], data):
            return Decoded(msg.name, None, "bad_crc")
        try:
            signals = msg.decode(bytes(data), decode_choices=False, scaling=True)
        except Exception:  # pragma: no cover - length and CRC already checked
            return Decoded(msg.name, None, "bad_length")
        return Decoded(msg.name, signals, "ok", int(signals["Counter"]))

    def decode(self, frame: can.Message) -> Decoded:
        """Decode a python-can message; never raises."""
        return self.decode_raw(
            frame.arbitration_id,
            frame.data,
            is_extended_id=frame.is_extended_id,
            is_remote_frame=frame.is_remote_frame,
            is_error_frame=frame.is_error_frame,
            is_fd=frame.is_fd,
        )

    def _name_of(self, arbitration_id: int, is_extended_id: bool) -> str | None:
        if is_extended_id:
            return None
        msg = self._by_id.get(arbitration_id)
        return msg.name if msg is not None else None

    # -- documentation --------------------------------------------------
    def bus_load(self, bitrate: int = 1_000_000) -> dict[str, float]:
        """Worst-case bus load of the cyclic frames at their DBC cycle times.

        A classic standard-id frame with 8 data bytes has 111 bits before bit
        stuffing (SOF, id, control, data, CRC, delimiters, ACK, EOF, 3 bits
        interframe space); worst-case stuffing adds up to 24 bits.
        """
        bits_per_s = 0.0
        for m in self.db.messages:
            cycle_ms = m.cycle_time or 0
            if cycle_ms:
                frame_bits = 47 + 8 * m.length + (34 + 8 * m.length - 1) // 4
                bits_per_s += frame_bits * 1000.0 / cycle_ms
        return {"bits_per_s": bits_per_s, "load_fraction": bits_per_s / bitrate}


_K_IDENTITY, _K_LINEAR_INT, _K_LINEAR = range(3)


@dataclass(frozen=True, slots=True)
class _FastCodec:
    """One message's codec pieces, all taken from the DBC through cantools at load."""

    name: str
    length: int
    data_id: int
    little: object  # cantools' compiled bitstruct format of the little-endian signals
    big: object | None  # the same for big-endian signals; None when there are none
    enc: tuple  # (signal, minimum, maximum, kind, scale, offset, is_float) in DBC order, without Counter and CRC
    dec: tuple  # (signal, scaled, scale, offset) in DBC order
    crc_init: int  # the E2E CRC register after the data id's two bytes


def _fast_codec(msg, data_id: int) -> _FastCodec | None:
    """The fast codec of ``msg``, or None when it needs cantools' general path."""
    from cantools.database.conversion import (
        IdentityConversion,
        LinearConversion,
        LinearIntegerConversion,
        NamedSignalConversion,
    )

    codecs = getattr(msg, "_codecs", None)
    if msg.is_container or not codecs or codecs.get("multiplexers") or msg.is_multiplexed():
        return None
    formats = codecs["formats"]
    if list(codecs["signals"]) != list(msg.signals):
        return None
    enc, dec = [], []
    for sig in msg.signals:
        conv = sig.conversion
        if isinstance(conv, NamedSignalConversion):
            conv = conv._conversion
        if type(conv) is IdentityConversion:
            kind = _K_IDENTITY
        elif type(conv) is LinearIntegerConversion:
            kind = _K_LINEAR_INT
        elif type(conv) is LinearConversion:
            kind = _K_LINEAR
        else:
            return None
        dec.append((sig.name, type(conv) is not IdentityConversion, conv.scale, conv.offset))
        if sig.name in ("Counter", "CRC"):
            # always encoded as counter % COUNTER_MODULO and 0 (raw, unscaled): the strict range
            # check of those values holds for every frame when it holds for all of them here
            lows = (0, COUNTER_MODULO - 1) if sig.name == "Counter" else (0, 0)
            if kind != _K_IDENTITY or conv.is_float or not all(sig.minimum <= v <= sig.maximum for v in lows):
                return None
            continue
        enc.append((sig.name, sig.minimum, sig.maximum, kind, conv.scale, conv.offset, conv.is_float))
    names = [s.name for s in msg.signals]
    if "Counter" not in names or "CRC" not in names:
        return None
    crc_init = _CRC_TABLE[_CRC_TABLE[0xFF ^ (data_id & 0xFF)] ^ ((data_id >> 8) & 0xFF)]
    has_big = any(s.byte_order == "big_endian" for s in msg.signals)
    return _FastCodec(msg.name, msg.length, data_id, formats.little_endian,
                      formats.big_endian if has_big else None, tuple(enc), tuple(dec), crc_init)


@lru_cache(maxsize=4)
def default_protocol(dbc_path: str | None = None) -> Protocol:
    """The protocol loaded once per process (per DBC path)."""
    return Protocol(dbc_path)
