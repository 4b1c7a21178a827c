"""Small things a new user notices: repeated progress lines, hidden choices, E2E helpers, the shipped example."""

from __future__ import annotations

import importlib.util
import io

import pytest

from hil.progress import Progress
from hil_shared.protocol import check, counter_of, crc8_sae_j1850, default_protocol, frame_crc, protect


def test_progress_on_a_log_prints_starting_once_not_every_interval():
    out = io.StringIO()
    bar = Progress(out, "table1-1 pid lockstep", every_s=0.0)
    for _ in range(5):
        bar.bar(None, None)
    bar.bar(10, 100)
    assert out.getvalue().splitlines()[0] == "table1-1 pid lockstep: starting"
    assert out.getvalue().count("starting") == 1 and "step 10/100" in out.getvalue()


def test_controller_help_lists_the_controllers(capsys):
    from dut_adapters.reference.control import CONTROLLERS
    from hil.cli import main

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(one of: {', '.join(CONTROLLERS)})" in text


def test_public_e2e_helpers_make_frames_the_codec_accepts():
    proto = default_protocol()
    msg = proto.message("DutCommand")
    raw = msg.encode({"CRC": 0, "Counter": 0, "StepEcho": 17, "DriveCmd": 1200, "Valve1Cmd": -300,
                      "Valve2Cmd": 0})
    data = protect(proto.data_id("DutCommand"), raw, counter=21)
    assert counter_of(data) == 21 % 16 and check(proto.data_id("DutCommand"), data)
    assert data == proto.encode("DutCommand", {"StepEcho": 17, "DriveCmd": 1200, "Valve1Cmd": -300,
                                               "Valve2Cmd": 0}, 5)
    assert proto.decode_raw(msg.frame_id, data).status == "ok"
    bad = bytes([data[0] ^ 1]) + data[1:]
    assert not check(proto.data_id("DutCommand"), bad)
    assert frame_crc(proto.data_id("DutCommand"), data) == data[0]
    assert crc8_sae_j1850(b"123456789") == 0x4B
    with pytest.raises(ValueError, match="at least 2 bytes"):
        protect(1, b"\x00", 0)


def test_the_python_can_example_dut_ships_in_the_package():
    spec = importlib.util.find_spec("dut_adapters.examples.python_can_dut")
    assert spec is not None and spec.origin.endswith("dut_adapters/examples/python_can_dut.py")


def test_every_e2e_helper_docs_api_lists_is_a_public_name_of_hil_shared_protocol():
    import re
    from pathlib import Path

    import hil_shared.protocol as protocol

    doc = (Path(__file__).resolve().parent.parent / "docs" / "api.md").read_text()
    table = doc.split("## The E2E helpers", 1)[1].split("\n\n| name |", 1)[1].split("\n\n", 1)[0]
    listed = re.findall(r"^\| `([A-Za-z_0-9]+)", table, re.M)
    assert {"protect", "check", "counter_of", "frame_crc", "crc8_sae_j1850", "CounterMonitor", "Protocol"} <= set(listed)
    assert sorted(set(listed) - set(protocol.__all__)) == []
    assert all(hasattr(protocol, name) for name in protocol.__all__)
