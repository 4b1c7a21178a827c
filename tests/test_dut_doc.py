"""docs/dut.md (the wire contract) and docs/c_dut_kit.md: the generated sections equal the code, the stated facts hold."""

from __future__ import annotations

import re
from pathlib import Path

from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from dut_adapters.c.contract_doc import DUT_DOC, KIT_DOC, SECTIONS, update
from dut_adapters.reference.nominal import load_nominal_params
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared import settings
from hil_shared.protocol.codec import Protocol

ROOT = Path(__file__).resolve().parents[1]


def test_generated_sections_equal_what_the_code_renders():
    for path, sections in SECTIONS.items():
        text = path.read_text()
        assert update(text, sections, str(path)) == text, f"{path.name}: regenerate with python -m dut_adapters.c doc --write"


def test_chamber_sensor_scale_is_per_kilopascal_as_the_nominal_file_says():
    text = DUT_DOC.read_text()
    gain = load_nominal_params().values["sensors.pressure_gain_mV_per_Pa"]
    assert f"/ {gain * 1e3:g} mV/kPa" in text
    assert "0.4 mV/Pa" not in text  # the old doc's 1000x error


def test_the_datagram_in_the_doc_is_what_python_can_packs():
    text = DUT_DOC.read_text()
    dump = text.split("<!-- generated: datagram begin -->", 1)[1].split("```", 2)[1]
    raw = bytes.fromhex("".join(line[6:6 + 47] for line in dump.strip().splitlines()))
    msg = unpack_message(raw, check=True)
    assert pack_message(msg) == raw
    decoded = Protocol().decode(msg)
    assert decoded.status == "ok" and decoded.name == "DutCommand" and decoded.signals["StepEcho"] == 7


def test_every_runtime_flag_and_exit_reason_is_documented():
    text = DUT_DOC.read_text()
    for s in settings.settings_of(RuntimeOptions):
        assert f"`{s.flag}`" in text, s.flag
    sources = [ROOT / "dut_adapters" / "runtime" / name for name in ("node.py", "loop.py")]
    sources.append(ROOT / "dut_adapters" / "c" / "kit" / "hil_dut.c")
    reasons = set()
    for path in sources:
        src = path.read_text()
        reasons |= set(re.findall(r'request_stop\((?:n, )?"(\w+)"', src))
        reasons |= set(re.findall(r'"exit_reason"[:,] "(\w+)"', src))
    reasons |= {"plant_never_heard", "plant_silent"}  # passed on from silent_for()
    assert {"plant_finished", "sigterm", "config_error", "bus_error"} <= reasons
    section = text.split("## 9. The report", 1)[1].split("## 10.", 1)[0]
    for reason in reasons:
        assert f"`{reason}`" in section, reason


def test_the_fault_table_uses_the_dbcs_codes():
    text = DUT_DOC.read_text()
    codes = Protocol().value_table("DutHeartbeat", "FaultCode")
    for name in ("sensor_out_of_range", "frames_missing", "frames_stale", "e2e_error", "internal"):
        assert f"| {codes[name]} {name} |" in text, name
    for name, value in Protocol().value_table("DutHeartbeat", "State").items():
        assert f"| {value} {name} |" in text, name


def test_kit_doc_names_the_files_and_products_that_exist():
    text = KIT_DOC.read_text()
    kit = ROOT / "dut_adapters" / "c"
    for rel in re.findall(r"`((?:kit|examples)/[\w.]+)`", text):
        assert (kit / rel).is_file(), rel
    assert "cantools generate_c_source" in text and "cantools generate_c_source" in DUT_DOC.read_text()
