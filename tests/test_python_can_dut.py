"""python-can's conventions: a DUT that calls ``can.Bus()`` joins the run's bus; a live run can be sniffed.

The harness exports ``CAN_INTERFACE``, ``CAN_CHANNEL`` and ``CAN_CONFIG`` beside ``HIL_CAN_*``
(``BusConfig.to_env``); dut_adapters/examples/python_can_dut.py is a DUT written with plain python-can and
cantools that relies on nothing else.  ``python -m can.logger`` on a run's fixed group and
port records its frames (docs/dut.md, "Watching a run").
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).parent))
from c_kit_support import hil_run, passed  # noqa: E402

from hil_shared.bus import BusConfig, BusEndpoint, unique_multicast_group, unique_port  # noqa: E402
from hil_shared.protocol.codec import Protocol  # noqa: E402

HERE = Path(__file__).parent
PYTHON_CAN_VARS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


def _python_can_env(monkeypatch, env: dict) -> None:
    for var in PYTHON_CAN_VARS:
        monkeypatch.delenv(var, raising=False)
    for var, value in env.items():
        monkeypatch.setenv(var, value)


def test_bus_env_carries_python_cans_own_configuration(monkeypatch):
    cfg = BusConfig(options={"receive_own_messages": False}).resolved()
    env = cfg.to_env()
    assert env["CAN_INTERFACE"] == env["HIL_CAN_INTERFACE"] == "udp_multicast"
    assert env["CAN_CHANNEL"] == env["HIL_CAN_CHANNEL"] == cfg.channel
    assert json.loads(env["CAN_CONFIG"]) == {"port": cfg.port, "hop_limit": 1, "fd": True,
                                             "receive_own_messages": False}
    _python_can_env(monkeypatch, env)
    loaded = can.util.load_config()
    assert (loaded["interface"], loaded["channel"], loaded["port"], loaded["hop_limit"]) == \
           ("udp_multicast", cfg.channel, cfg.port, 1)
    socketcan = BusConfig(interface="socketcan", channel="vcan0").to_env()
    assert (socketcan["CAN_INTERFACE"], socketcan["CAN_CHANNEL"], json.loads(socketcan["CAN_CONFIG"])) == \
           ("socketcan", "vcan0", {})


def test_can_bus_without_arguments_hears_the_runs_bus(monkeypatch):
    cfg = BusConfig().resolved()
    _python_can_env(monkeypatch, cfg.to_env())
    proto = Protocol()
    with can.Bus() as bus, BusEndpoint(cfg, "plant") as plant:
        frame = proto.can_message("PlantStatus", {"State": 0, "Reason": 0, "Step": 0}, 0)
        deadline = time.monotonic() + 30.0
        got = None
        while got is None and time.monotonic() < deadline:
            plant.send(frame)
            got = bus.recv(timeout=0.2)
        assert got is not None, "can.Bus() did not hear the run's bus"
        assert got.arbitration_id == 0x710 and proto.decode(got).status == "ok"


def test_a_dut_that_only_calls_can_bus_runs_table1_1_to_the_end(tmp_path):
    code, result, run_dir = hil_run(tmp_path, "--dut-cmd", sys.executable, "-m",
                                    "dut_adapters.examples.python_can_dut")
    assert code == 0, result.get("reason")
    assert passed(result)
    assert result["steps"]["done"] == result["steps"]["planned"] == 7000
    report = json.loads((run_dir / "dut_report.json").read_text())
    assert report["exit_reason"] == "plant_finished" and report["steps"]["answered"] == 7000
    config = report["python_can_config"]  # what the DUT was told, both ways: the same bus
    assert config["CAN_INTERFACE"] == "udp_multicast"
    assert config["CAN_CHANNEL"] == config["HIL_CAN_CHANNEL"] and config["CAN_CHANNEL"].startswith("ff11::")
    assert json.loads(config["CAN_CONFIG"])["port"] == int(config["HIL_CAN_PORT"])
    frames = report["frames"]
    assert frames["lost"] == 0 and frames["corrupt"] == 0
    assert frames["own_echo"] >= frames["by_message"]["DutCommand"]["sent"] == 7000  # its echoes came back


def test_a_live_run_can_be_sniffed_with_can_logger(tmp_path):
    group, port = unique_multicast_group(), unique_port()
    log = tmp_path / "run.asc"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "udp_multicast", "-c", group,
                               "--bus-kwargs", f"port={port}", "-f", str(log)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert logger.stdout.readline().startswith("Connected to UdpMulticastBus")
        code, result, _ = hil_run(tmp_path / "runs", "--controller", "pid", "--duration", "2",
                                  "--bus-channel", group, "--bus-port", str(port))
        assert code == 0, result.get("reason")
    finally:
        logger.send_signal(signal.SIGINT)
        logger.communicate(timeout=60)
    proto = Protocol()
    ids, decoded = Counter(), Counter()
    for msg in can.ASCReader(str(log)):
        ids[msg.arbitration_id] += 1
        if proto.decode(msg).status == "ok":
            decoded[msg.arbitration_id] += 1
    steps = result["steps"]["done"]
    assert steps == 2000
    for frame_id in (0x100, 0x110, 0x111, 0x112, 0x710, 0x720):  # both directions, every kind
        assert decoded[frame_id] > 0, f"0x{frame_id:03X} not in the log"
    for frame_id in (0x100, 0x110, 0x111, 0x112):  # at most one per step (a busy logger may drop some)
        assert ids[frame_id] <= steps
    assert sum(ids.values()) == sum(decoded.values())  # every logged frame decodes with the DBC
