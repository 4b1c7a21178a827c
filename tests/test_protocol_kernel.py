"""The compiled multi-frame encoder gives the codec's bytes, refuses what the codec refuses, and saturates
exactly as the emulator's link clips (``hil_shared.protocol.kernel``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from hil_shared.errors import ProtocolError
from hil_shared.protocol import Protocol
from hil_shared.protocol.codec import DEFAULT_DBC
from hil_shared.protocol.kernel import FrameBatch
from plant_emulator.link import STEP_MESSAGES, STEP_SIGNALS

PROTO = Protocol()
PAYLOAD = {m.name: [s for s in m.signals if s.name not in ("Counter", "CRC")] for m in PROTO.db.messages}


def _value(sig):
    """A value for ``sig``: inside its range, at its edges, just outside, NaN, or half-way between two raws."""
    lo, hi, scale = sig.minimum, sig.maximum, sig.scale
    return st.one_of(
        st.floats(lo, hi), st.integers(math.ceil(lo), math.floor(hi)), st.sampled_from([lo, hi]),
        st.sampled_from([lo - scale, hi + scale, lo - 0.5 * scale, hi + 1e-3, math.nan]),
        st.integers(int(lo / scale), int(hi / scale) - 1).map(lambda r: (r + 0.5) * scale))


def _codec_or_error(name: str, signals: dict, counter: int):
    try:
        return PROTO.encode(name, signals, counter)
    except ProtocolError:
        return "refused"


@pytest.mark.parametrize("name", sorted(PAYLOAD))
@settings(max_examples=400, deadline=None)
@given(data=st.data(), counter=st.integers(0, 10**6))
def test_one_message_batch_gives_the_codecs_bytes_or_its_refusal(name, data, counter):
    sigs = PAYLOAD[name]
    values = [data.draw(_value(s), label=s.name) for s in sigs]
    batch = FrameBatch(PROTO, (name,), tuple((name, s.name) for s in sigs))
    want = _codec_or_error(name, {s.name: v for s, v in zip(sigs, values)}, counter)
    try:
        got = batch.encode(values, counter)[0]
    except ProtocolError:
        got = "refused"
    assert got == want


def _link_clip(sig, value: float) -> float:
    """What :meth:`plant_emulator.link.PlantLink._clip` does to a sensor value."""
    lo, hi = float(sig.minimum), float(sig.maximum)
    if value < lo:
        return lo
    if value > hi:
        return hi
    return lo if value != value else value


@settings(max_examples=400, deadline=None)
@given(data=st.data(), step=st.integers(0, 10**7))
def test_step_batch_saturates_like_the_link_then_gives_the_codecs_bytes(data, step):
    sigs = [PROTO.message(m).get_signal_by_name(s) for m, s in STEP_SIGNALS]
    values = [data.draw(_value(s), label=s.name) for s in sigs]
    values[5] = values[7] = step % 65536  # both Step signals
    batch = FrameBatch(PROTO, STEP_MESSAGES, STEP_SIGNALS, saturate=True)
    per_message: dict[str, dict] = {}
    clipped = 0
    for (message, key), sig, v in zip(STEP_SIGNALS, sigs, values):
        c = _link_clip(sig, v)
        clipped += c != v or v != v
        per_message.setdefault(message, {})[key] = c
    assert batch.encode(values, step) == [PROTO.encode(m, per_message[m], step % 16) for m in STEP_MESSAGES]
    assert batch.clipped == clipped


def test_refusals_name_the_message_the_signal_and_the_value():
    batch = FrameBatch(PROTO, ("DutCommand",), tuple(("DutCommand", s.name) for s in PAYLOAD["DutCommand"]))
    assert batch.encode((1, 2.0, 0.0, -4.0), 3) == [PROTO.encode("DutCommand", {"StepEcho": 1, "DriveCmd": 2.0,
                                                                                "Valve1Cmd": 0.0, "Valve2Cmd": -4.0}, 3)]
    with pytest.raises(ProtocolError, match=r"cannot encode DutCommand: DriveCmd = 20000\.0 outside \[-16384, 16382\]"):
        batch.encode((1, 20000.0, 0.0, 0.0), 0)
    with pytest.raises(ProtocolError, match="Valve1Cmd = nan outside"):
        batch.encode((1, 0.0, math.nan, 0.0), 0)
    with pytest.raises(ProtocolError, match="cannot encode DutCommand: values"):
        batch.encode((1, "a lot", 0.0, 0.0), 0)


def test_given_signals_must_cover_the_payload_exactly_once():
    with pytest.raises(ProtocolError, match=r"do not cover \[\('DutCommand', 'Valve2Cmd'\)\]"):
        FrameBatch(PROTO, ("DutCommand",), (("DutCommand", "StepEcho"), ("DutCommand", "DriveCmd"),
                                             ("DutCommand", "Valve1Cmd")))
    with pytest.raises(ProtocolError, match="exactly once"):
        FrameBatch(PROTO, ("DutCommand",), tuple(("DutCommand", s.name) for s in PAYLOAD["DutCommand"])
                   + (("DutCommand", "DriveCmd"),))


def test_a_big_endian_signal_is_refused_at_construction_so_callers_keep_the_codec(tmp_path: Path):
    """A DBC the kernel cannot pack (a Motorola-order signal) makes FrameBatch refuse; the emulator's link
    then sends through the codec (its ``ProtocolError`` fallback)."""
    text = DEFAULT_DBC.read_text().replace("SG_ Uptime : 24|32@1+", "SG_ Uptime : 31|32@0+")
    dbc = tmp_path / "motorola.dbc"
    dbc.write_text(text)
    proto = Protocol(dbc)
    assert proto.message("DutHeartbeat").get_signal_by_name("Uptime").byte_order == "big_endian"
    with pytest.raises(ProtocolError, match="DutHeartbeat.Uptime is not a little-endian integer signal"):
        FrameBatch(proto, ("DutHeartbeat",), tuple(("DutHeartbeat", s.name) for s in PAYLOAD["DutHeartbeat"]))


def test_the_dut_runtime_and_the_reference_firmware_load_no_numba():
    """The compiled encoder is the emulator's: a DUT process starts without numba's import (seconds on a
    loaded host, for no gain on one frame a step)."""
    import subprocess
    import sys

    code = ("import sys, dut_adapters.runtime.loop, dut_adapters.reference.firmware; "
            "print(sorted(m for m in sys.modules if m == 'numba' or m.startswith('numba.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"
