"""Malformed frames: the emulator's receive path (``PlantLink.handle``, what the loop calls for every frame)
under random frames (Hypothesis), and a real lockstep run against a DUT that mixes malformed frames in."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.conditions import get_condition
from hil_shared.protocol.codec import default_protocol
from hil_shared.recording import read_recording
import hil
from plant_emulator.link import PlantLink

HERE = Path(__file__).resolve().parent
PROTO = default_protocol()
STATUSES = ("ok", "bad_crc", "bad_length", "unknown_id", "extended_id", "remote", "error_frame", "fd_frame")


@pytest.fixture(scope="module")
def endpoint():
    ep = BusEndpoint(BusConfig().resolved(), "plant-fuzz")
    yield ep
    ep.close()


def _valid(name: str, draw) -> bytes:
    if name == "DutCommand":
        sig = {"StepEcho": draw(st.integers(0, 1023)),
               **{k: draw(st.integers(-8192, 8191)) * 2 for k in ("DriveCmd", "Valve1Cmd", "Valve2Cmd")}}
    else:
        sig = {"State": draw(st.integers(0, 2)), "FaultCode": 0, "Uptime": draw(st.integers(0, 2**32 - 1))}
    return PROTO.encode(name, sig, draw(st.integers(0, 15)))


@st.composite
def frames(draw):
    kind = draw(st.sampled_from(("valid", "flipped", "short", "random", "remote", "error", "fd", "extended")))
    name = draw(st.sampled_from(("DutCommand", "DutHeartbeat")))
    aid = PROTO.frame_id(name)
    if kind == "valid":
        return can.Message(arbitration_id=aid, data=_valid(name, draw), is_extended_id=False)
    if kind == "flipped":
        data = bytearray(_valid(name, draw))
        i = draw(st.integers(0, 7))
        data[i] ^= draw(st.integers(1, 255))
        return can.Message(arbitration_id=aid, data=bytes(data), is_extended_id=False)
    if kind == "short":
        return can.Message(arbitration_id=aid, data=draw(st.binary(min_size=0, max_size=7)), is_extended_id=False)
    if kind == "remote":
        return can.Message(arbitration_id=aid, is_remote_frame=True, dlc=draw(st.integers(0, 8)), is_extended_id=False)
    if kind == "error":
        return can.Message(arbitration_id=draw(st.integers(0, 0x7FF)), is_error_frame=True, data=bytes(8))
    if kind == "fd":
        return can.Message(arbitration_id=aid, is_fd=True, data=draw(st.binary(min_size=0, max_size=64)),
                           is_extended_id=False)
    if kind == "extended":
        return can.Message(arbitration_id=draw(st.integers(0, 0x1FFFFFFF)), data=draw(st.binary(max_size=8)),
                           is_extended_id=True)
    return can.Message(arbitration_id=draw(st.integers(0, 0x7FF)), data=draw(st.binary(max_size=8)),
                       is_extended_id=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch=st.lists(frames(), min_size=1, max_size=60), expected=st.integers(0, 5000))
def test_random_frames_are_counted_by_kind_and_never_raise(endpoint, batch, expected):
    link = PlantLink(endpoint, PROTO)
    link.expected_step = expected
    for msg in batch:
        link.handle(msg)  # never raises
    want = Counter(PROTO.decode(m).status for m in batch)
    stats = list(link.rx.values()) + [link.rx_other]
    assert sum(s.received for s in stats) == len(batch)
    got = {"ok": sum(s.ok for s in stats), "bad_crc": sum(s.corrupt for s in stats)}
    for status in STATUSES[2:]:
        got[status] = sum(getattr(s, status) for s in stats)
    assert got == {k: want.get(k, 0) for k in STATUSES}
    # the DUT's two messages are counted as theirs, everything else under "other"
    assert link.rx["DutCommand"].received == sum(PROTO.decode(m).name == "DutCommand" for m in batch)
    # the emulator keeps going: a well-formed answer to the step it waits on is still taken
    sig = {"StepEcho": expected % 1024, "DriveCmd": 1234, "Valve1Cmd": -2000, "Valve2Cmd": 0}
    link.handle(PROTO.can_message("DutCommand", sig, 3))
    assert link.answer_step == expected and link.answer_cmd == pytest.approx((1.234, -2.0, 0.0))


def test_lockstep_run_with_a_dut_sending_malformed_frames_completes_with_the_counts(tmp_path):
    bad_at, steps = 100, 800
    cond = get_condition("table1-1").with_overrides(duration_s=steps * 1e-3, settle_s=0.2, ramp_s=0.1)
    r = hil.run(cond, dut=[sys.executable, str(HERE / "bad_dut_malformed.py")], out=str(tmp_path / "runs"),
                dut_env={"BAD_AFTER_STEPS": str(bad_at)}).to_json()
    assert r["outcome"] != "error", r["reason"]
    assert r["steps"]["done"] == steps
    k = (steps - bad_at) // 8  # each kind once per 8 steps
    cmd = r["frames"]["plant_per_message"]["DutCommand"]
    tot = r["frames"]["plant"]
    assert cmd["bad_length"] == pytest.approx(k, abs=1)
    assert cmd["corrupt"] == pytest.approx(k, abs=1)
    assert cmd["lost"] >= 4 * k - 4  # each counter jump of +5 loses 4
    assert cmd["repeated"] == pytest.approx(k, abs=1)
    assert tot["unknown_id"] == pytest.approx(k, abs=1)
    assert tot["extended_id"] == pytest.approx(k, abs=1)
    # remote and error frames: counted when the bus backend carries them (udp_multicast does)
    assert tot["remote"] + tot["undecodable"] >= k - 1 and tot["error_frame"] + tot["undecodable"] >= k - 1
    rec = read_recording(Path(r["run_dir"]) / "recording.mcap")
    rx = [s for s, d in zip(rec.frames["status"], rec.frames["direction"]) if d == "rx"]
    seen = Counter(rx)
    assert seen["bad_crc"] == cmd["corrupt"] and seen["bad_length"] == cmd["bad_length"]
    assert seen["unknown_id"] == tot["unknown_id"] and seen["extended_id"] == tot["extended_id"]
    truth = rec.truth["step"]
    assert np.array_equal(truth, np.arange(steps))
