"""The protocol: every message round-trips, the CRC catches every single-bit
flip, counters wrap, strict encoding refuses out-of-range values, and decoding
never raises on malformed frames."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings, strategies as st

from hil_shared.errors import ProtocolError
from hil_shared.protocol import COUNTER_MODULO, CounterMonitor, FrameStats, Protocol, crc8_sae_j1850, frame_crc

PROTO = Protocol()


def _crc8_bitwise(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def _example_signals(name: str) -> dict[str, float]:
    """Mid-range non-trivial values for every payload signal of ``name``."""
    msg = PROTO.message(name)
    values = {}
    for sig in msg.signals:
        if sig.name in ("CRC", "Counter"):
            continue
        span = sig.maximum - sig.minimum
        raw = round((sig.minimum + 0.37 * span - sig.offset) / sig.scale)
        values[sig.name] = raw * sig.scale + sig.offset
    return values


def test_crc8_matches_catalogued_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B


@given(st.binary(min_size=0, max_size=16))
def test_crc8_table_equals_bitwise_reference(data):
    assert crc8_sae_j1850(data) == _crc8_bitwise(data)


def test_frame_crc_covers_data_id():
    payload = bytes(8)
    assert frame_crc(0x110, payload) != frame_crc(0x111, payload)


@pytest.mark.parametrize("name", PROTO.names)
def test_every_message_round_trips(name):
    signals = _example_signals(name)
    data = PROTO.encode(name, signals, counter=11)
    assert len(data) == 8
    decoded = PROTO.decode_raw(PROTO.frame_id(name), data)
    assert decoded.status == "ok"
    assert decoded.name == name
    assert decoded.counter == 11
    for key, value in signals.items():
        assert decoded.signals[key] == pytest.approx(value)


@pytest.mark.parametrize("name", PROTO.names)
def test_crc_catches_every_single_bit_flip(name):
    data = PROTO.encode(name, _example_signals(name), counter=3)
    for bit in range(64):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert PROTO.decode_raw(PROTO.frame_id(name), bytes(flipped)).status == "bad_crc", bit


def test_counter_wraps_modulo_16():
    data = PROTO.encode("ForceSetpoint", {"ForceRef": 0.0, "Step": 0}, counter=COUNTER_MODULO + 5)
    assert PROTO.decode_raw(0x112, data).counter == 5


def test_counter_monitor_classifies_sequence_gaps_and_repeats():
    mon = CounterMonitor()
    assert mon.check(14) == 0  # first frame
    assert mon.check(15) == 0
    assert mon.check(0) == 0  # wrap is in sequence
    assert mon.check(0) == -1  # repeat
    assert mon.check(3) == 2  # 1 and 2 lost
    assert mon.check(2) == 14  # a jump backwards reads as a long gap


def test_strict_encoding_names_message_signal_and_value():
    with pytest.raises(ProtocolError, match=r"DutCommand: DriveCmd = 40000"):
        PROTO.encode("DutCommand", {"StepEcho": 0, "DriveCmd": 40000, "Valve1Cmd": 0, "Valve2Cmd": 0}, 0)
    with pytest.raises(ProtocolError, match="nan"):
        PROTO.encode("DutCommand", {"StepEcho": 0, "DriveCmd": float("nan"), "Valve1Cmd": 0, "Valve2Cmd": 0}, 0)
    with pytest.raises(ProtocolError, match="Valve2Cmd.*missing"):
        PROTO.encode("DutCommand", {"StepEcho": 0, "DriveCmd": 0, "Valve1Cmd": 0}, 0)
    with pytest.raises(ProtocolError, match="no message 'Nope'"):
        PROTO.encode("Nope", {}, 0)


@pytest.mark.parametrize(
    "frame, status",
    [
        (can.Message(arbitration_id=0x112, data=bytes(7), is_extended_id=False), "bad_length"),
        (can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False), "unknown_id"),
        (can.Message(arbitration_id=0x112, data=bytes(8), is_extended_id=True), "extended_id"),
        (can.Message(arbitration_id=0x112, is_remote_frame=True, dlc=8, is_extended_id=False), "remote"),
        (can.Message(is_error_frame=True), "error_frame"),
        (can.Message(arbitration_id=0x112, data=bytes(12), is_fd=True, is_extended_id=False), "fd_frame"),
    ],
)
def test_malformed_frames_decode_to_their_kind(frame, status):
    assert PROTO.decode(frame).status == status


@settings(max_examples=300)
@given(
    arbitration_id=st.integers(0, 0x1FFFFFFF),
    data=st.binary(max_size=8),
    extended=st.booleans(),
    remote=st.booleans(),
)
def test_decode_never_raises_and_stats_add_up(arbitration_id, data, extended, remote):
    if not extended:
        arbitration_id &= 0x7FF
    frame = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended,
                        is_remote_frame=remote, dlc=len(data))
    stats = FrameStats()
    stats.count(PROTO.decode(frame).status)
    counted = stats.as_dict()
    assert counted["received"] == 1
    assert sum(v for k, v in counted.items() if k not in ("received", "sent")) == 1


def test_bus_load_at_1kHz_fits_a_1Mbit_bus():
    load = PROTO.bus_load(1_000_000)
    # four 8-byte frames per millisecond plus two 50 Hz status frames, worst-case stuffing
    assert 0.40 < load["load_fraction"] < 0.60


def _cantools_encode(proto: Protocol, name: str, signals: dict, counter: int) -> bytes:
    """The general path: cantools' own encode, then the E2E CRC."""
    msg = proto.message(name)
    values = dict(signals)
    values["Counter"] = counter % COUNTER_MODULO
    values["CRC"] = 0
    data = bytearray(msg.encode(values, strict=True, padding=False))
    data[0] = frame_crc(proto._data_id[name], data)
    return bytes(data)


@pytest.mark.parametrize("name", Protocol().names)
def test_fast_path_matches_cantools_for_random_valid_inputs(name):
    import random

    proto = Protocol()
    assert name in proto._fast  # every message of the DBC takes the fast path
    msg = proto.message(name)
    rng = random.Random(name)
    for i in range(2000):
        signals = {}
        for sig in msg.signals:
            if sig.name in ("CRC", "Counter"):
                continue
            lo, hi = sig.minimum, sig.maximum
            pick = rng.random()
            if pick < 0.1:
                value = lo
            elif pick < 0.2:
                value = hi
            elif pick < 0.5:  # an exact raw step
                value = sig.conversion.raw_to_scaled(
                    rng.randint(round((lo - sig.offset) / sig.scale), round((hi - sig.offset) / sig.scale)), False)
                value = min(max(value, lo), hi)
            elif pick < 0.6 and isinstance(lo, int):
                value = rng.randint(int(lo), int(hi))
            else:
                value = rng.uniform(lo, hi)
            signals[sig.name] = value
        counter = rng.randint(0, 1000)
        data = proto.encode(name, signals, counter)
        assert data == _cantools_encode(proto, name, signals, counter), (signals, counter)
        fast = proto.decode_raw(msg.frame_id, data)
        ref = msg.decode(data, decode_choices=False, scaling=True)
        assert fast.status == "ok"
        assert fast.signals == ref and list(fast.signals) == list(ref)
        assert [type(v) for v in fast.signals.values()] == [type(v) for v in ref.values()]
        assert fast.counter == int(ref["Counter"]) == counter % COUNTER_MODULO
        # random payloads with a valid CRC decode to cantools' values too
        raw = bytearray(rng.randbytes(msg.length))
        raw[0] = frame_crc(proto._data_id[name], raw)
        got = proto.decode_raw(msg.frame_id, bytes(raw))
        assert got.signals == msg.decode(bytes(raw), decode_choices=False, scaling=True)


# ---------------------------------------------------------------------------
# the command limit: declared once, in the DBC


def test_command_limit_is_the_dbc_command_limit_attribute_of_each_command_signal():
    from hil_shared.protocol import COMMAND_SIGNALS, command_limit_mV, command_limit_V, command_resolution_V

    msg = PROTO.message("DutCommand")
    for name in COMMAND_SIGNALS:
        sig = msg.get_signal_by_name(name)
        declared_mV = float(sig.dbc.attributes["CommandLimit"].value)
        assert declared_mV == command_limit_mV() == 10000.0, name
        assert sig.unit == "mV" and sig.minimum <= -declared_mV and declared_mV <= sig.maximum, name
        assert command_resolution_V() == sig.scale / 1000.0 == 0.002, name
    assert command_limit_V() == 10.0


def test_every_copy_of_the_command_limit_is_the_one_read_from_the_dbc():
    from dut_adapters.launch import doubles
    from dut_adapters.reference.control import base
    from dut_adapters.runtime import node
    from hil_shared.protocol import command_limit_mV, command_limit_V
    from plant_emulator import interlock, session
    from plant_emulator.model import equations

    limit = command_limit_V()
    assert (equations.U_FULL_SCALE_V, interlock.DRIVE_LIMIT_V, session.COMMAND_LIMIT_V, base.U_MAX_V,
            doubles.U_MAX_V) == (limit,) * 5
    assert node.U_LIMIT_MV == command_limit_mV()
    assert node.command_mV(12.0) == command_limit_mV() and node.command_mV(-12.0) == -command_limit_mV()


def _dbc_with(tmp_path, old: str, new: str):
    from hil_shared.protocol.codec import DEFAULT_DBC

    text = DEFAULT_DBC.read_text()
    assert old in text
    path = tmp_path / "edited.dbc"
    path.write_text(text.replace(old, new))
    return str(path)


def test_a_dbc_whose_command_signals_disagree_or_lack_the_limit_is_refused(tmp_path):
    from hil_shared.protocol import command_limit_V

    disagree = _dbc_with(tmp_path, 'SG_ 256 Valve2Cmd 10000;', 'SG_ 256 Valve2Cmd 8000;')
    with pytest.raises(ProtocolError, match="disagree on CommandLimit"):
        command_limit_V(disagree)
    (tmp_path / "b").mkdir()
    missing = _dbc_with(tmp_path / "b", 'BA_ "CommandLimit" SG_ 256 DriveCmd 10000;\n', '')
    with pytest.raises(ProtocolError, match="DriveCmd has no CommandLimit"):
        command_limit_V(missing)
    (tmp_path / "c").mkdir()
    beyond = _dbc_with(tmp_path / "c", 'SG_ 256 DriveCmd 10000;', 'SG_ 256 DriveCmd 20000;')
    with pytest.raises(ProtocolError, match="DriveCmd: CommandLimit 20000"):
        command_limit_V(beyond)
    (tmp_path / "d").mkdir()
    lower = _dbc_with(tmp_path / "d", 'SG_ 256 DriveCmd 10000;\nBA_ "CommandLimit" SG_ 256 Valve1Cmd 10000;\n'
                      'BA_ "CommandLimit" SG_ 256 Valve2Cmd 10000;',
                      'SG_ 256 DriveCmd 8000;\nBA_ "CommandLimit" SG_ 256 Valve1Cmd 8000;\n'
                      'BA_ "CommandLimit" SG_ 256 Valve2Cmd 8000;')
    assert command_limit_V(lower) == 8.0
