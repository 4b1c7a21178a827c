"""The bus knows its members: frames from anyone but this run's plant and DUT are counted and make the run an error.

Two cases through the CLI on a fixed udp_multicast group and port (what the docs once
suggested for watching a run): two runs sharing it, and a third node that sends a
spoofed ``PlantStatus(finished)``.  Both end ``error`` / ``foreign_traffic``, never a
firmware ``fail`` or a DUT that "hung"; the reference DUT does not obey the spoof.
Both end early: the emulator stops the run ``FOREIGN_STOP_S`` after the first foreign
frame, so the runs are given 20 s of simulated time and must end long before it.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import hil
from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import Protocol

PY = sys.executable
PATIENT = ("--heartbeat-timeout-s", "60", "--lockstep-timeout-s", "60")


def _fixed_bus() -> tuple[str, int]:
    return "ff11::" + ":".join(secrets.token_hex(2) for _ in range(3)), 20000 + secrets.randbelow(20000)


def _run(out: Path, channel: str, port: int, duration: str = "20") -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "hil", "run", "--condition", "table2-1", "--duration", duration, "--out",
                             str(out), "-q", *PATIENT, "--bus-channel", channel, "--bus-port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _result(p: subprocess.Popen, out: Path):
    _, err = p.communicate(timeout=900)
    assert "Traceback" not in err, err
    (run_dir,) = out.iterdir()
    return p.returncode, hil.load_run(run_dir)


@pytest.mark.timeout(1200)
def test_two_runs_on_one_group_and_port_are_both_foreign_traffic_errors(tmp_path):
    channel, port = _fixed_bus()
    a, b = _run(tmp_path / "a", channel, port), _run(tmp_path / "b", channel, port)
    stops = []
    for p, out in ((a, tmp_path / "a"), (b, tmp_path / "b")):
        code, res = _result(p, out)
        assert code == 3 and res.outcome == "error" and res.reason_code == "foreign_traffic", res.reason
        heard = [(res.frames[side] or {}).get("foreign") or 0 for side in ("plant", "dut")]
        assert max(heard) > 0, res.frames
        stops.append(res.safe_stop.reason)
        # the run ended early: a safe stop long before the 20 s planned (its own for foreign traffic, or its
        # DUT's exit when that DUT obeyed the other run's plant, whose status it heard first)
        assert res.steps.done < res.steps.planned // 2, res.steps
    assert "foreign_traffic" in stops, stops


@pytest.mark.timeout(1200)
def test_a_spoofed_plant_status_is_foreign_and_not_obeyed_by_the_reference_dut(tmp_path):
    channel, port = _fixed_bus()
    out = tmp_path / "runs"
    p = _run(out, channel, port)
    proto = Protocol()
    ep = BusEndpoint(BusConfig(channel=channel, port=port).resolved(), "spoofer")
    sent = []

    def spoof():
        # wait until the run is under way (its DUT answers set-points), then claim the plant has finished
        deadline = time.monotonic() + 600.0
        while time.monotonic() < deadline and p.poll() is None:
            for msg in ep.poll():
                d = proto.decode(msg)
                if d.status == "ok" and d.name == "DutCommand":
                    break
            else:
                time.sleep(0.01)
                continue
            break
        finished = proto.value_table("PlantStatus", "State")["finished"]
        for i in range(40):
            if p.poll() is not None:
                break
            ep.send(proto.can_message("PlantStatus", {"State": finished, "Reason": 0, "Step": 0}, i))
            sent.append(i)
            time.sleep(0.05)
    t = threading.Thread(target=spoof, daemon=True)
    t.start()
    code, res = _result(p, out)
    t.join(30)
    ep.close()
    assert sent, "the spoofer never sent"
    assert code == 3 and res.reason_code == "foreign_traffic", res.reason
    report = res.dut.report
    assert report is not None and report.frames["foreign"] > 0
    # the DUT ignored the spoofed "finished": it answered every step until the real plant's safe stop, which
    # came for the foreign traffic, long before the 20 s planned
    assert res.safe_stop.reason == "foreign_traffic", res.safe_stop
    assert report.exit_reason == "plant_safe_stop"
    assert res.steps.answered == res.steps.done < res.steps.planned // 2, res.steps
